"""Rerun: our .mcap opened by Rerun's own MCAP loader; `replay` writes a loadable .rrd."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from test_bag import LAYOUT, synthetic_episode

from demo_recorder.bag import BagWriter, write_episode_bag

RERUN = shutil.which('rerun', path=str(__import__('pathlib').Path(sys.executable).parent))


def rerun(*args, timeout=120) -> str:
    if RERUN is None:
        pytest.fail('the rerun CLI of rerun-sdk is not installed next to this python')
    r = subprocess.run([RERUN, *args], capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return r.stdout


def pose_rows(printed: str, entity: str) -> np.ndarray:
    """Translations of every row of `entity` in `rerun rrd print -vvv` output, (N, 3).

    A row's translation is its only [[x, y, z]] cell (quaternions have four numbers, the
    MCAP channel/schema rows hold none).
    """
    rows = []
    inside = False
    for line in printed.splitlines():
        if line.startswith('Chunk('):
            inside = f' - {entity} - ' in line
            continue
        if inside and line.startswith('│ │ row_'):
            m = re.findall(r'\[\[([-0-9.e]+), ([-0-9.e]+), ([-0-9.e]+)\]\]', line)
            if m:
                rows.append([float(v) for v in m[-1]])
    return np.array(rows)


def test_rerun_opens_our_mcap_and_finds_the_pose_stream(tmp_path):
    ep = synthetic_episode()
    bag = write_episode_bag(tmp_path / 'demo', ep)
    info = rerun('mcap', 'info', str(bag / 'demo.mcap'))
    assert 'geometry_msgs/msg/PoseStamped' in info and '/drone/pose' in info
    rrd = tmp_path / 'demo.rrd'
    rerun('mcap', 'convert', str(bag / 'demo.mcap'), '-o', str(rrd))
    printed = rerun('rrd', 'print', '-vvv', str(rrd))
    xyz = pose_rows(printed, '/drone/pose')
    assert xyz.shape == ep.path.shape
    np.testing.assert_allclose(xyz, ep.path, atol=1e-5)     # Rerun keeps float32


def test_rerun_opens_a_crashed_recording(tmp_path):
    """What a SIGKILLed recorder leaves (no summary, provisional footer) loads in Rerun too.

    Rerun 0.41 insists on an MCAP summary unless told to rebuild it (--recover); the closed
    bags of record and generate have one and need no flag (test above).
    """
    from rclpy.serialization import serialize_message

    from demo_recorder.bag import POSE_QOS, POSE_TOPIC, POSE_TYPE
    from drone_sim.ros_msgs import pose_msg

    bag = BagWriter(tmp_path / 'live', flush_period_s=None).open()
    c = bag.add_topic(POSE_TOPIC, POSE_TYPE, [POSE_QOS])
    for k in range(50):
        bag.write(c, k * 10_000_000, serialize_message(pose_msg(1.0, 1.0 + 0.01 * k, 1.0,
                                                                 k * 10_000_000)))
    bag.flush()
    shutil.copytree(bag.path, tmp_path / 'crash')
    bag.close()
    rrd = tmp_path / 'crash.rrd'
    rerun('mcap', 'convert', '--recover', str(tmp_path / 'crash' / 'live.mcap'), '-o', str(rrd))
    xyz = pose_rows(rerun('rrd', 'print', '-vvv', str(rrd)), '/drone/pose')
    assert xyz.shape == (50, 3)


def test_replay_bags_and_results_to_rrd(tmp_path):
    ep = synthetic_episode()
    bag = write_episode_bag(tmp_path / 'demo_a', ep)
    results = {'protocol': 'generalize', 'methods': {},
               'episodes': [{'method': m, 'task': 'test_000', 'kind': kind,
                             'layout': LAYOUT.to_dict(), 'path': ep.path.tolist(),
                             'event': ev}
                            for m, kind, ev in [('micrl', 'greedy', 'goal'),
                                                ('icrl', 'rollout', 'obstacle'),
                                                ('icrl', 'rollout', 'goal')]]}
    (tmp_path / 'results.json').write_text(json.dumps(results))
    rrd = tmp_path / 'out.rrd'
    r = subprocess.run([sys.executable, '-m', 'demo_recorder.replay', str(bag),
                        str(bag / 'demo_a.mcap'), '--results', str(tmp_path / 'results.json'),
                        '--save', str(rrd)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert '2 bags' in r.stdout and '3 episodes' in r.stdout
    printed = rerun('rrd', 'print', str(rrd))
    for entity in ('/bags/demo_a/path', '/bags/demo_a/arena/obstacle', '/bags/demo_a/drone',
                   '/bags/demo_a/states', '/results/test_000/arena/goal',
                   '/results/test_000/micrl/greedy_000', '/results/test_000/icrl/rollout_001'):
        assert f' - {entity} - ' in printed, entity
    drone = [ln for ln in printed.splitlines() if ' - /bags/demo_a/drone - ' in ln]
    assert sum(int(re.search(r'with (\d+) rows', ln).group(1)) for ln in drone) == \
        2 * len(ep.path)    # the directory and the bare .mcap share the entity name


def test_replay_bad_results_file(tmp_path):
    (tmp_path / 'r.json').write_text('{"episodes": [{"path": [[1, 2]]}]}')
    r = subprocess.run([sys.executable, '-m', 'demo_recorder.replay', '--results',
                        str(tmp_path / 'r.json'), '--save', str(tmp_path / 'x.rrd')],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.count('\n') == 1 and 'not a usable results file' in r.stderr
    assert 'Traceback' not in r.stderr
