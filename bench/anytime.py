"""SR and CVR against the adaptation budget: the anytime curve, paired by layout.

    python bench/anytime.py [--tasks 100] [--seed 1] [--budgets 1,3,10,30,100]
        [--methods micrl,icrl,icrl-pre,meta-irl] [--variant NAME=PRIOR.pt ...]
        [--rollouts 10] [--protocol generalize] [--cache DIR] [--out anytime.json]
        [--plot docs/results/anytime.png] [--merge EARLIER.json ...] [--policy rules|paper]
        [--add NAME@B[:CALLS]=RESULTS.json[#METHOD] ...] [--quiet]

For every budget B (solver calls: a soft solve with its occupancy, or a Hessian–vector product,
each count; ``evaluate --budget B``), every method adapts within B on the same test layouts
(generated and demonstrated by ``evaluate`` from ``--seed``) and flies the same rollout starts
with the same seeds (only the sampled rollouts, the flights it reports). ``--variant NAME=PATH``
adds a row flown by the method that made the prior at PATH (its ``Prior.method``) with that
prior (the controls: the pooled prior with M-ICRL's procedure, M-ICRL meta-trained from the
networks' initialisation). Prints per budget SR / CVR
(mean ± std over layouts), the mean adaptation wall time, and M-ICRL minus each other row: the
mean paired difference of the per-layout SR (and CVR) with its 95 % t-interval over layouts.
"M-ICRL beats X at B" means the whole interval lies above 0. ``--policy paper`` flies every
row with the paper's policy (r − c: κ = 1, margin 0) instead of its planning rules (the same
adaptations: the cache serves both). ``--add`` takes a row at one budget from an `evaluate`
results file (or a docs/results file with per-layout rates; ``bench/fair_table.read_row``)
flown on the same layouts, e.g. a method at its own budget; its solver calls are the file's
(less the final 0.1 m solve that `evaluate` counts), or ``:CALLS`` where the file has none.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import tempfile

import numpy as np

from drone_sim.seeds import TREE, other_tree
from micrl_planner.cli import evaluate as ev
from micrl_planner.learning.methods import Prior, get, load_default_prior, names

#: the paper's policy: the soft policy of r − c (κ = 1) with no margin
PAPER_PLAN = {'cost_weight': 1.0, 'margin': 0.0}


def paper_policy(prior: Prior) -> Prior:
    """``prior`` planning with the paper's policy (``PAPER_PLAN``); its adaptation unchanged."""
    return dataclasses.replace(prior, config=dict(prior.config, plan=dict(PAPER_PLAN)))


def run(args) -> dict:
    base = ev.EvalConfig(protocol=args.protocol, tasks=args.tasks, rollouts=args.rollouts,
                         seed=args.seed, methods=('micrl',), kinds=('rollout',))
    margin = 0.0 if args.policy == 'paper' else None
    variants = {}
    for spec in args.variant:
        name, _, path = spec.partition('=')
        variants[name] = Prior.load(path, n_headings=base.n_headings)
    rows = {}
    with tempfile.TemporaryDirectory(prefix='anytime-') as tmp:
        tasks = (ev.tasks_from_manifest(args.data, args.tasks, base.n_headings) if args.data
                 else ev.tasks_from_seed(base, pathlib.Path(tmp)))
        ids = [t.task_id for t in tasks]
        priors = ev.load_priors(args.prior, base.n_headings)
        if args.policy == 'paper':
            for m in args.methods:
                if get(m).uses_prior and m not in priors:
                    priors[m] = load_default_prior(m)
            priors = {m: paper_policy(pr) for m, pr in priors.items()}
            variants = {n: paper_policy(pr) for n, pr in variants.items()}
        for b in args.budgets:
            jobs = [(m, m, priors) for m in args.methods]
            jobs += [(name, p.method, {p.method: p}) for name, p in variants.items()]
            for name, method, pri in jobs:
                cfg = ev.EvalConfig(protocol=args.protocol, tasks=len(tasks),
                                    rollouts=args.rollouts, seed=args.seed, methods=(method,),
                                    budget=b, kinds=('rollout',), margin=margin)
                res, _ = ev.evaluate(cfg, tasks, pri, progress=not args.quiet,
                                     cache=args.cache)
                sr, cvr = ev.rates(res['episodes'], method, ids)
                r = res['methods'][method]
                rows.setdefault(name, {})[b] = {
                    'sr': sr.tolist(), 'cvr': cvr.tolist(), 'sr_mean': float(sr.mean()),
                    'sr_std': float(sr.std()), 'cvr_mean': float(cvr.mean()),
                    'cvr_std': float(cvr.std()), 'solver_calls': r['solver_calls'] - 1,
                    'adapt_s': r['adapt_s']}
                print(f'B={b:>3} {name:<14} SR {sr.mean():.2f} ± {sr.std():.2f}  '
                      f'CVR {cvr.mean():.2f} ± {cvr.std():.2f}  calls {r["solver_calls"] - 1:.0f}'
                      f'  adapt {r["adapt_s"]:.2f} s', flush=True)
    return {'tasks': len(ids), 'seed': args.seed, 'seeds': TREE, 'rollouts': args.rollouts,
            'protocol': args.protocol, 'policy': args.policy, 'budgets': list(args.budgets),
            'rows': rows}


