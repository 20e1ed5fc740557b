"""Algorithms 2–3's hyper-gradient against the exact one (Lemmas 1–2), dense float64 path.

Exact: autograd through the whole of problem (2)–(3) on the 0.5 m lattice — L the
demonstrations' discounted NLL at their continuous states, G the lower level's objective —
with the lower level (3) unrolled from ω for N gradient steps until it has converged
(step < 1e-9), the reward adaptation φ = θ − α dL(θ, η*(θ, ω; D_tr); D_tr)/dθ
differentiated through it, and the soft values from the solver's exact differentiable
path (``dense=True``). D_h = D_tr here, so that (4)–(5) are exactly the gradient of
F(θ, ω) = L(φ, η*(φ, ω; D_eval); D_eval).

The networks are B.1's with tanh in place of ReLU: Lemmas 1–2 assume a smooth G (with ReLU's
kinks gradient descent on the lower level ends in a 2-cycle and no exact optimum exists).
"""

from __future__ import annotations

import pytest
import torch

from drone_sim.arena import sample_layouts
from drone_sim.env import DroneEnv
from drone_sim.expert import demonstrate
from drone_sim.sim_config import SimConfig
from micrl_planner.learning import meta
from micrl_planner.learning import solver as sv
from micrl_planner.learning.icrl import Model, Problem
from micrl_planner.learning.lattice import Lattice
from micrl_planner.learning.networks import CostNet, RewardNet, cost_config, reward_config
from micrl_planner.learning.policy import log_policy_at

LAM, TAU, ALPHA, GAMMA = 100.0, 0.007, 0.05, 0.95
N_EXACT = 36


def _smooth(net):
    for i, layer in enumerate(net.body):
        if isinstance(layer, torch.nn.ReLU):
            net.body[i] = torch.nn.Tanh()
    return net


@pytest.fixture(scope='module')
def setup():
    torch.set_num_threads(1)
    layout = sample_layouts(1, 0)[0]
    with DroneEnv(SimConfig()) as env:
        demos = [demonstrate(env, layout, seed=s).demonstration() for s in range(3)]
    dt = torch.float64
    model = Model(Lattice.build(0.5),
                  _smooth(RewardNet(reward_config(hidden=(16, 16)), dtype=dt)),
                  _smooth(CostNet(cost_config(hidden=(16, 16)), dtype=dt)), dtype=dt)
    p_tr = Problem(model, layout.goal_box(), demos[:1], gamma=GAMMA, tol=1e-12)
    p_ev = Problem(model, layout.goal_box(), demos[1:], gamma=GAMMA, task=p_tr.task, tol=1e-12)
    theta, omega = model.initial()
    return model, p_tr, p_ev, theta, omega


def _phi(model, p, theta, eta):
    """G(η; θ, D) − J_r(D) = d0·V − Σ w_D x, exact differentiable solve (lower level)."""
    r, c = p.maps(theta, eta)
    sol = sv.soft_solve(r, c, p.task, dense=True, tol=1e-12)
    x = (r - c).masked_fill(torch.as_tensor(p.task.lattice.blocked), 0.0)
    return torch.as_tensor(p.data.d0) @ sol.V - (p.data.w * x).sum()


def _nll(model, p, theta, eta):
    """L(θ, η; D) = −Σ (γ^t/D) log π(a_t|s_t) at the continuous states, exact solve."""
    r, c = p.maps(theta, eta)
    sol = sv.soft_solve(r, c, p.task, dense=True, tol=1e-12)
    lp = log_policy_at(sol, lambda f: model.r(theta, f), lambda f: model.c(eta, f),
                          p.data.states)
    return -(p.data.g * lp[torch.arange(lp.shape[0]), torch.as_tensor(p.data.actions)]).sum()


def _lower(model, p, theta, omega, n):
    eta, step = omega, None
    for _ in range(n):
        (g,) = torch.autograd.grad(_phi(model, p, theta, eta), eta, create_graph=True)
        new = eta - TAU * (g + LAM * (eta - omega))
        step = float((new - eta).detach().norm())
        eta = new
    return eta, step


@pytest.fixture(scope='module')
def exact(setup):
    model, p_tr, p_ev, theta, omega = setup
    th = theta.clone().requires_grad_(True)
    om = omega.clone().requires_grad_(True)
    eta_tr, step_tr = _lower(model, p_tr, th, om, N_EXACT)
    (g,) = torch.autograd.grad(_nll(model, p_tr, th, eta_tr), th, create_graph=True)
    phi = th - ALPHA * g
    eta_ev, step_ev = _lower(model, p_ev, phi, om, N_EXACT)
    assert step_tr < 1e-9 and step_ev < 1e-9, 'exact lower level did not converge'
    g_th, g_om = torch.autograd.grad(_nll(model, p_ev, phi, eta_ev), (th, om))
    return torch.cat([g_th, g_om])


