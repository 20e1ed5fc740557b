"""`evaluate`: results.json format, the Markdown table, plots, bad input, and the CI gate.

The gate: a small `generalize` evaluation with the shipped priors, every
method within the same budget of 10 solver calls, fails when M-ICRL's SR falls below ICRL's
or the pooled prior's, or its CVR exceeds ICRL's.
"""

import json
import pathlib
import subprocess

import numpy as np
import pytest
from conftest import bad_priors, executable, ros_env

from micrl_planner.cli.evaluate import EvalConfig, EvaluateError, check, published, summarise
from micrl_planner.evaluation.protocol import rates


def run_evaluate(tmp_path, *args, timeout=900):
    cmd = [str(executable('micrl_planner', 'evaluate')), '--quiet',
           '--out', str(tmp_path / 'results.json'), '--plots', str(tmp_path / 'plots'), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=ros_env(),
                          cwd=tmp_path)


def test_expert_evaluation_writes_documented_results(tmp_path):
    proc = run_evaluate(tmp_path, '--methods', 'expert', '--tasks', '2', '--rollouts', '3',
                        '--seed', '5')
    assert proc.returncode == 0, proc.stderr
    assert '| SR (ours) | 1.00 ± 0.00 |' in proc.stdout
    assert '| SR (paper) | 1.00 ± 0.00 |' in proc.stdout
    res = json.loads((tmp_path / 'results.json').read_text())
    assert res['format_version'] == 1 and res['protocol'] == 'generalize'
    assert set(res['methods']['expert']) >= {'sr_mean', 'sr_std', 'cvr_mean', 'cvr_std'}
    assert len(res['episodes']) == 2 * 3
    expert = res['methods']['expert']
    assert expert['spl_mean'] == 1.0 and expert['greedy_sr'] is None   # its own reference
    assert 0.0 < expert['clearance_min'] <= expert['clearance_median']
    assert '| SPL | 1.00 |' in proc.stdout
    for e in res['episodes']:
        assert set(e) >= {'method', 'task', 'layout', 'kind', 'path', 'event', 'length',
                          'ref_length', 'clearance'}
        assert e['length'] == e['ref_length'] > 0 and e['clearance'] > 0
        assert len(e['layout']['goal']) == 2 and len(e['layout']['obstacle']) == 2
        assert e['kind'] == 'rollout' and e['event'] == 'goal'
        x, y = e['path'][0][:2]
        assert 0.5 <= x <= 6.5 and 0.5 <= y <= 3.5  # generalize starts below the obstacle
    assert (tmp_path / 'plots' / 'table.png').stat().st_size > 1000
    assert not (tmp_path / 'plots' / 'maps.npz').exists()       # the expert learns no map
    assert len(list((tmp_path / 'plots').glob('test_*.png'))) == 2


def test_same_seed_same_results(tmp_path):
    a, b = tmp_path / 'a', tmp_path / 'b'
    a.mkdir()
    b.mkdir()
    for d in (a, b):
        assert run_evaluate(d, '--methods', 'expert', '--tasks', '1', '--rollouts', '2',
                            '--protocol', 'paper', '--plots', '').returncode == 0
    assert (a / 'results.json').read_bytes() == (b / 'results.json').read_bytes()


@pytest.mark.parametrize('args, words', [
    (['--data', 'missing/manifest.json'], 'missing/manifest.json'),
    (['--methods', 'micrl,nope'], 'unknown method'),
    (['--tasks', '0'], 'at least 1'),
    (['--budget', '0'], 'must lie in [1,'),
    (['--budget', '99999999999999999999999'], 'must lie in [1,'),
    (['--kinds', 'rollout,hover'], "unknown kind(s) of flight ['hover']"),
    (['--replan-distance', 'nan'], '--replan-distance must be a finite number'),
])
def test_bad_input_one_line(tmp_path, args, words):
    proc = run_evaluate(tmp_path, *args)
    assert proc.returncode == 2
    assert words in proc.stderr and 'Traceback' not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_spl_weighs_each_success_by_the_expert_length():
    from micrl_planner.evaluation import protocol as pr

    eps = [{'method': 'm', 'task': 'a', 'kind': 'rollout', 'event': ev, 'length': p,
            'ref_length': 10.0} for ev, p in (('goal', 10.0), ('goal', 20.0), ('obstacle', 5.0),
                                               ('goal', 8.0))]
    assert pr.spl(eps, 'm', ['a'])[0] == (1.0 + 0.5 + 0.0 + 1.0) / 4
    assert np.isnan(pr.spl(eps, 'm', ['b'])[0])
    assert pr.path_length([[0, 0, 1], [3, 4, 1], [3, 5, 2]]) == 6.0


