"""Shared test settings: an isolated DDS domain, the install tree on the path, deadlines."""

from __future__ import annotations

import os
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
INSTALL = ROOT / 'ros_ws' / 'install'
PKGS = ('drone_sim', 'demo_recorder', 'micrl_planner')
SITE = f'lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages'

# One DDS domain per test process, so parallel sessions on one machine never hear each other:
# a session takes the four domains from 4k + 1 (k from its pid), each of its pytest-xdist
# workers one of them (`make test` runs two); discovery stays on this host (127.0.0.1).
_BASE = int(os.environ.setdefault('ROS_DOMAIN_ID', str(1 + 4 * (os.getpid() % 57))))
_WORKER = os.environ.get('PYTEST_XDIST_WORKER', '')
if _WORKER.startswith('gw'):
    os.environ['ROS_DOMAIN_ID'] = str((_BASE + int(_WORKER[2:])) % 233)
    # one torch thread per worker and per command it starts: two workers on two cores with
    # two threads each oversubscribe the cores (CONTRIBUTING.md, "Run the tests")
    os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
os.environ.setdefault('MPLBACKEND', 'Agg')


def ros_env() -> dict:
    """Environment of a shell that sourced install/setup.bash (for installed executables)."""
    env = dict(os.environ)
    site = [str(INSTALL / p / SITE) for p in PKGS]
    env['PYTHONPATH'] = os.pathsep.join(site + [env.get('PYTHONPATH', '')]).rstrip(os.pathsep)
    prefixes = [str(INSTALL / p) for p in PKGS] + [sys.prefix]
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(prefixes)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def executable(pkg: str, name: str) -> pathlib.Path:
    """The file `ros2 run <pkg> <name>` would start."""
    path = INSTALL / pkg / 'lib' / pkg / name
    if not path.exists():
        pytest.fail(f'{path} missing: run `make build` first')
    return path


@pytest.fixture(autouse=True)
def _sigint_handled():
    """Each test starts with Python's own SIGINT handler: a test run after one that left SIGINT
    ignored in this process would start subprocesses that ignore Ctrl-C too (an ignored signal
    stays ignored across exec), e.g. `replay --serve` never stopping on SIGINT."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield


@pytest.fixture(scope='session')
def tiny_dataset(tmp_path_factory) -> pathlib.Path:
    """The manifest of a small generated dataset (2 training tasks with 2 D_eval demos, 1
    test task, seed 3), made once per session; tests that change it copy it first."""
    from demo_recorder.generate import main as generate

    out = tmp_path_factory.mktemp('data')
    assert generate(['--out', str(out), '--train-tasks', '2', '--eval-demos', '2',
                     '--test-tasks', '1', '--seed', '3']) in (0, None)
    return out / 'manifest.json'


def interrupt_training(out: pathlib.Path, args: list, env: dict | None = None,
                       signum=None) -> tuple[int, str]:
    """Start `python -m micrl_planner.cli.train --out OUT ARGS`, send ``signum`` (SIGINT) once
    OUT is first written, and return (exit status, stderr)."""
    import signal
    import subprocess
    import time

    proc = subprocess.Popen([sys.executable, '-m', 'micrl_planner.cli.train', '--out', str(out),
                             *args], stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 120
    while not out.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert out.exists(), proc.communicate()[1]
    proc.send_signal(signal.SIGINT if signum is None else signum)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def bad_priors(folder: pathlib.Path) -> list[tuple[pathlib.Path, str]]:
    """(checkpoint, words its refusal names): the shipped M-ICRL prior with one defect each
    (tensors of the wrong shape, NaN, 1e30; another heading set; a directory), all of which
    a command must refuse in one line before use."""
    import torch

    from micrl_planner.learning.prior import DATA_DIR, Prior

    good = Prior.load(DATA_DIR / 'micrl.pt')
    out = []
    for name, theta, words in (('short', good.theta[:-1], 'its network needs'),
                               ('nan', torch.full_like(good.theta, float('nan')), 'NaN'),
                               ('huge', good.theta * 0 + 1e30, 'beyond')):
        path = folder / f'{name}.pt'
        Prior('micrl', theta, good.omega, good.config, log_step=good.log_step).save(path)
        out.append((path, words))
    sixteen = Prior('micrl', good.theta, good.omega, {**good.config, 'n_headings': 16},
                    log_step=good.log_step)
    out.append((sixteen.save(folder / 'h16.pt'), '16 headings'))
    (folder / 'a_dir.pt').mkdir()
    out.append((folder / 'a_dir.pt', 'is a directory'))
    return out
