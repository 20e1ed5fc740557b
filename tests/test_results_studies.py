"""docs/results.md §10–§19 are the results files', number for number: every table of the paper
split (§11), beyond the paper (§12), the paper's M-ICRL (§18) and the anytime prior (§19), and
each figure their prose quotes, is recomputed from docs/results/*.json (means and spreads over
layouts, SPL, counts, Spearman's ρ, the paired differences and their 95 % t-intervals) and
compared with the text at the decimals it shows. §10 and §13–§17 quote bench scripts' printouts
and seed tree 1, which no results file holds; they are not checked here."""

from __future__ import annotations

import itertools
import math
import re

import numpy as np
import pytest
from results_doc import load, section

from micrl_planner.evaluation.config import published
from micrl_planner.evaluation.report import paired

TOKEN = re.compile(r'[−+-]?\d+(?:\.\d+)?')
BUDGETS = ('1', '3', '10')


def table(n: int, head: str) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the Markdown table of section n whose first header cell is ``head``:
    each row its cells, the rule dropped, bold marks dropped."""
    runs = itertools.groupby(section(n).splitlines(), key=lambda line: line.startswith('|'))
    tables = [[[c.strip().replace('**', '') for c in line.strip().strip('|').split('|')]
               for line in lines if not set(line) <= set('|- ')] for row, lines in runs if row]
    found = [t for t in tables if t[0][0] == head]
    assert len(found) == 1, head
    return found[0][0], found[0][1:]


def prose(n: int) -> str:
    """Section n on one line: whitespace collapsed, bold marks dropped."""
    return ' '.join(section(n).replace('**', '').split())


def agree(cell: str, values) -> None:
    """Every number of ``cell``, in order, is its value rounded to the decimals it shows."""
    toks = TOKEN.findall(cell)
    assert len(toks) == len(values), (cell, list(values))
    for tok, v in zip(toks, values, strict=True):
        assert float(tok.replace('−', '-')) == round(float(v), len(tok.partition('.')[2])), \
            (cell, tok, float(v))


def num(v: float, nd: int = 3, sign: bool = False) -> str:
    """A figure as the document writes it: the Unicode minus, '+' on differences."""
    return (f'{v:+.{nd}f}' if sign else f'{v:.{nd}f}').replace('-', '−')


def ci(d, nd: int = 3) -> str:
    """A paired difference and its interval, '+0.020 [−0.010, +0.050]'."""
    return f'{num(d[0], nd, True)} [{num(d[1], nd, True)}, {num(d[2], nd, True)}]'


def delta(x: dict, y: dict, key: str = 'sr') -> tuple[float, float, float]:
    """``paired`` of two rows of a results file on their per-layout ``key``."""
    return paired(x[key], y[key])


def quoted(n: int, figures: list[str]) -> None:
    """Each figure, as written, is in section n's prose."""
    missing = [f for f in figures if f not in prose(n)]
    assert not missing, missing


# §11 -------------------------------------------------------------------------------------------
SPLIT = {'`paper`': 'paper, kinematic', '`generalize`': 'generalize, kinematic',
         '`paper`, dynamic': 'paper, dynamic',
         '`generalize`, dynamic + gusts': 'generalize, dynamic + gusts 0.15'}
SPLIT_COLS = {'M-ICRL': 'micrl', 'ICRL': 'icrl', 'ICRL(pre)': 'icrl-pre', 'Meta-IRL': 'meta-irl',
              'Expert': 'expert'}
SPLIT_ROWS = [(p, k) for p in ('paper (Table 1)', *SPLIT) for k in ('SR', 'CVR')]


def split(run: str, m: str, key: str = 'sr') -> np.ndarray:
    """Per-layout ``key`` of row m in paper-split.json's run (by its table label or name)."""
    return np.asarray(load('paper-split')['runs'][SPLIT.get(run, run)]['per_layout'][m]
                      ['rollout'][key])


@pytest.mark.parametrize(('protocol', 'metric'), SPLIT_ROWS)
def test_the_paper_split_table(protocol, metric):
    """§11's table: mean ± std (population) over the 10 layouts of paper-split.json's per-layout
    rates; the paper's row from the registry (its M-ICRL is micrl-paper's)."""
    head, rows = table(11, 'protocol')
    assert head[2:] == list(SPLIT_COLS) and [tuple(r[:2]) for r in rows] == SPLIT_ROWS
    cells = next(r[2:] for r in rows if (r[0], r[1]) == (protocol, metric))
    key = metric.lower()
    for col, cell in zip(head[2:], cells, strict=True):
        m = SPLIT_COLS[col]
        if protocol == 'paper (Table 1)':
            agree(cell, published()['micrl-paper' if m == 'micrl' else m][key])
            continue
        v = split(protocol, m, key)
        summary = load('paper-split')['runs'][SPLIT[protocol]]['methods'][m]
        assert (summary[f'{key}_mean'], summary[f'{key}_std']) == pytest.approx(
            (v.mean(), v.std()), abs=1e-4)
        agree(cell, [v.mean(), v.std()])


def test_the_paper_split_runs_are_the_ones_described():
    """10 layouts × 10 rollouts, seed 0, each run's protocol, mode and gusts; the calls."""
    runs = load('paper-split')['runs']
    for name, run in runs.items():
        assert (run['tasks'], run['rollouts'], run['seed']) == (10, 10, 0)
        assert f"{run['protocol']}, {run['mode']}" in name
        assert run['gust_prob'] == (0.15 if 'gusts' in name else 0.0)
        calls = {m: round(r['solver_calls']) - 1 for m, r in run['methods'].items()}
        assert calls == {'micrl': 10, 'icrl': 100, 'icrl-pre': 100, 'meta-irl': 1, 'expert': -1}
    assert {run['demos'] for run in runs.values()} == {1}
    quoted(11, ['The 10 paper test layouts of `micrl generate --seed 0`, one demonstration each',
                '(M-ICRL 10 calls, κ = 3, 0.3 m; ICRL and ICRL(pre) 100 calls, 0.1 m; '
                'Meta-IRL 1 call), 10 rollouts per layout, seed 0',
                'Mean ± std over the 10 layouts'])


