"""Rerun: our .mcap opened by Rerun's own MCAP loader; `replay` writes a loadable .rrd.

The recordings `replay` writes are read back with Rerun's own reader (rerun.chunk.RrdReader):
the entities, their timelines, the pixels of the cost maps and the blueprint's views.
"""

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
from drone_sim.arena import ARENA, Layout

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


# ---- the results view, bag plans, live sinks (issue "Pictures people would rather look at") --

LAYOUT_B = Layout(goal=(5.5, 10.4), obstacle=(2.5, 4.2))
TASKS = {'test_000': LAYOUT, 'test_001': LAYOUT_B}


class _Model:
    """What save_maps reads of an adapted model: mean maps on the 0.1 m lattice + extent."""

    def __init__(self, cost, reward):
        self.cost, self.reward = cost, reward

    def cost_map(self, reduce):
        return self.cost

    def reward_map(self, reduce):
        return self.reward

    def map_extent(self):
        return (0.3, 6.7, 0.3, 11.7)


def _grid(lo, hi, seed):
    g = np.random.default_rng(seed).uniform(lo, hi, size=(114, 64)).astype(np.float32)
    g[50, 20] = np.nan                                          # a blocked cell
    return g


def _episode(method, task, kind, event, dx=0.0):
    path = synthetic_episode().path + [dx, 0.0, 0.0]
    if event == 'obstacle':
        path = path[:12]
    return {'method': method, 'task': task, 'kind': kind, 'layout': TASKS[task].to_dict(),
            'start': path[0].tolist(), 'path': path.tolist(), 'event': event,
            'length': 0.1 * (len(path) - 1), 'ref_length': 3.5, 'clearance': 0.5}


def _results_dir(tmp_path):
    """results.json of 2 layouts × (micrl, icrl, expert) and plots/maps.npz written by
    `evaluate`'s own save_maps (micrl's costs near 1, icrl's near 40: one shared scale)."""
    from micrl_planner.evaluation.report import save_maps

    episodes = []
    for task in TASKS:
        for method in ('micrl', 'icrl', 'expert'):
            kinds = ('rollout', 'rollout') + (('greedy',) if method != 'expert' else ())
            for i, kind in enumerate(kinds):
                event = 'obstacle' if (method, kind, i) == ('icrl', 'rollout', 1) else 'goal'
                episodes.append(_episode(method, task, kind, event, dx=0.05 * i))
    episodes[-1]['event'] = 'wall'
    data = {'format_version': 1, 'protocol': 'generalize', 'mode': 'kinematic',
            'methods': {m: {'sr_mean': 0.9, 'sr_std': 0.1, 'cvr_mean': 0.05, 'cvr_std': 0.05}
                        for m in ('micrl', 'icrl', 'expert')},
            'labels': {'micrl': 'M-ICRL', 'icrl': 'ICRL', 'expert': 'Expert'},
            'episodes': episodes}
    (tmp_path / 'results.json').write_text(json.dumps(data))
    models = {(m, t): _Model(_grid(lo, hi, k), _grid(-10, -3, k + 7))
              for k, (t, (m, lo, hi)) in enumerate(
                  (t, x) for t in TASKS for x in (('micrl', 0.2, 4.0), ('icrl', 35.0, 50.0)))}
    (tmp_path / 'plots').mkdir()
    save_maps(models, tmp_path / 'plots' / 'maps.npz')
    return tmp_path / 'results.json', models


def read_rrd(path) -> tuple[dict, dict]:
    """Rerun's own reader (rerun.chunk.RrdReader): {entity: [record batch]} of the recording
    and of the blueprint store."""
    import rerun as rr

    reader = rr.chunk.RrdReader(str(path))
    assert len(reader.recordings()) == 1
    out = []
    for store in (reader.recordings()[0], *reader.blueprints()[:1]):
        by = {}
        for chunk in reader.stream(store=store).to_chunks():
            by.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
        out.append(by)
    assert len(out) == 2, 'no blueprint in the .rrd'
    return out[0], out[1]


