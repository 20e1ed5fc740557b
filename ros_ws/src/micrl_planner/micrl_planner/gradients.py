"""Gradients of Appendix A.3 by occupancy measures, and their Hessian-vector products.

Pure torch / NumPy / SciPy; no ROS. Never autograd through truncated value iteration (wrong
when truncated: shared/notes/solver-measurements.md) and never dense network Hessians.

Notation: x(s, a) = r_theta(s, a) - c_eta(s, a) on the lattice, J_r = d r / d theta and
J_c = d c / d eta (S A x n) never formed (vjp / jvp instead), rho the discounted occupancy of
pi_{eta; theta} from d0, and for the demonstration set D (size D) the empirical weights
w_t = gamma^t / D at the demonstrated (s_t, a_t) (``DemoSet``).

A.3, empirical versions (each: one solve + one network vjp over S x A inputs)::

    grad_theta L = E_rho[grad r] - sum_t w_t grad r(s_t, a_t)           (grad_theta_L)
    grad_eta G   = sum_t w_t grad c(s_t, a_t) - E_rho[grad c]  (= grad_omega L)  (grad_eta_G)

Second order (Hessian-vector products; Algorithm 3 needs both). With Phi(x) = d0 . V(x),
rho = dPhi/dx, so the occupancy's tangent map drho = H_Phi dx is symmetric
(``Linearisation.tangent``, two extra sparse solves with the cached LU)::

    hess_eta_eta G . v   = sum_t w_t (grad^2 c_t) v - sum rho (grad^2 c) v + J_c^T H_Phi J_c v
    hess_theta_eta G . v = -J_r^T H_Phi (J_c v)       (v in eta-space, result in theta-space)
    hess_eta_theta G . u = -J_c^T H_Phi (J_r u)       (u in theta-space, result in eta-space)

The network's own second derivatives come from double backward (autograd), never a dense
network Hessian. The paper's A.3 expression for the eta-eta Hessian omits
the demonstration term sum_t w_t grad^2 c_t; we differentiate the empirical gradient above
exactly, so the products match finite differences of ``grad_eta_G``.

Lemma 3 (``grad_log_pi``): grad_theta log pi(a|s) = J_r^T (rho_{s,a} - rho_s), the
occupancies conditioned on (s0, a0) = (s, a) and on s0 = s.

The exact gradient of the discretised NLL (``nll_grad``) differs from the A.3 form only
through interpolation: the telescoping behind A.3 holds exactly when every demonstrated state
is a lattice point, and in expectation otherwise.

Parameters are dicts of tensors (``networks.params``) and networks are functions
f(params, inputs) (``networks.functional``); every gradient is returned as a dict.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch.func import jvp, vjp

from micrl_planner.lattice import Lattice
from micrl_planner.solver import (
    Linearisation,
    SoftSolution,
    demo_features,
    log_policy_at,
    start_distribution,
    state_features,
)

__all__ = ['DemoSet', 'weighted_grad', 'expected_grad', 'demo_grad', 'grad_theta_L',
           'grad_omega_L', 'grad_eta_G', 'hvp_eta_eta', 'hvp_theta_eta', 'hvp_eta_theta',
           'grad_log_pi', 'nll', 'nll_grad', 'tree_add', 'tree_scale', 'tree_dot']


# --------------------------------------------------------------------------------------------
# Demonstrations (the empirical side)
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class DemoSet:
    """D demonstrations stacked: states (N, 3), actions (N,) heading indices, feats (N, 6)
    network inputs, w (N,) = gamma^t / D, d0 (S,) the starts spread bilinearly, sum 1.
    """

    states: np.ndarray
    actions: np.ndarray
    feats: torch.Tensor
    w: torch.Tensor
    d0: np.ndarray
    n_demos: int

    @classmethod
    def build(cls, lat: Lattice, demos, gamma: float, dtype=torch.float32) -> 'DemoSet':
        """demos: iterable of (states (T, 3), action indices (T,)), or objects with
        ``.states`` and ``.action_indices(n)`` (drone_sim.episode.Demonstration).
        """
        pairs = []
        for d in demos:
            if hasattr(d, 'action_indices'):
                pairs.append((np.asarray(d.states, float), d.action_indices(lat.n_headings)))
            else:
                s, a = d
                pairs.append((np.asarray(s, float), np.asarray(a, np.int64)))
        if not pairs:
            raise ValueError('DemoSet needs at least one demonstration')
        D = len(pairs)
        feats, ws = [], []
        for s, a in pairs:
            f, g = demo_features(s, a, lat.n_headings, gamma, dtype)
            feats.append(f)
            ws.append(g / D)
        starts = np.stack([s[0] for s, _ in pairs])
        return cls(states=np.concatenate([s for s, _ in pairs]),
                   actions=np.concatenate([a for _, a in pairs]),
                   feats=torch.cat(feats), w=torch.cat(ws),
                   d0=start_distribution(lat, starts), n_demos=D)


# --------------------------------------------------------------------------------------------
# Small pytree helpers (dicts of tensors)
# --------------------------------------------------------------------------------------------
def tree_add(a: dict, b: dict, alpha: float = 1.0) -> dict:
    """a + alpha * b."""
    return {k: a[k] + alpha * b[k] for k in a}


def tree_scale(a: dict, s: float) -> dict:
    return {k: s * v for k, v in a.items()}


def tree_dot(a: dict, b: dict) -> torch.Tensor:
    return sum((a[k] * b[k]).sum() for k in a)


def _w(weights, like: torch.Tensor) -> torch.Tensor:
    t = weights if isinstance(weights, torch.Tensor) else torch.from_numpy(np.asarray(weights))
    return t.to(dtype=like.dtype, device=like.device)


# --------------------------------------------------------------------------------------------
# First order
# --------------------------------------------------------------------------------------------
def weighted_grad(f, p: dict, inputs: torch.Tensor, weights) -> dict:
    """grad_p sum_i weights[i] f(p, inputs)[i] (one vjp); weights shaped like f's output."""
    out, pull = vjp(lambda q: f(q, inputs), p)
    return pull(_w(weights, out))[0]