def test_the_paper_split_footnote():
    """The ICRL re-run (paper-split-icrl-rerun.json): its mean ± std, and the layouts on which it
    flies one rollout lower than paper-split.json."""
    rerun, ids = load('paper-split-icrl-rerun'), load('paper-split-icrl-rerun')['task_ids']
    assert ids == load('paper-split')['runs']['generalize, kinematic']['task_ids']
    sr, cvr = (np.asarray(rerun['per_layout']['icrl']['rollout'][k]) for k in ('sr', 'cvr'))
    lower = {ids[i]: d for i, d in enumerate(split('`generalize`', 'icrl') - sr) if d}
    assert lower == pytest.approx({t: 0.1 for t in lower})
    tasks = ' and on '.join(sorted(lower))
    quoted(11, [f'ICRL flies {sr.mean():.2f} ± {sr.std():.2f} / {cvr.mean():.2f} ± '
                f'{cvr.std():.2f} there, one rollout lower on {tasks};'])


def test_the_paper_split_bullets():
    """§11's bullets: SPL and its paired difference, least clearance, counts of failed
    rollouts, ΔSR with their intervals, ICRL against the paper's."""
    runs = load('paper-split')['runs']
    kin, dyn = runs['paper, kinematic']['methods'], runs['paper, dynamic']['methods']
    for run in ('`paper`', '`paper`, dynamic'):
        assert all(split(run, m).min() == 1.0 for m in ('micrl', 'icrl', 'icrl-pre'))
    rollouts = runs['generalize, kinematic']['rollouts']

    def count(run, m, key):
        v = split(run, m, key)
        return round(float((v if key == 'cvr' else 1 - v).sum()) * rollouts)

    gen = ('`generalize`', '`generalize`, dynamic + gusts')
    assert {(count(r, 'micrl', 'sr'), count(r, 'icrl', 'sr'), count(r, 'icrl', 'cvr'))
            for r in gen} == {(0, 2, 2)}
    assert (count(gen[0], 'icrl-pre', 'sr'), count(gen[1], 'icrl-pre', 'sr'),
            count(gen[1], 'icrl-pre', 'cvr')) == (0, 2, 0)
    for run in gen:     # no difference among the three cost learners beyond its interval
        for a, b in (('micrl', 'icrl'), ('micrl', 'icrl-pre'), ('icrl', 'icrl-pre')):
            d = paired(split(run, a), split(run, b))
            assert d[1] <= 0 <= d[2]
    d_spl = paired(split('`paper`', 'micrl', 'spl'), split('`paper`', 'icrl', 'spl'))
    quoted(11, [
        f"SPL {kin['micrl']['spl_mean']:.2f} against {kin['icrl']['spl_mean']:.2f} kinematic, "
        f"ΔSPL {ci(d_spl)}; dynamic {dyn['micrl']['spl_mean']:.2f} against "
        f"{dyn['icrl']['spl_mean']:.2f})",
        f"(least clearance {kin['micrl']['clearance_min']:.2f} m against "
        f"{kin['icrl']['clearance_min']:.2f} m)",
        f'every cost learner flies all {10 * rollouts} rollouts of each mode to the goal',
        'ICRL misses 2 of 100 in each (obstacle contacts), ICRL(pre) 2 under gusts (walls)',
        f"(ΔSR {ci(paired(split(gen[0], 'micrl'), split(gen[0], 'icrl')))})",
        f"(ΔSR {ci(paired(split(gen[0], 'micrl'), split(gen[0], 'meta-irl')), 2)} against "
        'M-ICRL under `generalize`)',
        f"({split('`paper`', 'icrl').mean():.2f} / "
        f"{split(gen[0], 'icrl').mean():.2f} against {published()['icrl']['sr'][0]:.2f})"])


# §12 -------------------------------------------------------------------------------------------
DEMO_ROWS = {'M-ICRL': 'micrl', 'ICRL': 'icrl', 'Meta-IRL': 'meta-irl'}


def paired_against_ones(mean: float, std: float, n: int) -> tuple[float, float, float]:
    """``paired(ones, x)`` from x's mean and population std alone (sr-vs-data.json keeps no
    per-layout rates): the differences 1 − x have that mean and spread, all the interval
    needs; rebuilt as mean ± std alternately (n even)."""
    assert n % 2 == 0
    return paired((1 - mean) + std * np.resize([1.0, -1.0], n), np.zeros(n))


def test_sr_against_training_tasks_and_demonstrations():
    """§12's two tables: sr-vs-data.json's mean ± std per prior, mean SR / CVR per count."""
    data = load('sr-vs-data')
    head, rows = table(12, 'training tasks')
    assert [r[0] for r in rows] == ['M-ICRL SR', 'M-ICRL CVR']
    for label, *cells in rows:
        key = label.split()[-1].lower()
        for n, cell in zip(head[1:], cells, strict=True):
            agree(cell, [data['train_tasks'][n][f'{key}_{s}'] for s in ('mean', 'std')])
    head, rows = table(12, 'demonstrations of the test task')
    assert [r[0] for r in rows] == [f'{m} SR / CVR' for m in DEMO_ROWS]
    for label, *cells in rows:
        m = DEMO_ROWS[label.removesuffix(' SR / CVR')]
        for n, cell in zip(head[1:], cells, strict=True):
            agree(cell, [data['demos'][n][m]['sr_mean'], data['demos'][n][m]['cvr_mean']])


