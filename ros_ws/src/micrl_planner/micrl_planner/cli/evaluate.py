"""`evaluate`: headless episodes → SR / CVR for the registered methods and the expert (CLI).

For each test layout: its one demonstration bag (``--demos N``: plus N − 1 more flown by the
expert from the demonstration start distribution), each method adapted from it and, from each
of R starts, the flights of ``--kinds`` (default all three): a stochastic rollout of the
adapted soft policy (the paper's), the greedy policy (argmax, re-decided from the live pose
every step) and the closed loop (the plan ``adapt`` sends, followed as the sim node follows
it, re-planned from the live pose by the node's rule ``--replan-distance`` /
``--replan-period``), all flown in the PyBullet simulator (drone_sim), events counted.
``--margin M`` plans every method with its learned cost and the walls grown by M metres
(default: each method's validated margin, ``methods.Method.margin``). Prints the paper's
Table 1 drone row in Markdown beside ours.

Protocols:
- ``paper``: starts from the demonstration start distribution (``arena.sample_start``), as Table 1.
- ``generalize`` (default): starts uniform over drone_sim.arena.GENERALIZE_START_BOX (below
  the obstacle); with ``--mode dynamic`` lateral gusts push the flights off their plan.

``--budget B`` (either protocol): every method adapts within B solver calls (a soft solve with
its occupancy, or a Hessian–vector product, each count; the final 0.1 m policy solve, common
to all, does not): ICRL and ICRL(pre) stop after B iterations, M-ICRL takes at most B of its
learned steps (and spends the rest only when its prior stores a refinement, ``methods``),
Meta-IRL's one step fits any B ≥ 1. ``bench/anytime.py`` runs the curve
B ∈ {1, 3, 10, 30, 100}.

results.json (format_version 1)::

    {"format_version": 1, "protocol": str, "mode": str, "gust_prob": float, "seed": int,
     "seeds": int (the seed tree, drone_sim.seeds.TREE), "rollouts": int, "tasks": int,
     "budget": int | null, "wind": [vx, vy] (m/s),
     "kinds": [str], "replan": {"distance": m, "period_s": s}, "margin": m | null,
     "methods": {name: {"sr_mean", "sr_std", "cvr_mean", "cvr_std", "spl_mean",
                        "greedy_sr", "greedy_cvr", "greedy_spl", "closed_sr",
                        "closed_cvr", "closed_spl", "clearance_min",
                        "clearance_median", "solver_calls", "adapt_s",
                        "constraint_auc", "constraint_auc_std", "constraint_auc_tasks",
                        "free_forbidden"}},
     "labels": {name: str (the row's label, e.g. "M-ICRL")},
     "published": {name: {"sr": [mean, std], "cvr": [mean, std]}},
     "episodes": [{"method", "task", "layout": {"goal": [x, y], "obstacle": [x, y]},
                   "kind": "rollout" | "greedy" | "closed-loop", "start": [x, y, z],
                   "path": [[x, y, z], ...], "event": str, "length": m,
                   "ref_length": m (the expert's from that start; null where the expert
                   failed from it), "clearance": m}]}

SR and CVR of a method are the mean ± std over test layouts of each layout's rate over its R
stochastic rollouts (null when ``--kinds`` flies none); greedy_* and closed_* the same for
the greedy and the closed-loop flights from the same R starts. SPL (success weighted by path
length, Anderson et al. 2018) weighs each success by the expert's path length from its start
over the flight's; clearance_min / _median: the least hull–obstacle separation along the
successful rollouts (the least of all, and the median).
constraint_auc (mean, std, per layout) and free_forbidden score each adapted cost map as the
constraint (``evaluation.constraint``; null for the expert).

``--cache DIR`` keeps every adapted model (θ', η', solver calls, adaptation time) in DIR as a
safe checkpoint keyed by method, demonstrations, prior, budget and seed; a later run of
another protocol or mode on the same layouts flies the stored models instead of adapting
again (adaptation does not depend on either). ``--prior METHOD=PATH`` replaces a shipped
prior (e.g. one trained on fewer tasks).

Several ranks (``learning.distributed``): ``--workers N`` on this machine, or one rank
per process under torchrun (``torchrun --nnodes M --nproc-per-node N --rdzv-backend c10d
--rdzv-endpoint HOST:PORT -m micrl_planner.cli.evaluate ...``), one torch thread each. Every rank
lays out every test task (from the seed, or from the manifest: the same on all) but flies or
reads the demonstrations of its own share only, layout i on rank i mod N with the starts and
seeds of index i, then adapts and flies that share; rank 0 gathers the episodes and
per-method statistics and alone prints, writes results.json and draws the plots (from the
maps and demonstrations the other ranks send). The results equal a
single process's run at one torch thread, all but ``adapt_s`` (a time). ``--cache`` is safe:
each rank stores other layouts' models, every file written atomically.

The work is done by the package ``micrl_planner.evaluation`` (tasks, protocol, cache,
report); this module is its command line and re-exports it for the benches.
"""