def expected_grad(f, p: dict, feats: torch.Tensor, rho) -> dict:
    """E_rho[sum_t gamma^t grad f] = sum_{s,a} rho(s, a) grad f(s, a); feats (S, A, 6)."""
    return weighted_grad(f, p, feats, rho)


def demo_grad(f, p: dict, demo: DemoSet) -> dict:
    """(1/D) sum_j sum_t gamma^t grad f(s_t^j, a_t^j)."""
    return weighted_grad(f, p, demo.feats, demo.w)


def grad_theta_L(f_r, theta: dict, feats, rho, demo: DemoSet) -> dict:
    """A.3: grad_theta L(theta, omega, D) = E_pi[sum gamma^t grad r] - (1/D) sum_j grad J_r."""
    return tree_add(expected_grad(f_r, theta, feats, rho), demo_grad(f_r, theta, demo), -1.0)


def grad_eta_G(f_c, eta: dict, feats, rho, demo: DemoSet) -> dict:
    """A.3: grad_eta G(eta; theta, D) = (1/D) sum_j grad J_c(zeta_j) - E_pi[sum gamma^t grad c]."""
    return tree_add(demo_grad(f_c, eta, demo), expected_grad(f_c, eta, feats, rho), -1.0)


#: A.3: grad_omega L equals grad_omega G (the same expression).
grad_omega_L = grad_eta_G


# --------------------------------------------------------------------------------------------
# Second order
# --------------------------------------------------------------------------------------------
def _jvp_map(f, p: dict, feats, v: dict) -> torch.Tensor:
    """J v: directional derivative of the (S, A) map f(p, feats) along v."""
    return jvp(lambda q: f(q, feats), (p,), (v,))[1]


def _to_out(a: np.ndarray, like: torch.Tensor) -> torch.Tensor:
    return torch.from_numpy(a).to(dtype=like.dtype, device=like.device)


def hvp_eta_eta(f_c, eta: dict, feats, lin: Linearisation, rho, demo: DemoSet,
                v: dict, d0=None) -> dict:
    """hess_eta_eta G(eta; theta, D) . v (eta-space), exact derivative of ``grad_eta_G``.

    lin: ``sol.linearisation()`` of the solution rho came from; d0 defaults to demo.d0 (it
    must be the d0 rho was computed from). One forward, one backward with graph and two
    double-backward passes of the network over the S x A inputs (J_c v comes from the
    double-vjp identity J v = d/dW (J^T W . v)), plus the two tangent solves.
    """
    d0 = demo.d0 if d0 is None else d0
    with torch.enable_grad():
        p = {k: t.detach().requires_grad_(True) for k, t in eta.items()}
        out = f_c(p, feats)                                  # (S, A)
        out_d = f_c(p, demo.feats)                           # (T,)
        W = (-_w(rho, out)).requires_grad_(True)
        g = torch.autograd.grad([out, out_d], list(p.values()),
                                grad_outputs=[W, _w(demo.w, out_d)], create_graph=True)
        gv = sum((gi * v[k].to(gi)).sum() for gi, k in zip(g, p, strict=True))
        (dc,) = torch.autograd.grad(gv, W, retain_graph=True)   # J_c v (S, A)
        drho = lin.tangent(d0, -dc.detach().to(torch.float64).cpu().numpy())
        h = torch.autograd.grad(gv - (_to_out(drho, out) * out).sum(), list(p.values()))
    return {k: hk.detach() for k, hk in zip(p, h, strict=True)}


def hvp_theta_eta(f_r, theta: dict, f_c, eta: dict, feats, lin: Linearisation,
                  v_eta: dict, d0) -> dict:
    """hess_theta_eta G . v_eta = -J_r^T H_Phi (J_c v_eta) (theta-space).

    This is d/dtheta of (grad_eta G . v_eta); Algorithm 3, line 5 uses it with v_eta = x(K).
    """
    dc = _jvp_map(f_c, eta, feats, v_eta)
    drho = lin.tangent(d0, dc.detach().to(torch.float64).cpu().numpy())
    g = weighted_grad(f_r, theta, feats, _to_out(drho, dc))
    return tree_scale(g, -1.0)