def test_summary_and_gate_logic():
    eps = [{'method': 'm', 'task': t, 'kind': 'rollout', 'event': ev}
           for t, evs in (('a', ['goal', 'goal']), ('b', ['goal', 'obstacle']))
           for ev in evs]
    s = summarise(eps, 'm', ['a', 'b'])
    assert s['sr_mean'] == pytest.approx(0.75) and s['sr_std'] == pytest.approx(0.25)
    assert s['cvr_mean'] == pytest.approx(0.25)
    good = {'methods': {'micrl': {'sr_mean': 0.9, 'cvr_mean': 0.0},
                        'icrl': {'sr_mean': 0.9, 'cvr_mean': 0.1}}}
    bad = {'methods': {'micrl': {'sr_mean': 0.8, 'cvr_mean': 0.0},
                       'icrl': {'sr_mean': 0.9, 'cvr_mean': 0.1}}}
    assert check(good) == 0 and check(bad) == 1
    assert set(published()) == {'micrl-paper', 'icrl', 'icrl-pre', 'meta-irl', 'expert'}
    with pytest.raises(EvaluateError):
        EvalConfig(protocol='nope')


#: the CI gate's absolute floor for M-ICRL on its 5 layouts × 10 rollouts, and its lead in SR
#: over the pooled control there (the shipped priors: 1.00 against 0.70)
GATE_SR_FLOOR, GATE_CVR_CEILING, GATE_META_LEAD = 0.9, 0.05, 0.15
CONTROL = pathlib.Path(__file__).resolve().parents[1] / 'ros_ws' / 'src' / 'micrl_planner' / \
    'micrl_planner' / 'data' / 'pooled-control.pt'


def test_ci_gate_micrl_no_worse_at_equal_budget(tmp_path):
    """The CI gate on the shipped priors: `generalize` (starts uniform below
    the obstacle), every method adapted within B = 10 solver calls; fails when M-ICRL's SR
    falls below ICRL's or its CVR exceeds ICRL's (``--check``), or when its SR falls below the
    pooled prior's (ICRL(pre) within the same budget)."""
    proc = run_evaluate(tmp_path, '--methods', 'micrl,icrl,icrl-pre', '--budget', '10',
                        '--tasks', '5', '--rollouts', '10', '--kinds', 'rollout', '--check',
                        '--plots', '')       # the gate reads the rollouts (sr_mean, cvr_mean)
    print(proc.stdout)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'check PASS' in proc.stdout
    res = json.loads((tmp_path / 'results.json').read_text())
    assert res['protocol'] == 'generalize' and res['budget'] == 10 and res['seeds'] == 2
    m, i, p = (res['methods'][k] for k in ('micrl', 'icrl', 'icrl-pre'))
    assert m['solver_calls'] - 1 == 10 == i['solver_calls'] - 1 == p['solver_calls'] - 1
    assert m['sr_mean'] >= p['sr_mean'], (m, p)
    # an absolute floor, not only a relative one: the shipped prior flies 1.00 / 0.00 here
    # (docs/results.md, §13); a prior whose learned steps are broken flies far below it
    assert m['sr_mean'] >= GATE_SR_FLOOR and m['cvr_mean'] <= GATE_CVR_CEILING, m
    # meta-learning, not the planning rules: the pooled control (the same networks, data,
    # seed and trainer with the adaptation off, then M-ICRL's learned steps, κ and margin;
    # docs/reproducing.md) on the same layouts, starts and seeds flies clearly worse
    (tmp_path / 'control').mkdir()
    proc = run_evaluate(tmp_path / 'control', '--methods', 'micrl', '--prior',
                        f'micrl={CONTROL}', '--budget', '10', '--tasks', '5', '--rollouts',
                        '10', '--kinds', 'rollout', '--plots', '')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    pooled = json.loads((tmp_path / 'control' / 'results.json').read_text())
    ids = sorted({e['task'] for e in res['episodes']})
    ours = rates(res['episodes'], 'micrl', ids)[0]
    theirs = rates(pooled['episodes'], 'micrl', ids)[0]
    assert (ours >= theirs).all() and ours.mean() >= theirs.mean() + GATE_META_LEAD, \
        (ours, theirs)


