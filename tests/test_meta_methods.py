"""The uniform adaptation interface evaluation uses, and the shipped priors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from drone_sim.arena import sample_layouts
from drone_sim.env import DroneEnv
from drone_sim.episode import Demonstration, goal_box_of
from drone_sim.expert import demonstrate
from drone_sim.sim_config import SimConfig
from micrl_planner.learning import methods as M
from micrl_planner.learning.checkpoint import CheckpointError


@pytest.fixture(scope='module')
def demo():
    torch.set_num_threads(1)
    layout = sample_layouts(1, 7)[0]
    with DroneEnv(SimConfig()) as env:
        return demonstrate(env, layout, seed=0).demonstration()


@pytest.fixture(scope='module')
def prior():
    cfg = M.default_config(resolution=0.5)
    theta, omega = M.build_model(cfg).initial()
    return M.Prior('micrl', theta, omega, cfg)


@pytest.mark.parametrize('method', ['micrl', 'meta-irl', 'icrl-pre', 'icrl'])
def test_adapt_interface(demo, prior, method):
    p = prior if method != 'icrl' else None
    cfg = prior.config if method == 'icrl' else None
    model = M.adapt(method, demo, p, budget=3, seed=0, config=cfg)
    probs = model.policy(demo.states[:7])
    assert probs.shape == (7, 8) and np.allclose(probs.sum(1), 1.0)
    assert (probs >= 0).all()
    ny, nx = model.model.lattice.shape
    assert model.reward_map().shape == (ny, nx) and model.cost_map('mean').shape == (ny, nx)
    assert model.model.lattice.resolution == M.POLICY_RESOLUTION
    assert model.solver_calls >= 2 and model.adapt_seconds >= 0.0
    if method.startswith('icrl'):
        assert model.solver_calls <= 3 + 1
    if method == 'meta-irl':
        assert np.nanmax(np.abs(model.cost_map())) == 0.0
    x0, x1, y0, y1 = model.map_extent()
    assert x0 < x1 and y0 < y1


def test_same_seed_same_model(demo, prior):
    a = M.adapt('micrl', demo, prior, seed=0)
    b = M.adapt('micrl', demo, prior, seed=0)
    assert torch.equal(a.theta, b.theta) and torch.equal(a.eta, b.eta)


def test_goal_rule_without_layout(demo):
    bare = Demonstration(states=demo.states, actions=demo.actions, layout=None)
    x0, x1, y0, y1 = goal_box_of(bare)
    end = demo.states[-1, :2] + 0.1 * demo.actions[-1, :2]
    assert x0 <= end[0] <= x1 and y0 <= end[1] <= y1
    assert demo.layout.in_goal(*end)
    gx0, gx1, gy0, gy1 = demo.layout.goal_box()
    assert abs((x0 + x1) / 2 - (gx0 + gx1) / 2) < 0.75


def test_unknown_method(demo, prior):
    with pytest.raises(ValueError, match='unknown method'):
        M.adapt('bc', demo, prior)


@pytest.mark.parametrize('method', ['micrl', 'icrl-pre', 'meta-irl'])
def test_shipped_priors_load_safely(method):
    path = M.DATA_DIR / f'{method}.pt'
    if not path.is_file():
        pytest.fail(f'{path} is not shipped')
    assert path.stat().st_size < 1_000_000
    prior = M.load_default_prior(method)
    assert prior.method == method and prior.config['n_headings'] == 8
    model = M.build_model(prior.config, use_cost=method != 'meta-irl')
    assert prior.theta.shape == (model.n_theta,) and prior.omega.shape == (model.n_eta,)
    assert M.load_default_prior('icrl') is None


def test_missing_prior_message(tmp_path):
    with pytest.raises(CheckpointError, match='no such'):
        M.Prior.load(tmp_path / 'none.pt')


def test_effective_budget(prior):
    """A budget that does not cut an ICRL run short is no budget (one cache key)."""
    full = M.icrl_config(prior.config).iterations
    assert M.effective_budget('icrl', None, full, 0) is None
    assert M.effective_budget('icrl-pre', prior, full + 5, 0) is None
    assert M.effective_budget('icrl', None, 3, 0) == 3
    assert M.effective_budget('micrl', prior, M.adapt_config(prior.config).K, 0) is None
    assert M.effective_budget('micrl', prior, 1, 0) == 1
    assert M.effective_budget('meta-irl', prior, 1, 0) is None
    assert M.effective_budget('icrl', None, None, 0) is None


def test_budget_caps_micrl(demo, prior):
    """budget b: at most b solver calls for M-ICRL's adaptation (plus the final solve)."""
    assert M.adapt('micrl', demo, prior, budget=1).solver_calls == 1 + 1
    assert M.adapt('micrl', demo, prior, budget=50).solver_calls == 2 + 1    # its K is 2