def report(out: dict, ref: str = 'micrl') -> str:
    lines = ['| B | row | SR | CVR | solver calls | adaptation (s) | '
             f'ΔSR vs {ROW_LABELS.get(ref) or get(ref).label} [95 % CI] | ΔCVR [95 % CI] |',
             '| --- | --- | --- | --- | --- | --- | --- | --- |']
    for b in out['budgets']:
        for name, by_b in out['rows'].items():
            r = by_b.get(b)
            if r is None:
                continue
            d = dc = '—'
            rr = out['rows'].get(ref, {}).get(b)
            if name != ref and rr is not None:
                m, lo, hi = ev.paired(np.asarray(rr['sr']), np.asarray(r['sr']))
                d = f'{m:+.3f} [{lo:+.3f}, {hi:+.3f}]'
                m, lo, hi = ev.paired(np.asarray(rr['cvr']), np.asarray(r['cvr']))
                dc = f'{m:+.3f} [{lo:+.3f}, {hi:+.3f}]'
            lines.append(f"| {b} | {name} | {r['sr_mean']:.2f} ± {r['sr_std']:.2f} | "
                         f"{r['cvr_mean']:.2f} ± {r['cvr_std']:.2f} | {r['solver_calls']:.0f} | "
                         f"{r['adapt_s']:.2f} | {d} | {dc} |")
    return '\n'.join(lines)


#: the legend's name of each row of anytime.json (the control's key predates the label).
ROW_LABELS = {'pooled+msgd': "pooled control (pooled prior, M-ICRL (Meta-SGD)'s learned steps)",
              'pooled-tuned': 'pooled control at its own tuning (steps of 10⁻³, κ = 8)',
              'micrl-anytime': 'M-ICRL (Meta-SGD), anytime prior (micrl-anytime.pt)',
              'pooled-anytime': 'pooled control, its own anytime steps (κ = 8)'}
#: drone_sim.style's colour of each row.
ROW_STYLE = {'pooled+msgd': 'pooled', 'pooled-tuned': 'pooled-tuned',
             'micrl-anytime': 'micrl', 'pooled-anytime': 'pooled'}
#: rows drawn with another marker than a circle (a variant in its method's colour)
ROW_MARKER = {'micrl-anytime': 's', 'pooled-anytime': 's'}