def hvp_eta_theta(f_r, theta: dict, f_c, eta: dict, feats, lin: Linearisation,
                  u_theta: dict, d0) -> dict:
    """hess_eta_theta G . u_theta = -J_c^T H_Phi (J_r u_theta) (eta-space)."""
    dr = _jvp_map(f_r, theta, feats, u_theta)
    drho = lin.tangent(d0, dr.detach().to(torch.float64).cpu().numpy())
    g = weighted_grad(f_c, eta, feats, _to_out(drho, dr))
    return tree_scale(g, -1.0)


# --------------------------------------------------------------------------------------------
# Lemma 3 and the likelihood
# --------------------------------------------------------------------------------------------
def conditional_occupancies(lin: Linearisation, s: int, a: int) -> tuple[np.ndarray, np.ndarray]:
    """(rho_{s,a}, rho_s) (S, A): occupancies given (s0, a0) = (s, a) and given s0 = s."""
    task = lin.task
    S, A = task.n_states, task.n_actions
    e = np.zeros(S)
    e[s] = 1.0
    rho_s = lin.occupancy(e)
    nxt = task.P[s * A + a].toarray().ravel()
    rho_sa = task.gamma * lin.occupancy(nxt)
    if not task.goal[s]:
        rho_sa[s, a] += 1.0
    return rho_sa, rho_s


def grad_log_pi(f, p: dict, feats, lin: Linearisation, s: int, a: int,
                of: str = 'reward') -> dict:
    """Lemma 3 at lattice state s, action a.

    of='reward': grad_theta log pi(a|s) = E[sum gamma^t grad r | s, a] - E[... | s];
    of='cost':   grad_omega log pi(a|s) = E[sum gamma^t grad c | s] - E[... | s, a].
    """
    rho_sa, rho_s = conditional_occupancies(lin, s, a)
    if of == 'reward':
        return weighted_grad(f, p, feats, rho_sa - rho_s)
    if of == 'cost':
        return weighted_grad(f, p, feats, rho_s - rho_sa)
    raise ValueError(f"of must be 'reward' or 'cost', got {of!r}")


def nll(sol: SoftSolution, r_fn, c_fn, demo: DemoSet) -> torch.Tensor:
    """Empirical negative log-likelihood L(theta, omega, D) = -(1/D) sum_j sum_t gamma^t
    log pi(a_t | s_t) with pi at the demonstrated (continuous) states.
    """
    lp = log_policy_at(sol, r_fn, c_fn, demo.states)
    picked = lp[np.arange(lp.shape[0]), demo.actions]
    return -(demo.w.to(lp.dtype) * picked).sum()


def nll_grad(sol: SoftSolution, f_r, theta: dict, f_c, eta: dict, demo: DemoSet,
             feats) -> tuple[dict, dict]:
    """Exact gradient of ``nll`` w.r.t. (theta, eta) on the discretised model.

    d log pi(a|s) = sum_b (1[a=b] - pi(b|s)) (dx(s, b) + gamma dV(p_{s,b})), and every dV at
    an interpolated next position is a lattice occupancy: all of them together are one
    occupancy from a signed d0 (one solve) plus a vjp at the demonstrated states.
    """
    task, lat = sol.task, sol.task.lattice
    lin = sol.linearisation()
    with torch.no_grad():
        lp = log_policy_at(sol, lambda f: f_r(theta, f), lambda f: f_c(eta, f), demo.states)
    pi = lp.exp().to(torch.float64).cpu().numpy()
    N, A = pi.shape
    coef = -pi
    coef[np.arange(N), demo.actions] += 1.0
    coef *= -demo.w.to(torch.float64).numpy()[:, None]          # d nll = sum coef (...)
    pos, blocked = lat.next_positions(demo.states)
    coef[blocked] = 0.0
    idx, w = lat.interp(pos.reshape(-1, 2))
    if task.goal_box is not None:
        w = w * (~lat.in_box(task.goal_box, pos)).reshape(-1, 1)
        inside = lat.in_box(task.goal_box, demo.states[:, :2])
        coef[inside] = 0.0
    d0 = np.zeros(task.n_states)
    np.add.at(d0, idx.ravel(), (task.gamma * coef.reshape(-1, 1) * w).ravel())
    rho = lin.occupancy(d0)                                     # signed, linear in d0
    f_demo = state_features(demo.states, lat.heading, demo.feats.dtype)
    g_r = tree_add(weighted_grad(f_r, theta, f_demo, coef), weighted_grad(f_r, theta, feats, rho))
    g_c = tree_add(weighted_grad(f_c, eta, f_demo, coef), weighted_grad(f_c, eta, feats, rho))
    return g_r, tree_scale(g_c, -1.0)
