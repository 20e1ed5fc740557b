"""ICRL for one task (problem (1)) and the per-task oracle every learner here uses.

``Model``: the lattice, the reward and cost networks of ``networks.py`` as functions of flat
parameter vectors θ (P_r,) and η (P_c,), and the shared feature table F (S, A, 6).

``Problem``: one task (goal box → ``solver.Task``) with one data set D of demonstrations.
With x = r_θ − c_η it evaluates (Appendix A.3), per solver call (one soft solve + one
occupancy), at the demonstrations' start distribution d0 (S,):

    Φ(θ, η; D) = d0·V(x) − Σ_{s,a} w_D(s, a) x(s, a)

with w_D = (1/D) Σ_j Σ_t γ^t [bilinear share of s_t^j at lattice state s, a = a_t^j]
(``solver.demo_occupancy``): the demonstrations' discounted visits on the lattice the
values live on. (Evaluating x at the continuous demonstrated states instead lets the networks
raise x exactly there and lower it at the lattice points, because recorded states do not chain
exactly under the heading set: Φ then runs off to −∞ while the true NLL rises.)

whose gradients are the paper's
    ∇_θ L = E_ρ[Σ γ^t ∇_θ r] − (1/D) Σ_j ∇_θ J_r(ζ_j)                    (A.3)
    ∇_η L = ∇_η G = (1/D) Σ_j ∇_η J_c(ζ_j) − E_ρ[Σ γ^t ∇_η c]             (A.3)
since ∇ d0·V = Σ_{s,a} ρ(s, a) ∇x(s, a) (ρ the discounted occupancy). Φ is the
demonstrations' discounted negative log-likelihood L once −log π(a|s) = V(s) − Q(s, a)
telescopes along them, and G(η; θ, D) = Φ + J_r(D), so L and G share these gradients
(Appendix A.4). The Hessian–vector products ∇²_ηη G·v and ∇²_θη G·v come from the
occupancy tangent of the cached linearisation (forward mode through the MDP solve, no new
factorisation) plus the networks' own second derivatives (double backward).
The NLL that is *reported* is the exact −(1/D)Σ_j Σ_t γ^t log π(a_t|s_t) at the continuous
demonstrated states (``solver.log_policy_at``) and, per step undiscounted, ``nll_per_step``.

``icrl``: problem (1) for one task: upper level Adam on θ with ∇_θ L, lower level K − 1
gradient steps η ← η − τ[∇_η G + λ(η − ω)] per upper iteration, warm-started solves.
At the lower level's optimum with λ = 0, ∇_η L = ∇_η G = 0, so the partial ∇_θ L is the
total derivative of problem (1); with λ > 0 it is the usual first-order ICRL step.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
import torch

from micrl_planner import solver as sv
from micrl_planner.lattice import Lattice

log = logging.getLogger(__name__)


class CallCounter:
    """Solver calls spent (one soft solve + one occupancy = 1; an HVP on a cached solve = 0)."""

    def __init__(self):
        self.calls = 0


def _flat(params) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for p in params])


class Model:
    """Reward/cost networks as functions of flat vectors on one lattice.

    r(θ, F) and c(η, F) map features (..., 6) to (...). ``use_cost=False`` makes c ≡ 0
    (Meta-IRL: reward only). dtype: float64 on the dense test path, float32 otherwise.
    """

    def __init__(self, lat: Lattice, reward_net: torch.nn.Module, cost_net: torch.nn.Module,
                 dtype=torch.float32, use_cost: bool = True):
        self.lattice = lat
        self.dtype = dtype
        self.reward_net = reward_net.to(dtype)
        self.cost_net = cost_net.to(dtype)
        self.use_cost = use_cost
        self._r_shapes = [(n, p.shape) for n, p in self.reward_net.named_parameters()]
        self._c_shapes = [(n, p.shape) for n, p in self.cost_net.named_parameters()]
        self.F = sv.features(lat, dtype)                       # (S, A, 6)

    @property
    def n_theta(self) -> int:
        return sum(math.prod(s) for _, s in self._r_shapes)

    @property
    def n_eta(self) -> int:
        return sum(math.prod(s) for _, s in self._c_shapes)

    def initial(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(θ, η) of the networks as constructed (their own seeded initialisation)."""
        return (_flat(self.reward_net.parameters()).to(self.dtype),
                _flat(self.cost_net.parameters()).to(self.dtype))

    @staticmethod
    def _unflat(vec: torch.Tensor, shapes) -> dict:
        out, i = {}, 0
        for n, s in shapes:
            k = math.prod(s)
            out[n] = vec[i:i + k].reshape(s)
            i += k
        return out

    def r(self, theta: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
        p = self._unflat(theta, self._r_shapes)
        return torch.func.functional_call(self.reward_net, p, (f,))

    def c(self, eta: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
        if not self.use_cost:
            return torch.zeros(f.shape[:-1], dtype=f.dtype) + 0.0 * eta.sum()
        p = self._unflat(eta, self._c_shapes)
        return torch.func.functional_call(self.cost_net, p, (f,))


@dataclasses.dataclass(frozen=True)
class DemoSet:
    """A data set D of demonstrations as the oracle needs them.

    w (S, A) discounted lattice visits (1/D) Σ_j demo_occupancy(ζ_j), g (N,) γ^t / D weights,
    states (N, 3), actions (N,) heading indices, d0 (S,) empirical start distribution,
    steps: total number of demonstrated steps, n: number of demonstrations D.
    """

    w: torch.Tensor
    g: torch.Tensor
    states: np.ndarray
    actions: np.ndarray
    d0: np.ndarray
    steps: int
    n: int

    @classmethod
    def build(cls, lat: Lattice, demos, gamma: float, dtype=torch.float32) -> 'DemoSet':
        demos = list(demos)
        if not demos:
            raise ValueError('a data set needs at least one demonstration')
        w = torch.zeros((lat.n_states, lat.n_actions), dtype=torch.float64)
        gs, ss, aa = [], [], []
        for d in demos:
            a = d.action_indices(lat.n_headings)
            w += sv.demo_occupancy(lat, d.states, a, gamma) / len(demos)
            gs.append(sv.discounts(len(d), gamma, dtype) / len(demos))
            ss.append(d.states)
            aa.append(a)
        starts = np.stack([d.states[0] for d in demos])
        return cls(w=w.to(dtype), g=torch.cat(gs), states=np.concatenate(ss),
                   actions=np.concatenate(aa), d0=sv.start_distribution(lat, starts),
                   steps=int(sum(len(d) for d in demos)), n=len(demos))


class Problem:
    """One task with one data set: gradients and HVPs of Φ(θ, η; D) (module docstring).

    The last solution is cached (keyed on θ, η) and its V warm-starts the next solve; tol is
    the solver's relative residual (finite-difference checks want ~1e-12).
    """

    def __init__(self, model: Model, goal_box, demos, gamma: float = 0.99,
                 counter: CallCounter | None = None, task=None, tol: float = 1e-6):
        self.model = model
        self.task = task if task is not None else sv.Task.build(model.lattice, goal_box, gamma)
        self.data = DemoSet.build(model.lattice, demos, self.task.gamma, model.dtype)
        self.counter = counter or CallCounter()
        self.tol = tol
        self._key = None
        self._sol = None
        self._rho = None
        self._V = None

    # -- solving -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the cached solution and warm start: what follows depends on its inputs only
        (trainers call this per task step, so a resumed run repeats an uninterrupted one)."""
        self._key = self._sol = self._rho = self._V = None

    def maps(self, theta, eta) -> tuple[torch.Tensor, torch.Tensor]:
        """r (S, A), c (S, A) on the lattice."""
        F = self.model.F
        return self.model.r(theta, F), self.model.c(eta, F)

    def solve(self, theta: torch.Tensor, eta: torch.Tensor):
        """(SoftSolution, ρ (S, A)) at (θ, η); one solver call unless cached."""
        key = (theta.detach().clone(), eta.detach().clone())
        if self._key is not None and torch.equal(key[0], self._key[0]) \
                and torch.equal(key[1], self._key[1]):
            return self._sol, self._rho
        with torch.no_grad():
            r, c = self.maps(theta, eta)
        sol = sv.soft_solve(r, c, self.task, V0=self._V, tol=self.tol)
        rho = sv.occupancy(sol, self.task, self.data.d0)
        self.counter.calls += 1
        self._key, self._sol, self._rho, self._V = key, sol, rho, sol.V
        return sol, rho

    def _surrogate(self, theta, eta, rho) -> torch.Tensor:
        """Σ (ρ − w_D) x(F), with ρ held fixed; its gradient is ∇Φ."""
        r, c = self.maps(theta, eta)
        x = (r - c).masked_fill(torch.as_tensor(self.model.lattice.blocked), 0.0)
        return ((rho.to(x.dtype) - self.data.w) * x).sum()

    def grads(self, theta, eta) -> tuple[float, torch.Tensor, torch.Tensor]:
        """(L, ∇_θ L (P_r,), ∇_η L (P_c,)) of the exact discounted NLL at (θ, η).

        L = −Σ_j Σ_t (γ^t/D) log π(a_t | s_t) at the continuous demonstrated states
        (``solver.log_policy_at``). Its gradient: the direct part through x at s_t and the
        interpolated V, plus, for u = ∂L/∂V (S,), Σ ρ_u ∇x with ρ_u = occupancy(u) — the
        envelope term ∂V/∂x = (I − γP_π)^-1 π (Lemma 3 at continuous states). One solver call.
        """
        sol, _ = self.solve(theta, eta)
        th = theta.detach().requires_grad_(True)
        et = eta.detach().requires_grad_(True)
        d = self.data
        with torch.enable_grad():
            V = sol.V.detach().clone().requires_grad_(True)
            sv_ = dataclasses.replace(sol, V=V)
            lp = sv.log_policy_at(sv_, lambda f: self.model.r(th, f),
                                  lambda f: self.model.c(et, f), d.states)
            lp = lp[torch.arange(lp.shape[0]), torch.as_tensor(d.actions)]
            loss = -(d.g * lp).sum()
            g_t, g_e, u = torch.autograd.grad(loss, (th, et, V), allow_unused=True)
            rho_u = torch.as_tensor(sol.linearisation().occupancy(u.detach()),
                                    dtype=self.model.dtype)
            r, c = self.maps(th, et)
            x = (r - c).masked_fill(torch.as_tensor(self.model.lattice.blocked), 0.0)
            h_t, h_e = torch.autograd.grad((rho_u * x).sum(), (th, et), allow_unused=True)
        g_e = torch.zeros_like(et) if g_e is None else g_e
        h_e = torch.zeros_like(et) if h_e is None else h_e
        return float(loss.detach()), (g_t + h_t).detach(), (g_e + h_e).detach()

    def grad_eta(self, theta, eta) -> torch.Tensor:
        """∇_η G(η; θ, D) = (1/D)Σ_j ∇_η J_c(ζ_j) − E_ρ[Σ γ^t ∇_η c] (A.3), on the lattice
        (the demonstrations' visits w_D). One solver call (shared with ``grads``)."""
        _, rho = self.solve(theta, eta)
        et = eta.detach().requires_grad_(True)
        with torch.enable_grad():
            s = self._surrogate(theta.detach(), et, rho)
            (g,) = torch.autograd.grad(s, et, allow_unused=True)
        return torch.zeros_like(et) if g is None else g.detach()

    def G(self, theta, eta) -> float:
        """G(η; θ, D) − J_r(D) = d0·V − Σ w_D x (the lower level's objective, up to a
        constant in η)."""
        sol, _ = self.solve(theta, eta)
        with torch.no_grad():
            r, c = self.maps(theta, eta)
            x = (r - c).masked_fill(torch.as_tensor(self.model.lattice.blocked), 0.0)
            return float(torch.as_tensor(self.data.d0, dtype=sol.V.dtype) @ sol.V) \
                - float((self.data.w * x).sum())

    def _drho(self, theta, eta, v) -> torch.Tensor:
        """Occupancy tangent dρ (S, A) along the cost direction v (P_c,): dx = −J_c v."""
        sol, _ = self.solve(theta, eta)
        F = self.model.F
        _, dc = torch.func.jvp(lambda e: self.model.c(e, F), (eta.detach(),), (v.detach(),))
        dx = (-dc).masked_fill(torch.as_tensor(self.model.lattice.blocked), 0.0)
        drho = sol.linearisation().tangent(self.data.d0, dx.detach())
        return torch.as_tensor(drho, dtype=self.model.dtype)

    def hvp_eta_eta(self, theta, eta, v) -> torch.Tensor:
        """∇²_ηη G(η; θ, D)·v (P_c,): ∇_η Σ dρ x  +  ∇_η(∇_η surrogate · v) (ρ fixed)."""
        _, rho = self.solve(theta, eta)
        drho = self._drho(theta, eta, v)
        et = eta.detach().requires_grad_(True)
        th = theta.detach()
        with torch.enable_grad():
            s = self._surrogate(th, et, rho)
            (g,) = torch.autograd.grad(s, et, create_graph=True)
            inner = (g * v.detach()).sum()
            r, c = self.maps(th, et)
            t1 = (drho * (r - c).masked_fill(torch.as_tensor(self.model.lattice.blocked),
                                             0.0)).sum()
            (h,) = torch.autograd.grad(inner + t1, et)
        return h.detach()

    def hvp_theta_eta(self, theta, eta, v) -> torch.Tensor:
        """∇²_θη G(η; θ, D)·v (P_r,) = ∇_θ Σ dρ r_θ (r depends on θ only, c on η only)."""
        drho = self._drho(theta, eta, v)
        th = theta.detach().requires_grad_(True)
        with torch.enable_grad():
            r = self.model.r(th, self.model.F)
            r = r.masked_fill(torch.as_tensor(self.model.lattice.blocked), 0.0)
            (h,) = torch.autograd.grad((drho * r).sum(), th)
        return h.detach()

    # -- reporting ---------------------------------------------------------------------------
    def nll(self, theta, eta, per_step: bool = True) -> float:
        """Exact NLL of the data at their continuous states: mean −log π per step
        (per_step) or −(1/D) Σ_j Σ_t γ^t log π (discounted, problem (1)'s L)."""
        sol, _ = self.solve(theta, eta)
        with torch.no_grad():
            lp = sv.log_policy_at(sol, lambda f: self.model.r(theta, f),
                                  lambda f: self.model.c(eta, f), self.data.states)
            lp = lp[torch.arange(lp.shape[0]), torch.as_tensor(self.data.actions)]
        if per_step:
            return float(-lp.mean())
        return float(-(self.data.g * lp).sum())


@dataclasses.dataclass(frozen=True)
class IcrlConfig:
    """ICRL (problem (1)) step sizes.

    iterations: upper-level iterations (each: K − 1 lower steps sharing the upper step's
    solve, so K − 1 solver calls when K ≥ 2).
    lr_theta: Adam step of the upper level; tau: lower-level step (Adam on η when
    lower='adam', plain GD otherwise); lam: proximal weight λ towards the prior ω.
    """

    iterations: int = 100
    K: int = 2
    lr_theta: float = 5e-3
    tau: float = 5e-3
    lam: float = 0.0
    lower: str = 'adam'

    def __post_init__(self):
        if self.K < 2:
            raise ValueError('ICRL needs K ≥ 2 (at least one lower-level step)')
        if self.lower not in ('adam', 'gd'):
            raise ValueError(f"lower must be 'adam' or 'gd', got {self.lower!r}")


def icrl(problem: Problem, theta: torch.Tensor, omega: torch.Tensor, cfg: IcrlConfig,
         budget: int | None = None, callback=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Problem (1) on one task from (θ, ω); returns (θ, η) after ``cfg.iterations`` upper
    iterations or once ``budget`` solver calls are spent (whichever comes first).

    Iteration: for k < K − 1: (Φ, g_θ, g_η) at (θ, η); η ← η − τ(g_η + λ(η − ω)); on the last
    lower step θ takes its Adam step with the same solve's g_θ (the upper-level gradient at
    the lower level's current iterate).
    """
    from micrl_planner.meta import _Adam

    theta = theta.detach().clone()
    eta = omega.detach().clone()
    opt_t = _Adam(theta.numel(), cfg.lr_theta, theta.dtype)
    opt_e = _Adam(eta.numel(), cfg.tau, eta.dtype)
    start = problem.counter.calls
    for n in range(cfg.iterations):
        for k in range(cfg.K - 1):
            if budget is not None and problem.counter.calls - start >= budget:
                return theta, eta
            phi, g_t, _ = problem.grads(theta, eta)
            g_e = problem.grad_eta(theta, eta) + cfg.lam * (eta - omega)
            eta = opt_e.step(eta, g_e) if cfg.lower == 'adam' else eta - cfg.tau * g_e
            if k == cfg.K - 2:
                theta = opt_t.step(theta, g_t)
        if callback is not None:
            callback(n, phi)
    return theta, eta