def test_sr_against_data_prose():
    """§12's figures: rollouts ahead of ICRL, ΔSR and its interval at 2, 5 demonstrations, the
    re-made ICRL row against the recorded one (paper-split.json)."""
    demos, n = load('sr-vs-data')['demos'], load('sr-vs-data')['tasks']
    assert load('sr-vs-data')['rollouts'] == 10
    assert all(demos[k]['micrl']['sr_mean'] == 1 and demos[k]['micrl']['sr_std'] == 0
               for k in demos)
    rerun = load('paper-split-icrl-rerun')
    one = paired(np.ones(n), rerun['per_layout']['icrl']['rollout']['sr'])
    assert paired_against_ones(demos['1']['icrl']['sr_mean'], demos['1']['icrl']['sr_std'],
                               n) == pytest.approx(one)
    for key in ('sr_mean', 'sr_std', 'cvr_mean', 'cvr_std'):
        assert demos['1']['icrl'][key] == pytest.approx(rerun['methods']['icrl'][key])
    assert all(demos[k]['meta-irl']['sr_mean'] < demos[k]['icrl']['sr_mean'] for k in demos)
    assert [round((1 - demos[k]['icrl']['sr_mean']) * n * 10) for k in demos] == [4, 1, 1]
    d = {k: {m: paired_against_ones(demos[k][m]['sr_mean'], demos[k][m]['sr_std'], n)
             for m in ('icrl', 'meta-irl')} for k in demos}
    assert ci(d['2']['icrl']) == ci(d['5']['icrl'])
    old = load('paper-split')['runs']['generalize, kinematic']['methods']['icrl']
    quoted(12, [
        f'kinematic, the {n} paper test layouts × 10 rollouts)',
        'four rollouts of 100 with one demonstration and one with two or five',
        f"(ΔSR {ci(d['2']['icrl'])} at 2 and at 5)",
        f"(ΔSR {ci(d['5']['meta-irl'], 2)} against M-ICRL at 5)",
        f"{demos['1']['icrl']['sr_mean']:.2f} / {demos['1']['icrl']['cvr_mean']:.2f} where "
        f"{old['sr_mean']:.2f} / {old['cvr_mean']:.2f} was recorded"])


def spearman(x, y) -> tuple[float, float]:
    """Spearman's ρ and its two-sided p, by the t approximation scipy.stats.spearmanr uses
    (the t tail integrated numerically); no ties."""
    assert len(set(x)) == len(x) and len(set(y)) == len(y)
    rho = float(np.corrcoef(np.argsort(np.argsort(x)), np.argsort(np.argsort(y)))[0, 1])
    df = len(x) - 2
    t = abs(rho) * math.sqrt(df / ((1 + rho) * (1 - rho)))
    s = np.linspace(t, t + 60, 200_001)
    log_c = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)
    return rho, float(2 * np.trapezoid(np.exp(log_c - (df + 1) / 2 * np.log1p(s * s / df)), s))


def test_task_distance():
    """§12's task distance: ρ (p), Pearson r, NLL mean ± std (population) and the distances'
    ranges of task-distance.json and task-distance-planned.json."""
    learned, planned = load('task-distance'), load('task-distance-planned')
    assert (learned['tasks'], learned['heldout'], learned['policy'], planned['policy']) == (
        100, 10, 'learned', 'planned')
    for key in ('task', 'd_mean', 'd_avg', 'meta-irl'):       # Meta-IRL unchanged
        assert [r[key] for r in learned['rows']] == [r[key] for r in planned['rows']]

    def fig(data, dist, m):
        x, y = [r[dist] for r in data['rows']], np.array([r[m] for r in data['rows']])
        return (*spearman(x, y), float(np.corrcoef(x, y)[0, 1]), y.mean(), y.std())

    a, b = fig(learned, 'd_mean', 'micrl'), fig(learned, 'd_mean', 'meta-irl')
    c, e = fig(learned, 'd_avg', 'micrl'), fig(learned, 'd_avg', 'meta-irl')
    p = fig(planned, 'd_mean', 'micrl')
    ranges = ' and '.join(f"{min(r[k] for r in learned['rows']):.2f}–"
                          f"{max(r[k] for r in learned['rows']):.2f}" for k in ('d_mean', 'd_avg'))
    quoted(12, [
        f"Spearman ρ = {a[0]:.2f} (p = {a[1]:.3f}, n = {len(learned['rows'])}), Pearson r "
        f'{a[2]:.2f};',
        f"Meta-IRL's does not measurably (ρ = {b[0]:.2f}, p = {b[1]:.2f}; r {b[2]:.2f})",
        f'(ρ {num(c[0], 2)}, p = {c[1]:.2f}; {num(e[0], 2)}, p = {e[1]:.2f})',
        f'The held-out NLL per step is {a[3]:.2f} ± {a[4]:.2f} for M-ICRL against '
        f'{b[3]:.2f} ± {b[4]:.2f} for Meta-IRL',
        f'M-ICRL ρ = {p[0]:.2f} (p = {p[1]:.2f}), r {p[2]:.2f}, NLL {p[3]:.2f} ± {p[4]:.2f}',
        f'({ranges} of the L1 maximum 2)',
        f"each of the {learned['tasks']} held-out layouts: {learned['heldout']} fresh expert"])


# §18 -------------------------------------------------------------------------------------------
FAIR = {'M-ICRL (Meta-SGD)': 'micrl', 'M-ICRL (paper)': 'micrl-paper',
        'the control at its own tuning': 'pooled-tuned', 'ICRL': 'icrl', 'ICRL(pre)': 'icrl-pre',
        'Meta-IRL (no cost: one policy)': 'meta-irl'}