from __future__ import annotations

import json
import logging
import os
import pathlib
import sys
import tempfile
from typing import TYPE_CHECKING

from drone_sim.cli import Parser
from drone_sim.errors import MicrlError, check_output, exit_130_on_interrupt, lock_output, report
from drone_sim.files import replace_atomically
from micrl_planner.evaluation import *  # noqa: F403  (the benches' ``ev.`` namespace)
from micrl_planner.evaluation import (
    DEFAULT_GUSTS,
    KINDS,
    MODES,
    PROTOCOLS,
    EvalConfig,
    EvaluateError,
    check,
    evaluate,
    parse_wind,
    row_names,
    save_plots,
    table_markdown,
    tasks_from_manifest,
    tasks_from_seed,
    with_extra_demos,
)
from micrl_planner.planning.plan import ReplanRule

if TYPE_CHECKING:
    from micrl_planner.learning import distributed  # imports torch: after parsing (fast --help)


def parse_args(argv):
    p = Parser('evaluate', 'Headless episodes -> SR / CVR of the registered methods and the '
               'expert, each adapted from\none demonstration per test layout; prints the '
               "table beside the paper's and writes results.json.",
               example='evaluate --data data/paper/manifest.json --protocol paper --out '
                       'out/results.json')
    p.add_argument('--data', help='manifest.json of a dataset (default: test layouts '
                                  'generated from --seed)')
    p.add_argument('--tasks', type=int, default=10, help='test layouts')
    p.add_argument('--seed', type=int, default=0,
                   help='seed of the generated layouts and of the rollouts')
    p.add_argument('--methods', help='comma-separated rows: registered methods and expert '
                                     '(default: every registered method, then expert)')
    p.add_argument('--protocol', default='generalize', choices=PROTOCOLS,
                   help='paper: starts from the demonstration start distribution (Table 1); '
                        'generalize: starts all over the box below the obstacle')
    p.add_argument('--rollouts', type=int, default=20,
                   help='stochastic rollouts of each adapted policy per layout (plus the '
                        'greedy plan)')
    p.add_argument('--mode', default='kinematic', choices=MODES,
                   help='kinematic: exact 0.1 m moves; dynamic: PyBullet physics at 240 Hz')
    p.add_argument('--gusts', type=float, default=None,
                   help=f'gust probability per step (default {DEFAULT_GUSTS} for generalize in '
                        'dynamic mode, else 0)')
    p.add_argument('--wind', default='0,0', metavar='VX,VY',
                   help='steady wind in m/s, its drift speed (dynamic mode only)')
    p.add_argument('--kinds', default=','.join(KINDS),
                   help='flights of each adapted policy from each start: rollout (the '
                        "paper's), greedy (argmax from the live pose), closed-loop (the plan "
                        'adapt sends, followed and re-planned as the nodes do)')
    p.add_argument('--replan-distance', type=float, default=ReplanRule.distance,
                   help="closed loop: re-plan when this far (m) off the plan (adapt's rule)")
    p.add_argument('--replan-period', type=float, default=ReplanRule.period_s,
                   help='closed loop: at most one new plan per this many simulated seconds')
    p.add_argument('--margin', type=float, default=None,
                   help='plan every method with its learned cost and the walls grown by this '
                        'many metres '
                        "(default: each method's validated margin unless its prior carries one)")
    p.add_argument('--out', default='results.json', help='results file (JSON) to write')
    p.add_argument('--plots', default='plots', help='folder for the PNG plots ("" for none)')
    p.add_argument('--budget', type=int, default=None,
                   help='solver calls every method may spend adapting (default: its own)')
    p.add_argument('--check', action='store_true',
                   help='exit 1 unless M-ICRL SR >= ICRL SR and M-ICRL CVR <= ICRL CVR')
    p.add_argument('--demos', type=int, default=1,
                   help='demonstrations per test layout the methods adapt from')
    p.add_argument('--prior', action='append', default=[], metavar='METHOD=PATH',
                   help='use this prior checkpoint instead of the shipped one (repeatable)')
    p.add_argument('--cache', help='folder that stores adapted models for later runs')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.add_argument('--workers', type=int, default=1,
                   help='ranks on this machine sharing the test layouts (torch.distributed, '
                        'gloo, one torch thread each); under torchrun leave it out')
    return p.parse_args(argv)


def load_priors(specs, n_headings: int) -> dict:
    """{method: Prior} from ``METHOD=PATH`` strings (``--prior``), each checked as ``adapt``
    checks one (heading set, shapes, values) and against its method."""
    from micrl_planner.learning.checkpoint import CheckpointError
    from micrl_planner.learning.methods import load_prior, names

    out = {}
    with_prior = names(uses_prior=True)
    for spec in specs:
        method, sep, path = spec.partition('=')
        if not sep or method not in with_prior:
            raise EvaluateError(f'--prior {spec!r}: expected METHOD=PATH with METHOD one of '
                                f'{", ".join(with_prior)}')
        try:
            out[method] = load_prior(path, n_headings=n_headings)
        except (CheckpointError, OSError) as exc:
            raise EvaluateError(str(exc).splitlines()[0]) from None
        if out[method].method != method:
            raise EvaluateError(f'--prior {spec}: a prior trained for {out[method].method}, '
                                f'not {method}')
    return out


