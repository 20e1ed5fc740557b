"""SIGTERM (what `ros2 launch`, systemd, `timeout` and `docker stop` send) and SIGINT to the
installed node commands, at each stage of their work: each exits within seconds, in one line.

`adapt` importing, reading its bag or adapting, and spinning after its plan; `sim` spinning
(`record`: tests/test_record.py). A `--ros-args --params-file` that rcl could not use is
one line too. The commands' statuses are in docs/reliability.md.
"""

from __future__ import annotations

import signal
import subprocess
import time

import pytest
from conftest import executable, ros_env
from test_adapt_ros import Proc, adapt_cmd, bag, episode  # noqa: F401 (fixtures)

#: Seconds a command may take to exit after the signal (loaded 2-core CI box).
EXIT_S = 5.0


def stop_with(proc: Proc, signum: int) -> tuple[int, float]:
    """Send ``signum`` to the process; (its exit status, seconds until it exited)."""
    t0 = time.monotonic()
    proc.p.send_signal(signum)
    try:
        rc = proc.p.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail(f'still running 30 s after signal {signum}:\n{proc.output[-2000:]}')
    took = time.monotonic() - t0
    proc._t.join(timeout=5)
    return rc, took


@pytest.mark.parametrize('signum, code', [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_adapt_stops_while_adapting(bag, signum, code):  # noqa: F811
    proc = Proc(adapt_cmd(bag, '--start', '3.5,1.0', '--budget', '100'))
    try:
        time.sleep(2.0)              # importing, reading the bag or adapting (100 steps)
        assert proc.p.poll() is None and 'adapted to' not in proc.output, proc.output
        rc, took = stop_with(proc, signum)
    finally:
        proc.kill()
    assert rc == code and took < EXIT_S, (rc, took, proc.output)
    name = signal.Signals(signum).name
    assert f'adapt: interrupted by {name} before the node was ready' in proc.output
    assert 'Traceback' not in proc.output


def test_adapt_stops_on_sigterm_while_spinning(bag):  # noqa: F811
    proc = Proc(adapt_cmd(bag, '--start', '3.5,1.0'))
    try:
        proc.wait_for('reaches the goal', 90.0)
        rc, took = stop_with(proc, signal.SIGTERM)
    finally:
        proc.kill()
    assert rc == 143 and took < EXIT_S, (rc, took, proc.output)
    assert 'Traceback' not in proc.output


@pytest.mark.parametrize('content, words', [
    (None, 'No such file or directory'),
    ('garbage: [\n', 'not YAML'),
    ('7\n', 'not a YAML mapping'),
])
def test_an_unusable_params_file_is_one_line(tmp_path, content, words):
    path = tmp_path / 'params.yaml'
    if content is not None:
        path.write_text(content)
    out = subprocess.run([str(executable('micrl_planner', 'adapt')), 'some_bag', '--once',
                          '--ros-args', '--params-file', str(path)],
                         capture_output=True, text=True, timeout=60, env=ros_env())
    assert out.returncode == 2
    assert out.stderr.strip() == f'adapt: --params-file {path}: {words}' or \
        (out.stderr.count('\n') == 1 and words in out.stderr), out.stderr


def test_sim_stops_on_sigterm():
    proc = Proc([executable('drone_sim', 'sim')])
    try:
        time.sleep(6.0)
        assert proc.p.poll() is None, proc.output
        rc, took = stop_with(proc, signal.SIGTERM)
    finally:
        proc.kill()
    assert rc in (0, 143) and took < EXIT_S, (rc, took, proc.output)
    assert 'Traceback' not in proc.output