@pytest.mark.parametrize('row', list(FAIR.values()))
def test_the_fair_table(row):
    """§18's both-columns table from heldout-fair.json: calls (adaptation only), SR mean ±
    std / CVR (/ SPL), ΔSR = M-ICRL (Meta-SGD) − row, paired over the 100 layouts."""
    _, rows = table(18, 'row')
    assert [r[0].split(',')[0] for r in rows] == list(FAIR)
    cells = next(r[1:] for r in rows if FAIR[r[0].split(',')[0]] == row)
    by, ref = (load('heldout-fair')['rows'][k] for k in (row, 'micrl'))
    agree(cells[0], [max(0, round(by['rules']['solver_calls']) - 1)])
    for col, rate, diff in (('paper', *cells[1:3]), ('rules', *cells[3:5])):
        r = by[col]
        assert r['sr_std'] == pytest.approx(np.std(r['sr']))
        agree(rate, [np.mean(r['sr']), r['sr_std'], np.mean(r['cvr'])]
              + ([r['spl']] if col == 'rules' else []))
        agree(diff, [] if row == 'micrl' else delta(ref[col], r))


STEPS = ('1e-3', '5e-3', '2e-2', '5e-2')
SWEEPS = {'ICRL, from its initialisation (default 5·10⁻³)': ('icrl', '5e-3'),
          'ICRL(pre), from its pooled prior (shipped 2·10⁻²)': ('icrl-pre', '2e-2')}


def step_by_the_rule(rows: dict, default: str) -> str:
    """§18's rule for the baselines' step: the highest SR; within 0.02 of it, the lower CVR,
    then the default."""
    best = max(r['sr_mean'] for r in rows.values())
    near = [k for k, r in rows.items() if r['sr_mean'] >= best - 0.02 - 1e-12]
    low = min(rows[k]['cvr_mean'] for k in near)
    near = [k for k in near if rows[k]['cvr_mean'] <= low + 1e-12]
    return default if default in near else near[0]


@pytest.mark.parametrize('label', list(SWEEPS))
def test_the_baselines_step_sweep_at_their_budget(label):
    """§18's step sweep at B = 100: SR / CVR per step from step-sweep-<method>.json (20
    validation layouts, the paper's policy), and the bold cell is the rule's choice."""
    head, rows = table(18, 'Adam step at B = 100, κ = 1, margin 0 (20 layouts × 5)')
    assert head[1:] == ['10⁻³', '5·10⁻³', '2·10⁻²', '5·10⁻²']
    method, default = SWEEPS[label]
    run = load(f'step-sweep-{method}')
    assert run['tasks'] == 20 and run['ref'] == f'{method}@{default}'
    sweep = {a: run['rows'][f'{method}@{a}']['paper'] for a in STEPS}
    cells = next(r[1:] for r in rows if r[0] == label)
    for a, cell in zip(STEPS, cells, strict=True):
        agree(cell, [sweep[a]['sr_mean'], sweep[a]['cvr_mean']])
    line = next(t for t in section(18).splitlines() if t.startswith(f'| {label} |'))
    bold = [i for i, c in enumerate(line.strip().strip('|').split('|')[1:]) if '**' in c]
    chosen = STEPS[bold[0]] if len(bold) == 1 else bold
    assert chosen == step_by_the_rule(sweep, default) == '5e-3'


def test_meta_irls_alpha_sweep():
    """§18's α sweep from alpha-sweep-meta-irl.json; the bold cell is the rule's choice."""
    head, rows = table(18, 'Meta-IRL, reward step α, 150 iterations each (20 layouts × 5, '
                           'one policy)')
    run = load('alpha-sweep-meta-irl')['rows']
    keys = ['meta-irl@5e-3', 'meta-irl@2e-2', 'meta-irl@5e-2', 'meta-irl (shipped)']
    for k, cell in zip(keys, rows[0][1:], strict=True):
        agree(cell, [run[k]['paper']['sr_mean'], run[k]['paper']['cvr_mean']])
    swept = {a: run[f'meta-irl@{a}']['paper'] for a in ('5e-3', '2e-2', '5e-2')}
    line = next(t for t in section(18).splitlines() if t.startswith('| SR / CVR | 0.73'))
    assert '**' in line.split('|')[3] and step_by_the_rule(swept, '2e-2') == '2e-2'
    quoted(18, [f"({ci(delta(run['meta-irl (shipped)']['paper'], swept['2e-2']))}, shipped − "
                'retrained, paired)'])


def test_the_hyper_gradient_check():
    """§18's descent check from hypergrad-check.json: the residual ratio's median and the
    tasks where it grew, the tasks where F falls along −g at every ε, the median ratio of the
    measured slope (smallest ε) to the predicted, the tasks where ∂F/∂φ has the wrong sign."""
    _, rows = table(18, 'lower level')
    check = load('hypergrad-check')
    assert len(rows) == len(check) == 2
    for row, t in zip(rows, (c['tasks'] for c in check.values()), strict=True):
        ratio = [r['residual'] / r['residual_at_omega'] for r in t]
        grew = sum(r['residual'] > r['residual_at_omega'] for r in t)
        falls = sum(all(s > 0 for s in r['measured']) for r in t)
        slope = [r['measured'][0] / r['predicted'] for r in t]
        wrong = sum(all(s < 0 for s in r['phi_measured']) for r in t)
        agree(row[1], [np.median(ratio), grew, len(t)])
        agree(row[2], [falls, len(t)])
        agree(row[3], [np.median(slope)])
        agree(row[4], [wrong, len(t)])