def test_extra_demonstrations_twice_in_one_folder(tmp_path):
    """with_extra_demos: seeded (the same demonstrations twice), any number of calls."""
    from micrl_planner.cli.evaluate import tasks_from_seed, with_extra_demos

    cfg = EvalConfig(tasks=1, demos=3, seed=2)
    tasks = tasks_from_seed(cfg, tmp_path)
    a = with_extra_demos(cfg, tasks, tmp_path)[0]
    b = with_extra_demos(cfg, tasks, tmp_path)[0]
    assert len(a.demos) == 3 and a.demo is tasks[0].demo
    assert all((x.states == y.states).all() for x, y in zip(a.extra, b.extra, strict=True))
    assert not (a.extra[0].states[:5] == a.extra[1].states[:5]).all()


def test_a_rank_makes_only_its_share_of_the_demonstrations(tmp_path):
    """tasks_from_seed(only=...): every layout, but demonstrations flown only for the share,
    each the one of the whole run (seeded by its index); extra demonstrations follow."""
    from micrl_planner.cli.evaluate import tasks_from_seed, with_extra_demos

    cfg = EvalConfig(tasks=3, demos=2, seed=2)
    whole = tasks_from_seed(cfg, tmp_path / 'all')
    share = with_extra_demos(cfg, tasks_from_seed(cfg, tmp_path / 'one', only={1}),
                             tmp_path / 'one')
    assert [t.layout for t in share] == [t.layout for t in whole]
    assert share[0].demo is None is share[2].demo and share[0].extra == ()
    assert (share[1].demo.states == whole[1].demo.states).all() and len(share[1].demos) == 2


def test_cache_key_holds_every_input_of_an_adaptation(tmp_path):
    """One key per adaptation: the same inputs give the same key; the learned step sizes, θ,
    ω, the budget, the seed or the demonstration each give another; the planning rules (κ,
    the margin), which do not change the adaptation, give the same."""
    import dataclasses

    import torch

    from micrl_planner.cli.evaluate import tasks_from_seed
    from micrl_planner.evaluation.cache import cache_key
    from micrl_planner.learning.methods import load_default_prior

    tasks = tasks_from_seed(EvalConfig(tasks=2, seed=2), tmp_path)
    prior = load_default_prior('micrl')
    base = cache_key('micrl', tasks[0], prior, 10, 0)
    assert cache_key('micrl', tasks[0], prior, 10, 0) == base
    steps = dataclasses.replace(prior, log_step=prior.log_step + 0.01)
    theta = dataclasses.replace(prior, theta=prior.theta + 1e-3)
    omega = dataclasses.replace(prior, omega=torch.flip(prior.omega, (0,)))
    for other in (cache_key('micrl', tasks[0], steps, 10, 0),
                  cache_key('micrl', tasks[0], theta, 10, 0),
                  cache_key('micrl', tasks[0], omega, 10, 0),
                  cache_key('micrl', tasks[0], prior, 5, 0),
                  cache_key('micrl', tasks[0], prior, 10, 1),
                  cache_key('micrl', tasks[1], prior, 10, 0),
                  cache_key('icrl-pre', tasks[0], prior, 10, 0)):
        assert other != base
    rules = dataclasses.replace(prior, config={**prior.config,
                                               'plan': {'cost_weight': 1.0, 'margin': 0.0}})
    assert cache_key('micrl', tasks[0], rules, 10, 0) == base


def test_cache_reuses_adaptations_across_protocols(tmp_path):
    """--cache: the second run (another protocol) flies the stored models; a damaged cache
    file is adapted again, never fatal; --demos 2 adapts from two demonstrations."""
    cache = tmp_path / 'cache'
    common = ['--methods', 'micrl', '--tasks', '1', '--rollouts', '2', '--plots', '',
              '--cache', str(cache)]
    first = run_evaluate(tmp_path, *common, '--protocol', 'paper')
    assert first.returncode == 0, first.stderr
    stored = sorted(cache.glob('micrl-test_000-*.pt'))
    assert len(stored) == 1
    r1 = json.loads((tmp_path / 'results.json').read_text())
    second = run_evaluate(tmp_path, *common, '--protocol', 'generalize')
    assert second.returncode == 0, second.stderr
    r2 = json.loads((tmp_path / 'results.json').read_text())
    # the same adapted model (its adaptation time is the stored one), flown from other starts
    assert r2['methods']['micrl']['adapt_s'] == r1['methods']['micrl']['adapt_s']
    assert r2['protocol'] == 'generalize' and r1['protocol'] == 'paper'
    assert sorted(cache.glob('*.pt')) == stored
    stored[0].write_bytes(b'not a checkpoint')
    third = run_evaluate(tmp_path, *common, '--protocol', 'paper')
    assert third.returncode == 0, third.stderr
    r3 = json.loads((tmp_path / 'results.json').read_text())
    assert [e['path'] for e in r3['episodes']] == [e['path'] for e in r1['episodes']]
    two = run_evaluate(tmp_path, *common, '--protocol', 'paper', '--demos', '2')
    assert two.returncode == 0, two.stderr
    assert json.loads((tmp_path / 'results.json').read_text())['demos'] == 2
    assert len(list(cache.glob('micrl-test_000-*.pt'))) == 2   # another key: other demos