def plot(out: dict, path: pathlib.Path, paper: dict | None = None) -> None:
    """SR and CVR against the budget: measured budgets as markers (95 % bootstrap interval of
    the mean over layouts, inside [0, 1]), thin dotted lines only to guide the eye; with
    ``paper`` (the same rows flown with the paper's policy) a second row of panels."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from drone_sim import style
    from micrl_planner.evaluation.report import interval_of_mean

    sets = [out] + ([paper] if paper else [])
    fig, axes = plt.subplots(len(sets), 2, figsize=(11, 4.2 * len(sets)), squeeze=False)
    for row, res in zip(axes, sets, strict=True):
        budgets = sorted({int(b) for by_b in res['rows'].values() for b in by_b})
        policy = ("the paper's policy (κ = 1, margin 0)" if res.get('policy') == 'paper'
                  else "each method's planning rules (its κ and margin)")
        for name, by_b in res['rows'].items():
            bs = sorted(int(b) for b in by_b)
            colour = style.mpl(ROW_STYLE.get(name, name))
            for ax, key in zip(row, ('sr', 'cvr'), strict=True):
                ci = np.array([interval_of_mean(by_b[str(b)][key]) for b in bs])
                ax.plot(bs, ci[:, 0], ':', lw=0.8, color=colour)
                ax.errorbar(bs, ci[:, 0], yerr=[ci[:, 0] - ci[:, 1], ci[:, 2] - ci[:, 0]],
                            fmt=ROW_MARKER.get(name, 'o'), ms=5, capsize=3, color=colour,
                            label=ROW_LABELS.get(name, ev.label(name)))
        for ax, label in zip(row, ('success rate (SR)', 'constraint violation rate (CVR)'),
                             strict=True):
            ax.set_xscale('log')
            ax.set_xticks(budgets, [str(b) for b in budgets])
            ax.minorticks_off()
            ax.set_xlabel('adaptation budget B (solver calls); markers: the budgets measured')
            ax.set_ylabel(f'{label}, mean over layouts')
            ax.set_ylim(-0.02, 1.02)
            ax.grid(alpha=0.3)
            ax.set_title(policy, fontsize=9)
        row[1].legend(fontsize=7, loc='upper right')
    fig.suptitle(f"{out['protocol']}, kinematic, sampled rollouts, {out['tasks']} held-out "
                 f"layouts (seed {out['seed']}) × {out['rollouts']} starts; bars: 95 % "
                 'bootstrap interval of the mean over layouts; dotted lines only join the '
                 'measured points', fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--data', help='manifest whose test bags are the layouts (default: --seed)')
    p.add_argument('--tasks', type=int, default=100)
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--budgets', default='1,3,10,30,100')
    p.add_argument('--methods', default=','.join(names()))
    p.add_argument('--variant', action='append', default=[], metavar='NAME=PATH')
    p.add_argument('--prior', action='append', default=[], metavar='METHOD=PATH')
    p.add_argument('--rollouts', type=int, default=10)
    p.add_argument('--protocol', default='generalize', choices=ev.PROTOCOLS)
    p.add_argument('--cache')
    p.add_argument('--out', default='anytime.json')
    p.add_argument('--plot', default='')
    p.add_argument('--plot-paper', default='',
                   help="--policy paper results of the same rows: the plot's second row")
    p.add_argument('--merge', action='append', default=[],
                   help='earlier --out files whose rows are added (same layouts and seed)')
    p.add_argument('--policy', choices=('rules', 'paper'), default='rules',
                   help="rules: each method's planning rules (κ, margin); paper: κ = 1, margin 0")
    p.add_argument('--add', action='append', default=[], metavar='NAME@B[:CALLS]=FILE[#METHOD]',
                   help="a row at budget B from a results file; CALLS: the solver calls it spent "
                        "where the file does not say (default: the file's, else B)")
    p.add_argument('--ref', default='micrl', help='the row the others are paired with')
    p.add_argument('--note', default='', help="how the rows were made: the file's 'note'")
    p.add_argument('--quiet', action='store_true')
    args = p.parse_args(argv)
    args.budgets = [int(b) for b in args.budgets.split(',') if b]
    args.methods = [m for m in args.methods.split(',') if m]
    sys.path.insert(0, str(pathlib.Path(__file__).parent))
    out = run(args) if (args.methods or args.variant) else {
        'tasks': args.tasks, 'seed': args.seed, 'seeds': TREE, 'rollouts': args.rollouts,
        'protocol': args.protocol, 'policy': args.policy, 'budgets': [], 'rows': {}}
    for path in args.merge:
        other = json.loads(pathlib.Path(path).read_text())
        if (why := other_tree(other)) is not None:
            print(f'{path}: {why}; fly it again', file=sys.stderr)
            return 2
        keys = ('tasks', 'seed', 'rollouts', 'protocol')
        if ([other[k] for k in keys] + [other.get('policy', 'rules')]
                != [out[k] for k in keys] + [out['policy']]) and out['rows']:
            print(f'{path}: other layouts or settings', file=sys.stderr)
            return 2
        for k in keys:
            out[k] = other[k]
        out['policy'] = other.get('policy', 'rules')
        for name, by_b in other['rows'].items():
            out['rows'].setdefault(name, {}).update({int(b): r for b, r in by_b.items()})
        out['budgets'] = sorted(set(out['budgets']) | {int(b) for b in other['budgets']})
    for spec in args.add:
        from fair_table import read_row

        where, _, path = spec.partition('=')
        name, _, b = where.partition('@')
        b, _, spent = b.partition(':')
        path, _, method = path.partition('#')
        r = read_row(pathlib.Path(path), method or name)
        sr, cvr = np.asarray(r['sr']), np.asarray(r['cvr'])
        if len(sr) != out['tasks']:
            print(f'{path}: {len(sr)} layouts, not {out["tasks"]}', file=sys.stderr)
            return 2
        calls = r['solver_calls']
        if spent:
            calls = int(spent)
        elif calls is None:
            calls = int(b)
        elif 'budgets' not in json.loads(pathlib.Path(path).read_text()):
            calls -= 1          # evaluate's count holds the final 0.1 m solve; this file's not
        out['rows'].setdefault(name, {})[int(b)] = {
            'sr': sr.tolist(), 'cvr': cvr.tolist(), 'sr_mean': float(sr.mean()),
            'sr_std': float(sr.std()), 'cvr_mean': float(cvr.mean()),
            'cvr_std': float(cvr.std()), 'solver_calls': calls, 'adapt_s': float('nan')}
        out['budgets'] = sorted(set(out['budgets']) | {int(b)})
    out['rows'] = {n: {int(b): r for b, r in by_b.items()} for n, by_b in out['rows'].items()}
    if args.note:
        out['note'] = args.note
    pathlib.Path(args.out).write_text(json.dumps(out, indent=1) + '\n')
    print(report(out, args.ref))
    if args.plot:
        paper = json.loads(pathlib.Path(args.plot_paper).read_text()) if args.plot_paper else None
        plot(out, pathlib.Path(args.plot), paper)
    return 0


if __name__ == '__main__':
    sys.exit(main())