@pytest.fixture(scope='module')
def msgd_prior():
    """A prior of the shipped kind (lower 'msgd': 5 learned-step cost steps) on 0.5 m."""
    from micrl_planner.learning.meta import MetaConfig

    cfg = M.default_config(resolution=0.5, meta=MetaConfig(lower='msgd', K=6, tau=2e-2,
                                                           alpha=0.0, lam=0.0))
    theta, omega = M.build_model(cfg).initial()
    gen = torch.Generator().manual_seed(3)
    log_step = float(np.log(2e-2)) + 0.3 * torch.randn(omega.shape, generator=gen)
    return M.Prior('micrl', theta, omega, cfg, log_step=log_step)


def test_msgd_adapts_as_trained_within_budget(demo, msgd_prior, tmp_path):
    """The stored procedure runs unchanged: its K − 1 steps with its learned step sizes (the
    reward kept at θ); a budget b < K − 1 takes the first b of them; saved and loaded, the
    prior adapts to the same model."""
    from micrl_planner.learning import meta
    from micrl_planner.learning.icrl import Problem

    full = M.adapt('micrl', demo, msgd_prior)
    assert full.solver_calls == 5 + 1
    assert torch.equal(full.theta, msgd_prior.theta)
    model = M.build_model(msgd_prior.config)
    ref, _, _ = meta.msgd_lower(Problem(model, goal_box_of(demo), [demo]), msgd_prior.theta,
                                msgd_prior.omega, msgd_prior.log_step, 5)
    assert torch.allclose(full.eta, ref)
    assert not torch.allclose(full.eta, msgd_prior.omega)
    assert M.adapt('micrl', demo, msgd_prior, budget=3).solver_calls == 3 + 1
    assert M.effective_budget('micrl', msgd_prior, 5, 0) is None
    assert M.effective_budget('micrl', msgd_prior, 100, 0) is None
    assert M.effective_budget('micrl', msgd_prior, 3, 0) == 3
    msgd_prior.save(tmp_path / 'p.pt')
    back = M.Prior.load(tmp_path / 'p.pt')
    assert torch.equal(back.log_step, msgd_prior.log_step)
    assert torch.equal(M.adapt('micrl', demo, back).eta, full.eta)


def test_per_step_sizes_adapt_by_their_own_rows_and_anytime_reuses_the_solves(
        demo, msgd_prior, tmp_path):
    """A prior with per-step sizes ℓ (K − 1, P_c) takes row k at step k; a wrong number of
    rows is refused when the prior is loaded; ``adapt_anytime`` yields, budget after budget,
    exactly the models ``adapt`` makes at each, the later paying only the calls between."""
    import dataclasses

    from micrl_planner.learning import meta
    from micrl_planner.learning.icrl import Problem

    mcfg = dataclasses.replace(M.meta_config(msgd_prior.config), step_sizes='per-step',
                               outer_loss='every')
    cfg = dict(msgd_prior.config, meta=dataclasses.asdict(mcfg))
    rows = msgd_prior.log_step.expand(5, -1) + torch.tensor([1.0, 0, -0.5, 0.3, 0])[:, None]
    p = M.Prior('micrl', msgd_prior.theta, msgd_prior.omega, cfg, log_step=rows.clone())
    one = M.adapt('micrl', demo, p, budget=1)
    prob = Problem(M.build_model(cfg), goal_box_of(demo), [demo])
    g = prob.grad_eta(p.theta, p.omega)
    first = p.omega - rows[0].exp() * g / g.pow(2).mean().sqrt()
    assert torch.allclose(one.eta, first)
    shared = M.adapt('micrl', demo, msgd_prior, budget=1)
    assert not torch.allclose(one.eta, shared.eta)
    models = list(M.adapt_anytime('micrl', demo, p, (1, 3, None)))
    assert [m.solver_calls for m in models] == [1 + 1, 3 + 1, 5 + 1]
    for m, b in zip(models, (1, 3, None), strict=True):
        alone = M.adapt('micrl', demo, p, budget=b)
        assert torch.equal(m.eta, alone.eta) and m.solver_calls == alone.solver_calls
    p.save(tmp_path / 'p.pt')
    assert torch.equal(M.Prior.load(tmp_path / 'p.pt').log_step, p.log_step)
    M.Prior('micrl', p.theta, p.omega, cfg, log_step=rows[:4].clone()).save(tmp_path / 'q.pt')
    with pytest.raises(CheckpointError, match=r'log_step .*\(4, .*needs \(5, '):
        M.Prior.load(tmp_path / 'q.pt')
    with pytest.raises(ValueError, match='options of lower msgd'):
        meta.MetaConfig(step_sizes='per-step')


