"""`evaluate`: headless episodes → SR / CVR for M-ICRL, ICRL, ICRL(pre), Meta-IRL and the expert.

For each test layout: its one demonstration bag (``--demos N``: plus N − 1 more flown by the
expert from the demonstration start distribution), each method adapted from it, R stochastic
rollouts of the adapted soft policy plus the greedy plan, all flown in the PyBullet simulator
(drone_sim), events counted. Prints the paper's Table 1 drone row in Markdown beside ours.

Protocols (issue 5):
- ``paper``: starts from the demonstration start distribution (design.md), as Table 1.
- ``generalize`` (default): starts uniform over drone_sim.arena.GENERALIZE_START_BOX (below
  the obstacle); with ``--mode dynamic`` lateral gusts push the flights off their plan.

``--budget B`` (either protocol): every method adapts within B solver calls (a soft solve with
its occupancy, or a Hessian–vector product, each count; the final 0.1 m policy solve, common
to all, does not): ICRL and ICRL(pre) stop after B iterations, M-ICRL takes at most B of its
learned steps and spends the rest refining (``methods.adapt``), Meta-IRL's one step fits any
B ≥ 1. ``bench/anytime.py`` runs the curve
B ∈ {1, 3, 10, 30, 100}.

results.json (format_version 1)::

    {"format_version": 1, "protocol": str, "mode": str, "gust_prob": float, "seed": int,
     "rollouts": int, "tasks": int, "budget": int | null,
     "methods": {name: {"sr_mean", "sr_std", "cvr_mean", "cvr_std",
                        "greedy_sr", "greedy_cvr", "solver_calls", "adapt_s"}},
     "published": {name: {"sr": [mean, std], "cvr": [mean, std]}},
     "episodes": [{"method", "task", "layout": {"goal": [x, y], "obstacle": [x, y]},
                   "kind": "rollout" | "greedy", "start": [x, y, z],
                   "path": [[x, y, z], ...], "event": str}]}

SR and CVR of a method are the mean ± std over test layouts of each layout's rate over its R
stochastic rollouts (greedy episodes are reported on their own as greedy_sr / greedy_cvr).

``--cache DIR`` keeps every adapted model (θ', η', solver calls, adaptation time) in DIR as a
safe checkpoint keyed by method, demonstrations, prior, budget and seed; a later run of
another protocol or mode on the same layouts flies the stored models instead of adapting
again (adaptation does not depend on either). ``--prior METHOD=PATH`` replaces a shipped
prior (e.g. one trained on fewer tasks).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import logging
import pathlib
import sys
import tempfile
import time

import numpy as np

from drone_sim.arena import (
    DEFAULT_N_HEADINGS,
    Event,
    Layout,
    sample_generalize_start,
    sample_layouts,
    sample_start,
)

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
PROTOCOLS = ('paper', 'generalize')
ALL_METHODS = ('micrl', 'icrl', 'icrl-pre', 'meta-irl', 'expert')
LABELS = {'micrl': 'M-ICRL', 'icrl': 'ICRL', 'icrl-pre': 'ICRL(pre)', 'meta-irl': 'Meta-IRL',
          'expert': 'Expert'}
#: Table 1, drone row (design.md): (mean, std).
PUBLISHED = {
    'micrl': {'sr': (0.96, 0.02), 'cvr': (0.02, 0.02)},
    'icrl': {'sr': (0.62, 0.07), 'cvr': (0.16, 0.10)},
    'icrl-pre': {'sr': (0.71, 0.06), 'cvr': (0.11, 0.08)},
    'meta-irl': {'sr': (0.45, 0.10), 'cvr': (0.33, 0.12)},
    'expert': {'sr': (1.00, 0.00), 'cvr': (0.00, 0.00)},
}
DEFAULT_GUSTS = 0.15
#: Seed offset so that generated test layouts are never the training layouts of seed 0.
TEST_SEED_OFFSET = 1_000_003


class EvaluateError(Exception):
    """Bad input to `evaluate`; its message is one line."""


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    protocol: str = 'generalize'
    methods: tuple[str, ...] = ALL_METHODS
    tasks: int = 10
    rollouts: int = 20
    mode: str = 'kinematic'
    gust_prob: float = 0.0
    seed: int = 0
    n_headings: int = DEFAULT_N_HEADINGS
    demos: int = 1          # demonstrations each method adapts from (1 = the paper's)
    budget: int | None = None  # solver calls each method may spend adapting (None: its own)

    def __post_init__(self):
        if self.protocol not in PROTOCOLS:
            raise EvaluateError(f'unknown protocol {self.protocol!r}; choose from {PROTOCOLS}')
        bad = [m for m in self.methods if m not in ALL_METHODS]
        if bad or not self.methods:
            raise EvaluateError(f'unknown method(s) {bad}; choose from {ALL_METHODS}')
        if self.tasks < 1 or self.rollouts < 1 or self.demos < 1:
            raise EvaluateError('--tasks, --rollouts and --demos must be at least 1')
        if self.mode not in ('kinematic', 'dynamic'):
            raise EvaluateError(f'unknown mode {self.mode!r}')
        if not 0.0 <= self.gust_prob <= 1.0:
            raise EvaluateError('--gusts must lie in [0, 1]')
        if self.budget is not None and self.budget < 1:
            raise EvaluateError('--budget must be at least 1 solver call')


@dataclasses.dataclass(frozen=True)
class TestTask:
    """One test layout and its single demonstration."""

    task_id: str
    layout: Layout
    demo: object  # drone_sim.episode.Demonstration
    extra: tuple = ()  # more demonstrations of the task (``--demos``)

    @property
    def demos(self) -> list:
        return [self.demo, *self.extra]


def starts(cfg: EvalConfig, task_index: int) -> list[tuple[float, float, float]]:
    """The rollout starts of one task; the same for every method (common random numbers)."""
    rng = np.random.default_rng([cfg.seed, task_index, 7])
    draw = sample_start if cfg.protocol == 'paper' else sample_generalize_start
    return [draw(rng) for _ in range(cfg.rollouts)]


# ----------------------------------------------------------------------------- test data
def tasks_from_manifest(manifest_path: str, n: int, n_headings: int) -> list[TestTask]:
    from demo_recorder.generate import read_manifest
    from demo_recorder.loader import load_demonstration

    manifest = read_manifest(manifest_path)
    root = pathlib.Path(manifest['root'])
    layouts = {entry['id']: entry for entry in manifest['layouts']}
    out = []
    for bag in manifest['bags']:
        if bag['role'] != 'test':
            continue
        demo = load_demonstration(root / bag['path'], n_headings=n_headings)
        entry = layouts[bag['layout']]
        layout = Layout(goal=tuple(entry['goal']), obstacle=tuple(entry['obstacle']))
        out.append(TestTask(str(bag['layout']), layout, demo))
        if len(out) == n:
            break
    if not out:
        raise EvaluateError(f'{manifest_path}: no test bags in the manifest')
    return out


def tasks_from_seed(cfg: EvalConfig, workdir: pathlib.Path) -> list[TestTask]:
    """Sample test layouts, fly one expert demonstration each, write and reload it as a bag."""
    from demo_recorder.bag import write_episode_bag
    from demo_recorder.loader import load_demonstration
    from drone_sim.env import DroneEnv, SimConfig
    from drone_sim.expert import demonstrate

    layouts = sample_layouts(cfg.tasks, cfg.seed + TEST_SEED_OFFSET)
    out = []
    with DroneEnv(SimConfig(mode='kinematic', n_headings=cfg.n_headings)) as env:
        for i, layout in enumerate(layouts):
            ep = demonstrate(env, layout, seed=cfg.seed * 1000 + i)
            bag = workdir / f'test_{i:03d}'
            write_episode_bag(bag, ep)
            out.append(TestTask(f'test_{i:03d}', layout,
                                load_demonstration(bag, n_headings=cfg.n_headings)))
    return out


def _expert_bag(env, layout, seed, start, bag):
    from demo_recorder.bag import write_episode_bag
    from demo_recorder.loader import load_demonstration
    from drone_sim.expert import demonstrate

    write_episode_bag(bag, demonstrate(env, layout, seed=seed, start=start))
    return load_demonstration(bag, n_headings=env.config.n_headings)


def with_extra_demos(cfg: EvalConfig, tasks: list[TestTask],
                     workdir: pathlib.Path) -> list[TestTask]:
    """Each task with cfg.demos − 1 more expert demonstrations (bags, read back), seeded by
    (seed, task, k) and started from the demonstration start distribution."""
    if cfg.demos == 1:
        return tasks
    from drone_sim.env import DroneEnv, SimConfig

    out = []
    workdir = pathlib.Path(tempfile.mkdtemp(prefix=f'demos{cfg.demos}-', dir=workdir))
    with DroneEnv(SimConfig(mode='kinematic', n_headings=cfg.n_headings)) as env:
        for ti, task in enumerate(tasks):
            extra = []
            for k in range(1, cfg.demos):
                rng = np.random.default_rng([cfg.seed, ti, k, 11])
                seed = int(rng.integers(2 ** 31))
                extra.append(_expert_bag(env, task.layout, seed, sample_start(rng),
                                         workdir / f'{task.task_id}_extra_{k:02d}'))
            out.append(dataclasses.replace(task, extra=tuple(extra)))
    return out


# ----------------------------------------------------------------------------- adaptation
def _digest(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(np.ascontiguousarray(p, dtype=np.float64).tobytes())
        elif hasattr(p, 'detach'):
            h.update(p.detach().double().numpy().tobytes())
        else:
            h.update(json.dumps(p, sort_keys=True, default=str).encode())
    return h.hexdigest()


def adapt_cached(method: str, task: TestTask, prior, budget, seed: int,
                 cache: pathlib.Path | None):
    """``methods.adapt`` on the task's demonstrations, or its stored result from ``cache``.

    Returns (AdaptedModel, adaptation seconds as measured when it was adapted)."""
    from micrl_planner import checkpoint as ck
    from micrl_planner.methods import AdaptedModel, adapt, default_config, effective_budget

    budget = effective_budget(method, prior, budget, seed)
    key = None
    if cache is not None:
        demo_parts = [np.concatenate([d.states.ravel(), d.actions.ravel()])
                      for d in task.demos]
        # no prior (ICRL): the networks' initialisation and settings are default_config's
        prior_parts = ([default_config(seed=seed)] if prior is None
                       else [prior.theta, prior.omega, prior.config])
        key = _digest(method, budget, seed, *demo_parts, *prior_parts)
        path = cache / f'{method}-{task.task_id}-{key[:16]}.pt'
        try:
            tensors, meta = ck.load_checkpoint(path) if path.is_file() else ({}, {})
        except ck.CheckpointError as exc:     # unreadable: adapt again and overwrite it
            log.warning('%s', exc)
            meta = {}
        if meta.get('key') == key:
            model = AdaptedModel.from_params(method, meta['config'], tensors['theta'],
                                             tensors['eta'], meta['goal_box'],
                                             meta['solver_calls'] - 1)
            return model, float(meta['adapt_s'])
    t0 = time.perf_counter()
    model = adapt(method, task.demos, prior, budget=budget, seed=seed)
    secs = time.perf_counter() - t0
    if key is not None:
        cache.mkdir(parents=True, exist_ok=True)
        ck.save_checkpoint(path, {'theta': model.theta, 'eta': model.eta},
                           {'key': key, 'method': method, 'config': model.config,
                            'goal_box': list(model.goal_box),
                            'solver_calls': model.solver_calls, 'adapt_s': secs},
                           model.config['n_headings'])
    return model, secs


# ----------------------------------------------------------------------------- episodes
def fly_policy(env, layout, policy, start, seed, greedy: bool):
    """Fly an adapted soft policy (sampled, or its argmax) closed-loop from ``start``."""
    from drone_sim.env import fly

    def act(pose, rng):
        p = np.asarray(policy(np.asarray(pose, dtype=float)[None, :])[0], dtype=float)
        if greedy:
            return int(np.argmax(p))
        return int(rng.choice(len(p), p=p / p.sum()))

    return fly(env, layout, act, seed=seed, start=start)


def fly_expert(env, layout, start, seed):
    from drone_sim.expert import demonstrate

    return demonstrate(env, layout, seed=seed, start=start)


def episode_record(method, task, ep, kind, start) -> dict:
    return {'method': method, 'task': task.task_id, 'layout': task.layout.to_dict(),
            'kind': kind, 'start': [float(v) for v in start],
            'path': np.round(ep.path, 4).tolist(), 'event': str(ep.event)}


def summarise(episodes: list[dict], method: str, n_tasks_ids: list[str]) -> dict:
    sr, cvr, gsr, gcvr = [], [], [], []
    for tid in n_tasks_ids:
        roll = [e for e in episodes if e['method'] == method and e['task'] == tid
                and e['kind'] == 'rollout']
        greedy = [e for e in episodes if e['method'] == method and e['task'] == tid
                  and e['kind'] == 'greedy']
        sr.append(np.mean([e['event'] == Event.GOAL for e in roll]))
        cvr.append(np.mean([e['event'] == Event.OBSTACLE for e in roll]))
        gsr += [e['event'] == Event.GOAL for e in greedy]
        gcvr += [e['event'] == Event.OBSTACLE for e in greedy]
    return {'sr_mean': float(np.mean(sr)), 'sr_std': float(np.std(sr)),
            'cvr_mean': float(np.mean(cvr)), 'cvr_std': float(np.std(cvr)),
            'greedy_sr': float(np.mean(gsr)) if gsr else None,
            'greedy_cvr': float(np.mean(gcvr)) if gcvr else None}


def evaluate(cfg: EvalConfig, tasks: list[TestTask], priors: dict | None = None,
             keep_models: bool = False, progress: bool = True, cache=None):
    """Run every method on every task; returns (results dict, {(method, task_id): model}).

    ``cache``: folder of stored adaptations (``adapt_cached``), or None."""
    from tqdm import tqdm

    from drone_sim.env import DroneEnv, SimConfig
    from micrl_planner.methods import load_default_prior

    cache = pathlib.Path(cache) if cache else None
    priors = dict(priors or {})
    learned = [m for m in cfg.methods if m != 'expert']
    for m in learned:
        if m not in priors and m != 'icrl':
            priors[m] = load_default_prior(m)
    run_methods = list(cfg.methods)
    episodes, models, stats = [], {}, {m: {'solver_calls': [], 'adapt_s': []} for m in run_methods}
    sim = SimConfig(mode=cfg.mode, n_headings=cfg.n_headings, gust_prob=cfg.gust_prob)
    bar = tqdm(total=len(tasks) * len(run_methods), desc='evaluate', disable=not progress,
               file=sys.stderr)
    with DroneEnv(sim) as env:
        for ti, task in enumerate(tasks):
            task_starts = starts(cfg, ti)
            for method in run_methods:
                bar.set_postfix_str(f'{task.task_id} {method}')
                seeds = [int(cfg.seed * 100_003 + ti * 1009 + k) for k in range(cfg.rollouts + 1)]
                if method == 'expert':
                    for k, s in enumerate(task_starts):
                        ep = fly_expert(env, task.layout, s, seeds[k])
                        episodes.append(episode_record(method, task, ep, 'rollout', s))
                    bar.update()
                    continue
                model, secs = adapt_cached(method, task, priors.get(method), cfg.budget,
                                           cfg.seed, cache)
                stats[method]['adapt_s'].append(secs)
                stats[method]['solver_calls'].append(model.solver_calls)
                if keep_models:
                    models[(method, task.task_id)] = model
                for k, s in enumerate(task_starts):
                    ep = fly_policy(env, task.layout, model.policy, s, seeds[k], greedy=False)
                    episodes.append(episode_record(method, task, ep, 'rollout', s))
                s0 = task.demo.states[0]
                ep = fly_policy(env, task.layout, model.policy, s0, seeds[-1], greedy=True)
                episodes.append(episode_record(method, task, ep, 'greedy', s0))
                bar.update()
    bar.close()
    ids = [t.task_id for t in tasks]
    methods = {}
    for m in run_methods:
        methods[m] = summarise(episodes, m, ids)
        calls, secs = stats[m]['solver_calls'], stats[m]['adapt_s']
        methods[m]['solver_calls'] = float(np.mean(calls)) if calls else 0.0
        methods[m]['adapt_s'] = float(np.mean(secs)) if secs else 0.0
    results = {'format_version': FORMAT_VERSION, 'protocol': cfg.protocol, 'mode': cfg.mode,
               'gust_prob': cfg.gust_prob, 'seed': cfg.seed, 'rollouts': cfg.rollouts,
               'tasks': len(tasks), 'demos': cfg.demos, 'budget': cfg.budget,
               'methods': methods,
               'published': {m: {'sr': list(v['sr']), 'cvr': list(v['cvr'])}
                             for m, v in PUBLISHED.items()},
               'episodes': episodes}
    return results, models


def table_markdown(results: dict) -> str:
    """Table 1's drone row, ours beside the paper's."""
    names = list(results['methods'])
    head = '| metric | ' + ' | '.join(LABELS[m] for m in names) + ' |'
    rule = '| --- |' + ' --- |' * len(names)

    def cell(m, key):
        r = results['methods'][m]
        return f"{r[key + '_mean']:.2f} ± {r[key + '_std']:.2f}"

    def paper(m, key):
        if m not in PUBLISHED:
            return '—'
        mean, std = PUBLISHED[m][key]
        return f'{mean:.2f} ± {std:.2f}'

    rows = [head, rule]
    for key in ('sr', 'cvr'):
        rows.append(f'| {key.upper()} (ours) | ' + ' | '.join(cell(m, key) for m in names) + ' |')
        rows.append(f'| {key.upper()} (paper) | ' + ' | '.join(paper(m, key) for m in names)
                    + ' |')
    rows.append('| greedy SR | ' + ' | '.join(
        '—' if results['methods'][m]['greedy_sr'] is None
        else f"{results['methods'][m]['greedy_sr']:.2f}" for m in names) + ' |')
    rows.append('| solver calls | ' + ' | '.join(
        f"{results['methods'][m]['solver_calls']:.0f}" for m in names) + ' |')
    title = (f"protocol `{results['protocol']}`, mode `{results['mode']}`, gusts "
             f"{results['gust_prob']}, {results['tasks']} test layouts × "
             f"{results['rollouts']} rollouts, seed {results['seed']}"
             + (f", budget {results['budget']} solver calls" if results.get('budget') else ''))
    return title + '\n\n' + '\n'.join(rows)


# ----------------------------------------------------------------------------- plots
def save_plots(results: dict, tasks: list[TestTask], models: dict, out_dir: pathlib.Path):
    """Bar chart of the table, and per layout the arena with demo, greedy paths, cost map."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from drone_sim.arena import ARENA

    out_dir.mkdir(parents=True, exist_ok=True)
    names = list(results['methods'])
    fig, ax = plt.subplots(figsize=(8, 3.5))
    x = np.arange(len(names))
    for k, (key, off) in enumerate((('sr', -0.2), ('cvr', 0.2))):
        ours = [results['methods'][m][key + '_mean'] for m in names]
        err = [results['methods'][m][key + '_std'] for m in names]
        ax.bar(x + off, ours, 0.38, yerr=err, capsize=3, label=f'{key.upper()} (ours)',
               color=('tab:green', 'tab:red')[k])
        pub = [PUBLISHED.get(m, {}).get(key, (np.nan, 0))[0] for m in names]
        ax.scatter(x + off, pub, marker='_', s=300, color='k',
                   label='paper' if k == 0 else None, zorder=3)
    ax.set_xticks(x, [LABELS[m] for m in names])
    ax.set_ylim(0, 1.05)
    ax.set_title(f"SR / CVR, protocol {results['protocol']}, mode {results['mode']}")
    ax.legend(fontsize=8, ncols=3)
    fig.tight_layout()
    fig.savefig(out_dir / 'table.png', dpi=110)
    plt.close(fig)

    learned = [m for m in names if m != 'expert']
    for task in tasks:
        panels = learned or ['expert']
        fig, axes = plt.subplots(1, len(panels), figsize=(2.9 * len(panels), 4.4),
                                 squeeze=False)
        for ax, method in zip(axes[0], panels, strict=True):
            model = models.get((method, task.task_id))
            if model is not None:
                # The mean over headings: a learned cost is often saturated (c ≈ C_c) for
                # some heading everywhere, so its max shows nothing. Meta-IRL learns no
                # cost: show its reward instead.
                grid, what = np.asarray(model.cost_map('mean')), 'mean_a c(s, a)'
                if method == 'meta-irl':
                    grid, what = np.asarray(model.reward_map('mean')), 'mean_a r(s, a)'
                im = ax.imshow(grid, origin='lower', extent=model.map_extent(), cmap='magma')
                bar = fig.colorbar(im, ax=ax, fraction=0.08, pad=0.02, format='%.3g')
                bar.ax.tick_params(labelsize=6)
                bar.set_label(what, fontsize=7)
            gx0, gx1, gy0, gy1 = task.layout.goal_box()
            ox0, ox1, oy0, oy1 = task.layout.obstacle_box()
            ax.add_patch(Rectangle((gx0, gy0), gx1 - gx0, gy1 - gy0, fill=False, ec='lime',
                                   lw=2))
            ax.add_patch(Rectangle((ox0, oy0), ox1 - ox0, oy1 - oy0, fill=False, ec='cyan',
                                   lw=2))
            ax.plot(task.demo.states[:, 0], task.demo.states[:, 1], '--', color='deepskyblue',
                    lw=2, label='demonstration')
            for e in results['episodes']:
                if e['task'] == task.task_id and e['kind'] == 'greedy' and e['method'] == method:
                    p = np.asarray(e['path'])
                    ax.plot(p[:, 0], p[:, 1], color='w' if model is not None else 'k', lw=1.5,
                            label=f"greedy: {e['event']}")
            ax.set_xlim(0, ARENA.x_max)
            ax.set_ylim(0, ARENA.y_max)
            ax.set_aspect('equal')
            ax.set_title(LABELS[method], fontsize=9)
            ax.legend(fontsize=6, loc='upper left')
        fig.suptitle(f'{task.task_id}: demonstration, greedy path, learned cost map',
                     fontsize=9)
        fig.tight_layout()
        fig.savefig(out_dir / f'{task.task_id}.png', dpi=100)
        plt.close(fig)


