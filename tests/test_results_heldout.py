"""docs/results.md §1–§9 (the held-out layouts) are the results files', number for number:
each table row and each figure the prose quotes is recomputed from the docs/results/*.json
file its section names (means, std, SPL, counts, constraint scores, paired differences with
95 % t-intervals over the 100 layouts). What no file holds is not checked."""

from __future__ import annotations

import re

import numpy as np
import pytest
import results_doc
from results_doc import load

from micrl_planner.evaluation.report import paired

COLS = ('micrl', 'icrl', 'icrl-pre', 'meta-irl', 'expert')   # the columns of §4, §6–§9
KEYS = ('sr', 'cvr', 'spl')


def section(n: int) -> str:
    """Section n of docs/results.md, '−' read as '-'."""
    return results_doc.section(n).replace('−', '-')


def rows(n: int, key: int = 1) -> dict[str, list[str]]:
    """{the first `key` cells joined: the others} of section n's table, bold marks dropped."""
    lines = [ln for ln in section(n).splitlines() if ln.startswith('|')][2:]
    cells = [[c.strip().replace('**', '') for c in ln.strip().strip('|').split('|')]
             for ln in lines]
    return {' '.join(r[:key]): r[key:] for r in cells}


def quoted(n: int, strings: list[str]) -> None:
    """Each string is in section n's prose (whitespace runs read as one space)."""
    missing = [q for q in strings if q not in ' '.join(section(n).split())]
    assert not missing, missing


def mean(v) -> float:
    return float(np.mean(np.asarray(v, dtype=float)))


def pm(v, n: int = 3, s: int = 2) -> str:
    """'mean ± std' over the layouts (population std, as evaluate's summary)."""
    return f'{np.mean(v):.{n}f} ± {np.std(v):.{s}f}'


def ci(a, b, n: int = 3) -> str:
    """a − b over paired layouts with its 95 % t-interval, as the document prints it."""
    d, lo, hi = paired(a, b)
    return f'{d:+.{n}f} [{lo:+.{n}f}, {hi:+.{n}f}]'


def count(v) -> int:
    """Flights of the 1000 (10 per layout, 100 layouts) from per-layout rates."""
    return round(1000 * mean(v))


def outcomes(r: dict) -> tuple[int, int, int]:
    """(goal, obstacle, neither) of the 1000 flights: the files do not split wall / timeout."""
    goal, obstacle = count(r['sr']), count(r['cvr'])
    return goal, obstacle, 1000 - goal - obstacle


def failures(run: dict, r: dict) -> dict[str, tuple[int, int]]:
    """{layout: (failed flights, obstacle contacts)} of the layouts where some flight failed."""
    return {t: (round(10 * (1 - s)), round(10 * c)) for t, s, c in
            zip(run['task_ids'], r['sr'], r['cvr'], strict=True) if s < 1}


def vs(g: dict, key: str, k: str) -> str:
    """M-ICRL − column k, paired over the layouts, of g's per-layout rates."""
    return ci(g['micrl'][key], g[k][key])


# §1: heldout-tree2-rollouts.json
S1 = {'M-ICRL': 'micrl', 'pooled+msgd (control)': 'pooled+msgd', 'ICRL': 'icrl',
      'ICRL(pre)': 'icrl-pre', 'Meta-IRL': 'meta-irl', 'Expert': 'expert'}


@pytest.mark.parametrize('label', list(S1))
def test_1_each_row_is_the_files(label):
    """Budget, SR, CVR, SPL, the paired Δ against M-ICRL and the constraint scores."""
    assert set(rows(1)) == set(S1)
    by = load('heldout-tree2-rollouts')['rows']
    r, ref, cells, s = by[S1[label]], by['micrl'], rows(1)[label], by[S1[label]]['summary']
    assert int(cells[0]) == r['budget'] == max(0, round(s['solver_calls']) - 1)
    assert cells[1:4] == [pm(r['sr']), pm(r['cvr']), f"{mean(r['spl']):.2f}"]
    delta = [ci(ref['sr'], r['sr']), ci(ref['cvr'], r['cvr'])]
    assert cells[4:6] == (['—', '—'] if S1[label] in ('micrl', 'expert') else delta)
    assert cells[6] == ('—' if not r['auc'] else
                        f"{mean(r['auc']):.3f} / {s['free_forbidden']:.3f}")


