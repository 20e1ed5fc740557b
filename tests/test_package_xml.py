"""package.xml: every depend key exists for rosdep, and every import of a package is declared.

rosdep's database cannot be downloaded here; the keys below were read from ros/rosdistro at
ROSDISTRO_COMMIT: ROS packages from jazzy/distribution.yaml, system keys from
rosdep/python.yaml (none needed from rosdep/base.yaml). Imports with no key at all are
installed by pip from requirements.txt (NO_KEY); the README says so.
"""

import ast
import sys
import xml.etree.ElementTree as ET

import pytest
from conftest import ROOT

ROSDISTRO_COMMIT = '8468e88ccd523427f9131e39d2af0938f1c298b2'   # 2026-08-22
#: jazzy/distribution.yaml: released packages (and the repository that releases them)
JAZZY_PACKAGES = {
    'rclpy': 'rclpy', 'rcl_interfaces': 'rcl_interfaces',
    'builtin_interfaces': 'rcl_interfaces', 'geometry_msgs': 'common_interfaces',
    'nav_msgs': 'common_interfaces', 'std_msgs': 'common_interfaces',
    'std_srvs': 'common_interfaces', 'visualization_msgs': 'common_interfaces',
    'diagnostic_msgs': 'common_interfaces',
    'tf2_msgs': 'geometry2', 'nav2_msgs': 'navigation2', 'launch': 'launch',
    'launch_ros': 'launch_ros',
    'ament_index_python': 'ament_index',
}
#: rosdep/python.yaml: key -> what it installs on Ubuntu (apt package, or pip: wheel)
ROSDEP_KEYS = {
    'python3-numpy': 'python3-numpy', 'python3-scipy': 'python3-scipy',
    'python3-matplotlib': 'python3-matplotlib', 'python3-yaml': 'python3-yaml',
    'python3-tqdm': 'python3-tqdm', 'python3-pytest': 'python3-pytest',
    'python3-lz4': 'python3-lz4', 'python3-zstandard': 'python3-zstandard',
    'python3-serial': 'python3-serial', 'python3-torch': 'python3-torch',
    'python3-pybullet-pip': 'pip: pybullet', 'python3-pymavlink-pip': 'pip: pymavlink',
    'python3-rosbags-pip': 'pip: rosbags', 'mcap-ros2-support': 'pip: mcap-ros2-support',
}
OWN = {'drone_sim', 'demo_recorder', 'micrl_planner'}
#: import name -> the key that provides it
IMPORT_KEY = {
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'matplotlib': 'python3-matplotlib',
    'yaml': 'python3-yaml', 'tqdm': 'python3-tqdm', 'serial': 'python3-serial',
    'torch': 'python3-torch', 'pybullet': 'python3-pybullet-pip',
    'pymavlink': 'python3-pymavlink-pip', 'rosbags': 'python3-rosbags-pip',
    'mcap': 'mcap-ros2-support',      # no key of its own; the mcap-ros2-support wheel needs it
    'lz4': 'python3-lz4', 'zstandard': 'python3-zstandard',
    **{p: p for p in JAZZY_PACKAGES},
}
#: imports no rosdep key provides: pip installs them (requirement name)
NO_KEY = {'rerun': 'rerun-sdk', 'mcap': 'mcap'}
#: message packages no distribution releases, imported only where asked for (``adapt --px4``):
#: `make` builds them from interfaces/; a PX4 workspace has its own (its autopilot's release)
WORKSPACE_ONLY = {'px4_msgs'}
BUILD_ONLY = {'setuptools'}          # setup.py's, as in ros2/examples (not declared)
PACKAGES = sorted(OWN)


def depends(pkg: str) -> dict[str, str]:
    root = ET.parse(ROOT / 'ros_ws' / 'src' / pkg / 'package.xml').getroot()
    return {e.text.strip(): e.tag for e in root if e.tag.endswith('depend')}


def imports(pkg: str) -> set[str]:
    found = set()
    for f in (ROOT / 'ros_ws' / 'src' / pkg).rglob('*.py'):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name.split('.')[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split('.')[0])
    return found - set(sys.stdlib_module_names) - {'__future__'} - BUILD_ONLY


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_key_exists_in_rosdistro(pkg):
    for key in depends(pkg):
        assert key in OWN or key in JAZZY_PACKAGES or key in ROSDEP_KEYS, (
            f'{pkg}/package.xml: {key} is no Jazzy package nor rosdep key (checked at '
            f'rosdistro {ROSDISTRO_COMMIT[:12]}); add it here only after reading it there')


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_import_is_declared(pkg):
    declared = depends(pkg)
    for name in sorted(imports(pkg)):
        if name == pkg or name in WORKSPACE_ONLY:
            continue
        key = name if name in OWN else IMPORT_KEY.get(name)
        if key is None:
            assert name in NO_KEY, f'{pkg} imports {name}: map it to a rosdep key or NO_KEY'
        else:
            assert key in declared, f'{pkg} imports {name}: declare <exec_depend>{key}'


def test_imports_without_a_key_are_in_requirements():
    wanted = {line.split('==')[0].strip() for line in
              (ROOT / 'requirements.txt').read_text().splitlines()
              if line.strip() and not line.startswith('#')}
    assert set(NO_KEY.values()) <= wanted


@pytest.mark.parametrize('pkg', PACKAGES)
def test_license_and_maintainer(pkg):
    root = ET.parse(ROOT / 'ros_ws' / 'src' / pkg / 'package.xml').getroot()
    assert root.findtext('license') == 'Apache-2.0'
    assert 'Apache License' in (ROOT / 'LICENSE').read_text()
    assert 'Version 2.0, January 2004' in (ROOT / 'LICENSE').read_text()
    # a placeholder stays visibly one (RFC 2606 .invalid, and says so) until a real
    # maintainer is named
    if root.find('maintainer').get('email').endswith('.invalid'):
        assert 'Placeholder: set the name and e-mail' in (
            ROOT / 'ros_ws' / 'src' / pkg / 'package.xml').read_text()


def test_the_verified_keys_are_the_ones_used():
    used = set().union(*(depends(p) for p in PACKAGES)) - OWN
    assert used == set(JAZZY_PACKAGES) | set(ROSDEP_KEYS), (
        used ^ (set(JAZZY_PACKAGES) | set(ROSDEP_KEYS)))
