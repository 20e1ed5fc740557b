"""A margin sweep's closed-loop flights, one results file per row, into one file.

    python bench/margin_table.py --row NAME@MARGIN=RESULTS.json[#METHOD] ... --out OUT.json

Each ``--row`` is an `evaluate --kinds closed-loop` results file (one margin, ``--margin``);
the output holds, per NAME and margin, the per-layout closed-loop SR and CVR (the share of a
layout's flights that reached the goal / touched the obstacle), their means, the closed-loop
SPL and the margin the file was flown at, and prints SR / CVR per row and margin.
"""

from __future__ import annotations

import argparse
import json
import pathlib

from micrl_planner.evaluation.protocol import rates


def read(path: pathlib.Path, method: str) -> dict:
    data = json.loads(path.read_text())
    ids = sorted({e['task'] for e in data['episodes'] if e['method'] == method})
    sr, cvr = rates(data['episodes'], method, ids, kind='closed-loop')
    return {'sr': sr.tolist(), 'cvr': cvr.tolist(), 'sr_mean': float(sr.mean()),
            'cvr_mean': float(cvr.mean()), 'spl': data['methods'][method]['closed_spl'],
            'margin': data['margin'], 'mode': data['mode'], 'seed': data['seed'],
            'tasks': ids}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--row', action='append', required=True,
                    metavar='NAME@MARGIN=RESULTS.json[#METHOD]')
    ap.add_argument('--out', required=True)
    args = ap.parse_args(argv)
    rows: dict = {}
    for spec in args.row:
        where, _, path = spec.partition('=')
        name, _, margin = where.partition('@')
        path, _, method = path.partition('#')
        r = read(pathlib.Path(path), method or name)
        if r['margin'] is None or abs(r['margin'] - float(margin)) > 1e-9:
            ap.error(f'{path}: flown at margin {r["margin"]}, not {margin}')
        rows.setdefault(name, {})[margin] = r
        print(f"{name:<14} margin {margin:>4} m  closed-loop SR {r['sr_mean']:.3f}  "
              f"CVR {r['cvr_mean']:.3f}  ({len(r['tasks'])} layouts)")
    pathlib.Path(args.out).write_text(json.dumps({'rows': rows}, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
