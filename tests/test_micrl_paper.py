"""The paper's M-ICRL as a method of its own: Algorithm 1 with Algorithms 2–3, λ > 0, α > 0."""

from __future__ import annotations

import pytest
import torch

from drone_sim.arena import sample_layouts
from drone_sim.env import DroneEnv
from drone_sim.expert import demonstrate
from drone_sim.sim_config import SimConfig
from micrl_planner.learning import meta
from micrl_planner.learning import methods as M
from micrl_planner.learning.icrl import Model, Problem
from micrl_planner.learning.lattice import Lattice
from micrl_planner.learning.networks import CostNet, RewardNet, cost_config, reward_config

PAPER = dict(lower='adam', K=4, tau=5e-3, lam=1.0, alpha=0.02, implicit='cg', batch=2)


@pytest.fixture(scope='module')
def tasks():
    torch.set_num_threads(1)
    model = Model(Lattice.build(0.5), RewardNet(reward_config(hidden=(16, 16))),
                  CostNet(cost_config(hidden=(16, 16))))
    out = []
    with DroneEnv(SimConfig()) as env:
        for layout in sample_layouts(4, 21):
            demos = [demonstrate(env, layout, seed=s).demonstration() for s in range(3)]
            tr = Problem(model, layout.goal_box(), demos[:1])
            ev = Problem(model, layout.goal_box(), demos[1:], task=tr.task)
            out.append(meta.MetaTask(tr=tr, eval=ev, h=ev))
    return model, out


def test_registered_beside_the_variant():
    paper, fast = M.get('micrl-paper'), M.get('micrl')
    assert paper.trainable and paper.uses_prior and paper.learns_cost
    assert paper.label != fast.label and 'paper' in paper.label and 'Meta-SGD' in fast.label
    assert M.names().index('micrl-paper') == M.names().index('micrl') + 1


@pytest.mark.parametrize('bad, match', [
    (dict(lower='msgd', alpha=0.0, lam=0.0), 'msgd'),
    (dict(lam=0.0), 'lam'), (dict(alpha=0.0), 'alpha'), (dict(K=1), 'K')])
def test_train_refuses_what_is_not_the_paper(bad, match):
    with pytest.raises(ValueError, match=match):
        M.get('micrl-paper').check_train(meta.MetaConfig(**{**PAPER, **bad}), {})
    with pytest.raises(ValueError, match='adapt'):
        M.get('micrl-paper').check_train(meta.MetaConfig(**PAPER), {'K': 3})


def test_conjugate_gradient_solves_problem_10():
    """'cg' reaches A⁻¹b on an SPD system in n steps, and stops at negative curvature."""
    gen = torch.Generator().manual_seed(0)
    q = torch.randn(6, 6, generator=gen, dtype=torch.float64)
    a = q @ q.T + 0.5 * torch.eye(6, dtype=torch.float64)
    b = torch.randn(6, generator=gen, dtype=torch.float64)
    x = meta._conjugate_gradient(lambda v: a @ v, b, 6)
    assert torch.allclose(x, torch.linalg.solve(a, b), atol=1e-8)
    neg = -torch.eye(6, dtype=torch.float64)
    assert torch.equal(meta._conjugate_gradient(lambda v: neg @ v, b, 6), torch.zeros(6,
                                                                                  dtype=torch.float64))


def test_partial_gradient_by_cg_is_algorithm_3(tasks):
    """implicit='cg': Δω = λx with x the K − 1 conjugate-gradient steps on problem (10) at
    η̂, Δθ = ∇θL − ∇²θη G x (eqs. 8–9), all finite."""
    model, ts = tasks
    theta, omega = model.initial()
    t = ts[0]
    cfg = meta.MetaConfig(**{**PAPER, 'K': 3})
    part = meta.partial_gradient(t.tr, t.eval, theta, omega, cfg)
    _, g_theta, g_eta = t.eval.grads(theta, part.eta)
    x = meta._conjugate_gradient(lambda v: cfg.lam * v + t.tr.hvp_eta_eta(theta, part.eta, v),
                                 g_eta, cfg.K - 1)
    assert float(x.norm()) > 0
    assert torch.allclose(part.d_omega, cfg.lam * x)
    assert torch.allclose(part.d_theta, g_theta - t.tr.hvp_theta_eta(theta, part.eta, x))
    assert torch.isfinite(part.d_theta).all()


def test_meta_training_moves_the_prior_and_stays_finite(tasks):
    model, ts = tasks
    theta, omega = model.initial()
    trainer = meta.MetaTrainer(ts, theta, omega, meta.MetaConfig(**PAPER), seed=0)
    for _ in range(3):
        out = trainer.step()
        assert all(map(lambda v: v == v and abs(v) < float('inf'), out.values()))
    assert not torch.equal(trainer.theta, theta) and not torch.equal(trainer.omega, omega)


@pytest.fixture(scope='module')
def paper_prior():
    cfg = M.default_config(resolution=0.5, meta=meta.MetaConfig(**PAPER))
    theta, omega = M.build_model(cfg).initial()
    return M.Prior('micrl-paper', theta, omega, cfg)


def test_adapts_reward_and_cost_within_its_budget(paper_prior):
    """Algorithm 1 line 4: the cost moves from ω and the reward from θ (α > 0); K solver
    calls (plus the final solve), a budget b caps K at b."""
    with DroneEnv(SimConfig()) as env:
        demo = demonstrate(env, sample_layouts(1, 22)[0], seed=0).demonstration()
    model = M.adapt('micrl-paper', demo, paper_prior)
    assert model.solver_calls == PAPER['K'] + 1
    dtype = model.theta.dtype
    assert not torch.equal(model.theta, paper_prior.theta.to(dtype))
    assert not torch.equal(model.eta, paper_prior.omega.to(dtype))
    assert M.adapt('micrl-paper', demo, paper_prior, budget=2).solver_calls == 2 + 1
    assert M.effective_budget('micrl-paper', paper_prior, PAPER['K'], 0) is None
    assert M.effective_budget('micrl-paper', paper_prior, 2, 0) == 2