def test_1_the_prose_quotes_the_file():
    by = load('heldout-tree2-rollouts')['rows']
    m, ctl = by['micrl'], by['pooled+msgd']
    assert 1000 - count(m['sr']) == 1
    quoted(1, [f"{mean(m['sr']):.3f} / {mean(m['cvr']):.3f} (1 of 1000 rollouts failed",
               f"(ΔSR {ci(m['sr'], by['icrl']['sr'])})",
               f"ICRL(pre) with its 100 ({ci(m['sr'], by['icrl-pre']['sr'])})",
               f"above Meta-IRL ({ci(m['sr'], by['meta-irl']['sr'])})",
               f"flies {mean(ctl['sr']):.3f} / {mean(ctl['cvr']):.3f}, ΔSR "
               f"{ci(m['sr'], ctl['sr'])}",
               f"(AUC {mean(ctl['auc']):.2f}; M-ICRL {mean(m['auc']):.2f})",
               f"forbids {100 * ctl['summary']['free_forbidden']:.0f} % of the free",
               f"(M-ICRL {100 * m['summary']['free_forbidden']:.0f} %)"])


# §2: anytime.json
S2 = ('micrl', 'pooled+msgd', 'icrl-pre', 'icrl', 'meta-irl')
BUDGETS = ('1', '3', '10', '30', '100')


@pytest.mark.parametrize('budget', BUDGETS)
def test_2_each_budget_is_the_files(budget):
    """SR, CVR, solver calls, adaptation time and the Δ against M-ICRL at the same B; at or
    above a method's own budget, the flights of §1 (not a second sample)."""
    got = {k.split()[1]: v for k, v in rows(2, 2).items() if k.split()[0] == budget}
    assert list(got) == list(S2)
    at = {k: load('anytime')['rows'][k][budget] for k in S2}
    own = load('heldout-tree2-rollouts')['rows']        # §1's flights, at a method's own B
    for k, r in at.items():
        delta = (['—', '—'] if k == 'micrl' else
                 [ci(at['micrl']['sr'], r['sr']), ci(at['micrl']['cvr'], r['cvr'])])
        assert got[k] == [pm(r['sr'], 2), pm(r['cvr'], 2), f"{r['solver_calls']:.0f}",
                          f"{r['adapt_s']:.2f}", *delta], k
        if int(budget) >= own[k]['budget']:
            assert r['sr'] == own[k]['sr'] and r['cvr'] == own[k]['cvr'], k


def test_2_the_prose_quotes_the_file():
    """The figures quoted, and the orderings: above every baseline at every B ≥ 10, beyond the
    interval, and below each of them at B = 1 and 3."""
    a = load('anytime')['rows']

    def sr(k, b, n=2):
        return f"{a[k][b]['sr_mean']:.{n}f}"

    def d(k, b):
        return ci(a['micrl'][b]['sr'], a[k][b]['sr'])

    quoted(2, [f"{sr('micrl', '10', 3)} / {a['micrl']['10']['cvr_mean']:.3f} against ICRL's "
               f"{sr('icrl', '10')} at B = 10 (ΔSR {d('icrl', '10')}) and "
               f"{sr('icrl', '30')} at 30",
               f"ICRL(pre)'s {sr('icrl-pre', '10')} at 10 and {sr('icrl-pre', '30')} at 30 "
               f"({d('icrl-pre', '30')})",
               f"against ICRL's {sr('icrl', '100', 3)} ({d('icrl', '100')}) and ICRL(pre)'s "
               f"{sr('icrl-pre', '100', 3)} ({d('icrl-pre', '100')})",
               f"Meta-IRL's one call flies {sr('meta-irl', '1')}, ICRL's 10 and 30 calls "
               f"{sr('icrl', '10')} and {sr('icrl', '30')}",
               f"flies {sr('pooled+msgd', '10')} / {a['pooled+msgd']['10']['cvr_mean']:.2f} at "
               f"B ≥ 10 (ΔSR {d('pooled+msgd', '10')})",
               f"flies worse ({sr('micrl', '1')}, {sr('micrl', '3')}) than the pooled prior "
               f"barely adapted (ICRL(pre) {sr('icrl-pre', '1')}, {sr('icrl-pre', '3')}; the "
               f"control {sr('pooled+msgd', '1')}, {sr('pooled+msgd', '3')}), than Meta-IRL "
               f"({sr('meta-irl', '1')}), and than ICRL from scratch ({sr('icrl', '1')}, "
               f"{sr('icrl', '3')}; ΔSR {d('icrl', '1')} and {d('icrl', '3')})",
               f"({sr('icrl-pre', '10')} → {sr('icrl-pre', '30')}; "
               f"{sr('icrl-pre', '100', 3)} at 100)"])
    for b in BUDGETS:
        for k in S2[1:]:
            _, lo, hi = paired(a['micrl'][b]['sr'], a[k][b]['sr'])
            assert (lo > 0) if int(b) >= 10 else (hi < 0), (b, k)


