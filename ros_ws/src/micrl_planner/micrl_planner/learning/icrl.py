"""ICRL for one task (problem (1)) and the per-task oracle every learner here uses.

``Model``: the lattice, the reward and cost networks of ``networks.py`` as functions of flat
parameter vectors θ (P_r,) and η (P_c,), and the shared feature table F (S, A, 6).

``Problem``: one task (goal box → ``solver.Task``) with one data set D of demonstrations
(``gradients.DemoSet``: lattice visits w_D for Φ / G, continuous states for the NLL).
Per solver call (one soft solve + one occupancy, cached) it evaluates the oracle of
Appendix A.3 by delegating to ``gradients.py``, the one implementation of that mathematics
(see its docstring for the equations): with x = r_θ − c_η and d0 the demonstrations' start
distribution (S,),

    Φ(θ, η; D) = d0·V(x) − Σ_{s,a} w_D(s, a) x(s, a) = G(η; θ, D) − J_r(D)     (``G``)
    ∇_η G = (1/D) Σ_j ∇_η J_c(ζ_j) − E_ρ[Σ γ^t ∇_η c]          (A.3, ``grad_eta``)
    ∇²_ηη G·v, ∇²_θη G·v by the occupancy tangent of the cached linearisation plus the
    networks' own second derivatives (``hvp_eta_eta``, ``hvp_theta_eta``)

and the upper level's L is the exact −(1/D)Σ_j Σ_t γ^t log π(a_t|s_t) at the continuous
demonstrated states (``policy.log_policy_at``) with its exact gradient, the envelope term
included (``grads``; reported by ``nll``, per step undiscounted by default).

``icrl``: problem (1) for one task: upper level Adam on θ with ∇_θ L, lower level K − 1
gradient steps η ← η − τ[∇_η G + λ(η − ω)] per upper iteration, warm-started solves.
At the lower level's optimum with λ = 0, ∇_η L = ∇_η G = 0, so the partial ∇_θ L is the
total derivative of problem (1); with λ > 0 it is the usual first-order ICRL step.
"""

from __future__ import annotations

import logging
import math

import torch

from micrl_planner.learning import gradients as gr
from micrl_planner.learning import solver as sv
from micrl_planner.learning.features import features
from micrl_planner.learning.gradients import DemoSet
from micrl_planner.learning.lattice import Lattice
from micrl_planner.learning.settings import IcrlConfig  # noqa: F401  (re-exported)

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
        self.F = features(lat, dtype)                       # (S, A, 6)
        self.nets = gr.LatticeNets.build(self.r, self.c, lat, self.F)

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


