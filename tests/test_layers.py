"""The layout holds: every import runs down the layers of docs/design.md, none forms a cycle,
and no module outgrows one screenful of ideas (450 lines).

Computed from the source's AST (every ``import``, at the top or inside a function), so a
lazy import counts like any other: a cycle hidden in a function is still a cycle.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

SRC = pathlib.Path(__file__).resolve().parents[1] / 'ros_ws' / 'src'
PACKAGES = ('drone_sim', 'demo_recorder', 'micrl_planner')
MAX_LINES = 450

#: module → layer for the flat packages (a module not listed fails the test: place it).
FLAT = {
    'drone_sim': {
        'core': ('errors', 'seeds', 'arena', 'interfaces', 'episode', 'sim_params', 'style',
                 'files'),
        'physics': ('sim_config', 'env', 'follow', 'expert'),
        'msgs': ('ros_msgs',),
        'node': ('nodes', 'sim_node'),
        'cli': ('cli', 'sim_cli', 'fly', 'launch_args'),
    },
    'demo_recorder': {
        'data': ('bag', 'clean', 'loader', 'manifest', 'mcap_read', 'msgtypes', 'record_config'),
        'node': ('record_node',),
        'cli': ('record_cli', 'generate', 'replay', 'replay_results'),
    },
}
#: what each layer may import (itself included), as (package, layer) pairs; micrl_planner's
#: layers are its subpackages.
D = 'drone_sim'
R = 'demo_recorder'
P = 'micrl_planner'
_SIM_LIB = {(D, 'core'), (D, 'physics'), (D, 'msgs')}
ALLOWED = {
    (D, 'core'): {(D, 'core')},
    (D, 'physics'): {(D, 'core'), (D, 'physics')},
    (D, 'msgs'): {(D, 'core'), (D, 'msgs')},
    (D, 'node'): _SIM_LIB | {(D, 'node')},
    (D, 'cli'): _SIM_LIB | {(D, 'node'), (D, 'cli')},
    (R, 'data'): _SIM_LIB | {(R, 'data')},
    (R, 'node'): _SIM_LIB | {(D, 'node'), (R, 'data'), (R, 'node')},
    (R, 'cli'): _SIM_LIB | {(D, 'node'), (D, 'cli'), (R, 'data'), (R, 'node'), (R, 'cli')},
    (P, 'learning'): {(D, 'core'), (P, 'learning')},
    (P, 'training'): {(D, 'core'), (D, 'physics'), (R, 'data'), (P, 'learning'),
                      (P, 'training')},
    (P, 'planning'): {(D, 'core'), (D, 'physics'), (P, 'learning'), (P, 'planning')},
    (P, 'evaluation'): _SIM_LIB | {(R, 'data'), (P, 'learning'), (P, 'training'),
                                   (P, 'planning'), (P, 'evaluation')},
    (P, 'vehicle'): _SIM_LIB | {(P, 'planning'), (P, 'vehicle')},
    (P, 'cli'): None,    # the command lines wire everything
    (P, ''): set(),      # micrl_planner/__init__.py imports nothing
}
#: third-party imports a layer may not make (ROS-free cores stay importable without ROS).
FORBIDDEN = {
    (D, 'core'): ('rclpy', 'pybullet', 'torch'),
    (D, 'physics'): ('rclpy', 'torch'),
    (D, 'msgs'): ('rclpy', 'pybullet', 'torch'),
    (R, 'data'): ('rclpy', 'torch'),
    (P, 'learning'): ('rclpy', 'pymavlink', 'pybullet', 'rerun', 'rosbags', 'mcap'),
    (P, 'training'): ('rclpy', 'pymavlink'),
    (P, 'planning'): ('rclpy', 'pymavlink', 'torch'),
    (P, 'evaluation'): ('rclpy', 'pymavlink'),
}


def modules():
    """{dotted name: path} of every module of the three packages."""
    out = {}
    for pkg in PACKAGES:
        root = SRC / pkg
        for path in sorted((root / pkg).rglob('*.py')):
            rel = path.relative_to(root).with_suffix('')
            parts = rel.parts[:-1] if rel.name == '__init__' else rel.parts
            out['.'.join(parts)] = path
    return out


def layer(name: str) -> tuple[str, str]:
    pkg, *rest = name.split('.')
    if pkg == P:
        return (P, rest[0] if len(rest) > 1 or (rest and rest[0] in {
            k[1] for k in ALLOWED if k[0] == P}) else '')
    if not rest:
        return (pkg, 'core' if pkg == D else 'data')
    for lay, mods in FLAT[pkg].items():
        if rest[0] in mods:
            return (pkg, lay)
    raise AssertionError(f'{name}: no layer (add it to FLAT in tests/test_layers.py)')


def imports(name: str, path: pathlib.Path, known) -> tuple[set[str], set[str]]:
    """(the project's modules ``name`` imports anywhere, the third-party packages it imports
    at its top level: a lazy ``import rclpy`` inside a function that builds a QoS profile
    keeps the module importable without ROS)."""
    tree = ast.parse(path.read_text(), str(path))
    ours, theirs = set(), set()
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    top_level = {id(n) for n in tree.body}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                base = '.'.join(package.split('.')[:len(package.split('.')) - node.level + 1]
                                + ([base] if base else []))
            targets = [f'{base}.{a.name}' for a in node.names] + [base]
        else:
            continue
        for t in targets:
            top = t.split('.')[0]
            if top in PACKAGES:
                while t and t not in known:
                    t = t.rpartition('.')[0]
                if t and t != name:
                    ours.add(t)
            elif top and id(node) in top_level:
                theirs.add(top)
    return ours, theirs


MODULES = modules()
GRAPH = {n: imports(n, p, MODULES) for n, p in MODULES.items()}


def test_every_module_has_a_layer_and_imports_only_downward():
    bad = []
    for name, (ours, theirs) in GRAPH.items():
        mine = layer(name)
        allowed = ALLOWED[mine]
        for dep in sorted(ours):
            theirs_layer = layer(dep)
            # a package's __init__ is its own layer's, and importing a parent package
            # (for its docstring or a name it holds) is importing its layer
            if allowed is not None and theirs_layer not in allowed and theirs_layer != mine:
                bad.append(f'{name} ({"/".join(mine)}) imports {dep} ({"/".join(theirs_layer)})')
        for pkg in FORBIDDEN.get(mine, ()):
            if pkg in theirs:
                bad.append(f'{name} ({"/".join(mine)}) imports {pkg}')
    assert not bad, '\n'.join(bad)


def test_no_import_cycles():
    """Tarjan's strongly connected components of the module graph: all of size one."""
    index, low, stack, on, comps = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in GRAPH[v][0]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in GRAPH:
        if v not in index:
            visit(v)
    assert not comps, '\n'.join(' <-> '.join(c) for c in comps)


@pytest.mark.parametrize('name', sorted(MODULES))
def test_module_is_short(name):
    n = len(MODULES[name].read_text().splitlines())
    assert n <= MAX_LINES, f'{name}: {n} lines (at most {MAX_LINES}: split it along a seam)'


def test_the_checker_sees_a_violation(tmp_path):
    """The rules bite: a learning module that imports the vehicle layer, or rclpy, fails."""
    fake = tmp_path / 'x.py'
    fake.write_text('import rclpy\nfrom micrl_planner.vehicle import sinks\n')
    ours, theirs = imports('micrl_planner.learning.x', fake, MODULES)
    assert layer(next(iter(ours))) == (P, 'vehicle')
    assert layer(next(iter(ours))) not in ALLOWED[(P, 'learning')]
    assert 'rclpy' in theirs and 'rclpy' in FORBIDDEN[(P, 'learning')]