def test_2_icrl_pre_gains_most_between_the_budgets_the_document_names():
    """Of the baselines, ICRL(pre) gains the most SR between the two budgets the text names."""
    a, text = load('anytime')['rows'], ' '.join(section(2).split())
    b0, b1 = re.search(r'gains most between (\d+) and (\d+) calls', text).groups()
    gain = {k: a[k][b1]['sr_mean'] - a[k][b0]['sr_mean'] for k in S2[1:]}
    assert max(gain, key=gain.get) == 'icrl-pre'


# §3: constraint.json
@pytest.mark.parametrize('label', list(rows(3)))
def test_3_each_row_is_the_files(label):
    """AUC ± std, free cells forbidden and ΔAUC = row − M-ICRL; 'icrl (100)' is 'icrl@100'."""
    by = load('constraint')['rows']
    assert {k.replace(' (', '@')[:-1] for k in rows(3)} == set(by)
    r, ref = by[label.replace(' (', '@')[:-1]], by['micrl@10']
    delta = '—' if label == 'micrl (10)' else ci(r['auc'], ref['auc'])
    assert rows(3)[label] == [pm(r['auc'], 3, 3), f"{mean(r['free_forbidden']):.3f}", delta]


def test_3_the_prose_and_the_held_out_runs_agree():
    by, own = load('constraint')['rows'], load('heldout-tree2-rollouts')['rows']
    for row, k in (('micrl@10', 'micrl'), ('icrl@100', 'icrl'), ('icrl-pre@100', 'icrl-pre')):
        assert by[row]['auc'] == own[k]['auc']
    assert set(by['meta-irl@10']['auc']) == {0.5}
    quoted(3, [f"({100 * mean(by['icrl@100']['free_forbidden']):.1f} % of free cells)",
               f"(AUC {mean(by['icrl@100']['auc']):.2f})",
               f"with AUC {mean(by['micrl@10']['auc']):.3f} (the aim was 0.9)"])


# §4, §6–§9: a column per method of COLS, each row's file, flights and form read off its label
SOURCES = {4: ('heldout-generalize', 'closed-loop'), 6: ('heldout-generalize-dynamic', 'rollout'),
           7: ('heldout-closed-loop-gusts', 'loop'), 8: ('heldout-paper-dynamic', 'loop'),
           9: ('heldout-wind-gusts', 'loop')}                # (file, flights a row names not)
LOOP8 = 'least clearance, closed loop, min / 5th pct / median (m)'


def spec(n: int, label: str) -> tuple[str, str, str] | None:
    """(file, flights, form) of a row; None for a clearance no file holds (greedy, §8's)."""
    name, kind = SOURCES[n]
    name = 'heldout-wind-only' if label.startswith('alone') else name
    kind = 'greedy' if 'greedy' in label else 'rollout' if 'rollouts' in label else kind
    if label.startswith('least clearance'):
        return None if kind == 'greedy' or n == 8 else (name, kind, 'clearance')
    form = ('outcomes' if 'goal' in label else 'rate+spl' if 'SR / CVR / SPL' in label else
            'rate' if 'SR / CVR' in label else 'spl' if 'SPL' in label else None)
    assert form, f'§{n}: no file for the row {label!r}'
    return name, kind, form


