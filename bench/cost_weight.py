"""The planning weight κ of the learned cost, swept on validation layouts for every method.

    python bench/cost_weight.py [--seed 2] [--tasks 20] [--rollouts 10] [--budget B]
        [--methods micrl,icrl,icrl-pre] [--weights 1,2,4,8] [--protocol generalize]
        [--prior METHOD=PATH ...] [--cache DIR] [--out cost_weight.json]

Each method adapts once per layout (``evaluate``'s adapted-model cache: the weight does not
change the adaptation), then flies the soft policy of r − κ·c for every κ from the same
rollout starts with the same seeds (``methods.plan_weight``; docs/method.md, "Planning
with the constraint weighted"). Prints SR / CVR / SPL of the sampled rollouts and of the greedy
flights per method and κ. The rule that picks a method's κ (stated before the sweep): the
highest sampled-rollout SR at the method's own budget, ties to the smaller κ. Run it on the
validation seed (2), never on the held-out layouts (seed 1) that report results.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import tempfile

from micrl_planner.cli import evaluate as ev
from micrl_planner.evaluation.cache import adapt_cached
from micrl_planner.evaluation.protocol import run_protocol
from micrl_planner.learning.methods import AdaptedModel, get, load_default_prior, load_prior, names

KEYS = ('sr_mean', 'cvr_mean', 'spl_mean', 'greedy_sr', 'greedy_cvr', 'greedy_spl',
        'clearance_min')


def weighted(model: AdaptedModel, kappa: float) -> AdaptedModel:
    """The same adapted θ', η' planning with weight κ (one solve on the 0.1 m lattice)."""
    out = AdaptedModel(model.method, model.model, model.theta, model.eta, model.goal_box,
                       model.task.gamma, model.solver_calls - 1, kappa)
    out.config = model.config
    return out


def run(args) -> dict:
    cfg = ev.EvalConfig(protocol=args.protocol, tasks=args.tasks, rollouts=args.rollouts,
                        seed=args.seed, methods=tuple(args.methods), budget=args.budget)
    cache = pathlib.Path(args.cache) if args.cache else None
    priors = {m: load_default_prior(m) for m in args.methods}
    for spec in args.prior:                      # METHOD=PATH: a prior other than the shipped
        m, _, path = spec.partition('=')
        priors[m] = load_prior(path)
    with tempfile.TemporaryDirectory(prefix='cost-weight-') as tmp:
        tasks = ev.tasks_from_seed(cfg, pathlib.Path(tmp))
        adapters, adapted = {}, {}       # one adaptation per (method, layout), any κ

        def adapt_once(m, ti, task):
            if (m, ti) not in adapted:
                adapted.clear()                # rows run task by task: keep one task's
                adapted[(m, ti)] = adapt_cached(m, task, priors[m], cfg.budget,
                                                cfg.seed, cache)
            return adapted[(m, ti)]

        for m in args.methods:
            for k in args.weights:
                def adapter(ti, task, m=m, k=k):
                    model, secs = adapt_once(m, ti, task)
                    return weighted(model, k), secs
                adapters[f'{m}@{k:g}'] = adapter
        summary, _, _ = run_protocol(cfg, tasks, adapters, progress=not args.quiet)
    print(f'{args.tasks} layouts (seed {args.seed}) × {args.rollouts} rollouts, '
          f'{args.protocol}, budget {args.budget or "each its own"}')
    print(f'{"row":<14}' + ''.join(f'{k:>14}' for k in KEYS))
    for row, s in summary.items():
        print(f'{row:<14}' + ''.join(f'{s[k]:>14.3f}' if s.get(k) is not None else f'{"—":>14}'
                                     for k in KEYS))
    return {'seed': args.seed, 'tasks': args.tasks, 'rollouts': args.rollouts,
            'protocol': args.protocol, 'budget': args.budget,
            'rows': {row: {k: s.get(k) for k in KEYS} for row, s in summary.items()}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--seed', type=int, default=2)
    p.add_argument('--tasks', type=int, default=20)
    p.add_argument('--rollouts', type=int, default=10)
    p.add_argument('--budget', type=int, default=None)
    p.add_argument('--protocol', default='generalize', choices=('paper', 'generalize'))
    p.add_argument('--methods', type=lambda s: s.split(','),
                   default=[n for n in names() if get(n).learns_cost])
    p.add_argument('--weights', type=lambda s: [float(v) for v in s.split(',')],
                   default=[1.0, 2.0, 4.0, 8.0])
    p.add_argument('--prior', action='append', default=[], metavar='METHOD=PATH',
                   help='fly METHOD with this prior instead of its shipped one')
    p.add_argument('--cache', default=None)
    p.add_argument('--out', default=None)
    p.add_argument('--quiet', action='store_true')
    args = p.parse_args(argv)
    out = run(args)
    if args.out:
        pathlib.Path(args.out).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