class Problem:
    """One task with one data set: gradients and HVPs of Φ(θ, η; D) (module docstring).

    The last ``KEEP`` solutions are cached (keyed on θ, η) and the newest V warm-starts the
    next solve; tol is the solver's relative residual (finite-difference checks want ~1e-12).
    """

    KEEP = 32

    def __init__(self, model: Model, goal_box, demos, gamma: float = 0.99,
                 counter: CallCounter | None = None, task=None, tol: float = 1e-6):
        self.model = model
        self.task = task if task is not None else sv.Task.build(model.lattice, goal_box, gamma)
        self.data = DemoSet.build(model.lattice, demos, self.task.gamma, model.dtype)
        self.counter = counter or CallCounter()
        self.tol = tol
        self._solved: list = []    # [(θ, η, SoftSolution, ρ)], newest last
        self._V = None

    # -- solving -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the cached solution and warm start: what follows depends on its inputs only
        (trainers call this per task step, so a resumed run repeats an uninterrupted one)."""
        self._solved = []
        self._V = None

    def maps(self, theta, eta) -> tuple[torch.Tensor, torch.Tensor]:
        """r (S, A), c (S, A) on the lattice."""
        F = self.model.F
        return self.model.r(theta, F), self.model.c(eta, F)

    def solve(self, theta: torch.Tensor, eta: torch.Tensor):
        """(SoftSolution, ρ (S, A)) at (θ, η); one solver call unless one of the last
        ``KEEP`` solutions is at exactly (θ, η) (the unrolled lower level's backward pass
        revisits its iterates)."""
        for th, et, sol, rho in reversed(self._solved):
            if torch.equal(th, theta.detach()) and torch.equal(et, eta.detach()):
                return sol, rho
        with torch.no_grad():
            r, c = self.maps(theta, eta)
        sol = sv.soft_solve(r, c, self.task, V0=self._V, tol=self.tol)
        rho = sv.occupancy(sol, self.task, self.data.d0)
        self.counter.calls += 1
        self._solved = [*self._solved[1 - self.KEEP:],
                        (theta.detach().clone(), eta.detach().clone(), sol, rho)]
        self._V = sol.V
        return sol, rho

    def grads(self, theta, eta) -> tuple[float, torch.Tensor, torch.Tensor]:
        """(L, ∇_θ L (P_r,), ∇_η L (P_c,)) of the exact discounted NLL at (θ, η).

        L = −Σ_j Σ_t (γ^t/D) log π(a_t | s_t) at the continuous demonstrated states
        (``policy.log_policy_at``). Its gradient: the direct part through x at s_t and the
        interpolated V, plus, for u = ∂L/∂V (S,), Σ ρ_u ∇x with ρ_u = occupancy(u) — the
        envelope term ∂V/∂x = (I − γP_π)^-1 π (Lemma 3 at continuous states). One solver call.
        (``gradients.nll_grad``.)
        """
        sol, _ = self.solve(theta, eta)
        return gr.nll_grad(sol, self.model.nets, theta, eta, self.data)

    def grads_on(self, source: 'Problem', theta, eta) -> tuple[float, torch.Tensor, torch.Tensor]:
        """``grads`` of this problem's data on ``source``'s solve at (θ, η): one task's D_tr
        and D_eval share the model and the task, hence the soft solution; no call of its own."""
        if source.model is not self.model or source.task is not self.task:
            raise ValueError('grads_on needs a problem of the same model and task')
        sol, _ = source.solve(theta, eta)
        return gr.nll_grad(sol, self.model.nets, theta, eta, self.data)

    def grad_eta(self, theta, eta) -> torch.Tensor:
        """∇_η G(η; θ, D) = (1/D)Σ_j ∇_η J_c(ζ_j) − E_ρ[Σ γ^t ∇_η c] (A.3), on the lattice
        (the demonstrations' visits w_D). One solver call (shared with ``grads``).
        (``gradients.grad_eta_G``.)"""
        _, rho = self.solve(theta, eta)
        return gr.grad_eta_G(self.model.nets, theta, eta, rho, self.data)

    def G(self, theta, eta) -> float:
        """G(η; θ, D) − J_r(D) = d0·V − Σ w_D x (the lower level's objective, up to a
        constant in η). (``gradients.phi``.)"""
        sol, _ = self.solve(theta, eta)
        return gr.phi(self.model.nets, sol, theta, eta, self.data)

    def hvp_eta_eta(self, theta, eta, v) -> torch.Tensor:
        """∇²_ηη G(η; θ, D)·v (P_c,) on the cached solve (``gradients.hvp_eta_eta``)."""
        sol, rho = self.solve(theta, eta)
        return gr.hvp_eta_eta(self.model.nets, theta, eta, sol.linearisation(), rho,
                              self.data, v)

    def hvp_eta_pair(self, theta, eta, v) -> tuple[torch.Tensor, torch.Tensor]:
        """(∇²_ηη G·v (P_c,), ∇²_θη G·v (P_r,)) on the cached solve, one shared occupancy
        tangent (``gradients.hvp_eta_pair``)."""
        sol, rho = self.solve(theta, eta)
        return gr.hvp_eta_pair(self.model.nets, theta, eta, sol.linearisation(), rho,
                               self.data, v)

    def hvp_theta_eta(self, theta, eta, v) -> torch.Tensor:
        """∇²_θη G(η; θ, D)·v (P_r,) on the cached solve (``gradients.hvp_theta_eta``)."""
        sol, _ = self.solve(theta, eta)
        return gr.hvp_theta_eta(self.model.nets, theta, eta, sol.linearisation(),
                                self.data.d0, v)

    # -- reporting ---------------------------------------------------------------------------
    def nll(self, theta, eta, per_step: bool = True) -> float:
        """Exact NLL of the data at their continuous states: mean −log π per step
        (per_step) or −(1/D) Σ_j Σ_t γ^t log π (discounted, problem (1)'s L)."""
        sol, _ = self.solve(theta, eta)
        with torch.no_grad():
            return float(gr.nll(sol, lambda f: self.model.r(theta, f),
                                lambda f: self.model.c(eta, f), self.data, per_step))


def icrl(problem: Problem, theta: torch.Tensor, omega: torch.Tensor, cfg: IcrlConfig,
         budget: int | None = None, callback=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Problem (1) on one task from (θ, ω); returns (θ, η) after ``cfg.iterations`` upper
    iterations or once ``budget`` solver calls are spent (whichever comes first).

    Iteration: for k < K − 1: (Φ, g_θ, g_η) at (θ, η); η ← η − τ(g_η + λ(η − ω)); on the last
    lower step θ takes its Adam step with the same solve's g_θ (the upper-level gradient at
    the lower level's current iterate).
    """
    from micrl_planner.learning.meta import _Adam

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