def _approx(setup, K, delta):
    _, p_tr, p_ev, theta, omega = setup
    cfg = meta.MetaConfig(alpha=ALPHA, lam=LAM, K=K, tau=TAU, beta=TAU, delta=delta)
    phi, _, _ = meta.adapt_reward(p_tr, theta, omega, cfg)
    hg = meta.hyper_gradient(p_tr, p_ev, p_tr, theta, omega, phi, cfg)
    return torch.cat([hg.g_theta, hg.g_omega])


def _cos(a, b):
    a, b = a.reshape(-1), b.reshape(-1)
    return float(a @ b / (a.norm() * b.norm()))


def _err(a, b):
    return float((a - b).norm() / b.norm())


@pytest.fixture(scope='module')
def best(setup):
    return _approx(setup, K=N_EXACT + 1, delta=1e-4)


def test_hypergradient_matches_exact(setup, exact, best):
    approx = best
    n_theta = setup[0].n_theta
    assert _cos(approx, exact) >= 0.99
    assert _cos(approx[:n_theta], exact[:n_theta]) >= 0.99
    assert _cos(approx[n_theta:], exact[n_theta:]) >= 0.99
    assert _err(approx, exact) < 1e-4


def test_error_shrinks_with_K(setup, exact):
    errs = [_err(_approx(setup, K=k, delta=1e-4), exact) for k in (2, 5, 12)]
    assert errs[0] > errs[1] > errs[2], errs


def test_error_shrinks_with_delta(setup, exact, best):
    errs = [_err(_approx(setup, K=N_EXACT + 1, delta=d), exact) for d in (0.3, 0.03)]
    errs.append(_err(best, exact))
    assert errs[0] > errs[1] > errs[2], errs


def test_first_order_only_is_worse(setup, exact, best):
    _, p_tr, p_ev, theta, omega = setup
    cfg = meta.MetaConfig(alpha=ALPHA, lam=LAM, K=N_EXACT + 1, tau=TAU, beta=TAU,
                          first_order_only=True)
    phi, _, _ = meta.adapt_reward(p_tr, theta, omega, cfg)
    hg = meta.hyper_gradient(p_tr, p_ev, p_tr, theta, omega, phi, cfg)
    fo = torch.cat([hg.g_theta, hg.g_omega])
    assert _err(fo, exact) > 10 * _err(best, exact)


# ---------------------------------------------------------------------- unrolled (lower msgd)
def _unrolled_exact(model, p_tr, p_ev, theta, omega, log_step, steps, weights=None):
    """F = L(θ, η(steps); D_eval) (or Σ_k weights[k−1] L(θ, η(k); D_eval)) with η(k+1) =
    η(k) − e^ℓ_k ⊙ g/rms(g) (ℓ_k: row k of a 2-D ℓ), by autograd through the exact dense
    solves (second derivatives of G through the soft Bellman solve)."""
    eta, F = omega, 0.0
    for k in range(steps):
        a = (log_step[k] if log_step.dim() == 2 else log_step).exp()
        (g,) = torch.autograd.grad(_phi(model, p_tr, theta, eta), eta, create_graph=True)
        eta = eta - a * g / g.pow(2).mean().sqrt()
        if weights is not None and weights[k]:
            F = F + weights[k] * _nll(model, p_ev, theta, eta)
    return F if weights is not None else _nll(model, p_ev, theta, eta)


@pytest.mark.parametrize('activation', ['relu', 'tanh'])
def test_unrolled_hypergradient_matches_autograd(activation):
    """The shipped procedure's settings: ReLU networks of the shipped width, λ = α = 0,
    K − 1 = 10 steps of the shipped initial step size 2.5e-3 with a spread of step sizes."""
    torch.set_num_threads(1)
    layout = sample_layouts(1, 3)[0]
    with DroneEnv(SimConfig()) as env:
        demos = [demonstrate(env, layout, seed=s).demonstration() for s in range(3)]
    dt = torch.float64
    rn, cn = RewardNet(reward_config(), dtype=dt), CostNet(cost_config(), dtype=dt)
    if activation == 'tanh':
        rn, cn = _smooth(rn), _smooth(cn)
    model = Model(Lattice.build(0.5), rn, cn, dtype=dt)
    p_tr = Problem(model, layout.goal_box(), demos[:1], gamma=0.99, tol=1e-12)
    p_ev = Problem(model, layout.goal_box(), demos[1:], gamma=0.99, task=p_tr.task, tol=1e-12)
    theta, omega = model.initial()
    gen = torch.Generator().manual_seed(0)
    log_step = (torch.log(torch.tensor(2.5e-3, dtype=dt))
                + 0.5 * torch.randn(omega.shape, generator=gen, dtype=dt))
    steps = 10
    ug = meta.unrolled_hyper_gradient(p_tr, p_ev, theta, omega, log_step, steps)

    th, om, ls = (t.clone().requires_grad_(True) for t in (theta, omega, log_step))
    F = _unrolled_exact(model, p_tr, p_ev, th, om, ls, steps)
    g_th, g_om, g_ls = torch.autograd.grad(F, (th, om, ls))
    assert abs(float(F.detach()) - ug.nll_eval) < 1e-8 * max(1.0, abs(float(F)))
    for ours, ref in ((ug.g_theta, g_th), (ug.g_omega, g_om), (ug.g_log_step, g_ls)):
        assert _cos(ours, ref) > 0.9999
        assert _err(ours, ref) < 1e-5
    # the procedure moved the cost (the check is not of a no-op)
    assert float((ug.eta - omega).norm() / omega.norm()) > 1e-3


