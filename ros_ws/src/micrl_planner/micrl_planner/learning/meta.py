"""M-ICRL: Algorithm 1 (meta-training) with Algorithms 2 and 3 (hyper-gradients).

Notation (paper, section 3): θ reward meta-prior (P_r,), ω cost meta-prior (P_c,), η a
task's cost parameters (P_c,), φ = θ − α ∂L/∂θ the task-specific reward adaptation.
Everything here works on flat parameter vectors and on a ``Problem`` (see ``icrl.py``):
one task with one data set, exposing the gradients of Appendix A.3 and the two Hessian–vector
products. No ROS, no arena: the lattice, solver and networks live behind ``Problem``.

- ``lower_level``: (K−1)-step gradient descent on G(η; θ, D) + λ/2‖η − ω‖², eq. (3),
  η(k+1) = η(k) − τ[∇_η G(η(k); θ, D) + λ(η(k) − ω)], started at η(0) = ω; or (``lower =
  'adam'``) the same gradients taken by Adam with step τ, which solves (3) in far fewer steps
  (plain steps diverge above a small τ on this arena; docs/results.md, §14). Algorithm 3's implicit
  gradient only needs η̂ near the solution of (3), not how it was reached.
- ``partial_gradient``: Algorithm 3 — (K−1) steps of gradient descent on problem (10),
  x(k+1) = x(k) − β([λI + ∇²_ηη G] x(k) − ∇_η L) (or, ``implicit = 'cg'``, K − 1
  conjugate-gradient steps on the same linear system, which need no β), then
  Δ_θ = ∇_θ L − ∇²_θη G x(K) and Δ_ω = λ x(K) (eqs. 8–9).
- ``hyper_gradient``: Algorithm 2 — first-order approximation (eqs. 6–7) of the
  hyper-gradients (4)–(5) with perturbation δ.
- ``msgd_lower`` / ``unrolled_hyper_gradient`` (``lower = 'msgd'``): the fast procedure the
  shipped prior is meta-trained through and adapted with (``msgd.py``, re-exported here).
- ``MetaTrainer``: Algorithm 1, task batches of size B, step sizes exposed in ``MetaConfig``;
  a batch's tasks shared over the ranks of a ``distributed.World``.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Sequence

import numpy as np
import torch

from drone_sim.seeds import batch_rng
from micrl_planner.learning.distributed import World
from micrl_planner.learning.msgd import (  # noqa: F401  (re-exported)
    UnrolledGradient,
    initial_steps,
    msgd_lower,
    outer_weights,
    step_size,
    unrolled_hyper_gradient,
)
from micrl_planner.learning.settings import MetaConfig  # noqa: F401  (re-exported)

log = logging.getLogger(__name__)


def lower_level(problem, theta: torch.Tensor, omega: torch.Tensor, K: int, tau: float,
                lam: float, method: str = 'gd') -> torch.Tensor:
    """η̂(θ, ω, D, K): K − 1 steps on G(η; θ, D) + λ/2‖η − ω‖², from η(0) = ω; plain
    gradient steps of size τ (``method='gd'``) or Adam steps of size τ (``'adam'``).

    Returns η (P_c,). Each step costs one solver call (counted by ``problem``).
    """
    eta = omega.clone()
    opt = _Adam(eta.numel(), tau, eta.dtype) if method == 'adam' else None
    for _ in range(K - 1):
        g = problem.grad_eta(theta, eta) + lam * (eta - omega)
        eta = opt.step(eta, g) if opt is not None else eta - tau * g
    return eta


@dataclasses.dataclass(frozen=True)
class Partial:
    """Output of Algorithm 3: Δ_θ (P_r,), Δ_ω (P_c,), and the η̂ it was computed at."""

    d_theta: torch.Tensor
    d_omega: torch.Tensor
    eta: torch.Tensor
    nll: float


def partial_gradient(problem_1, problem_2, theta: torch.Tensor, omega: torch.Tensor,
                     cfg: MetaConfig) -> Partial:
    """Algorithm 3, Partial-gradient(θ, ω, D1, D2).

    η̂ = η̂(θ, ω, D1, K) (lower level on D1); z solves (10) approximately by K − 1 steps
    x(k+1) = x(k) − β([λI + ∇²_ηη G(η̂; θ, D1)] x(k) − ∇_η L(θ, η̂, D2)), x(0) = 0;
    Δ_θ = ∇_θ L(θ, η̂, D2) − ∇²_θη G(η̂; θ, D1) x(K)  (line 5, eq. 8),
    Δ_ω = λ x(K)                                      (line 6, eq. 9).
    """
    eta = lower_level(problem_1, theta, omega, cfg.K, cfg.tau, cfg.lam, cfg.lower)
    nll, g_theta, g_eta = problem_2.grads(theta, eta)
    if cfg.implicit == 'cg':
        x = _conjugate_gradient(lambda v: cfg.lam * v + problem_1.hvp_eta_eta(theta, eta, v),
                                g_eta, cfg.K - 1)
    else:
        x = torch.zeros_like(eta)
        for _ in range(cfg.K - 1):
            hx = (problem_1.hvp_eta_eta(theta, eta, x) if x.abs().max() > 0
                  else torch.zeros_like(x))
            x = x - cfg.beta * (cfg.lam * x + hx - g_eta)
    if cfg.K > 1 and x.abs().max() > 0:
        d_theta = g_theta - problem_1.hvp_theta_eta(theta, eta, x)
    else:
        d_theta = g_theta
    return Partial(d_theta=d_theta, d_omega=cfg.lam * x, eta=eta, nll=nll)


def _conjugate_gradient(apply, b: torch.Tensor, steps: int) -> torch.Tensor:
    """x ≈ A⁻¹ b by at most ``steps`` conjugate-gradient steps from x = 0 (A = ``apply``,
    one Hessian–vector product a step); stops early at a residual of 1e-10 ‖b‖ or at a
    direction of non-positive curvature (pᵀAp ≤ 0), keeping the iterate so far."""
    x = torch.zeros_like(b)
    r, p = b.clone(), b.clone()
    rr = float(r @ r)
    for _ in range(steps):
        if rr <= 1e-20 * float(b @ b):
            break
        ap = apply(p)
        curv = float(p @ ap)
        if not curv > 0:
            break
        a = rr / curv
        x = x + a * p
        r = r - a * ap
        rr, rr_old = float(r @ r), rr
        p = r + (rr / rr_old) * p
    return x


def adapt_reward(problem_tr, theta: torch.Tensor, omega: torch.Tensor,
                 cfg: MetaConfig) -> tuple[torch.Tensor, torch.Tensor, Partial]:
    """Algorithm 1 line 4: η̂ = η̂(θ, ω, D_tr, K) and φ = θ − α ∂L(θ, η̂, D_tr)/∂θ.

    ∂/∂θ is the total derivative through η̂(θ) (Algorithm 3 with D1 = D2 = D_tr).
    Returns (φ (P_r,), η̂ (P_c,), the Partial).
    """
    part = partial_gradient(problem_tr, problem_tr, theta, omega, cfg)
    return theta - cfg.alpha * part.d_theta, part.eta, part


@dataclasses.dataclass(frozen=True)
class HyperGradient:
    """Approximate hyper-gradients (4)–(5) of one task: ∇_θ (P_r,), ∇_ω (P_c,)."""

    g_theta: torch.Tensor
    g_omega: torch.Tensor
    nll_eval: float


def hyper_gradient(problem_tr, problem_eval, problem_h, theta: torch.Tensor,
                   omega: torch.Tensor, phi: torch.Tensor, cfg: MetaConfig) -> HyperGradient:
    """Algorithm 2, Hyper-gradient(θ, ω, φ, D_tr, D_eval, D_h).

    Δ_φ, Δ_ω = Partial-gradient(φ, ω, D_eval, D_eval)          (line 1, eqs. 8–9)
    Δ_θ±, Δ_ω± = Partial-gradient(θ ± δΔ_φ, ω, D_tr, D_h)
    ∇_θ = Δ_φ − α(Δ_θ+ − Δ_θ−)/(2δ),  ∇_ω = Δ_ω − α(Δ_ω+ − Δ_ω−)/(2δ)   (eqs. 4–7).

    δ multiplies the unit direction Δ_φ/‖Δ_φ‖ here, with the difference rescaled by ‖Δ_φ‖:
    the same approximation, but δ keeps one meaning whatever the gradient's scale.
    """
    part = partial_gradient(problem_eval, problem_eval, phi, omega, cfg)
    d_phi, d_omega = part.d_theta, part.d_omega
    if cfg.first_order_only or cfg.alpha == 0:
        return HyperGradient(d_phi, d_omega, part.nll)
    scale = float(d_phi.norm())
    if scale == 0.0:
        return HyperGradient(d_phi, d_omega, part.nll)
    u = d_phi / scale
    plus = partial_gradient(problem_tr, problem_h, theta + cfg.delta * u, omega, cfg)
    minus = partial_gradient(problem_tr, problem_h, theta - cfg.delta * u, omega, cfg)
    k = cfg.alpha * scale / (2.0 * cfg.delta)
    g_theta = d_phi - k * (plus.d_theta - minus.d_theta)
    g_omega = d_omega - k * (plus.d_omega - minus.d_omega)
    return HyperGradient(g_theta, g_omega, part.nll)


class _Adam:
    """Adam on a flat vector (deterministic, no torch.optim state to pickle)."""

    def __init__(self, n: int, lr: float, dtype, b1=0.9, b2=0.999, eps=1e-8):
        self.m = torch.zeros(n, dtype=dtype)
        self.v = torch.zeros(n, dtype=dtype)
        self.t = 0
        self.lr, self.b1, self.b2, self.eps = lr, b1, b2, eps

    def step(self, x: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        self.t += 1
        self.m = self.b1 * self.m + (1 - self.b1) * g
        self.v = self.b2 * self.v + (1 - self.b2) * g * g
        mh = self.m / (1 - self.b1 ** self.t)
        vh = self.v / (1 - self.b2 ** self.t)
        return x - self.lr * mh / (vh.sqrt() + self.eps)

    def state(self, prefix: str) -> dict:
        return {f'{prefix}.m': self.m.clone(), f'{prefix}.v': self.v.clone(),
                f'{prefix}.t': torch.tensor(self.t)}

    def load(self, prefix: str, tensors: dict) -> None:
        self.m = tensors[f'{prefix}.m'].clone()
        self.v = tensors[f'{prefix}.v'].clone()
        self.t = int(tensors[f'{prefix}.t'])


@dataclasses.dataclass(frozen=True)
class MetaTask:
    """The three problems of one training task: D_tr, D_eval and D_h (here D_h = D_eval)."""

    tr: object
    eval: object
    h: object


class MetaTrainer:
    """Algorithm 1: θ(n+1) = θ(n) − (β_θ/B)Σ∇_θ, ω(n+1) = ω(n) − (β_ω/B)Σ∇_ω (line 8).

    ``tasks`` is a sequence of MetaTask; the batch of iteration n is drawn without
    replacement by a NumPy generator seeded with (seed, n): same seed, same batches, and a
    resumed run draws what the uninterrupted one would have drawn. With ``world`` set to a
    group's ``distributed.World`` (``train --workers N`` / torchrun) every rank draws the
    same batch, computes its share of the tasks and gets the others' rows (``task_rows``):
    the parameters stay bit-identical to a single process's (at one thread count).
    """

    def __init__(self, tasks: Sequence[MetaTask], theta: torch.Tensor, omega: torch.Tensor,
                 cfg: MetaConfig, seed: int = 0, log_step: torch.Tensor | None = None):
        self.tasks = list(tasks)
        self.cfg = cfg
        self.theta = theta.detach().clone()
        self.omega = omega.detach().clone()
        self.seed = int(seed)
        self.iteration = 0
        self.opt_t = _Adam(theta.numel(), cfg.lr_theta, theta.dtype)
        self.opt_w = _Adam(omega.numel(), cfg.lr_omega, omega.dtype)
        # lower 'msgd': the learned step sizes ℓ = log a (P_c,), initialised at log τ
        self.log_step = None
        if cfg.lower == 'msgd':
            self.log_step = initial_steps(cfg, self.omega, log_step)
            self.opt_l = _Adam(self.log_step.numel(), cfg.lr_steps, omega.dtype)
        self.world = World()   # train sets the group's: each rank computes its share
        self.last_calls = 0    # solver calls of the last step, every rank's
        self.comm_s = 0.0      # seconds the last step spent exchanging rows
        self.task_s = {}       # {task index: seconds its terms last took}, alike on every rank

    def batch(self) -> list[int]:
        b = min(self.cfg.batch, len(self.tasks))
        rng = batch_rng(self.seed, self.iteration)
        return sorted(int(i) for i in rng.choice(len(self.tasks), size=b, replace=False))

    def task_rows(self, idx: list[int], terms: Callable, like: tuple, floats: int) -> list:
        """``terms(task)`` -> (tensors shaped as ``like``, then ``floats`` floats) of every
        batch task ``idx``, in batch order. Under a World of several ranks each rank computes
        its share and the rows are exchanged (``World.share_rows``): the same values, hence
        the same sums in the caller's order, whatever the world size. The share is dealt by
        cost (``World.deal``): each task's seconds when last computed (``task_s``, exchanged
        with the rows, so every rank deals alike), a task not yet timed at the mean of those
        that are (all untimed: round robin). Sets ``last_calls`` (the batch's solver calls,
        every rank's) and ``comm_s``."""
        world = self.world
        if world.size == 1:
            before = self._calls()
            rows = [tuple(terms(self.tasks[i])) for i in idx]
            self.last_calls, self.comm_s = self._calls() - before, 0.0
            return rows
        sizes = [t.numel() for t in like]
        timed = [self.task_s[i] for i in idx if i in self.task_s]
        guess = float(np.mean(timed)) if timed else 1.0
        mine = {}
        for j in world.deal([self.task_s.get(i, guess) for i in idx]):
            before, t0 = self._calls(), time.perf_counter()
            out = terms(self.tasks[idx[j]])
            mine[j] = torch.cat([*(t.detach().double().reshape(-1) for t in out[:len(like)]),
                                 torch.tensor([*out[len(like):], self._calls() - before,
                                               time.perf_counter() - t0],
                                              dtype=torch.float64)])
        t0 = time.perf_counter()
        table = world.share_rows(mine, len(idx), sum(sizes) + floats + 2)
        self.comm_s = time.perf_counter() - t0
        self.last_calls = int(table[:, -2].sum())
        self.task_s.update({i: float(s) for i, s in zip(idx, table[:, -1], strict=True)})
        rows = []
        for row in table:
            parts = torch.split(row, [*sizes, floats + 2])
            rows.append((*(p.to(t.dtype).reshape(t.shape)
                           for p, t in zip(parts[:len(like)], like, strict=True)),
                         *(float(v) for v in parts[-1][:-2])))
        return rows

    def _calls(self) -> int:
        """Solver calls so far on the counters of the tasks' problems."""
        counters = {id(p.counter): p.counter for t in self.tasks for p in (t.tr, t.eval, t.h)}
        return sum(c.calls for c in counters.values())

    def _task_terms(self, task: MetaTask, heldout: bool) -> tuple:
        """One batch task of Algorithm 1: (∇_θ (P_r,), ∇_ω (P_c,), ∇_ℓ (P_c,), Φ, held-out
        NLL (NaN without ``heldout``)), clipped as ``cfg.clip`` says. The task's cached
        solves are dropped afterwards (fifty tasks' caches would not fit in memory)."""
        try:
            return self._terms(task, heldout)
        finally:
            for prob in (task.tr, task.eval, task.h):
                prob.reset()

    def _terms(self, task: MetaTask, heldout: bool) -> tuple:
        cfg = self.cfg
        for prob in (task.tr, task.eval, task.h):
            prob.reset()
        held = float('nan')
        if cfg.lower == 'msgd':
            # F = L(θ, η(K−1); D_eval): the outer loss is also the held-out NLL of the
            # model adapted on D_tr alone (its solve is cached: no extra call).
            hg = unrolled_hyper_gradient(task.tr, task.eval, self.theta, self.omega,
                                         self.log_step, cfg.K - 1, cfg.outer_loss)
            if heldout:
                held = task.eval.nll(self.theta, hg.eta)
            gl = hg.g_log_step
        else:
            phi, eta_tr, _ = adapt_reward(task.tr, self.theta, self.omega, cfg)
            if heldout:
                held = task.eval.nll(phi, eta_tr)
            hg = hyper_gradient(task.tr, task.eval, task.h, self.theta, self.omega, phi, cfg)
            gl = torch.zeros_like(self.omega)
        gt, gw = hg.g_theta, hg.g_omega
        if cfg.clip > 0:
            n = float(torch.sqrt(gt.pow(2).sum() + gw.pow(2).sum() + gl.pow(2).sum()))
            if n > cfg.clip:
                gt, gw, gl = (g * (cfg.clip / n) for g in (gt, gw, gl))
        return gt, gw, gl, hg.nll_eval, held

    def step(self, heldout: bool = True) -> dict:
        """One iteration n of Algorithm 1 (the batch's tasks shared over ``world``'s ranks).

        Returns {'nll_eval': mean Φ(φ, η̂(φ, ω; D_eval); D_eval) over the batch (the
        meta-objective), 'heldout_nll': mean −log π per step of D_eval under the model
        adapted from D_tr alone (φ, η̂(θ, ω; D_tr)) — one extra solver call per task —,
        'grad_theta', 'grad_omega': norms of the averaged hyper-gradients}.
        """
        cfg = self.cfg
        g_t = torch.zeros_like(self.theta)
        g_w = torch.zeros_like(self.omega)
        steps = self.log_step if self.log_step is not None else self.omega
        g_l = torch.zeros_like(steps)
        nlls, held = [], []
        rows = self.task_rows(self.batch(), lambda t: self._task_terms(t, heldout),
                              (self.theta, self.omega, steps), floats=2)
        for gt, gw, gl, nll, h in rows:
            g_t += gt
            g_w += gw
            g_l += gl
            nlls.append(nll)
            if heldout:
                held.append(h)
        b = len(nlls)
        g_t, g_w, g_l = g_t / b, g_w / b, g_l / b
        if cfg.optimizer == 'adam':
            self.theta = self.opt_t.step(self.theta, g_t)
            self.omega = self.opt_w.step(self.omega, g_w)
            if self.log_step is not None:
                self.log_step = self.opt_l.step(self.log_step.reshape(-1),
                                                g_l.reshape(-1)).reshape(self.log_step.shape)
        else:
            self.theta = self.theta - cfg.lr_theta * g_t
            self.omega = self.omega - cfg.lr_omega * g_w
            if self.log_step is not None:
                self.log_step = self.log_step - cfg.lr_steps * g_l
        self.iteration += 1
        return {'nll_eval': float(np.mean(nlls)),
                'heldout_nll': float(np.mean(held)) if held else float('nan'),
                'grad_theta': float(g_t.norm()), 'grad_omega': float(g_w.norm())}

    def state(self) -> dict:
        """Tensors that resume this run exactly (parameters, optimiser moments, iteration)."""
        out = {'theta': self.theta.clone(), 'omega': self.omega.clone(),
               'iteration': torch.tensor(self.iteration)}
        out.update(self.opt_t.state('adam_theta'))
        out.update(self.opt_w.state('adam_omega'))
        if self.log_step is not None:
            out['log_step'] = self.log_step.clone()
            out.update(self.opt_l.state('adam_steps'))
        return out

    def load_state(self, tensors: dict) -> None:
        self.theta = tensors['theta'].clone()
        self.omega = tensors['omega'].clone()
        self.iteration = int(tensors['iteration'])
        self.opt_t.load('adam_theta', tensors)
        self.opt_w.load('adam_omega', tensors)
        if self.log_step is not None:
            self.log_step = tensors['log_step'].clone()
            self.opt_l.load('adam_steps', tensors)