def test_the_baselines_on_the_fourier_networks():
    """§18's Fourier table from fourier-baselines.json; its plain column is the chosen plain
    run of each sweep file; the prose's gaps and Meta-IRL's paired gain."""
    _, rows = table(18, 'on the Fourier networks (`--fourier 4`), κ = 1, margin 0 '
                        '(20 layouts × 5)')
    run = {k: r['paper'] for k, r in load('fourier-baselines')['rows'].items()}
    plain = {'icrl': 'icrl@5e-3', 'icrl-pre': 'icrl-pre@5e-3', 'meta-irl': 'meta-irl@2e-2'}
    sweeps = {'icrl': 'step-sweep-icrl', 'icrl-pre': 'step-sweep-icrl-pre',
              'meta-irl': 'alpha-sweep-meta-irl'}
    gaps = []
    for (method, key), cells in zip(plain.items(), (r[1:] for r in rows), strict=True):
        assert run[key]['sr'] == load(sweeps[method])['rows'][key]['paper']['sr']
        steps = STEPS if method != 'meta-irl' else ('2e-2',)
        fourier = {a: run[f'{method}-fourier@{a}'] for a in steps}
        shown = [c for c in cells[:-1] if c != '—']
        for a, cell in zip(steps, shown, strict=True):
            agree(cell, [fourier[a]['sr_mean'], fourier[a]['cvr_mean']])
        agree(cells[-1], [run[key]['sr_mean'], run[key]['cvr_mean']])
        gaps.append(run[key]['sr_mean'] - max(r['sr_mean'] for r in fourier.values()))
    assert gaps[0] > 0.02 and gaps[1] > 0.02 and gaps[2] < -0.02     # the rule's outcome
    new, old = run['meta-irl-fourier@2e-2'], run['meta-irl@2e-2']
    quoted(18, [f'their best runs fly {gaps[0]:.2f} and {gaps[1]:.2f} lower',
                f"{num(new['sr_mean'], 2)} / {num(new['cvr_mean'], 2)} against "
                f"{num(old['sr_mean'], 2)} / {num(old['cvr_mean'], 2)} "
                f'({ci(delta(new, old))}, paired'])


def test_the_step_sweep_prose():
    """ICRL(pre)'s chosen step against its shipped one, paired on the 20 layouts."""
    rows = load('step-sweep-icrl-pre')['rows']
    new, old = rows['icrl-pre@5e-3']['paper'], rows['icrl-pre@2e-2']['paper']
    assert round(new['sr_mean'] - old['sr_mean'], 2) == 0.04
    quoted(18, [f'(paired on the 20 layouts: {ci(delta(new, old))}, within the interval)'])


def test_icrl_pre_at_its_chosen_step_on_the_held_out_layouts():
    """§18's paragraph on ICRL(pre) at 5·10⁻³: heldout-icrl-pre-step.json, whose shipped and
    M-ICRL (Meta-SGD) rows are heldout-fair.json's, paired with them."""
    rows, fair = load('heldout-icrl-pre-step')['rows'], load('heldout-fair')['rows']
    for col in ('paper', 'rules'):
        for k in ('micrl', 'icrl-pre'):
            assert rows[k][col]['sr'] == fair[k][col]['sr']
    new, old, ref = (rows[k] for k in ('icrl-pre@5e-3', 'icrl-pre', 'micrl'))
    quoted(18, [f"5·10⁻³ flies {num(new['paper']['sr_mean'])} / {num(new['paper']['cvr_mean'])} "
                f"with the paper's policy and {num(new['rules']['sr_mean'])} / "
                f"{num(new['rules']['cvr_mean'])} / {num(new['rules']['spl'], 2)}",
                f"against the shipped step's {num(old['paper']['sr_mean'])} / "
                f"{num(old['paper']['cvr_mean'])} and {num(old['rules']['sr_mean'])} / "
                f"{num(old['rules']['cvr_mean'])}",
                f"(5·10⁻³ − 2·10⁻²: {ci(delta(new['paper'], old['paper']))} and "
                f"{ci(delta(new['rules'], old['rules']))})",
                f"{ci(delta(ref['paper'], new['paper']))} with the paper's policy, "
                f"{ci(delta(ref['rules'], new['rules']))} with the planning rules"])


def test_meta_irl_on_the_fourier_networks_on_the_held_out_layouts():
    """§18's paragraph on Meta-IRL on the Fourier networks: heldout-meta-irl-fourier.json,
    whose shipped and M-ICRL (Meta-SGD) rows are heldout-fair.json's, paired with them."""
    rows, fair = load('heldout-meta-irl-fourier')['rows'], load('heldout-fair')['rows']
    for col in ('paper', 'rules'):
        for k in ('micrl', 'meta-irl'):
            assert rows[k][col]['sr'] == fair[k][col]['sr']
    assert rows['meta-irl-fourier']['paper']['sr'] == rows['meta-irl-fourier']['rules']['sr']
    new, old, ref = (rows[k] for k in ('meta-irl-fourier', 'meta-irl', 'micrl'))
    n, o = new['paper'], old['paper']
    quoted(18, [f"{num(n['sr_mean'])} / {num(n['cvr_mean'])} / {num(n['spl'], 2)} against the "
                f"shipped plain prior's {num(o['sr_mean'])} / {num(o['cvr_mean'])} / "
                f"{num(o['spl'], 2)}",
                f"(ΔCVR {ci(delta(n, o, 'cvr'))}, Fourier − plain, paired)",
                f'(ΔSR {ci(delta(n, o))})',
                f"{ci(delta(ref['paper'], n))} with the paper's policy, "
                f"{ci(delta(ref['rules'], new['rules']))} with the planning rules"])


