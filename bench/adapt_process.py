"""`adapt BAG --once` as a whole process: start → adapted → `/planner/path` received → exit.

    python bench/adapt_process.py [--methods micrl,icrl] [--repeats 5] [--seed 0] [--load N]
        [--prior METHOD=PATH]
    python bench/adapt_process.py --new-demo [--methods micrl@1] [--repeats 5] [--load N]

Writes one expert demonstration bag (a sampled layout), then for each method runs the
installed `adapt` executable (what `ros2 run micrl_planner adapt` starts) with
``OMP_NUM_THREADS=1`` (one core) and ``--start 3.5,1.0`` (no wait for a pose), while a
subscriber in this process waits for the latched `/planner/path` (TRANSIENT_LOCAL,
reliable). Prints per method the medians (and max) over ``--repeats`` of: the adaptation as
the node logs it, the time from process start to the path arriving at the subscriber, and
to the process's exit; methods run alternately so that machine load hits both alike.
A method ``NAME@B`` adapts with ``--budget B``; ``--prior METHOD=PATH`` gives that method's
`adapt` the prior PATH. ``--load N`` runs N CPU-bound processes
(a busy loop each) beside the whole measurement.

``--new-demo``: one running `adapt BAG --start 3.5,1.0` per method (``NAME@B``: ``--first-budget
B``), then ``--repeats`` times a new demonstration (the same flight as a nav_msgs/Path on
planner/demonstration) and the time from its publication to the new plan's arrival.
Needs `make build` (it reads ros_ws/install).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import re
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
INSTALL = ROOT / 'ros_ws' / 'install'
PKGS = ('drone_sim', 'demo_recorder', 'micrl_planner')


def env() -> dict:
    e = dict(os.environ, OMP_NUM_THREADS='1', PYTHONUNBUFFERED='1',
             ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    site = f'lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages'
    e['PYTHONPATH'] = os.pathsep.join([str(INSTALL / p / site) for p in PKGS]
                                      + [e.get('PYTHONPATH', '')]).rstrip(os.pathsep)
    e['AMENT_PREFIX_PATH'] = os.pathsep.join([str(INSTALL / p) for p in PKGS] + [sys.prefix])
    return e


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--methods', default='micrl,icrl')
    p.add_argument('--repeats', type=int, default=5)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--load', type=int, default=0, help='CPU-bound processes beside it')
    p.add_argument('--prior', action='append', default=[], metavar='METHOD=PATH')
    p.add_argument('--new-demo', action='store_true',
                   help='time a running node from a new demonstration to its new plan')
    args = p.parse_args(argv)
    exe = INSTALL / 'micrl_planner' / 'lib' / 'micrl_planner' / 'adapt'
    if not exe.exists():
        print(f'{exe} missing: run `make build` first', file=sys.stderr)
        return 2

    import rclpy
    from nav_msgs.msg import Path

    from demo_recorder.bag import write_episode_bag
    from drone_sim.arena import sample_layouts
    from drone_sim.env import DroneEnv
    from drone_sim.expert import demonstrate
    from drone_sim.interfaces import PATH_TOPIC, latched_qos
    from drone_sim.sim_config import SimConfig

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    layout = sample_layouts(1, args.seed + 77)[0]
    with DroneEnv(SimConfig()) as sim:
        ep = demonstrate(sim, layout, seed=args.seed)
    methods = [m for m in args.methods.split(',') if m]
    args.priors = {m: ['--prior', path] for m, _, path in (s.partition('=') for s in args.prior)}
    rows = {m: {'adapt': [], 'path': [], 'exit': [], 'calls': None} for m in methods}
    busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
            for _ in range(args.load)]
    rclpy.init()
    node = rclpy.create_node('bench_adapt_process')
    qos = latched_qos()
    if args.new_demo:
        try:
            return new_demo(args, node, exe, ep, methods, busy)
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
            for b in busy:
                b.kill()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            bag = write_episode_bag(pathlib.Path(tmp) / 'demo', ep)
            for _ in range(args.repeats):
                for m in methods:
                    got = []
                    sub = node.create_subscription(Path, PATH_TOPIC,
                                                   lambda msg, got=got: got.append(msg), qos)
                    t0 = time.monotonic()
                    name, _, budget = m.partition('@')
                    proc = subprocess.Popen([str(exe), str(bag), '--once', '--method', name,
                                             '--start', '3.5,1.0', *args.priors.get(name, []),
                                             *(['--budget', budget] if budget else [])],
                                            env=env(),
                                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                            text=True)
                    deadline = t0 + 120
                    while not got and time.monotonic() < deadline and proc.poll() is None:
                        rclpy.spin_once(node, timeout_sec=0.005)
                    end = time.monotonic() + 2.0      # the process exited: a last delivery
                    while not got and time.monotonic() < end:
                        rclpy.spin_once(node, timeout_sec=0.005)
                    t_path = time.monotonic() - t0 if got else float('nan')
                    out, _ = proc.communicate(timeout=120)
                    t_exit = time.monotonic() - t0
                    node.destroy_subscription(sub)
                    hit = re.search(r'adapted to .* in ([0-9.]+) s, (\d+) solver calls', out)
                    if proc.returncode not in (0, 1) or hit is None:
                        print(f'{m}: adapt failed (rc {proc.returncode}):\n{out[-2000:]}',
                              file=sys.stderr)
                        return 1
                    rows[m]['adapt'].append(float(hit.group(1)))
                    rows[m]['calls'] = int(hit.group(2))
                    rows[m]['path'].append(t_path)
                    rows[m]['exit'].append(t_exit)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for b in busy:
            b.kill()
    print(f'layout goal {layout.goal} obstacle {layout.obstacle}; demo {len(ep.path)} poses; '
          f'{args.repeats} runs each, one core (OMP_NUM_THREADS=1), {args.load} CPU-bound '
          'processes beside')
    print('| method | solver calls | adaptation (s) | start → /planner/path (s) | '
          'start → exit (s) |')
    print('| --- | --- | --- | --- | --- |')
    for m, r in rows.items():
        def cell(v):
            return f'{np.median(v):.2f} (max {np.max(v):.2f})'
        print(f"| {m} | {r['calls']} | {cell(r['adapt'])} | {cell(r['path'])} | "
              f"{cell(r['exit'])} |")
    if len(methods) == 2:
        a, b = methods
        path = np.median(rows[b]['path']) / np.median(rows[a]['path'])
        adapt = np.median(rows[b]['adapt']) / np.median(rows[a]['adapt'])
        print(f'ratio {b}/{a}: start → path {path:.2f}×, adaptation {adapt:.2f}×')
    return 0


def new_demo(args, node, exe, ep, methods, busy) -> int:
    """``--new-demo`` (module docstring): per method, median and max of publication → plan."""
    import rclpy
    from nav_msgs.msg import Path

    from demo_recorder.bag import write_episode_bag
    from drone_sim.interfaces import DEMONSTRATION_TOPIC, PATH_TOPIC, absolute, latched_qos
    from drone_sim.ros_msgs import pose_msg

    demo_msg = Path()
    demo_msg.header.frame_id = 'map'
    demo_msg.poses = [pose_msg(*s, int(i * 1e8)) for i, s in enumerate(ep.path)]
    pub = node.create_publisher(Path, absolute(DEMONSTRATION_TOPIC), 1)
    got: list = []
    node.create_subscription(Path, PATH_TOPIC, got.append, latched_qos())
    table = {}
    with tempfile.TemporaryDirectory() as tmp:
        bag = write_episode_bag(pathlib.Path(tmp) / 'demo', ep)
        for m in methods:
            name, _, first = m.partition('@')
            proc = subprocess.Popen([str(exe), str(bag), '--method', name, '--start', '3.5,1.0',
                                     *args.priors.get(name, []),
                                     *(['--first-budget', first] if first else [])],
                                    env=env(), stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL)
            try:
                got.clear()
                deadline = time.monotonic() + 120
                while (not got or pub.get_subscription_count() == 0) and \
                        time.monotonic() < deadline:
                    rclpy.spin_once(node, timeout_sec=0.01)
                end = time.monotonic() + 10          # the refinement, where there is one
                while time.monotonic() < end:
                    rclpy.spin_once(node, timeout_sec=0.01)
                times = []
                for _ in range(args.repeats):
                    n = len(got)
                    t0 = time.monotonic()
                    pub.publish(demo_msg)
                    while len(got) == n and time.monotonic() < t0 + 60:
                        rclpy.spin_once(node, timeout_sec=0.002)
                    times.append(time.monotonic() - t0 if len(got) > n else float('nan'))
                    end = time.monotonic() + 5
                    while time.monotonic() < end:
                        rclpy.spin_once(node, timeout_sec=0.01)
                table[m] = times
            finally:
                proc.terminate()
                proc.wait(timeout=20)
    print(f'new demonstration → new plan, {args.repeats} each, one core, {len(busy)} '
          'CPU-bound processes beside')
    for m, t in table.items():
        print(f'| {m} | {np.median(t):.3f} s (max {np.max(t):.3f} s) |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