def test_prior_option(tmp_path):
    from micrl_planner.learning.methods import DATA_DIR

    ok = run_evaluate(tmp_path, '--methods', 'micrl', '--tasks', '1', '--rollouts', '2',
                      '--prior', f'micrl={DATA_DIR / "micrl.pt"}')
    assert ok.returncode == 0, ok.stderr
    with np.load(tmp_path / 'plots' / 'maps.npz') as maps:     # for `replay --maps`
        assert sorted(maps) == ['test_000|micrl|cost', 'test_000|micrl|extent',
                                'test_000|micrl|reward']
        assert maps['test_000|micrl|cost'].shape == (114, 64)
        assert np.allclose(maps['test_000|micrl|extent'], [0.3, 6.7, 0.3, 11.7])
    for spec, words in (('micrl', 'METHOD=PATH'), ('icrl=x.pt', 'METHOD=PATH'),
                        (f'micrl={tmp_path / "none.pt"}', 'none.pt')):
        bad = run_evaluate(tmp_path, '--methods', 'micrl', '--prior', spec)
        assert bad.returncode == 2 and words in bad.stderr
        assert len(bad.stderr.strip().splitlines()) == 1


def test_bad_prior_refused_before_use(tmp_path):
    """A prior with bad tensors or another heading set (the simulator flies 8) is refused in
    one line with exit 2, as adapt refuses it, instead of being flown and scored."""
    from concurrent.futures import ThreadPoolExecutor

    cases = bad_priors(tmp_path)
    folders = [tmp_path / f'case{k}' for k in range(len(cases))]
    with ThreadPoolExecutor(2) as pool:     # two processes at a time: the two cores
        runs = list(pool.map(lambda case, out: run_evaluate(
            out, '--methods', 'micrl', '--tasks', '1', '--rollouts', '1', '--prior',
            f'micrl={case[0]}'), cases, [f.mkdir() or f for f in folders]))
    for (path, words), bad, out in zip(cases, runs, folders, strict=True):
        assert bad.returncode == 2 and words in bad.stderr, (path, bad.stderr)
        assert len(bad.stderr.strip().splitlines()) == 1 and 'Traceback' not in bad.stderr
        assert not (out / 'results.json').exists()


def test_outputs_checked_before_work(tmp_path):
    (tmp_path / 'taken').mkdir()
    bad = run_evaluate(tmp_path, '--methods', 'expert', '--tasks', '1', '--rollouts', '1',
                       '--out', str(tmp_path / 'taken'), timeout=60)
    assert bad.returncode == 2 and 'is a directory' in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and not list(tmp_path.rglob('*.tmp'))
    (tmp_path / 'plotfile').write_text('mine')
    bad = run_evaluate(tmp_path, '--methods', 'expert', '--tasks', '1', '--rollouts', '1',
                       '--plots', str(tmp_path / 'plotfile'), timeout=60)
    assert bad.returncode == 2 and 'expected a folder' in bad.stderr
    assert (tmp_path / 'plotfile').read_text() == 'mine'


def test_tampered_test_bag_refused(tmp_path):
    from demo_recorder.generate import main as generate

    ds = tmp_path / 'ds'
    assert generate(['--out', str(ds), '--train-tasks', '1', '--eval-demos', '1',
                     '--test-tasks', '1', '--seed', '3']) in (0, None)
    man = json.loads((ds / 'manifest.json').read_text())
    test_bag = next(b for b in man['bags'] if b['role'] == 'test')
    other = next(b for b in man['bags'] if b['role'] == 'tr')
    (mcap,), (src,) = (ds / test_bag['path']).glob('*.mcap'), (ds / other['path']).glob('*.mcap')
    mcap.write_bytes(src.read_bytes())
    bad = run_evaluate(tmp_path, '--methods', 'expert', '--data', str(ds / 'manifest.json'),
                       '--rollouts', '1', timeout=120)
    assert bad.returncode == 2 and 'does not match its sha256' in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