def flights(run: dict, k: str, kind: str) -> dict | None:
    """Column k's per-layout rates of a kind of flight ('loop': the closed loop, the expert's
    rollouts as it has no follower); its summary if the file has no per-layout rates."""
    by = run['per_layout'].get(k)
    if by is None:
        return {key: [run['methods'][k][f'{key}_mean']] for key in KEYS}
    return by.get({'loop': 'rollout' if k == 'expert' else 'closed-loop'}.get(kind, kind))


def check(doc: str, run: dict, k: str, kind: str, form: str) -> None:
    if form == 'clearance':     # the successful rollouts' least and median (no 5th percentile)
        s, (lo, _, med) = run['methods'][k], doc.split(' / ')
        digits = len(lo.split('.')[1])      # none where the file flew no rollouts (§7)
        assert s['clearance_min'] is None or [lo, med] == [
            f"{s['clearance_min']:.{digits}f}", f"{s['clearance_median']:.2f}"]
        return
    r = flights(run, k, kind)
    if r is None:
        assert doc == '—'
    elif form == 'outcomes':   # goal / obstacle / rest, goal / wall / obstacle / timeout, or
        c = [int(x) for x in doc.split(' / ')]       # goal / timeout
        c = [c[0], c[2], c[1] + c[3]] if len(c) == 4 else c if len(c) == 3 else [c[0], 0, c[1]]
        assert tuple(c) == outcomes(r)
    else:
        rate, spl = f"{mean(r['sr']):.3f} / {mean(r['cvr']):.3f}", f"{mean(r['spl']):.2f}"
        assert doc == {'rate': rate, 'rate+spl': f'{rate} / {spl}', 'spl': spl}[form]


CASES = [(n, label) for n in SOURCES for label in rows(n) if spec(n, label) is not None]


@pytest.mark.parametrize(('n', 'label'), CASES, ids=[f'{n}-{label}' for n, label in CASES])
def test_each_table_row_is_the_files(n, label):
    """Every method's cell of one row of §4, §6, §7, §8 or §9, recomputed from its file (the
    rows spec() gives no file, the greedy and §8's clearances, are not among them)."""
    name, kind, form = spec(n, label)
    cells, run = rows(n)[label], load(name)
    for k, doc in zip(COLS, cells, strict=True):           # strict: one cell per column
        check(doc, run, k, kind, form)


def test_8_the_experts_least_clearance_is_the_files():
    """The expert's flights are rollouts, whose clearance the file holds."""
    expert = load('heldout-paper-dynamic')['methods']['expert']
    assert rows(8)[LOOP8][4].split(' / ')[0] == f"{expert['clearance_min']:.2f}"


def test_4_the_paired_figures_and_the_greedy_failures_are_the_files():
    """The Δ against ICRL and ICRL(pre); the greedy plan's 6 failures, by layout."""
    run = load('heldout-generalize')
    g = {kind: {k: v[kind] for k, v in run['per_layout'].items() if kind in v}
         for kind in ('rollout', 'greedy', 'closed-loop')}

    def d(kind, key):
        return f"{vs(g[kind], key, 'icrl')} and {vs(g[kind], key, 'icrl-pre')}"

    assert d('closed-loop', 'sr') == d('greedy', 'sr')     # 'closed loop ΔSR the greedy ones'
    quoted(4, [f"rollouts ΔSPL {d('rollout', 'spl')}", f"greedy ΔSR {d('greedy', 'sr')}",
               f"ΔCVR {d('greedy', 'cvr')}", f"ΔSPL {d('greedy', 'spl')}; closed loop",
               f"ΔSPL {d('closed-loop', 'spl')}. With 10 solver calls",
               'its 6 failures are timeouts, 4 of 10 starts on test_070 and 2 on test_032',
               '(999 of 1000)'])
    beyond = [paired(g['greedy']['micrl'][key], g['greedy']['icrl'][key]) for key in KEYS]
    assert beyond[0][1] > 0 and beyond[1][2] < 0 and beyond[2][1] > 0   # SR, CVR, SPL
    assert failures(run, g['greedy']['micrl']) == {'test_070': (4, 0), 'test_032': (2, 0)}
    assert count(g['rollout']['micrl']['sr']) == 999