INTERRUPTED = 'evaluate: interrupted; no results written'


def main(argv=None) -> int:
    """Console script; Ctrl-C: one line, exit 130, no results file (``--cache`` keeps every
    model adapted so far, so a rerun with it resumes where this one stopped adapting)."""
    return exit_130_on_interrupt(lambda: _main(argv), INTERRUPTED)


def _config(args) -> EvalConfig:
    gusts = args.gusts
    if gusts is None:
        gusts = DEFAULT_GUSTS if (args.protocol != 'paper' and args.mode == 'dynamic') else 0.0
    return EvalConfig(protocol=args.protocol,
                      methods=tuple(m.strip() for m in (args.methods or ','.join(row_names()))
                                    .split(',') if m.strip()),
                      tasks=args.tasks, rollouts=args.rollouts, mode=args.mode,
                      gust_prob=gusts, seed=args.seed, demos=args.demos, budget=args.budget,
                      wind=parse_wind(args.wind),
                      kinds=tuple(k.strip() for k in args.kinds.split(',') if k.strip()),
                      replan=ReplanRule(distance=args.replan_distance,
                                        period_s=args.replan_period),
                      margin=args.margin)


def _main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    from micrl_planner.learning import distributed
    logging.basicConfig(level=logging.WARNING)
    try:                    # bad input: one line, before any work (and before any rank starts)
        distributed.check_workers(args.workers)
        cfg = _config(args)
        out = check_output(args.out)
        if args.plots:
            check_output(args.plots, '--plots', directory=True)
        priors = load_priors(args.prior, cfg.n_headings)
        # two runs on one --out: the second refused (under torchrun rank 0 holds the lock)
        lock = lock_output(out, 'evaluate') if distributed.writes_outputs() else None
    except (MicrlError, OSError, ValueError) as exc:
        return report('evaluate', exc)
    try:
        return distributed.run(_evaluate, args.workers, args, cfg, out, priors,
                               interrupted=INTERRUPTED)
    finally:
        if lock is not None:
            os.close(lock)


def _tasks(args, cfg: EvalConfig, tmp: pathlib.Path, only: list[int]):
    """The test tasks (with their extra demonstrations; demonstrations only for the indices in
    ``only``, this rank's share), or the one-line message of what is wrong with the input."""
    try:
        if args.data:
            tasks = tasks_from_manifest(args.data, cfg.tasks, cfg.n_headings, only=only)
        else:
            tasks = tasks_from_seed(cfg, tmp, only=only)
        return with_extra_demos(cfg, tasks, tmp)
    except (MicrlError, OSError, ValueError) as exc:
        return exc


def _evaluate(world: distributed.World, args, cfg: EvalConfig, out: pathlib.Path,
              priors: dict) -> int:
    """The evaluation on one rank of ``world``: every rank lays out every task (the same,
    from the seed or the manifest), makes the demonstrations of its share and flies them;
    rank 0 alone prints and writes (and gets the others' demonstrations for the plots)."""
    with tempfile.TemporaryDirectory(prefix='micrl-eval-') as tmp:
        tasks = _tasks(args, cfg, pathlib.Path(tmp), only=set(world.mine(cfg.tasks)))
        bad = isinstance(tasks, Exception)
        line = (str(tasks).splitlines() or [type(tasks).__name__])[0] if bad else None
        errors = world.errors(line)         # ranks that met the same bad input: one line
        if errors:
            if world.lead:
                for msg in errors:
                    report('evaluate', RuntimeError(msg))
            return int(getattr(tasks, 'exit_code', 2))
        try:
            results, models = evaluate(cfg, tasks, priors, keep_models=bool(args.plots),
                                       progress=not args.quiet, cache=args.cache,
                                       world=world)
        except (MicrlError, OSError, ValueError) as exc:
            return report('evaluate', exc)
    if args.plots and world.size > 1:        # the figures draw every task's demonstration
        parts = world.gather({i: t for i, t in enumerate(tasks) if t.demo is not None})
        if world.lead:
            tasks = [t for _, t in sorted({i: t for p in parts for i, t in p.items()}.items())]
    if not world.lead:
        return 0
    print(table_markdown(results))       # first: a failed write below still shows the run
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        replace_atomically(out, json.dumps(results))
        if args.plots:
            save_plots(results, tasks, models, pathlib.Path(args.plots))
    except OSError as exc:
        return report('evaluate', OSError(f'{exc.filename or out}: cannot write '
                                          f'({exc.strerror or exc})'))
    print(f'\nresults: {out}' + (f'   plots: {args.plots}/' if args.plots else ''))
    if args.check:
        return check(results)
    return 0


if __name__ == '__main__':
    sys.exit(main())