def test_roc_auc_is_the_pairwise_rank_statistic():
    import numpy as np

    from micrl_planner.evaluation.constraint import roc_auc

    rng = np.random.default_rng(0)
    pos, neg = rng.integers(0, 5, 30).astype(float), rng.integers(0, 5, 40).astype(float)
    pairs = np.mean([(p > n) + 0.5 * (p == n) for p in pos for n in neg])
    assert abs(roc_auc(pos, neg) - pairs) < 1e-12
    assert roc_auc([2.0, 3.0], [0.0, 1.0]) == 1.0 and roc_auc([1.0], [1.0]) == 0.5


def test_constraint_scores_of_a_cost_that_is_the_obstacle():
    """A cost network fitted to the obstacle (high inside the hull-grown box, low outside)
    scores AUC ≈ 1 and forbids almost no free cell; the networks' initial cost ≈ 0.5 / 0."""
    import numpy as np
    import torch

    from drone_sim.arena import Layout
    from micrl_planner.evaluation.constraint import constrained_cells, constraint_scores
    from micrl_planner.learning.methods import build_model, default_config, rebuild

    layout = Layout(goal=(5.0, 10.5), obstacle=(1.0, 4.5))
    cfg = default_config(fourier=4)
    theta, omega = build_model(cfg).initial()
    init = rebuild('micrl', cfg, theta, omega, layout.goal_box(), 0)
    s0 = constraint_scores(init, layout)
    assert s0['free_forbidden'] == 0.0 and 0.2 < s0['auc'] < 0.8
    lat = init.model.lattice
    inside = torch.as_tensor(constrained_cells(lat.xs, lat.ys, layout).reshape(-1))
    eta = omega.clone().requires_grad_(True)
    opt = torch.optim.Adam([eta], lr=1e-2)
    F = init.model.F
    for _ in range(150):
        c = init.model.c(eta, F).mean(dim=1)
        loss = ((c - 50.0 * inside) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    fitted = rebuild('micrl', cfg, theta, eta.detach(), layout.goal_box(), 0)
    s1 = constraint_scores(fitted, layout)
    assert s1['auc'] > 0.95 and s1['free_forbidden'] < 0.05, s1
    assert np.isfinite(s1['auc'])
    # the level: the fitted cost is high on the obstacle's cells and low on the free ones
    assert s1['obstacle_median'] > 25.0 > 5.0 > s1['free_median'], s1
    assert abs(s0['obstacle_median'] - s0['free_median']) < 5.0, s0


@pytest.mark.parametrize('protocol,mode,drawn', [('paper', 'dynamic', True),
                                                 ('paper', 'kinematic', False),
                                                 ('generalize', 'dynamic', False)])
def test_paper_figures_only_beside_what_they_measured(protocol, mode, drawn):
    """Table 1 was counted in the paper's simulator of the real drone (dynamic) from the
    demonstration starts (protocol paper): its marks appear on that chart only."""
    import matplotlib.pyplot as plt

    from micrl_planner.evaluation.report import table_figure

    row = {'sr_mean': 0.9, 'sr_std': 0.2, 'cvr_mean': 0.1, 'cvr_std': 0.05}
    results = {'protocol': protocol, 'mode': mode, 'tasks': 2,
               'methods': {'micrl': row, 'expert': row}}
    fig = table_figure(results)
    sr_ax, cvr_ax = fig.axes
    for ax in (sr_ax, cvr_ax):
        legend = ax.get_legend()
        labels = [t.get_text() for t in legend.get_texts()] if legend else []
        assert ("the paper's Table 1" in labels) is drawn
        # an interval of a rate stays inside [0, 1], and the axis shows all of it
        for line in ax.lines:
            y = np.asarray(line.get_ydata(), dtype=float)
            assert ((y >= 0) & (y <= 1)).all()
        assert ax.get_ylim() == (0.0, 1.1)
    assert [p.get_height() for p in sr_ax.patches] == [0.9, 0.9]
    plt.close(fig)