def test_the_anytime_curve_of_the_papers_micrl_and_the_control():
    """§18's anytime paragraph and reading: anytime.json's rows and their paired differences,
    heldout-fair.json's columns, the paper's Table 1 from the registry."""
    a, fair = load('anytime')['rows'], load('heldout-fair')['rows']
    paper, ctl = a['micrl-paper'], a['pooled-tuned']
    assert paper['30']['solver_calls'] == 11
    assert paper['30']['sr'] == fair['micrl-paper']['rules']['sr']
    assert ctl['10']['sr'] == fair['pooled-tuned']['rules']['sr']
    assert max(BUDGETS, key=lambda b: ctl[b]['sr_mean']) == '3'
    for b in ('1', '3'):                       # below ten calls the control beats both M-ICRLs
        assert delta(a['micrl'][b], ctl[b])[2] < 0 and delta(paper[b], ctl[b])[2] < 0
    assert delta(a['micrl']['10'], ctl['3'])[1] > 0          # ahead beyond the interval ...
    assert all(fair['pooled-tuned'][c]['d_sr'][1] > 0 for c in ('paper', 'rules'))  # both
    for c in ('paper', 'rules'):     # the paper's M-ICRL beats neither ICRL nor ICRL(pre)
        assert all(delta(fair['micrl-paper'][c], fair[m][c])[1] <= 0 for m in ('icrl', 'icrl-pre'))
    pub = published()
    quoted(18, [
        'M-ICRL (paper) ' + ' / '.join(f"{paper[b]['sr_mean']:.3f}" for b in BUDGETS)
        + f" at B = 1 / 3 / 10 (K capped at B) and {paper['30']['sr_mean']:.3f} at its own 11 "
        'calls; the control at its own tuning '
        + ' / '.join(f"{ctl[b]['sr_mean']:.3f}" for b in BUDGETS) + ', best at B = 3.',
        f"(B = 3): {ci(delta(a['micrl']['10'], ctl['3']))}; against it at B = 10: "
        f"{ci(delta(a['micrl']['10'], ctl['10']))};",
        f"(B = 1: variant − control {ci(delta(a['micrl']['1'], ctl['1']))}; B = 3: "
        f"{ci(delta(a['micrl']['3'], ctl['3']))})",
        f"in the paper it does, {pub['micrl-paper']['sr'][0]:.2f} against "
        f"{pub['icrl']['sr'][0]:.2f} and {pub['icrl-pre']['sr'][0]:.2f})",
        f"control at B = 10 ({ci(delta(paper['10'], ctl['10']))}, planning rules)",
        f"level with ICRL ({ci(delta(fair['micrl']['paper'], fair['icrl']['paper']))})",
        f"{load('heldout-fair')['tasks']} layouts of seed 1 × 10 rollouts, `generalize`"])


# §19 -------------------------------------------------------------------------------------------
CANDIDATES = {'the shipped `micrl.pt`': 'micrl', '(a)': 'cand_a', '(b)': 'cand_b',
              '(c)': 'cand_c', '(e)': 'cand_e', '(f)': 'cand_f',
              'the control at its own tuning': 'ctl8', '(d)': 'cand_d8'}
ANYTIME = {'M-ICRL (Meta-SGD), anytime prior': 'micrl-anytime',
           'M-ICRL (Meta-SGD), the default prior': 'micrl',
           'the control at its own tuning (κ = 8)': 'pooled-tuned', 'ICRL(pre)': 'icrl-pre',
           'ICRL': 'icrl', 'Meta-IRL': 'meta-irl', 'M-ICRL (paper)': 'micrl-paper'}


def by_the_rule(val: dict) -> dict[str, str]:
    """§19's rule, as written, on anytime-validation.json: the 'by the rule' column."""
    sr = {k: [val[k][b]['sr_mean'] for b in BUDGETS] for k in val}
    cvr = {k: np.mean([val[k][b]['cvr_mean'] for b in BUDGETS]) for k in val}
    cands = ['cand_a', 'cand_b', 'cand_c', 'cand_e', 'cand_f']
    kept = [k for k in cands if round(sr['micrl'][2] - sr[k][2], 9) <= 0.02]
    top = max(np.mean(sr[k]) for k in kept)
    best = min((k for k in kept if round(top - np.mean(sr[k]), 9) <= 0.02), key=cvr.get)
    assert np.mean(sr[best]) > np.mean(sr['micrl'])        # else the shipped prior stays
    out = {k: 'dropped (B = 10)' for k in cands if k not in kept}
    control = all(x > y for x, y in zip(sr['cand_d8'], sr['ctl8'], strict=True))
    return {**dict.fromkeys(cands, ''), **out, best: 'chosen', 'micrl': 'the reference',
            'ctl8': '', 'cand_d8': 'the control at every B' if control else ''}


def test_the_anytime_validation_table():
    """§19's rounds 1–2 from anytime-validation.json: SR / CVR at each B, the mean SR over
    B ∈ {1, 3, 10}, and the verdict of the rule stated before the sweep."""
    val = load('anytime-validation')
    assert (val['tasks'], val['rollouts'], val['seed'], val['budgets']) == (20, 5, 2, [1, 3, 10])
    rows, rule = val['rows'], by_the_rule(val['rows'])
    head, table_rows = table(19, 'candidate')
    assert head[1:] == ['B = 1', 'B = 3', 'B = 10', 'mean SR', 'by the rule']
    keys = [next(v for p, v in CANDIDATES.items() if r[0].startswith(p)) for r in table_rows]
    assert sorted(keys) == sorted(CANDIDATES.values())
    for k, (_, *cells, mean, verdict) in zip(keys, table_rows, strict=True):
        for b, cell in zip(BUDGETS, cells, strict=True):
            agree(cell, [rows[k][b]['sr_mean'], rows[k][b]['cvr_mean']])
        agree(mean, [np.mean([rows[k][b]['sr_mean'] for b in BUDGETS])])
        assert verdict == rule[k], k
    sr = {k: [rows[k][b]['sr_mean'] for b in BUDGETS] for k in rows}   # the reading below it
    assert sr['cand_e'][0] > sr['cand_b'][0] and sr['cand_e'][2] < sr['cand_b'][2]
    assert sr['cand_d8'][0] > sr['cand_b'][0] and sr['cand_b'][0] > sr['cand_a'][0]


ANYTIME_ROWS = [(b, label) for b in BUDGETS for label in ANYTIME]


