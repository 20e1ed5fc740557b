"""Appendix A.3 gradients, Lemma 3 and the Hessian-vector products (issue 4, section 2).

Every gradient is checked against central finite differences of the quantity it claims to
differentiate, re-solving the soft Bellman problem at each perturbed parameter (float64,
tight tolerance), and the HVPs also against dense double-backward autograd.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from drone_sim.arena import Layout
from micrl_planner.gradients import (
    DemoSet,
    demo_grad,
    expected_grad,
    grad_eta_G,
    grad_log_pi,
    grad_theta_L,
    hvp_eta_eta,
    hvp_eta_theta,
    hvp_theta_eta,
    nll,
    nll_grad,
    tree_add,
    tree_dot,
)
from micrl_planner.lattice import Lattice
from micrl_planner.networks import CostNet, RewardNet, functional, params
from micrl_planner.solver import Task, features, occupancy, soft_solve

torch.set_num_threads(1)

LAYOUT = Layout(goal=(3.5, 10.5), obstacle=(1.0, 4.5))
GAMMA = 0.97
TOL = 1e-13
DT = torch.float64
EPS = 1e-5          # finite-difference step along a unit direction


def _random_dir(p: dict, seed: int) -> dict:
    """A random unit direction in parameter space (small steps stay off ReLU kinks)."""
    g = torch.Generator().manual_seed(seed)
    d = {k: torch.randn(v.shape, generator=g, dtype=v.dtype) for k, v in p.items()}
    n = float(tree_dot(d, d).sqrt())
    return {k: v / n for k, v in d.items()}


def _cos(a: dict, b: dict) -> float:
    return float(tree_dot(a, b) / (tree_dot(a, a).sqrt() * tree_dot(b, b).sqrt()))


class Problem:
    """Networks, lattice, task, demo; solve(theta, eta) -> (sol, rho)."""

    def __init__(self, res: float, demo_states, demo_actions):
        self.lat = Lattice.build(res)
        self.task = Task.build(self.lat, LAYOUT.goal_box(), GAMMA)
        self.feats = features(self.lat, DT)
        self.rnet = RewardNet(seed=3, dtype=DT)
        self.cnet = CostNet(seed=4, init_bias=-1.0, dtype=DT)
        self.f_r, self.f_c = functional(self.rnet), functional(self.cnet)
        self.theta, self.eta = params(self.rnet), params(self.cnet)
        self.demo = DemoSet.build(self.lat, [(demo_states, demo_actions)], GAMMA, DT)

    def solve(self, theta=None, eta=None, dense=False):
        theta = self.theta if theta is None else theta
        eta = self.eta if eta is None else eta
        r, c = self.f_r(theta, self.feats), self.f_c(eta, self.feats)
        if not dense:
            r, c = r.detach(), c.detach()
        sol = soft_solve(r, c, self.task, tol=TOL, dense=dense)
        return sol, occupancy(sol, self.task, self.demo.d0)

    def G(self, theta=None, eta=None) -> float:
        """G(eta; theta, D) = max_pi H + J_r - J_c + (1/D) sum J_c(zeta) = d0.V + demo cost."""
        eta = self.eta if eta is None else eta
        sol, _ = self.solve(theta, eta)
        dem = (self.demo.w * self.f_c(eta, self.demo.feats)).sum()
        return float(torch.as_tensor(self.demo.d0) @ sol.V + dem)

    def grad_G(self, theta=None, eta=None) -> dict:
        theta = self.theta if theta is None else theta
        eta = self.eta if eta is None else eta
        _, rho = self.solve(theta, eta)
        return grad_eta_G(self.f_c, eta, self.feats, rho, self.demo)


def _demo_path(start, moves, n=8):
    """States and actions of a kinematic flight: moves = heading indices."""
    ang = 2 * np.pi * np.arange(n) / n
    s = [np.array(start, float)]
    for a in moves[:-1]:
        s.append(s[-1] + 0.1 * np.array([np.cos(ang[a]), np.sin(ang[a]), 0.0]))
    return np.stack(s), np.asarray(moves)


@pytest.fixture(scope='module')
def small():
    """0.5 m lattice, a diagonal-then-straight flight into the goal, off the lattice points."""
    states, actions = _demo_path((3.55, 1.05, 1.0), [1] * 6 + [2] * 86)
    return Problem(0.5, states, actions)


def test_lemma3_grad_log_pi_matches_finite_differences(small):
    sol, _ = small.solve()
    lin = sol.linearisation()
    v = _random_dir(small.theta, 0)
    eps = EPS
    lp_p = small.solve(tree_add(small.theta, v, eps))[0].log_pi
    lp_m = small.solve(tree_add(small.theta, v, -eps))[0].log_pi
    theta = {k: t.clone().requires_grad_(True) for k, t in small.theta.items()}
    sol_d, _ = small.solve(theta=theta, dense=True)
    for s, a in [(30, 2), (100, 1), (200, 5)]:
        g = grad_log_pi(small.f_r, small.theta, small.feats, lin, s, a)
        fd = float(lp_p[s, a] - lp_m[s, a]) / (2 * eps)
        assert abs(float(tree_dot(g, v)) - fd) <= 1e-5 * abs(fd) + 1e-7, (s, a)
        # autograd through the exact dense solve
        gd = torch.autograd.grad(sol_d.log_pi[s, a], list(theta.values()), retain_graph=True)
        for (k, got), want in zip(g.items(), gd, strict=True):
            torch.testing.assert_close(got, want, atol=1e-9, rtol=1e-7, msg=k)
    # the cost half of Lemma 3, against finite differences in eta
    w = _random_dir(small.eta, 1)
    lp_p = small.solve(eta=tree_add(small.eta, w, eps))[0].log_pi
    lp_m = small.solve(eta=tree_add(small.eta, w, -eps))[0].log_pi
    for s, a in [(30, 2), (150, 6)]:
        g = grad_log_pi(small.f_c, small.eta, small.feats, lin, s, a, of='cost')
        fd = float(lp_p[s, a] - lp_m[s, a]) / (2 * eps)
        assert abs(float(tree_dot(g, w)) - fd) <= 1e-5 * abs(fd) + 1e-7, (s, a)


def test_grad_eta_G_is_demo_minus_expected_and_the_derivative_of_G(small):
    sol, rho = small.solve()
    g = grad_eta_G(small.f_c, small.eta, small.feats, rho, small.demo)
    # the A.3 expression, assembled by hand with plain autograd
    eta = {k: v.clone().requires_grad_(True) for k, v in small.eta.items()}
    dem = (small.demo.w * small.f_c(eta, small.demo.feats)).sum()
    exp = (rho * small.f_c(eta, small.feats)).sum()
    want = torch.autograd.grad(dem - exp, list(eta.values()))
    for (k, got), w in zip(g.items(), want, strict=True):
        torch.testing.assert_close(got, w, msg=k)
    ref = tree_add(demo_grad(small.f_c, small.eta, small.demo),
                   expected_grad(small.f_c, small.eta, small.feats, rho), -1.0)
    assert _cos(g, ref) > 1 - 1e-12
    # ... and it is the gradient of G(eta) = d0.V + demo cost (envelope theorem)
    for seed in (1, 2):
        v = _random_dir(small.eta, seed)
        eps = EPS
        fd = (small.G(eta=tree_add(small.eta, v, eps))
              - small.G(eta=tree_add(small.eta, v, -eps))) / (2 * eps)
        assert abs(float(tree_dot(g, v)) - fd) <= 1e-5 * abs(fd) + 1e-7


def test_grad_theta_L_matches_finite_differences_of_the_nll_on_lattice_points():
    """A.3's grad_theta L is exact when the demonstration sits on lattice points (0.1 m
    lattice, axis-aligned moves) and ends in the goal (the telescoping sum of A.3 needs the
    whole episode); it must equal finite differences of the NLL."""
    states, actions = _demo_path((3.45, 1.05, 1.0), [2] * 12 + [0] * 5 + [2] * 78)
    p = Problem(0.1, states, actions)
    sol, rho = p.solve()
    g = grad_theta_L(p.f_r, p.theta, p.feats, rho, p.demo)
    g_exact, _ = nll_grad(sol, p.f_r, p.theta, p.f_c, p.eta, p.demo, p.feats)
    assert _cos(g, g_exact) > 1 - 1e-9
    v = _random_dir(p.theta, 5)
    eps = EPS

    def L(theta):
        s, _ = p.solve(theta)
        return float(nll(s, lambda f: p.f_r(theta, f), lambda f: p.f_c(p.eta, f), p.demo))

    eps = 1e-4                    # |V| ~ 300 on 7,296 states: a larger step beats round-off
    fd = (L(tree_add(p.theta, v, eps)) - L(tree_add(p.theta, v, -eps))) / (2 * eps)
    assert abs(float(tree_dot(g, v)) - fd) <= 5e-5 * abs(fd) + 1e-7


def test_exact_nll_gradient_off_lattice(small):
    """Off lattice points nll_grad is exact; the A.3 form stays close (interpolation)."""
    sol, rho = small.solve()
    g_t, g_e = nll_grad(sol, small.f_r, small.theta, small.f_c, small.eta, small.demo,
                        small.feats)

    def L(theta, eta):
        s, _ = small.solve(theta, eta)
        return float(nll(s, lambda f: small.f_r(theta, f), lambda f: small.f_c(eta, f),
                         small.demo))

    eps = EPS
    for seed in (7, 8):
        vt, ve = _random_dir(small.theta, seed), _random_dir(small.eta, seed + 10)
        fd = (L(tree_add(small.theta, vt, eps), tree_add(small.eta, ve, eps))
              - L(tree_add(small.theta, vt, -eps), tree_add(small.eta, ve, -eps))) / (2 * eps)
        got = float(tree_dot(g_t, vt) + tree_dot(g_e, ve))
        assert abs(got - fd) <= 1e-5 * abs(fd) + 1e-7
    a3 = grad_theta_L(small.f_r, small.theta, small.feats, rho, small.demo)
    assert _cos(a3, g_t) > 0.9


def test_hvp_eta_eta_matches_finite_differences_and_double_backward(small):
    sol, rho = small.solve()
    lin = sol.linearisation()
    v = _random_dir(small.eta, 21)
    h = hvp_eta_eta(small.f_c, small.eta, small.feats, lin, rho, small.demo, v)
    eps = EPS
    gp = small.grad_G(eta=tree_add(small.eta, v, eps))
    gm = small.grad_G(eta=tree_add(small.eta, v, -eps))
    fd = {k: (gp[k] - gm[k]) / (2 * eps) for k in gp}
    for k in h:
        torch.testing.assert_close(h[k], fd[k], atol=1e-6, rtol=1e-4, msg=k)
    # dense exact path: double backward of G(eta) = d0.V + demo cost through the
    # differentiable solve (its gradient is grad_eta_G, its Hessian what we want)
    eta = {k: t.clone().requires_grad_(True) for k, t in small.eta.items()}
    sol_d, _ = small.solve(eta=eta, dense=True)
    G = (torch.as_tensor(small.demo.d0) @ sol_d.V
         + (small.demo.w * small.f_c(eta, small.demo.feats)).sum())
    gG = torch.autograd.grad(G, list(eta.values()), create_graph=True)
    hv = torch.autograd.grad(sum((g_ * v[k]).sum() for g_, k in zip(gG, eta, strict=True)),
                             list(eta.values()))
    for (k, got), want in zip(h.items(), hv, strict=True):
        torch.testing.assert_close(got, want, atol=1e-8, rtol=1e-6, msg=k)
    # the quadratic form along v agrees too
    assert float(tree_dot(h, v)) == pytest.approx(float(tree_dot(fd, v)), rel=1e-5)


def test_hvp_theta_eta_and_eta_theta_match_finite_differences(small):
    sol, rho = small.solve()
    lin = sol.linearisation()
    v_eta = _random_dir(small.eta, 31)
    u_th = _random_dir(small.theta, 32)
    d0 = small.demo.d0
    h_te = hvp_theta_eta(small.f_r, small.theta, small.f_c, small.eta, small.feats, lin, v_eta,
                         d0)
    h_et = hvp_eta_theta(small.f_r, small.theta, small.f_c, small.eta, small.feats, lin, u_th,
                         d0)
    eps = EPS
    gp = small.grad_G(theta=tree_add(small.theta, u_th, eps))
    gm = small.grad_G(theta=tree_add(small.theta, u_th, -eps))
    fd = {k: (gp[k] - gm[k]) / (2 * eps) for k in gp}            # hess_eta_theta . u
    for k in h_et:
        torch.testing.assert_close(h_et[k], fd[k], atol=1e-6, rtol=1e-4, msg=k)
    # exact mixed second derivative of G through the dense differentiable solve
    theta = {k: t.clone().requires_grad_(True) for k, t in small.theta.items()}
    eta = {k: t.clone().requires_grad_(True) for k, t in small.eta.items()}
    sol_d, _ = small.solve(theta, eta, dense=True)
    G = (torch.as_tensor(d0) @ sol_d.V
         + (small.demo.w * small.f_c(eta, small.demo.feats)).sum())
    gG = torch.autograd.grad(G, list(eta.values()), create_graph=True)
    hv = torch.autograd.grad(sum((g_ * v_eta[k]).sum() for g_, k in zip(gG, eta, strict=True)),
                             list(theta.values()))
    for (k, got), want in zip(h_te.items(), hv, strict=True):
        torch.testing.assert_close(got, want, atol=1e-8, rtol=1e-6, msg=k)
    # the mixed Hessian is one matrix: <u, H_te v> = <H_et u, v>
    a, b = float(tree_dot(u_th, h_te)), float(tree_dot(h_et, v_eta))
    assert a == pytest.approx(b, rel=1e-9, abs=1e-12)
    assert a == pytest.approx(float(tree_dot(fd, v_eta)), rel=1e-5)


def test_gradients_deterministic(small):
    outs = []
    for _ in range(2):
        sol, rho = small.solve()
        outs.append(grad_theta_L(small.f_r, small.theta, small.feats, rho, small.demo))
    for k in outs[0]:
        assert torch.equal(outs[0][k], outs[1][k])


def test_expert_demonstration_end_to_end():
    """A real expert flight (drone_sim's kinematic PyBullet mode and expert pilot, which share
    no code with the solver) on the 0.1 m lattice: no demonstrated move is blocked, the NLL is
    finite, and A.3's occupancy gradient agrees with the exact NLL gradient (cosine)."""
    from drone_sim.arena import sample_layouts
    from drone_sim.env import DroneEnv, SimConfig
    from drone_sim.expert import demonstrate

    layout = sample_layouts(1, 0)[0]
    ep = demonstrate(DroneEnv(SimConfig(mode='kinematic')), layout, seed=0)
    lat = Lattice.build(0.1)
    task = Task.build(lat, layout.goal_box(), 0.99)
    feats = features(lat)
    rnet, cnet = RewardNet(), CostNet()
    f_r, f_c = functional(rnet), functional(cnet)
    theta, eta = params(rnet), params(cnet)
    demo = DemoSet.build(lat, [ep.demonstration()], 0.99)
    _, blocked = lat.next_positions(demo.states)
    assert not blocked[np.arange(len(demo.actions)), demo.actions].any()
    with torch.no_grad():
        sol = soft_solve(f_r(theta, feats), f_c(eta, feats), task)
        L = float(nll(sol, rnet, cnet, demo))
    assert np.isfinite(L) and 0 < L < len(demo.actions) * np.log(8)
    rho = occupancy(sol, task, demo.d0)
    a3 = grad_theta_L(f_r, theta, feats, rho, demo)
    exact, _ = nll_grad(sol, f_r, theta, f_c, eta, demo, feats)
    assert _cos(a3, exact) > 0.999