def column(batches, name) -> list:
    """Every row of one column over an entity's chunks (those that have it): a component's
    row is the list of its instances, a timeline's row its time."""
    return [v for b in batches if name in b.schema.names for v in b.column(name).to_pylist()]


def _image(batches) -> np.ndarray:
    """The RGBA (h, w, 4) of a logged rr.Image read back from its buffer and format."""
    (buf,), (fmt,) = column(batches, 'Image:buffer')[0], column(batches, 'Image:format')[0]
    return np.asarray(buf, dtype=np.uint8).reshape(fmt['height'], fmt['width'], 4)


def test_replay_results_views_maps_time_axis_and_blueprint(tmp_path):
    results, models = _results_dir(tmp_path)
    rrd = tmp_path / 'results.rrd'
    r = subprocess.run([sys.executable, '-m', 'demo_recorder.replay', '--results',
                        str(results), '--save', str(rrd)],      # maps: found in plots/
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert '16 episodes' in r.stdout and '8 maps' in r.stdout, r.stdout
    rec, bp = read_rrd(rrd)
    from demo_recorder.replay_results import colorize, map_range

    lo, hi = map_range([np.asarray(m.cost, float) for m in models.values()], 'log')
    for task in TASKS:
        for part in ('walls', 'goal', 'obstacle'):
            assert f'/results/{task}/arena/{part}' in rec
        for method in ('micrl', 'icrl'):
            for kind in ('cost', 'reward'):
                assert column(rec[f'/results/{task}/maps/{method}/{kind}'], 'Image:buffer')
            img = _image(rec[f'/results/{task}/maps/{method}/cost'])
            cost = np.asarray(models[(method, task)].cost, float)
            assert img.shape == (*cost.shape, 4)
            # One shared scale: pixels are colorize() over the range of all cost maps.
            np.testing.assert_array_equal(img, colorize(cost, lo, hi, 'log'))
            # reward maps: their own colour map (viridis), not cost's
            reward = np.asarray(models[(method, task)].reward, float)
            rlo, rhi = map_range([np.asarray(m.reward, float) for m in models.values()])
            np.testing.assert_array_equal(_image(rec[f'/results/{task}/maps/{method}/reward']),
                                          colorize(reward, rlo, rhi, 'linear', 'reward'))
            alpha = img[..., 3].copy()
            assert alpha[50, 20] == 0                                   # blocked: transparent
            alpha[50, 20] = 255
            assert (alpha == 255).all()
            # Placed on its extent: x0, y0 and one pixel = 0.1 m.
            (t,) = column(rec[f'/results/{task}/maps/{method}/cost'], 'Transform3D:translation')
            (s,) = column(rec[f'/results/{task}/maps/{method}/cost'], 'Transform3D:scale')
            np.testing.assert_allclose(t, [[0.3, 0.3, 0.0]], atol=1e-6)
            np.testing.assert_allclose(s, [[0.1, 0.1, 1.0]], atol=1e-6)
        for method in ('micrl', 'icrl', 'expert'):
            drones = rec[f'/results/{task}/{method}/drones']
            times = column(drones, 'sim_time')
            assert len(times) == len(synthetic_episode().path)          # one row per step
            assert np.allclose(np.diff([t.total_seconds() for t in times]), 0.1)
            assert f'/results/{task}/{method}/rollout_001' in rec
        assert f'/results/{task}/micrl/greedy_000' in rec
        labels = column(rec[f'/results/{task}/legend'], 'Points2D:labels')[0]
        assert labels == ['M-ICRL', 'ICRL', 'Expert']
    # Contacts: a point at the last pose of the obstacle flight, one at the wall flight's.
    (pts,) = column(rec['/results/test_000/icrl/contacts'], 'Points2D:positions')
    np.testing.assert_allclose(pts, [synthetic_episode().path[11, :2] + [0.05, 0.0]],
                               atol=1e-6)
    assert '/results/test_001/expert/contacts' in rec
    # Methods in fixed colours, named once in the annotation context.
    ((ctx,),) = column(rec['/results'], 'AnnotationContext:context')
    assert [c['class_description']['info']['label'] for c in ctx] == ['M-ICRL', 'ICRL',
                                                                       'Expert']
    assert '| M-ICRL | sky blue |' in column(rec['/results/legend'], 'TextDocument:text')[0][0]
    # The blueprint: one 2D view per layout on its subtree; only M-ICRL's cost map shown.
    views = {column(b, 'ViewBlueprint:display_name')[0][0]: e for e, b in bp.items()
             if column(b, 'ViewBlueprint:class_identifier') == [['2D']]}
    assert sorted(views) == list(TASKS)
    for task, view in views.items():
        query = column(bp[f'{view}/ViewContents'], 'ViewContents:query')
        assert query == [[f'+ results/{task}/**']]
        hidden = {e.split('/overrides/')[1].rsplit('/visualizers')[0]
                  for e, b in bp.items() if e.startswith(view + '/ViewContents/overrides/')
                  and column(b, 'EntityBehavior:visible') == [[False]]}
        assert hidden == {f'results/{task}/maps/{m}/{k}' for m in ('micrl', 'icrl')
                          for k in ('cost', 'reward')} - {f'results/{task}/maps/micrl/cost'}
    assert column(bp['/time_panel'], 'TimePanelBlueprint:timeline') == [['sim_time']]


def test_results_without_maps_and_a_bad_maps_file(tmp_path):
    results, _ = _results_dir(tmp_path)
    (tmp_path / 'plots' / 'maps.npz').rename(tmp_path / 'elsewhere.npz')
    rrd = tmp_path / 'x.rrd'
    r = subprocess.run([sys.executable, '-m', 'demo_recorder.replay', '--results', str(results),
                        '--save', str(rrd)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and '0 maps' in r.stdout, r.stderr
    assert not any('/maps/' in e for e in read_rrd(rrd)[0])
    np.savez(tmp_path / 'bad.npz', **{'test_000|micrl|cost': np.zeros((3, 3)),
                                      'test_000|micrl|extent': np.array([1.0, 0.0, 0.0, 1.0])})
    for maps, words in ((tmp_path / 'bad.npz', 'not a usable maps file'),
                        (tmp_path / 'none.npz', 'no such file')):
        r = subprocess.run([sys.executable, '-m', 'demo_recorder.replay', '--results',
                            str(results), '--maps', str(maps), '--save', str(rrd)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and r.stderr.count('\n') == 1 and words in r.stderr, r.stderr


def _plan_msg(waypoints, t_ns):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path

    from drone_sim.ros_msgs import stamp

    msg = Path()
    msg.header.frame_id = 'map'
    msg.header.stamp = stamp(t_ns)
    for x, y, z in waypoints:
        p = PoseStamped()
        p.header = msg.header
        p.pose.position.x, p.pose.position.y, p.pose.position.z = float(x), float(y), float(z)
        p.pose.orientation.w = 1.0
        msg.poses.append(p)
    return msg


def _bag_with_plan(path, ns='', plans=((0, ((3.5, 1.0, 1.0), (3.5, 4.0, 1.0))),)):
    from demo_recorder.bag import LATCHED_QOS, MARKERS_TYPE, POSE_QOS, POSE_TYPE, canonical_cdr
    from drone_sim.ros_msgs import layout_markers, pose_msg

    ep = synthetic_episode()
    with BagWriter(path, flush_period_s=None) as bag:
        marks = bag.add_topic(f'{ns}/arena/markers', MARKERS_TYPE, [LATCHED_QOS])
        plan = bag.add_topic(f'{ns}/planner/path', 'nav_msgs/msg/Path', [LATCHED_QOS])
        decoy = bag.add_topic('/other/planner/path', 'nav_msgs/msg/Path', [LATCHED_QOS])
        poses = bag.add_topic(f'{ns}/drone/pose', POSE_TYPE, [POSE_QOS])
        bag.write(marks, 0, canonical_cdr(layout_markers(LAYOUT, 0), MARKERS_TYPE))
        for t, wps in plans:
            bag.write(plan, t, canonical_cdr(_plan_msg(wps, t), 'nav_msgs/msg/Path'))
        bag.write(decoy, 0, canonical_cdr(_plan_msg([(1, 1, 1)], 0), 'nav_msgs/msg/Path'))
        for k, (x, y, z) in enumerate(ep.path):
            t = 50_000_000 + k * 100_000_000
            bag.write(poses, t, canonical_cdr(pose_msg(x, y, z, t), POSE_TYPE))
    return path


def test_replay_bag_shows_the_plan_beside_the_flight(tmp_path):
    """/planner/path (the adapted plan) on the time axis beside the flown path; a coloured
    drone; a 3D view whose eye sees the goal pad past the obstacle (from above, behind)."""
    from demo_recorder.replay import DRONE_RGBA, EYE, read_plans

    plans = ((0, ((3.5, 1.0, 1.0), (3.5, 4.0, 1.0))),
             (1_000_000_000, ((3.5, 2.0, 1.0), (2.0, 6.0, 1.0), (3.5, 10.5, 1.0))))
    bag = _bag_with_plan(tmp_path / 'flight', plans=plans)
    got = read_plans(bag)
    assert [t for t, _ in got] == [0, 1_000_000_000]
    np.testing.assert_allclose(got[1][1], plans[1][1])
    ns_bag = _bag_with_plan(tmp_path / 'uav1', ns='/uav1')
    np.testing.assert_allclose(read_plans(ns_bag)[0][1], plans[0][1])   # not /other/...
    rrd = tmp_path / 'bag.rrd'
    r = subprocess.run([sys.executable, '-m', 'demo_recorder.replay', str(bag), '--save',
                        str(rrd)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rec, bp = read_rrd(rrd)
    plan = rec['/bags/flight/plan']
    assert [t.total_seconds() for t in column(plan, 'sim_time')] == [0.0, 1.0]
    np.testing.assert_allclose(column(plan, 'LineStrips3D:strips')[1][0], plans[1][1])
    times = [t.total_seconds() for t in column(rec['/bags/flight/drone'], 'sim_time')]
    assert times[0] == pytest.approx(0.05)                  # relative to the first message
    colors = column(rec['/bags/flight/drone'], 'Boxes3D:colors')
    rgba = int(colors[0][0])
    assert rgba == int.from_bytes(bytes(DRONE_RGBA), 'big') and DRONE_RGBA[:3] != (20, 20, 20)
    eyes = [b for e, b in bp.items() if e.endswith('/EyeControls3D')]
    assert len(eyes) == 1
    np.testing.assert_allclose(column(eyes[0], 'EyeControls3D:position')[0], [EYE['position']])
    # From the eye, the sight line to the goal pad's near edge passes above the obstacle,
    # for the nearest pad and the farthest obstacle the layout ranges allow.
    eye = np.array(EYE['position'])
    goal_y = ARENA.goal_y_range[0] - ARENA.goal_size / 2
    obstacle_y = ARENA.obstacle_y_range[1] + ARENA.obstacle_size[1]
    assert eye[2] * (goal_y - obstacle_y) / (goal_y - eye[1]) > ARENA.obstacle_height


def _listeners(port: int) -> set[str]:
    """Local addresses (hex, as /proc/net/tcp{,6} print them) listening on ``port``."""
    out = set()
    for name in ('/proc/net/tcp', '/proc/net/tcp6'):
        with open(name) as f:
            for line in f.readlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                addr, p = local.rsplit(':', 1)
                if state == '0A' and int(p, 16) == port:
                    out.add(addr)
    return out


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_serve_listens_on_localhost_only(tmp_path):
    import signal
    import time

    results, _ = _results_dir(tmp_path)
    port = _free_port()
    proc = subprocess.Popen([sys.executable, '-m', 'demo_recorder.replay', '--results',
                             str(results), '--serve', '--port', str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        line = ''
        while 'serving on' not in line:
            assert time.monotonic() < deadline and proc.poll() is None, proc.stderr.read()
            line = proc.stdout.readline()
        assert f'rerun+http://127.0.0.1:{port}/proxy' in line
        assert _listeners(port) == {'0100007F'}                  # 127.0.0.1, nothing else
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def test_spawn_starts_the_viewer_on_localhost_without_analytics(tmp_path, monkeypatch):
    """spawn_viewer runs the viewer CLI beside the interpreter with --bind 127.0.0.1, CI set
    (Rerun's analytics skip CI) and FORCE_RERUN_ANALYTICS removed. A stand-in viewer records
    its arguments and environment and listens as the real one would."""
    import time

    from demo_recorder import replay

    fake = tmp_path / 'bin' / 'rerun'
    fake.parent.mkdir()
    seen = tmp_path / 'seen.json'
    fake.write_text(f'''#!{sys.executable}
import json, os, socket, sys, time
a = sys.argv[1:]
json.dump({{'argv': a, 'CI': os.environ.get('CI'),
           'force': os.environ.get('FORCE_RERUN_ANALYTICS')}}, open({str(seen)!r}, 'w'))
s = socket.socket()
s.bind((a[a.index('--bind') + 1], int(a[a.index('--port') + 1])))
s.listen()
time.sleep(3)
''')
    fake.chmod(0o755)
    monkeypatch.setattr(sys, 'executable', str(tmp_path / 'bin' / 'python'))
    monkeypatch.setenv('FORCE_RERUN_ANALYTICS', '1')
    port = _free_port()
    t0 = time.monotonic()
    url = replay.spawn_viewer('127.0.0.1', port, timeout_s=20)
    assert time.monotonic() - t0 < 20
    assert url == f'rerun+http://127.0.0.1:{port}/proxy'
    got = json.loads(seen.read_text())
    assert got['argv'][:4] == ['--bind', '127.0.0.1', '--port', str(port)]
    assert got['CI'] == '1' and got['force'] is None
    assert _listeners(port) == {'0100007F'}


def test_replay_of_a_real_two_layout_evaluation(tmp_path):
    """`evaluate --plots DIR` → `replay --results` (maps found in DIR): a cost map per layout
    and learned method, flights of every method on the time axis, one view per layout."""
    from conftest import ros_env

    out = tmp_path / 'results.json'
    r = subprocess.run([sys.executable, '-m', 'micrl_planner.cli.micrl', 'evaluate', '--methods',
                        'micrl,expert', '--tasks', '2', '--rollouts', '2', '--plots',
                        str(tmp_path / 'plots'), '--out', str(out), '--quiet'],
                       capture_output=True, text=True, timeout=900, env=ros_env())
    assert r.returncode == 0, r.stderr
    rrd = tmp_path / 'eval.rrd'
    r = subprocess.run([sys.executable, '-m', 'micrl_planner.cli.micrl', 'replay', '--results',
                        str(out), '--save', str(rrd)], capture_output=True, text=True,
                       timeout=120, env=ros_env())
    assert r.returncode == 0, r.stderr
    assert '4 maps' in r.stdout, r.stdout
    rec, bp = read_rrd(rrd)
    tasks = sorted({e['task'] for e in json.loads(out.read_text())['episodes']})
    assert len(tasks) == 2
    for task in tasks:
        assert column(rec[f'/results/{task}/maps/micrl/cost'], 'Image:buffer')
        for method in ('micrl', 'expert'):
            assert len(column(rec[f'/results/{task}/{method}/drones'], 'sim_time')) > 10
    names = [column(b, 'ViewBlueprint:display_name')[0][0] for b in bp.values()
             if column(b, 'ViewBlueprint:class_identifier') == [['2D']]]
    assert sorted(names) == tasks
    # The legend names each row by the label evaluate wrote from its method registry.
    ((ctx,),) = column(rec['/results'], 'AnnotationContext:context')
    labels = [c['class_description']['info']['label'] for c in ctx]
    assert labels == ['M-ICRL (Meta-SGD)', 'Expert']
