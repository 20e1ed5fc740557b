"""`fly`: the expert flies one sampled layout headless and reports the outcome.

    fly [--seed S] [--mode kinematic|dynamic] [--gusts P] [--headings 8|16]
        [--start X Y] [--gui]

Prints the layout, the number of steps, the terminal event and the path length. Exit
status 0 when the flight reached the goal, 1 when it did not, 2 on bad arguments (one line on
stderr; arguments are checked before PyBullet is loaded, so no banner precedes it). ``--seed``
lies in [0, 2^32), as ``train --seed``.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from drone_sim.arena import DEFAULT_N_HEADINGS, SUPPORTED_N_HEADINGS, sample_layout
from drone_sim.cli import Parser
from drone_sim.env import DroneEnv
from drone_sim.expert import ExpertPilot
from drone_sim.follow import fly
from drone_sim.interfaces import MODES
from drone_sim.seeds import layout_rng
from drone_sim.sim_config import SimConfig, check_start


def parser() -> Parser:
    p = Parser('fly', 'The expert pilot flies one sampled layout of the M-ICRL arena '
               'headless and prints\nthe outcome (exit 0: reached the goal, 1: did not).',
               example='fly --seed 3 --mode dynamic --gusts 0.2')
    p.add_argument('--seed', type=int, default=0, help='layout and flight seed')
    p.add_argument('--mode', choices=MODES, default='kinematic',
                   help='kinematic: exact 0.1 m moves; dynamic: PyBullet physics at 240 Hz')
    p.add_argument('--gusts', type=float, default=0.0, metavar='P',
                   help='chance per step of a lateral gust, in [0, 1]')
    p.add_argument('--headings', type=int, choices=SUPPORTED_N_HEADINGS,
                   default=DEFAULT_N_HEADINGS,
                   help='size of the heading set')
    p.add_argument('--start', type=float, nargs=2, metavar=('X', 'Y'),
                   help='start position (default: drawn from the start distribution)')
    p.add_argument('--gui', action='store_true', help='show the PyBullet GUI')
    return p


def main(argv=None) -> int:
    p = parser()
    try:
        args = p.parse_args(argv)
        if not 0 <= args.seed < 2 ** 32:
            p.error(f'--seed must lie in [0, 2^32), got {args.seed}')
    except SystemExit as e:  # argparse already printed the usage and the problem
        return int(e.code or 0)
    try:
        cfg = SimConfig(mode=args.mode, n_headings=args.headings, gust_prob=args.gusts,
                        gui=args.gui)
        if args.start is not None:
            check_start(args.start)
    except ValueError as e:
        print(f'fly: {e}', file=sys.stderr)
        return 2
    layout = sample_layout(layout_rng(args.seed))
    try:
        env = DroneEnv(cfg)
    except RuntimeError as e:
        print(f'fly: {e}', file=sys.stderr)
        return 2
    with env:
        pilot = ExpertPilot(layout, cfg.n_headings)
        if args.gui:
            inner = pilot

            def pilot(pose, rng):  # noqa: F811 - slow the flight down to watch it
                time.sleep(0.02)
                return inner(pose, rng)
        try:
            ep = fly(env, layout, pilot, seed=args.seed, start=args.start)
        except ValueError as e:
            print(f'fly: {e}', file=sys.stderr)
            return 2
    length = float(np.linalg.norm(np.diff(ep.path, axis=0), axis=1).sum())
    gx, gy = layout.goal
    ox, oy = layout.obstacle
    print(f'layout: goal ({gx:.3f}, {gy:.3f}) obstacle corner ({ox:.3f}, {oy:.3f})')
    print(f'mode: {args.mode}  gusts: {args.gusts:g}  headings: {args.headings}  '
          f'seed: {args.seed}')
    x, y, _ = ep.path[0]
    print(f'start: ({x:.3f}, {y:.3f})')
    print(f'steps: {len(ep.actions)}')
    print(f'event: {ep.event.value}')
    print(f'path length: {length:.2f} m')
    return 0 if ep.success else 1


if __name__ == '__main__':
    sys.exit(main())