def test_5_the_table_and_the_prose_are_the_files():
    """heldout-demos.json's summaries and paired figures; its one-demonstration runs are §4's."""
    runs, got = load('heldout-demos')['runs'], rows(5)
    s = {k: v['summary'] for k, v in runs.items()}
    for name, label in (('micrl', 'M-ICRL'), ('icrl', 'ICRL')):
        for row, a, b in (('rollouts SR / CVR', 'sr_mean', 'cvr_mean'),
                          ('greedy SR / SPL', 'greedy_sr', 'greedy_spl'),
                          ('constraint AUC / free cells forbidden', 'constraint_auc',
                           'free_forbidden')):
            assert got[f'{label} {row}'] == [f"{s[f'{name}-{n}'][a]:.3f} / "
                                             f"{s[f'{name}-{n}'][b]:.3f}" for n in (1, 2, 5)]
    ro, gr, auc = ({k: v['sr_per_layout'][kind] if kind else v['constraint_auc_tasks']
                    for k, v in runs.items()} for kind in ('rollout', 'greedy', None))
    g = load('heldout-generalize')['per_layout']
    assert (ro['micrl-1'], gr['icrl-1']) == (g['micrl']['rollout']['sr'],
                                             g['icrl']['greedy']['sr'])
    assert all(s[f'micrl-{n}']['greedy_sr'] + s[f'micrl-{n}']['greedy_cvr'] == pytest.approx(1)
               for n in (2, 5))                # no two-state cycle left: no greedy timeout
    assert s['icrl-5']['sr_mean'] + s['icrl-5']['cvr_mean'] == pytest.approx(1)
    one, two, five = (1000 - count([s[f'micrl-{n}']['sr_mean']]) for n in (1, 2, 5))
    quoted(5, [f'({one}, {two} and {five} failures of 1000',
               f"by {s['icrl-1']['sr_mean'] - s['icrl-5']['sr_mean']:.3f} (paired: "
               f"{ci(ro['icrl-5'], ro['icrl-1'])}",
               f"(free cells forbidden {s['icrl-1']['free_forbidden']:.3f} → "
               f"{s['icrl-5']['free_forbidden']:.3f})",
               f"(AUC {s['icrl-1']['constraint_auc']:.3f} → {s['icrl-5']['constraint_auc']:.3f})",
               f"ΔSR {ci(ro['micrl-5'], ro['icrl-5'])} (rollouts), "
               f"{ci(gr['micrl-5'], gr['icrl-5'])} (greedy)",
               f"five against one {ci(ro['micrl-5'], ro['micrl-1'])}",
               f"({s['micrl-1']['greedy_sr']:.3f} → {s['micrl-5']['greedy_sr']:.3f}",
               f"{ci(gr['micrl-5'], gr['micrl-1'])}, within the interval",
               f"(SPL {s['micrl-1']['greedy_spl']:.3f} → {s['micrl-5']['greedy_spl']:.3f})",
               f"(AUC {s['micrl-1']['constraint_auc']:.3f} → {s['micrl-5']['constraint_auc']:.3f}"
               f", {ci(auc['micrl-5'], auc['micrl-1'])})",
               f"flies {s['icrl-2']['sr_mean']:.3f} / {s['icrl-2']['cvr_mean']:.3f}, below both"])


def test_5_the_kappa_1_figures_are_the_files():
    k1 = load('heldout-kappa1-demos')
    h, v = k1['heldout'], k1['validation']
    assert k1['task_ids'] == load('heldout-demos')['task_ids']
    assert all(mean(h[n]['sr']) + mean(h[n]['cvr']) == pytest.approx(1) for n in '125')

    def three(run, key, digits=3):
        return ' / '.join(f'{mean(run[n][key]):.{digits}f}' for n in '125')

    quoted(5, [f"fly {three(h, 'sr')} with 1 / 2 / 5 demonstrations (rollouts; CVR "
               f"{three(h, 'cvr')}; ΔSR at two against one {ci(h['2']['sr'], h['1']['sr'])}, "
               f"at five {ci(h['5']['sr'], h['1']['sr'])})",
               f"AUC {three(v, 'auc')} (five against one {ci(v['5']['auc'], v['1']['auc'])})",
               f"obstacle cells {three(v, 'obstacle_median', 2)} "
               f"({ci(v['5']['obstacle_median'], v['1']['obstacle_median'], 2)})",
               f"free cells {three(v, 'free_median', 2)} "
               f"({ci(v['5']['free_median'], v['1']['free_median'], 2)})"])


