"""`replay`: bags and evaluation results → a Rerun recording (.rrd file or live viewer).

    replay BAG... [--results results.json] [--save out.rrd] [--spawn] [--topic TOPIC]

Per bag (entity ``bags/<name>``): the flown path as a line strip, the resampled states of
the demonstration as points, the drone pose over the ``sim_time`` timeline (the bag's log
times, relative to its first message) and, when the bag carries /arena/markers, the arena:
goal, obstacle and walls as boxes. Per episode of an ``evaluate`` results file (entity
``results/<task>/<method>/<kind>_<i>``): its path, coloured by event, over the arena of its
layout. Without --save or --spawn the recording is saved to ``replay.rrd``. The pose topic
is found as demo_recorder.loader finds it (/drone/pose, /uav1/drone/pose, ...) unless
--topic names it.

Bad input (a BagError, an unreadable results file) → one line on stderr, exit code 2.
--spawn needs a display for the viewer (not exercised by the tests, which run headless).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

from demo_recorder.loader import BagError, check_poses, demonstration_from_poses, read_poses
from drone_sim.arena import ARENA, Layout, scene

APP_ID = 'micrl_replay'
#: RGBA per event of an evaluated episode.
EVENT_COLORS = {'goal': (40, 200, 60, 255), 'obstacle': (230, 40, 30, 255),
                'wall': (240, 160, 20, 255), 'timeout': (150, 150, 150, 255),
                'none': (90, 90, 230, 255)}


def arena_boxes(layout: Layout | None) -> dict[str, tuple[np.ndarray, np.ndarray, tuple]]:
    """name → (centres (k, 3), half sizes (k, 3), rgba 0–255): ``arena.scene``'s boxes."""
    out: dict[str, list] = {}
    for box in scene(layout):
        c, h, rgba = out.setdefault(box.name, ([], [], tuple(round(255 * v) for v in box.rgba)))
        c.append(box.centre)
        h.append([v / 2 for v in box.size])
    return {n: (np.array(c), np.array(h), rgba) for n, (c, h, rgba) in out.items()}


def _log_arena(rec, prefix: str, layout: Layout | None) -> None:
    import rerun as rr

    for name, (centres, half, rgba) in arena_boxes(layout).items():
        rec.log(f'{prefix}/arena/{name}', rr.Boxes3D(centers=centres, half_sizes=half,
                                                     colors=[rgba], fill_mode='solid'),
                static=True)