def test_msgd_prior_needs_its_step_sizes(msgd_prior):
    with pytest.raises(CheckpointError, match='log_step'):
        M.Prior('micrl', msgd_prior.theta, msgd_prior.omega, msgd_prior.config)
    with pytest.raises(CheckpointError, match='does not match'):
        M.Prior('micrl', msgd_prior.theta, msgd_prior.omega, msgd_prior.config,
                log_step=msgd_prior.log_step[:-1])


def test_msgd_refine_spends_a_larger_budget(demo, msgd_prior):
    """config['refine']: calls beyond the learned steps go on solving (3) by Adam; the
    learned steps come first, so a budget within them adapts as without refinement."""
    cfg = dict(msgd_prior.config, refine={'tau': 5e-3})
    p = M.Prior('micrl', msgd_prior.theta, msgd_prior.omega, cfg, log_step=msgd_prior.log_step)
    assert M.adapt('micrl', demo, p, budget=9).solver_calls == 9 + 1
    assert torch.equal(M.adapt('micrl', demo, p, budget=3).eta,
                       M.adapt('micrl', demo, msgd_prior, budget=3).eta)
    assert not torch.equal(M.adapt('micrl', demo, p, budget=9).eta,
                           M.adapt('micrl', demo, msgd_prior).eta)
    assert M.effective_budget('micrl', p, 100, 0) == 100


def test_msgd_refine_with_a_reward_step_runs_icrl_from_the_adapted_point(demo, msgd_prior):
    """refine['lr_theta'] > 0: the calls beyond the learned steps run ICRL (problem (1)) from
    (θ, η̂): the reward moves too, the budget is kept, and the learned steps come first."""
    from micrl_planner.learning.icrl import IcrlConfig, Problem, icrl
    from micrl_planner.learning.meta import msgd_lower

    ref = {'tau': 5e-3, 'lr_theta': 5e-3}
    p = M.Prior('micrl', msgd_prior.theta, msgd_prior.omega,
                dict(msgd_prior.config, refine=ref), log_step=msgd_prior.log_step)
    out = M.adapt('micrl', demo, p, budget=9)
    assert out.solver_calls == 9 + 1
    assert not torch.equal(out.theta, msgd_prior.theta)
    problem = Problem(M.build_model(p.config), goal_box_of(demo), [demo])
    eta, _, _ = msgd_lower(problem, p.theta, p.omega, p.log_step, 5)
    th, et = icrl(problem, p.theta, eta, IcrlConfig(iterations=4, lr_theta=5e-3, tau=5e-3),
                  budget=4)
    assert torch.allclose(out.theta, th) and torch.allclose(out.eta, et)


def test_the_shipped_anytime_prior_is_trained_for_every_step(demo):
    """micrl-anytime.pt (docs/results.md §19): per-step sizes, an outer loss over every step;
    it adapts at 1, 3 and its 10 steps in turn, each a prefix of the next."""
    from micrl_planner.learning.prior import DATA_DIR

    p = M.load_prior(DATA_DIR / 'micrl-anytime.pt')
    mcfg = M.meta_config(p.config)
    assert p.method == 'micrl' and mcfg.step_sizes == 'per-step' and mcfg.outer_loss == 'every'
    assert p.log_step.shape == (mcfg.K - 1, p.omega.numel()) == (10, p.omega.numel())
    assert not torch.equal(p.log_step[0], p.log_step[-1])
    models = list(M.adapt_anytime('micrl', demo, p, (1, 3, None)))
    assert [m.solver_calls for m in models] == [1 + 1, 3 + 1, 10 + 1]
    assert not torch.equal(models[0].eta, models[2].eta)


def test_an_icrl_pre_file_from_the_initialisation_flies_icrl(demo, tmp_path):
    """`bench/make_prior.py --from init --seed S --icrl-lr A --plan K,M` writes ICRL's own start
    under seed S: at ICRL's step the adaptation is ICRL's, bit for bit, planned with (K, M);
    the start of another seed is another adaptation."""
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / 'bench' / 'make_prior.py'
    spec = importlib.util.spec_from_file_location('make_prior', path)
    make_prior = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_prior)
    files = {}
    for seed in (2, 0):
        files[seed] = tmp_path / f'init{seed}.pt'
        assert make_prior.main(['--from', 'init', '--seed', str(seed), '--out',
                                str(files[seed]), '--icrl-lr', '5e-3', '--plan', '1,0']) == 0
    icrl = M.adapt('icrl', demo, None, budget=3, seed=2)
    same = M.adapt('icrl-pre', demo, M.load_prior(files[2]), budget=3, seed=2)
    other = M.adapt('icrl-pre', demo, M.load_prior(files[0]), budget=3, seed=2)
    assert torch.equal(icrl.theta, same.theta) and torch.equal(icrl.eta, same.eta)
    assert (same.cost_weight, same.margin) == (1.0, 0.0)
    assert not torch.equal(icrl.eta, other.eta)