@pytest.mark.parametrize(('budget', 'label'), ANYTIME_ROWS)
def test_the_anytime_heldout_table(budget, label):
    """§19's held-out table from anytime.json: SR mean ± std, CVR, and ΔSR, ΔCVR = the anytime
    prior − the row, paired over the 100 layouts."""
    _, rows = table(19, 'B')
    assert [tuple(r[:2]) for r in rows] == ANYTIME_ROWS
    sr, cvr, d_sr, d_cvr = next(r[2:] for r in rows if (r[0], r[1]) == (budget, label))
    a = load('anytime')['rows']
    r, ref = a[ANYTIME[label]][budget], a['micrl-anytime'][budget]
    assert (r['sr_mean'], r['sr_std']) == pytest.approx((np.mean(r['sr']), np.std(r['sr'])))
    agree(sr, [r['sr_mean'], r['sr_std']])
    agree(cvr, [np.mean(r['cvr'])])
    same = ANYTIME[label] == 'micrl-anytime'
    agree(d_sr, [] if same else delta(ref, r))
    agree(d_cvr, [] if same else delta(ref, r, 'cvr'))


def test_the_anytime_prose():
    """§19's figures: anytime.json's rows and paired differences, the control's anytime steps
    (pooled-anytime), the paper's policy (anytime-paper.json), the validation figures."""
    info, a = load('anytime'), load('anytime')['rows']
    assert (info['tasks'], info['rollouts'], info['seed']) == (100, 10, 1)
    any_, default = a['micrl-anytime'], a['micrl']
    for b in ('3', '10'):       # above every other row beyond the interval at B = 3 and 10
        assert all(delta(any_[b], a[m][b])[1] > 0 for m in ANYTIME.values()
                   if m not in ('micrl-anytime', 'micrl'))
    assert any_['1']['sr_mean'] < 0.9 and any_['3']['sr_mean'] >= 0.97     # the aims
    assert any_['3']['cvr_mean'] > 0.01
    paper = load('anytime-paper')
    assert (paper['policy'], paper['tasks']) == ('paper', 100)
    val = load('anytime-validation')['rows']

    quoted(19, [
        f"its prior flies {default['1']['sr_mean']:.2f} and {default['3']['sr_mean']:.2f}.",
        f"The anytime prior flies {rate(any_['1'])} at B = 1 (the default prior "
        f"{default['1']['sr_mean']:.3f}: {ci(delta(any_['1'], default['1']))}), {rate(any_['3'])} "
        f"at B = 3 (the default {default['3']['sr_mean']:.3f}) and {rate(any_['10'])} at its "
        'ten steps.',
        f"SR ≥ 0.90 at B = 1 is missed ({any_['1']['sr_mean']:.2f});",
        f"CVR ≤ 0.01 missed ({any_['3']['cvr_mean']:.3f})",
        f"the default prior ({ci(delta(any_['10'], default['10']))})",
        f"({ci(delta(any_['3'], a['pooled-tuned']['3']))} at B = 3)",
        f"own tuning ({ci(delta(any_['1'], a['pooled-tuned']['1']))}), below ICRL(pre)'s",
        f"one fine-tuning step ({ci(delta(any_['1'], a['icrl-pre']['1']))})",
        f"which flies {rate(a['pooled-anytime']['1'])} at B = 1 "
        f"({ci(delta(any_['1'], a['pooled-anytime']['1']))}, paired;",
        f"the anytime prior flies {rate(paper['rows']['micrl-anytime']['1'])}, below all three",
        f"(on validation {val['cand_d8']['10']['sr_mean']:.2f} against the anytime prior's "
        f"{val['cand_b']['10']['sr_mean']:.2f}; its own tuning flies "
        f"{a['pooled-tuned']['10']['sr_mean']:.3f} there",
        '(100 layouts of seed 1 × 10 rollouts, `generalize`, kinematic,',
        '(validation, seed 2, 20 layouts × 5 rollouts, `generalize`, kinematic;'])


PAPER_ROWS = {'M-ICRL (Meta-SGD), the default prior': 'micrl',
              'M-ICRL (Meta-SGD), anytime prior': 'micrl-anytime', 'M-ICRL (paper)': 'micrl-paper',
              'the control at its own tuning': 'pooled-tuned', 'ICRL(pre)': 'icrl-pre',
              'ICRL': 'icrl', 'Meta-IRL': 'meta-irl'}


def test_the_anytime_curve_with_the_papers_policy():
    """§19's paper's-policy table from anytime-paper.json: every method at every budget, SR ±
    std, CVR, solver calls and the paired differences to both variant priors; its prose; the
    rows at a method's own budget are heldout-fair.json's paper column."""
    _, rows = table(19, "B (paper's policy)")
    a, fair = load('anytime-paper')['rows'], load('heldout-fair')['rows']
    assert len(rows) == 5 * len(PAPER_ROWS)
    for b, label, sr, cvr, calls, d_def, d_any in rows:
        r = a[PAPER_ROWS[label]][b]
        agree(sr, [r['sr_mean'], r['sr_std']])
        agree(cvr, [r['cvr_mean']])
        agree(calls, [r['solver_calls']])
        for cell, ref in ((d_def, 'micrl'), (d_any, 'micrl-anytime')):
            if cell != '—':
                agree(cell, delta(a[ref][b], r))
    for k in ('micrl', 'pooled-tuned', 'meta-irl'):
        assert a[k]['10']['sr'] == fair[k]['paper']['sr']
    assert a['micrl-paper']['30']['sr'] == fair['micrl-paper']['paper']['sr']
    for k in ('icrl', 'icrl-pre'):
        assert a[k]['100']['sr'] == fair[k]['paper']['sr']
    best1 = sorted(a, key=lambda k: -a[k]['1']['sr_mean'])[:4]
    assert best1 == ['icrl-pre', 'meta-irl', 'pooled-tuned', 'micrl-anytime']
    for k in a:
        if k != 'micrl-anytime':
            assert delta(a['micrl-anytime']['3'], a[k]['3'])[1] > 0, k
        if k != 'micrl-paper':
            assert all(a[k][b]['sr_mean'] > a['micrl-paper'][b]['sr_mean'] for b in a[k]), k
    quoted(19, [f"({ci(delta(a['micrl-anytime']['1'], a['icrl-pre']['1']))} against ICRL(pre))",
                f"the control {ci(delta(a['micrl-anytime']['3'], a['pooled-tuned']['3']))}",
                f"ICRL(pre) {ci(delta(a['micrl-anytime']['3'], a['icrl-pre']['3']))}",
                f"Meta-IRL {ci(delta(a['micrl-anytime']['3'], a['meta-irl']['3']))}",
                f"(default − anytime {ci(delta(a['micrl']['10'], a['micrl-anytime']['10']))})",
                f"ICRL(pre) at 30: {ci(delta(a['micrl']['30'], a['icrl-pre']['30']))}",
                f"({ci(delta(a['micrl']['100'], a['icrl']['100']))}; anytime "
                f"{ci(delta(a['micrl-anytime']['100'], a['icrl']['100']))})",
                f"(default − paper {ci(delta(a['micrl']['3'], a['micrl-paper']['3']))})",
                f"at B = 1 it is below it ({ci(delta(a['micrl']['1'], a['micrl-paper']['1']))})",
                f"with a CVR of {a['micrl-paper']['1']['cvr_mean']:.3f} against "
                f"{a['micrl']['1']['cvr_mean']:.3f}",
                f"{rate(a['micrl-anytime']['3'])} with the paper's policy",
                f"ICRL(pre)'s one fine-tuning step ({a['icrl-pre']['1']['sr_mean']:.3f}), then "
                f"Meta-IRL ({a['meta-irl']['1']['sr_mean']:.3f}) and the control "
                f"({a['pooled-tuned']['1']['sr_mean']:.3f})",
                f"({a['micrl-paper']['1']['sr_mean']:.3f} at B = 1, "
                f"{a['micrl-paper']['30']['sr_mean']:.3f} at its eleven calls)"])


