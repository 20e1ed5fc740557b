"""`micrl demo` (what `make demo` runs): the main job end to end on the embedded defaults.

1. a layout is sampled from ``--seed`` and the expert demonstrates it once in the simulator;
2. the flight is written as a rosbag2/MCAP bag and read back by the bag loader;
3. the shipped M-ICRL prior is adapted to that one demonstration;
4. the greedy plan (thinned to the waypoints `adapt` would publish) and sampled rollouts of
   the adapted policy are flown in the PyBullet simulator, from the demonstration's start and
   from starts below the obstacle that the demonstration never visited;
5. the demonstration, the flights and the learned cost and reward maps are written to a
   Rerun recording (.rrd) beside the bag, with the flights as ``evaluate`` results
   (``<bag>-flights.json``, ``<bag>-maps.npz``) that ``micrl replay --results`` reads too.
"""

from __future__ import annotations

import json
import pathlib
import sys
import time

from drone_sim.arena import GENERALIZE_START_BOX, Event, sample_generalize_start, sample_layouts
from drone_sim.cli import Parser
from drone_sim.interfaces import MARKERS_TOPIC, MODES, absolute
from drone_sim.seeds import demo_layout_seed, episode_rng, node_episode_seed


def parse_args(argv):
    p = Parser('micrl demo', 'The main job end to end on the embedded defaults: one expert '
               'demonstration -> a bag -> the\nshipped M-ICRL prior adapted to it -> flights '
               'from seen and unseen starts -> a Rerun recording.',
               example='micrl demo --seed 2 --mode dynamic')
    p.add_argument('--seed', type=int, default=0, help='seed of the layout and the flights')
    p.add_argument('--out', default='out/demo', help='folder for the bag (a new one each run)')
    p.add_argument('--rollouts', type=int, default=10, help='rollouts from unseen starts')
    p.add_argument('--mode', default='kinematic', choices=MODES,
                   help='kinematic: exact 0.1 m moves; dynamic: PyBullet physics at 240 Hz')
    return p.parse_args(argv)


def new_dir(root: pathlib.Path, stem: str) -> pathlib.Path:
    """root/stem-N for the first N not taken (a demo never overwrites an earlier bag)."""
    root.mkdir(parents=True, exist_ok=True)
    n = 0
    while (root / f'{stem}-{n}').exists():
        n += 1
    return root / f'{stem}-{n}'


def flight_record(ep, layout, kind: str) -> dict:
    """One flight of the adapted M-ICRL policy as an ``evaluate`` results episode."""
    return {'task': 'demo', 'method': 'micrl', 'kind': kind, 'event': ep.event.value,
            'layout': layout.to_dict(), 'path': [[round(float(v), 4) for v in p] for p in ep.path]}


def main(argv=None) -> int:
    started = time.perf_counter()
    args = parse_args(sys.argv[1:] if argv is None else argv)
    from demo_recorder.bag import write_episode_bag
    from demo_recorder.loader import BagError, load_demonstration
    from demo_recorder.replay import replay
    from drone_sim.env import DroneEnv
    from drone_sim.expert import demonstrate
    from drone_sim.sim_config import SimConfig
    from micrl_planner.evaluation.config import label
    from micrl_planner.evaluation.protocol import fly_policy
    from micrl_planner.evaluation.report import save_maps
    from micrl_planner.learning.methods import adapt, load_default_prior
    from micrl_planner.planning.path import greedy_path

    layout = sample_layouts(1, demo_layout_seed(args.seed))[0]
    print(f'layout: goal centre ({layout.goal[0]:.2f}, {layout.goal[1]:.2f}), obstacle corner '
          f'({layout.obstacle[0]:.2f}, {layout.obstacle[1]:.2f})')
    with DroneEnv(SimConfig(mode=args.mode)) as env:
        ep = demonstrate(env, layout, seed=args.seed)
        bag = write_episode_bag(new_dir(pathlib.Path(args.out), f'demo-seed{args.seed}'), ep)
        print(f'1. expert demonstration: {len(ep.actions)} steps, {ep.event.value}; bag {bag}')
        try:
            demo = load_demonstration(bag)
        except BagError as exc:
            print(f'demo: {exc}', file=sys.stderr)
            return 2
        print(f'2. loaded back: {len(demo)} (state, heading) pairs, layout from '
              f'{absolute(MARKERS_TOPIC)}')
        t0 = time.perf_counter()
        model = adapt('micrl', demo, load_default_prior('micrl'), seed=args.seed)
        print(f"3. {label('micrl')} adapted to the one demonstration in "
              f'{time.perf_counter() - t0:.2f} s '
              f'({model.solver_calls} solver calls: {model.solver_calls - 1} adaptation steps '
              'and the final 0.1 m solve)')
        start = demo.states[0]
        plan = greedy_path(model.policy, start, layout, env.config.n_headings)
        wps = plan.waypoints()
        print(f'4. greedy plan: {len(plan.actions)} steps -> {len(wps)} waypoints '
              f'({"reaches" if plan.reached else "does not reach"} the goal):')
        for w in wps:
            print(f'     ({w[0]:.2f}, {w[1]:.2f}, {w[2]:.2f})')
        flown = fly_policy(env, layout, model.policy, start, args.seed, greedy=True)
        print(f'   flown from the demonstration start: {flown.event.value} after '
              f'{len(flown.actions)} steps')
        flights = [flight_record(flown, layout, 'greedy')]
        rng = episode_rng(args.seed)
        events = []
        for k in range(args.rollouts):
            s = sample_generalize_start(rng)
            ep = fly_policy(env, layout, model.policy, s, node_episode_seed(args.seed, k),
                            greedy=False)
            events.append(ep.event)
            flights.append(flight_record(ep, layout, 'rollout'))
        n = max(len(events), 1)
        sr = sum(e is Event.GOAL for e in events) / n
        cvr = sum(e is Event.OBSTACLE for e in events) / n
        x0, x1, y0, y1 = GENERALIZE_START_BOX
        print(f'5. {len(events)} sampled rollouts from unseen starts (x in [{x0}, {x1}], '
              f'y in [{y0}, {y1}]): SR {sr:.2f}, CVR {cvr:.2f}')
    results = bag.parent / f'{bag.name}-flights.json'
    results.write_text(json.dumps({
        'protocol': 'demo', 'mode': args.mode, 'seed': args.seed,
        'labels': {'micrl': label('micrl')},
        'methods': {'micrl': {'sr_mean': sr, 'sr_std': 0.0, 'cvr_mean': cvr, 'cvr_std': 0.0}},
        'episodes': flights}) + '\n')
    maps = save_maps({('micrl', 'demo'): model}, bag.parent / f'{bag.name}-maps.npz',
                     demos={'demo': demo.states})   # the demonstration drawn over the maps too
    rrd = bag.parent / f'{bag.name}.rrd'
    counts = replay([bag], results=results, maps=maps, save=rrd)
    print(f"6. Rerun recording: the demonstration ({counts['poses']} poses), {counts['episodes']} "
          f"flights and the learned cost and reward maps: {rrd}")
    print(f'done in {time.perf_counter() - started:.1f} s after start-up (simulator, adaptation, '
          'flights and recording)')
    print(f'next: `.venv/bin/rerun {rrd}` to look at it, `micrl evaluate` for the SR/CVR table '
          'against the baselines')
    return 0


if __name__ == '__main__':
    sys.exit(main())