def test_6_the_paired_figures_are_the_files():
    run = load('heldout-generalize-dynamic')
    g = {k: v['rollout'] for k, v in run['per_layout'].items()}
    quoted(6, [f"ΔSR {vs(g, 'sr', 'icrl')} against ICRL, {vs(g, 'sr', 'icrl-pre')} against "
               f"ICRL(pre), {vs(g, 'sr', 'meta-irl')} against Meta-IRL; ΔCVR "
               f"{vs(g, 'cvr', 'icrl')}, {vs(g, 'cvr', 'icrl-pre')} and "
               f"{vs(g, 'cvr', 'meta-irl')}; ΔSPL {vs(g, 'spl', 'icrl')} and "
               f"{vs(g, 'spl', 'icrl-pre')}", f"expert's SR ({vs(g, 'sr', 'expert')})",
               f"within {100 * run['methods']['micrl']['clearance_min']:.1f} cm of the obstacle"])


def loop(name: str) -> dict:
    """{column: its closed-loop per-layout rates} of one file."""
    run = load(name)
    return {k: flights(run, k, 'loop') for k in run['per_layout']}


def loop_prose(n: int, name: str) -> None:
    """The closed loop's Δ; M-ICRL's floors (SR, CVR, SPL, within 0.010 of the expert)."""
    c = loop(name)
    assert vs(c, 'cvr', 'icrl') == vs(c, 'cvr', 'icrl-pre')
    quoted(n, [f"ΔSR {vs(c, 'sr', 'icrl')} against ICRL, {vs(c, 'sr', 'icrl-pre')} against "
               f"ICRL(pre), {vs(c, 'sr', 'meta-irl')} against Meta-IRL; ΔCVR "
               f"{vs(c, 'cvr', 'icrl')} against ICRL and ICRL(pre) (level), "
               f"{vs(c, 'cvr', 'meta-irl')} against Meta-IRL; ΔSPL {vs(c, 'spl', 'icrl')} "
               f"against ICRL and {vs(c, 'spl', 'icrl-pre')} against ICRL(pre)"])
    m = c['micrl']
    assert mean(m['sr']) >= 0.97 and mean(m['cvr']) <= 0.01 and mean(m['spl']) >= 0.9
    assert mean(c['expert']['sr']) - mean(m['sr']) <= 0.010 + 1e-12


def test_7_the_prose_is_the_files():
    """The paired figures, the floors, the failures by layout and the 5 contacts on 3."""
    loop_prose(7, 'heldout-closed-loop-gusts')
    run = load('heldout-closed-loop-gusts')
    fails = failures(run, run['per_layout']['micrl']['closed-loop'])
    assert fails['test_070'] == (7, 3) and fails['test_032'] == (1, 0)
    assert sum(f for f, _ in fails.values()) == 10 and sum(c for _, c in fails.values()) == 5
    assert {t for t, (_, c) in fails.items() if c} == {'test_070', 'test_013', 'test_071'}
    quoted(7, ["7 of M-ICRL's 10 failures are on one layout, test_070 (4 timeouts, 3 obstacle",
               'Its 5 contacts (on 3 layouts', 'on test_070', 'on test_013', 'on test_071',
               'within 0.010 of the expert'])


