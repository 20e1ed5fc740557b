"""The README's result table is the results files', number for number: each cell is recomputed
from docs/results/*.json (means, spreads, SPL, the paired differences and their intervals, the
closed loop), and the paper's column from the registry's published row."""

from __future__ import annotations

import re

import numpy as np
import pytest
from results_doc import ROOT, load

from micrl_planner.evaluation.report import paired
from micrl_planner.learning.methods import get

ROWS = {'M-ICRL (Meta-SGD)': 'micrl', 'M-ICRL (paper)': 'micrl-paper',
        'control: pooled prior, its own steps and κ': 'pooled-tuned', 'ICRL': 'icrl',
        'ICRL(pre)': 'icrl-pre', 'Meta-IRL (no cost)': 'meta-irl', 'Expert': 'expert'}


def table() -> dict[str, list[str]]:
    """{row key: its cells} of the README's first table, bold marks dropped."""
    text = (ROOT / 'README.md').read_text()
    block = text[text.index('## Results at a glance'):]
    out = {}
    for line in block.splitlines():
        cells = [c.strip().strip('*') for c in line.strip().strip('|').split('|')]
        if cells and cells[0] in ROWS:
            out[ROWS[cells[0]]] = cells[1:]
        if out and not line.startswith('|'):
            break
    return out


def numbers(cell: str) -> list[float]:
    return [float(v.replace('−', '-')) for v in re.findall(r'[−+-]?\d+\.\d+|\b\d+\b', cell)]


def test_the_table_has_every_row():
    assert set(table()) == set(ROWS.values())


@pytest.mark.parametrize('row', sorted(set(ROWS.values())))
def test_each_cell_is_the_results_files(row):
    """Both policy columns from docs/results/heldout-fair.json (bench/fair_table.py), the closed
    loop from heldout-closed-loop-gusts.json, the paper's column from the registry."""
    cells = table()[row]
    fair = load('heldout-fair')['rows'][row]
    paper, rules = fair['paper'], fair['rules']
    # the budget column counts adaptation solves; the files, the final 0.1 m solve too
    assert numbers(cells[0]) == [max(0, round(rules['solver_calls']) - 1)]
    assert numbers(cells[1]) == [round(paper['sr_mean'], 3), round(paper['cvr_mean'], 3)]
    assert numbers(cells[3]) == [round(rules['sr_mean'], 3), round(rules['cvr_mean'], 3),
                                 round(rules['spl'], 2)]
    for cell, col in ((cells[2], paper), (cells[4], rules)):
        assert numbers(cell) == ([] if col['d_sr'] is None or row == 'expert'
                                 else [round(v, 3) for v in col['d_sr']])
    loop = load('heldout-closed-loop-gusts')['methods'].get(row)
    if loop is not None and loop['closed_sr'] is not None:
        assert numbers(cells[5]) == [round(loop['closed_sr'], 3), round(loop['closed_cvr'], 3),
                                     round(loop['closed_spl'], 2)]
    elif loop is None:
        assert cells[5] == '—'
    pub = get(row).published if row not in ('pooled-tuned', 'expert') else None
    if pub:
        assert numbers(cells[6]) == [*pub['sr'], *pub['cvr']]
    elif row != 'expert':
        assert cells[6] == '—'


def test_the_fair_rows_pair_the_same_layouts():
    """Every row of heldout-fair.json holds the 100 held-out layouts in both columns, and the
    reference's own rows are those of the files it quotes."""
    fair = load('heldout-fair')
    assert fair['ref'] == 'micrl' and fair['tasks'] == 100
    for by in fair['rows'].values():
        assert set(by) == {'paper', 'rules'}
        assert all(len(r['sr']) == len(r['cvr']) == 100 for r in by.values())
    heldout = load('heldout-generalize')
    kappa1 = load('heldout-kappa1-demos')['heldout']['1']
    assert fair['rows']['micrl']['rules']['sr'] == heldout['per_layout']['micrl']['rollout']['sr']
    assert fair['rows']['micrl']['paper']['sr'] == kappa1['sr']


def test_the_caveats_are_the_results_files():
    """The figures the README's caveats quote, each from its file."""
    text = ' '.join((ROOT / 'README.md').read_text().split())
    anytime = load('anytime')['rows']
    heldout = {n: r['rules'] for n, r in load('heldout-fair')['rows'].items()}
    loop = load('heldout-closed-loop-gusts')['per_layout']
    quoted = [f"control flies {anytime['pooled-tuned']['3']['sr_mean']:.3f} at B = 3",
              f"the variant only {anytime['micrl']['1']['sr_mean']:.2f} and "
              f"{anytime['micrl']['3']['sr_mean']:.2f} at 1 and 3 solver calls",
              f"0.999 against {heldout['micrl-paper']['sr_mean']:.3f}",
              f"flies {anytime['micrl-anytime']['1']['sr_mean']:.3f} at 1 call, "
              f"{anytime['micrl-anytime']['3']['sr_mean']:.3f} at 3 and "
              f"{anytime['micrl-anytime']['10']['sr_mean']:.3f} at 10"]
    step = load('heldout-icrl-pre-step')['rows']
    quoted.append(f"ICRL(pre) at 5·10⁻³ {step['icrl-pre@5e-3']['rules']['sr_mean']:.3f} against "
                  f"{heldout['icrl-pre']['sr_mean']:.3f}")
    fourier = load('heldout-meta-irl-fourier')['rows']['meta-irl-fourier']['rules']
    quoted.append(f"Meta-IRL on Fourier networks {fourier['sr_mean']:.3f} against "
                  f"{heldout['meta-irl']['sr_mean']:.3f}")
    check = {k: v['tasks'] for k, v in load('hypergrad-check').items()}
    fails = {k: sum(not all(s > 0 for s in r['measured']) for r in t) for k, t in check.items()}
    assert fails['K=51,lam=100'] == 0
    quoted.append(f"fails to descend it on {fails['shipped']} of {len(check['shipped'])} tasks; "
                  'with (3) solved (51 calls) it falls, but flies worse')
    k51 = load('micrl-paper-k51')
    mean_f = {k: [np.mean([r['F'] for r in o[w]]) for w in ('init', 'trained')]
              for k, o in k51['objective'].items()}
    assert mean_f['K=11,lam=1'][1] > mean_f['K=11,lam=1'][0]            # "rises"
    assert mean_f['K=51,lam=100'][1] < mean_f['K=51,lam=100'][0]        # "it falls"
    assert k51['validation']['k51']['sr_mean'] < 0.67                     # "flies worse"
    best = max(anytime['pooled-tuned'], key=lambda b: anytime['pooled-tuned'][b]['sr_mean'])
    assert best == '3'
    d, lo, hi = paired(loop['micrl']['closed-loop']['sr'], loop['icrl']['closed-loop']['sr'])
    quoted.append(f'({d:+.3f} [{lo:+.3f}, {hi:+.3f}])'.replace('-', '−'))
    for q in quoted:
        assert q in text, q