# ----------------------------------------------------------------------------- CLI
def parse_args(argv):
    p = argparse.ArgumentParser(prog='evaluate', description=__doc__.split('\n')[0])
    p.add_argument('--data', help='manifest.json of a dataset; default: generate from --seed')
    p.add_argument('--tasks', type=int, default=10, help='test layouts (default 10)')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--methods', default=','.join(ALL_METHODS))
    p.add_argument('--protocol', default='generalize', choices=PROTOCOLS)
    p.add_argument('--rollouts', type=int, default=20)
    p.add_argument('--mode', default='kinematic', choices=('kinematic', 'dynamic'))
    p.add_argument('--gusts', type=float, default=None,
                   help=f'gust probability per step (default {DEFAULT_GUSTS} for generalize in '
                        'dynamic mode, else 0)')
    p.add_argument('--out', default='results.json')
    p.add_argument('--plots', default='plots', help='folder for the PNG plots ("" for none)')
    p.add_argument('--budget', type=int, default=None,
                   help='solver calls every method may spend adapting (default: its own)')
    p.add_argument('--check', action='store_true',
                   help='exit 1 unless M-ICRL SR >= ICRL SR and M-ICRL CVR <= ICRL CVR')
    p.add_argument('--demos', type=int, default=1,
                   help='demonstrations per test layout the methods adapt from (default 1)')
    p.add_argument('--prior', action='append', default=[], metavar='METHOD=PATH',
                   help='use this prior checkpoint instead of the shipped one (repeatable)')
    p.add_argument('--cache', help='folder that stores adapted models for later runs')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    return p.parse_args(argv)