def log_bag(rec, path, topic: str | None = None) -> int:
    """Log one bag under bags/<name>; returns the number of poses. Raises BagError."""
    import rerun as rr

    path = pathlib.Path(path)
    t_ns, xyz, layout = read_poses(path, topic)
    check_poses(path, xyz)
    prefix = f'bags/{path.stem if path.is_file() else path.name}'
    _log_arena(rec, prefix, layout)
    rec.log(f'{prefix}/path', rr.LineStrips3D([xyz], colors=[(60, 120, 230, 255)],
                                              radii=[0.02]), static=True)
    try:
        demo = demonstration_from_poses(xyz)
        rec.log(f'{prefix}/states', rr.Points3D(demo.states, radii=[0.03],
                                                colors=[(250, 250, 250, 255)]), static=True)
    except ValueError:
        pass  # no full 0.1 m step: nothing to resample
    t0 = int(t_ns[0])
    # One pose per frame; decimate very long streams to ~20 k frames.
    stride = max(1, len(xyz) // 20000)
    for k in range(0, len(xyz), stride):
        rec.set_time('sim_time', duration=(int(t_ns[k]) - t0) * 1e-9)
        rec.log(f'{prefix}/drone', rr.Boxes3D(centers=[xyz[k]],
                                              half_sizes=[np.array(ARENA.drone_size) / 2],
                                              colors=[(20, 20, 20, 255)]))
    rec.reset_time()
    return len(xyz)


def read_results(path) -> dict:
    """An `evaluate` results.json (issue 5 format): needs episodes[] with path and layout."""
    path = pathlib.Path(path)
    try:
        data = json.loads(path.read_text())
        episodes = data['episodes']
        for e in episodes:
            Layout(goal=tuple(e['layout']['goal']), obstacle=tuple(e['layout']['obstacle']))
            p = np.asarray(e['path'], dtype=float)
            if p.ndim != 2 or p.shape[1] != 3:
                raise ValueError(f'episode path of shape {p.shape}, expected (T, 3)')
    except FileNotFoundError:
        raise BagError(path, 'no such file') from None
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise BagError(path, f'not a usable results file ({type(err).__name__}: {err})') \
            from None
    return data


def log_results(rec, data: dict) -> int:
    """Log every episode of a results dict; returns how many."""
    import rerun as rr

    seen = set()
    counters = {}
    for e in data['episodes']:
        task = str(e.get('task', 'task'))
        layout = Layout(goal=tuple(e['layout']['goal']),
                        obstacle=tuple(e['layout']['obstacle']))
        if task not in seen:
            _log_arena(rec, f'results/{task}', layout)
            seen.add(task)
        key = (task, str(e.get('method', 'method')), str(e.get('kind', 'rollout')))
        i = counters.get(key, 0)
        counters[key] = i + 1
        color = EVENT_COLORS.get(str(e.get('event', 'none')), EVENT_COLORS['none'])
        rec.log(f'results/{key[0]}/{key[1]}/{key[2]}_{i:03d}',
                rr.LineStrips3D([np.asarray(e['path'], dtype=float)], colors=[color],
                                radii=[0.015], labels=[str(e.get('event', ''))]),
                static=True)
    return sum(counters.values())


def replay(bags, results=None, save=None, spawn=False, topic: str | None = None) -> dict:
    """Build the recording; returns counts {'bags', 'poses', 'episodes'}. Raises BagError."""
    import rerun as rr

    data = read_results(results) if results else None
    rec = rr.RecordingStream(APP_ID)
    sinks = []
    if save:
        sinks.append(rr.FileSink(str(save)))
    if spawn:
        # The viewer binary of rerun-sdk sits next to this interpreter (venv/bin/rerun).
        beside = pathlib.Path(sys.executable).with_name('rerun')
        rr.spawn(connect=False, executable_path=str(beside) if beside.exists() else None)
        sinks.append(rr.GrpcSink())
    rec.set_sinks(*sinks)
    poses = sum(log_bag(rec, b, topic) for b in bags)
    episodes = log_results(rec, data) if data else 0
    rec.flush()
    rec.disconnect()
    return {'bags': len(bags), 'poses': poses, 'episodes': episodes}


def parse_args(argv):
    p = argparse.ArgumentParser(prog='replay', description=__doc__.split('\n')[0])
    p.add_argument('bags', nargs='*', help='rosbag2 directories or .mcap files')
    p.add_argument('--results', help='results.json written by `evaluate`')
    p.add_argument('--save', help='write the recording to this .rrd file')
    p.add_argument('--spawn', action='store_true', help='open a Rerun viewer')
    p.add_argument('--topic', default=None, help='pose topic (default: found in the bag)')
    ns = p.parse_args(argv)
    if not ns.bags and not ns.results:
        p.error('give at least one BAG or --results')
    if not ns.save and not ns.spawn:
        ns.save = 'replay.rrd'
    return ns


def main(argv=None) -> int:
    ns = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        counts = replay(ns.bags, ns.results, ns.save, ns.spawn, ns.topic)
    except BagError as err:
        print(f'replay: {err}', file=sys.stderr)
        return 2
    where = ns.save if ns.save else 'the viewer'
    print(f'replay: {counts["bags"]} bags ({counts["poses"]} poses), {counts["episodes"]} '
          f'episodes → {where}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