def test_8_the_prose_is_the_files():
    """The paired figures, the floors, test_070's contacts and AUC, the expert's median."""
    run = load('heldout-paper-dynamic')
    c, r = loop('heldout-paper-dynamic'), {k: v['rollout'] for k, v in run['per_layout'].items()}
    assert vs(c, 'sr', 'icrl-pre') == '+0.000 [+0.000, +0.000]'
    assert vs(r, 'sr', 'icrl') == vs(r, 'sr', 'icrl-pre')
    quoted(8, [f"ΔSR {vs(c, 'sr', 'icrl')} against ICRL, 0.000 against ICRL(pre), "
               f"{vs(c, 'sr', 'meta-irl')} against Meta-IRL; ΔSPL {vs(c, 'spl', 'icrl')} "
               f"against ICRL", f"The rollouts: ΔSR {vs(r, 'sr', 'icrl')} against ICRL and "
               "ICRL(pre)", "2 of that layout's ten rollouts touched",
               'its closed-loop failures are 208 timeouts and one wall'])
    assert outcomes(c['meta-irl'])[1:] == (0, 208 + 1)
    for k in COLS[:3]:                                   # the floor, all three cost learners
        assert mean(c[k]['sr']) >= 0.97 and mean(c[k]['cvr']) <= 0.01
    assert count(c['micrl']['sr']) == 1000
    assert {t: n for t, (_, n) in failures(run, r['micrl']).items()} == {'test_070': 2}
    auc = np.asarray(load('constraint')['rows']['micrl@10']['auc'])
    mine = auc[run['task_ids'].index('test_070')]
    assert int((auc < mine).sum()) + 1 == 10
    quoted(8, [f'AUC {mine:.3f}, the 10th lowest of 100, mean {auc.mean():.3f}'])
    median = rows(8)[LOOP8][4].split(' / ')[2]
    assert median == f"{run['methods']['expert']['clearance_median']:.2f}"


def test_9_the_prose_is_the_files():
    """The paired figures; every closed-loop flight as under the gusts alone (§7); the wind
    alone as the kinematic closed loop (§4), SPL a little lower, within 0.01."""
    loop_prose(9, 'heldout-wind-gusts')
    r = {k: v['rollout'] for k, v in load('heldout-wind-gusts')['per_layout'].items()}
    quoted(9, [f"ΔSR {vs(r, 'sr', 'icrl')} and ΔCVR {vs(r, 'cvr', 'icrl')} against ICRL, ΔSR "
               f"{vs(r, 'sr', 'icrl-pre')} and ΔCVR {vs(r, 'cvr', 'icrl-pre')} against "
               f"ICRL(pre); against the expert {vs(r, 'sr', 'expert')} (level)"])
    gusts, dyn = loop('heldout-closed-loop-gusts'), load('heldout-generalize-dynamic')
    changed = 0
    for k, c in loop('heldout-wind-gusts').items():
        assert c['sr'] == gusts[k]['sr'] and c['cvr'] == gusts[k]['cvr'], k
        a, b = r[k], dyn['per_layout'][k]['rollout']
        dsr, dcvr = np.subtract(a['sr'], b['sr']), np.subtract(a['cvr'], b['cvr'])
        changed += round(10 * np.maximum(abs(dsr), abs(dcvr)).sum())
        if k == 'micrl':                         # one goal that became an obstacle contact
            assert list(np.round(dsr[dsr != 0], 6)) == [-0.1]
            assert list(np.round(dcvr[dcvr != 0], 6)) == [0.1]
    quoted(9, ['every one of the 5000 closed-loop flights ends as it did there',
               f'and {5000 - changed} of the 5000 rollouts do'])  # the fewest changes possible
    kin, o = load('heldout-generalize')['per_layout'], loop('heldout-wind-only')
    for k in COLS[:4]:
        assert o[k]['sr'] == kin[k]['closed-loop']['sr'], k
        assert o[k]['cvr'] == kin[k]['closed-loop']['cvr'], k
        assert 0 < mean(kin[k]['closed-loop']['spl']) - mean(o[k]['spl']) < 0.01, k
    quoted(9, [f"SPL {mean(o['micrl']['spl']):.2f}; ΔSR {vs(o, 'sr', 'icrl')} and ΔSPL "
               f"{vs(o, 'spl', 'icrl')} against ICRL, {vs(o, 'sr', 'icrl-pre')} and "
               f"{vs(o, 'spl', 'icrl-pre')} against ICRL(pre)",
               "M-ICRL's 6 are the greedy cycles of test_070 (4) and test_032 (2)"])
    assert failures(load('heldout-wind-only'), o['micrl']) == {
        'test_070': (4, 0), 'test_032': (2, 0)}