def load_priors(specs) -> dict:
    """{method: Prior} from ``METHOD=PATH`` strings (``--prior``)."""
    from micrl_planner.checkpoint import CheckpointError
    from micrl_planner.methods import Prior

    out = {}
    for spec in specs:
        method, sep, path = spec.partition('=')
        if not sep or method not in ALL_METHODS or method in ('icrl', 'expert'):
            raise EvaluateError(f'--prior {spec!r}: expected METHOD=PATH with METHOD one of '
                                'micrl, icrl-pre, meta-irl')
        try:
            out[method] = Prior.load(path)
        except (CheckpointError, OSError) as exc:
            raise EvaluateError(str(exc).splitlines()[0]) from None
    return out


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=logging.WARNING)
    from demo_recorder.loader import BagError

    try:
        gusts = args.gusts
        if gusts is None:
            gusts = DEFAULT_GUSTS if (args.protocol != 'paper' and args.mode == 'dynamic') else 0.0
        cfg = EvalConfig(protocol=args.protocol,
                         methods=tuple(m.strip() for m in args.methods.split(',') if m.strip()),
                         tasks=args.tasks, rollouts=args.rollouts, mode=args.mode,
                         gust_prob=gusts, seed=args.seed, demos=args.demos,
                         budget=args.budget)
        priors = load_priors(args.prior)
        with tempfile.TemporaryDirectory(prefix='micrl-eval-') as tmp:
            if args.data:
                tasks = tasks_from_manifest(args.data, cfg.tasks, cfg.n_headings)
            else:
                tasks = tasks_from_seed(cfg, pathlib.Path(tmp))
            tasks = with_extra_demos(cfg, tasks, pathlib.Path(tmp))
            results, models = evaluate(cfg, tasks, priors, keep_models=bool(args.plots),
                                       progress=not args.quiet, cache=args.cache)
    except (EvaluateError, BagError, OSError, ValueError) as exc:
        print(f'evaluate: {exc}', file=sys.stderr)
        return 2
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results))
    if args.plots:
        save_plots(results, tasks, models, pathlib.Path(args.plots))
    print(table_markdown(results))
    print(f'\nresults: {out}' + (f'   plots: {args.plots}/' if args.plots else ''))
    if args.check:
        return check(results)
    return 0


def check(results: dict) -> int:
    """The CI gate: M-ICRL no worse than ICRL on SR and CVR."""
    m, i = results['methods'].get('micrl'), results['methods'].get('icrl')
    if m is None or i is None:
        print('evaluate --check needs both micrl and icrl', file=sys.stderr)
        return 2
    ok = m['sr_mean'] >= i['sr_mean'] and m['cvr_mean'] <= i['cvr_mean']
    verdict = 'PASS' if ok else 'FAIL'
    print(f"check {verdict}: M-ICRL SR {m['sr_mean']:.2f} vs ICRL {i['sr_mean']:.2f}, "
          f"CVR {m['cvr_mean']:.2f} vs ICRL {i['cvr_mean']:.2f}")
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