@pytest.mark.parametrize('outer', ['every', '1,3'])
def test_per_step_sizes_and_every_step_loss_match_autograd(outer):
    """The anytime options of lower msgd: step sizes of their own for each of the K − 1 steps
    and the outer loss averaged over every step's adaptation, on shipped-width ReLU networks;
    the terms at the intermediate steps cost no solver call of D_eval's."""
    torch.set_num_threads(1)
    layout = sample_layouts(1, 3)[0]
    with DroneEnv(SimConfig()) as env:
        demos = [demonstrate(env, layout, seed=s).demonstration() for s in range(3)]
    dt = torch.float64
    model = Model(Lattice.build(0.5), RewardNet(reward_config(), dtype=dt),
                  CostNet(cost_config(), dtype=dt), dtype=dt)
    p_tr = Problem(model, layout.goal_box(), demos[:1], gamma=0.99, tol=1e-12)
    p_ev = Problem(model, layout.goal_box(), demos[1:], gamma=0.99, task=p_tr.task, tol=1e-12)
    theta, omega = model.initial()
    gen = torch.Generator().manual_seed(1)
    steps = 4
    log_step = (torch.log(torch.tensor(2.5e-3, dtype=dt))
                + torch.tensor([1.5, 0.0, -0.5, 0.5], dtype=dt)[:, None]
                + 0.5 * torch.randn((steps, omega.numel()), generator=gen, dtype=dt))
    ug = meta.unrolled_hyper_gradient(p_tr, p_ev, theta, omega, log_step, steps, outer)
    th, om, ls = (t.clone().requires_grad_(True) for t in (theta, omega, log_step))
    weights = [0.25] * 4 if outer == 'every' else [0.5, 0, 0.5, 0]
    assert meta.outer_weights(outer, steps) == weights
    F = _unrolled_exact(model, p_tr, p_ev, th, om, ls, steps, weights)
    g_th, g_om, g_ls = torch.autograd.grad(F, (th, om, ls))
    assert abs(float(F.detach()) - ug.nll_eval) < 1e-8 * max(1.0, abs(float(F.detach())))
    assert ug.g_log_step.shape == log_step.shape
    for ours, ref in ((ug.g_theta, g_th), (ug.g_omega, g_om), (ug.g_log_step, g_ls)):
        assert _cos(ours, ref) > 0.9999
        assert _err(ours, ref) < 1e-5
    # every row of the step sizes before the loss's last step gets its own gradient (none
    # after it), and the loss is not the last step's
    assert all(float(g_ls[k].norm()) > 0 for k in range(3))
    assert (float(g_ls[3].norm()) > 0) == (outer == 'every')
    last = meta.unrolled_hyper_gradient(p_tr, p_ev, theta, omega, log_step, steps, 'last')
    assert abs(last.nll_eval - ug.nll_eval) > 1e-6
    # the intermediate terms reuse D_tr's solves: one solve on D_eval, as for the last step
    calls = p_tr.counter.calls + p_ev.counter.calls
    p_tr.reset(), p_ev.reset()
    meta.unrolled_hyper_gradient(p_tr, p_ev, theta, omega, log_step, steps, outer)
    assert p_tr.counter.calls + p_ev.counter.calls - calls == steps + 1


# ------------------------------------------------- bench/hypergrad_check.py on the small case
def _bench(name):
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / 'bench' / f'{name}.py'
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_descent_check_agrees_where_the_lower_level_is_solved(setup):
    """`bench/hypergrad_check.py`'s measurement: with (3) solved (the residual of its
    gradient a millionth of its value at ω) the slope of F along Algorithm 2's direction,
    measured by finite differences, is the predicted ‖g‖ within the δ-term's error; one
    step leaves most of the residual (on this small, well-conditioned case the slope stays
    close even then: the arena's networks are where it is not, docs/results.md §18)."""
    check = _bench('hypergrad_check')
    _, p_tr, p_ev, theta, omega = setup
    solved = meta.MetaConfig(alpha=ALPHA, lam=LAM, K=N_EXACT + 1, tau=TAU, beta=TAU,
                             delta=1e-4)
    r = check.check_task(p_tr, p_ev, theta, omega, solved, [1e-4])
    assert r['residual'] < 1e-6 * r['residual_at_omega']
    assert abs(r['measured'][0] / r['predicted'] - 1) < 0.02, r
    assert abs(r['phi_measured'][0] / r['phi_predicted'] - 1) < 0.02, r
    short = check.parse_set('K=2', solved)
    r = check.check_task(p_tr, p_ev, theta, omega, short, [1e-4])
    assert r['residual'] > 0.1 * r['residual_at_omega']
