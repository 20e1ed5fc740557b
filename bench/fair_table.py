"""The held-out table in both policy columns: per-layout rates of every row, paired with one.

    python bench/fair_table.py --ref micrl --row NAME:POLICY=FILE[#METHOD] ... \
        [--out docs/results/heldout-fair.json]

POLICY is ``paper`` (the paper's policy: κ = 1, margin 0) or ``rules`` (the method's planning
rules, κ and margin chosen on validation). FILE is an ``evaluate`` results file (its episodes),
or a results file of ``docs/results/`` that keeps per-layout rates (``per_layout``, ``rows`` or
``heldout``); METHOD names the method inside it (default NAME), and in a file this script
wrote, ``METHOD/POLICY`` one of its columns. Every row must cover the same
layouts (checked by their ids where the file has them, by their count otherwise). Prints, per
column, SR / CVR (mean ± std over layouts), SPL where known, the solver calls, and the
reference row minus each other row: the paired mean difference of the per-layout SR with its
95 % t-interval ("the reference beats X" when the whole interval lies above 0).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

from micrl_planner.evaluation.protocol import rates
from micrl_planner.evaluation.report import paired

POLICIES = ('paper', 'rules')


def read_row(path: pathlib.Path, method: str) -> dict:
    """{'sr', 'cvr' (per layout), 'spl' (mean or None), 'solver_calls', 'task_ids'} of
    ``method`` in the results file ``path``."""
    data = json.loads(path.read_text())
    ids = data.get('task_ids')
    if 'episodes' in data:                                  # evaluate's own results file
        ids = sorted({e['task'] for e in data['episodes'] if e['method'] == method})
        sr, cvr = rates(data['episodes'], method, ids)
        s = data['methods'][method]
        return {'sr': sr.tolist(), 'cvr': cvr.tolist(), 'spl': s.get('spl_mean'),
                'solver_calls': s.get('solver_calls'), 'task_ids': ids}
    if 'per_layout' in data:
        r, s = data['per_layout'][method]['rollout'], data['methods'][method]
        return {'sr': r['sr'], 'cvr': r['cvr'], 'spl': s.get('spl_mean'),
                'solver_calls': s.get('solver_calls'), 'task_ids': ids}
    if 'rows' in data:
        name, _, policy = method.partition('/')             # this script's own files
        r = data['rows'][name][policy] if policy else data['rows'][method]
        s = r.get('summary', {})
        return {'sr': r['sr'], 'cvr': r['cvr'], 'spl': s.get('spl_mean', r.get('spl')),
                'solver_calls': s.get('solver_calls', r.get('solver_calls')), 'task_ids': ids}
    if 'heldout' in data:                                   # heldout-kappa1-demos.json
        r = data['heldout'][method]
        return {'sr': r['sr'], 'cvr': r['cvr'], 'spl': None, 'solver_calls': None,
                'task_ids': ids}
    raise ValueError(f'{path}: no per-layout rates of {method!r}')


def build(specs: list[str], ref: str) -> dict:
    rows: dict = {}
    for spec in specs:
        head, _, target = spec.partition('=')
        name, _, policy = head.partition(':')
        if policy not in POLICIES or not target:
            raise ValueError(f'--row {spec!r}: need NAME:{"|".join(POLICIES)}=FILE[#METHOD]')
        file, _, method = target.partition('#')
        row = read_row(pathlib.Path(file), method or name)
        row['source'] = f'{pathlib.Path(file).name}#{method or name}'
        rows.setdefault(name, {})[policy] = row
    counts = {len(r['sr']) for by in rows.values() for r in by.values()}
    idsets = {tuple(r['task_ids']) for by in rows.values() for r in by.values() if r['task_ids']}
    if len(counts) != 1 or len(idsets) > 1:
        raise ValueError('the rows do not cover the same layouts')
    if ref not in rows:
        raise ValueError(f'--ref {ref!r} is not a row')
    for by in rows.values():
        for policy, r in by.items():
            sr, cvr = np.asarray(r['sr']), np.asarray(r['cvr'])
            r.update(sr_mean=float(sr.mean()), sr_std=float(sr.std()),
                     cvr_mean=float(cvr.mean()), cvr_std=float(cvr.std()))
            theirs = rows[ref].get(policy)
            r['d_sr'] = (None if theirs is None or by is rows[ref]
                         else list(paired(theirs['sr'], r['sr'])))
            r.pop('task_ids')
    return {'ref': ref, 'tasks': counts.pop(), 'rows': rows}


def report(out: dict) -> str:
    head = '| row | policy | solver calls | SR | CVR | SPL | ΔSR = ref − row [95 % CI] |'
    lines = [head, '| --- | --- | --- | --- | --- | --- | --- |']
    for name, by in out['rows'].items():
        for policy in POLICIES:
            r = by.get(policy)
            if r is None:
                continue
            spl = '—' if r['spl'] is None else f"{r['spl']:.2f}"
            calls = '—' if r['solver_calls'] is None else f"{max(0, r['solver_calls'] - 1):.0f}"
            d = '—' if r['d_sr'] is None else '{:+.3f} [{:+.3f}, {:+.3f}]'.format(*r['d_sr'])
            lines.append(f"| {name} | {policy} | {calls} | {r['sr_mean']:.3f} ± "
                         f"{r['sr_std']:.2f} | {r['cvr_mean']:.3f} ± {r['cvr_std']:.2f} | "
                         f'{spl} | {d} |')
    return '\n'.join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--ref', required=True, help='the row every other is paired with')
    p.add_argument('--row', action='append', default=[], metavar='NAME:POLICY=FILE[#METHOD]')
    p.add_argument('--note', default='', help='what the rows are, stored in --out')
    p.add_argument('--out', help='JSON of the rows and their intervals')
    args = p.parse_args(argv)
    try:
        out = build(args.row, args.ref)
    except (OSError, ValueError, KeyError) as exc:
        print(f'fair_table: {exc}', file=sys.stderr)
        return 2
    out['note'] = args.note
    print(f"{out['tasks']} layouts; reference {out['ref']}")
    print(report(out))
    if args.out:
        pathlib.Path(args.out).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