def rate(r: dict) -> str:
    """'SR / CVR' of a row at three decimals."""
    return f"{r['sr_mean']:.3f} / {r['cvr_mean']:.3f}"


def test_the_papers_micrl_with_its_lower_level_solved():
    """§18's K = 51 table from micrl-paper-k51.json: the fixed tasks' objective at the
    initialisation and trained, the tasks where it fell, the training log's first and last
    ten iterations, the validation rates (the shipped run's, 0.67 / 0.33, from the sweep)."""
    _, rows = table(18, 'run')
    run = load('micrl-paper-k51')
    assert len(rows) == 2
    for row, key in zip(rows, ('K=11,lam=1', 'K=51,lam=100'), strict=True):
        o, c = run['objective'][key], run['curve'][key]
        agree(row[1], [np.mean([r['F'] for r in o[k]]) for k in ('init', 'trained')])
        fell = sum(b['F'] < a['F'] for a, b in zip(o['init'], o['trained'], strict=True))
        agree(row[2], [fell, len(o['init'])])
        agree(row[3], [np.mean(c[:10]), np.mean(c[-10:])])
        assert f"{o['iterations']} iterations" in row[0] and len(c) == o['iterations']
    v = run['validation']
    assert (v['tasks'], v['seed'], v['rollouts'], v['policy']) == (20, 2, 5, 'paper')
    agree(rows[1][4], [v['k51']['sr_mean'], v['k51']['cvr_mean']])


def test_the_margin_sweep_of_the_papers_micrl_and_the_control():
    """§18's margin table from margin-sweep-paper-control.json; the bold cell and the chosen
    margin are the rule's (highest closed-loop SR, ties to the smaller margin)."""
    _, rows = table(18, 'margin (closed loop, dynamic + gusts 0.15, 20 layouts × 10)')
    run = load('margin-sweep-paper-control')['rows']
    margins = ['0', '0.1', '0.2', '0.3']
    for row, key in zip(rows, ('micrl-paper', 'pooled-tuned'), strict=True):
        r = run[key]
        assert all(r[m]['mode'] == 'dynamic' and r[m]['seed'] == 2 and len(r[m]['tasks']) == 20
                   for m in margins)
        for cell, m in zip(row[1:5], margins, strict=True):
            agree(cell, [r[m]['sr_mean'], r[m]['cvr_mean']])
        best = max(margins, key=lambda m: (r[m]['sr_mean'], -float(m)))
        assert row[5] == ('0' if best == '0' else f'{best} m')


def test_the_chosen_margins_on_the_held_out_layouts():
    """§18's re-flight at the chosen margins (heldout-margins.json): the rates, the paired
    differences to margin 0, to the variant and to ICRL / ICRL(pre), as the prose quotes them;
    the rows at margin 0 are heldout-fair.json's."""
    r = {k: v['rules'] for k, v in load('heldout-margins')['rows'].items()}
    fair = load('heldout-fair')['rows']
    assert r['micrl-paper@0']['sr'] == fair['micrl-paper']['rules']['sr']
    assert r['pooled-tuned@0']['sr'] == fair['pooled-tuned']['rules']['sr']

    def rate(k):
        return f"{r[k]['sr_mean']:.3f} / {r[k]['cvr_mean']:.3f}"

    quoted(18, [f"0.1 m flies {rate('micrl-paper@0.1')} against {rate('micrl-paper@0')} at "
                f"margin 0 (0.1 m − 0: {ci(delta(r['micrl-paper@0.1'], r['micrl-paper@0']))})",
                f"the control at 0.3 m {rate('pooled-tuned@0.3')} against "
                f"{rate('pooled-tuned@0')} "
                f"({ci(delta(r['pooled-tuned@0.3'], r['pooled-tuned@0']))})",
                f"chosen margin is {ci(delta(r['micrl'], r['pooled-tuned@0.3']))}",
                f"below ICRL ({ci(delta(r['micrl-paper@0.1'], r['icrl']))}) and ICRL(pre) "
                f"({ci(delta(r['micrl-paper@0.1'], r['icrl-pre']))})"])
    for a, b in (('micrl-paper@0.1', 'micrl-paper@0'), ('pooled-tuned@0.3', 'pooled-tuned@0')):
        _, lo, hi = delta(r[a], r[b])
        assert lo < 0 < hi
