"""M-ICRL's fast lower level (``MetaConfig.lower = 'msgd'``): Meta-SGD steps on the cost and
their exact unrolled hyper-gradient, on a ``Problem`` (``icrl.py``) and flat vectors.

``msgd_lower`` / ``unrolled_hyper_gradient`` (``lower = 'msgd'``): the fast procedure the
shipped prior is meta-trained through and adapted with. K − 1 steps on G(η; θ, D_tr) from
η(0) = ω (λ = 0) with learned per-parameter step sizes a = exp(ℓ) (P_c,) (Meta-SGD, Li et
al. 2017) on the RMS-normalised gradient,
    η(k+1) = η(k) − a ⊙ g_k / rms(g_k),   g_k = ∇_η G(η(k); θ, D_tr),
the reward kept at θ (φ = θ, α = 0), and the exact gradient of the outer loss
F(θ, ω, ℓ) = L(θ, η(K−1); D_eval) by reverse mode through the K − 1 steps: with
v = ∂F/∂η(k+1), u = a ⊙ v and w = (u − ĝ ĝ·u)/rms(g_k) (ĝ = g_k/‖g_k‖),
    ∂F/∂ℓ += −u ⊙ g_k/rms(g_k),  ∂F/∂θ += −∇²_θη G(η(k))·w,  v ← v − ∇²_ηη G(η(k))·w,
and ∂F/∂ω = v at k = 0. One solve per step on D_tr (K − 1 calls at test time), one on
D_eval, and K − 1 Hessian–vector products that share each step's cached solve.
Two options of this procedure (``MetaConfig``): per-step sizes a_k = exp(ℓ_k), ℓ (K − 1,
P_c), and the outer loss F = Σ_k w_k L(θ, η(k); D_eval) over every step (w_k = 1/(K − 1),
MAML++'s multi-step loss, Antoniou et al. 2019), whose terms at η(1) .. η(K − 2) add
    v += w_k ∇_η L(η(k)),  ∂F/∂θ += w_k ∇_θ L(η(k))
on the way back and cost no solver call: D_tr and D_eval are one task's, so the solve at
η(k) made for step k serves L too (``Problem.grads_on``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from micrl_planner.learning.settings import MetaConfig, outer_loss_steps


def _rms(g: torch.Tensor) -> torch.Tensor:
    return g.pow(2).mean().sqrt().clamp_min(1e-30)


def step_size(log_step: torch.Tensor, k: int) -> torch.Tensor:
    """a_k = exp(ℓ_k) (P_c,) of step k: row k of per-step sizes (K − 1, P_c), else ℓ itself."""
    return (log_step[k] if log_step.dim() == 2 else log_step).exp()


def msgd_lower(problem, theta: torch.Tensor, omega: torch.Tensor, log_step: torch.Tensor,
               steps: int) -> tuple[torch.Tensor, list, list]:
    """η(steps) of η(k+1) = η(k) − a_k ⊙ g_k / rms(g_k), η(0) = ω (module docstring).

    Returns (η (P_c,), [η(0) .. η(steps−1)], [g_0 .. g_{steps−1}]); one solver call a step.
    """
    if log_step.dim() == 2 and steps > log_step.shape[0]:
        raise ValueError(f'{steps} steps, but step sizes for {log_step.shape[0]} only')
    eta, etas, gs = omega.clone(), [], []
    for k in range(steps):
        g = problem.grad_eta(theta, eta)
        etas.append(eta)
        gs.append(g)
        eta = eta - step_size(log_step, k) * g / _rms(g)
    return eta, etas, gs


def outer_weights(outer_loss: str, steps: int) -> list[float]:
    """w_1 .. w_steps of the outer loss F = Σ_k w_k L(η(k); D_eval) (``MetaConfig``):
    'last' all on η(steps), 'every' 1/steps each, 'K1,K2,..' equal weights at those steps."""
    if outer_loss == 'last':
        return [0.0] * (steps - 1) + [1.0]
    if outer_loss == 'every':
        return [1.0 / steps] * steps
    at = outer_loss_steps(outer_loss, steps)
    return [1.0 / len(at) if k in at else 0.0 for k in range(1, steps + 1)]


@dataclasses.dataclass(frozen=True)
class UnrolledGradient:
    """∂F/∂θ (P_r,), ∂F/∂ω (P_c,), ∂F/∂ℓ (shaped as ℓ) of the outer loss F, F, and η(K−1)."""

    g_theta: torch.Tensor
    g_omega: torch.Tensor
    g_log_step: torch.Tensor
    nll_eval: float
    eta: torch.Tensor


def unrolled_hyper_gradient(problem_tr, problem_eval, theta: torch.Tensor,
                            omega: torch.Tensor, log_step: torch.Tensor,
                            steps: int, outer_loss: str = 'last') -> UnrolledGradient:
    """Exact gradient of F = Σ_k w_k L(θ, η(k); D_eval) (``outer_weights``) through
    ``msgd_lower`` on D_tr (module docstring): reverse mode over the steps with
    ``Problem.hvp_eta_pair`` on each step's cached solve (``Problem.KEEP`` ≥ steps)."""
    if steps > problem_tr.KEEP:
        raise ValueError(f'{steps} unrolled steps exceed the solve cache ({problem_tr.KEEP})')
    w = outer_weights(outer_loss, steps)
    eta, etas, gs = msgd_lower(problem_tr, theta, omega, log_step, steps)
    nll, g_theta, v = problem_eval.grads(theta, eta)
    F, g_theta, v = w[-1] * nll, w[-1] * g_theta, w[-1] * v
    g_log = torch.zeros_like(log_step)
    for k in reversed(range(steps)):
        g = gs[k]
        s = _rms(g)
        u = step_size(log_step, k) * v
        if log_step.dim() == 2:
            g_log[k] = -u * g / s
        else:
            g_log = g_log - u * g / s
        z = (u - g * (g @ u) / (g @ g).clamp_min(1e-30)) / s
        h_ee, h_te = problem_tr.hvp_eta_pair(theta, etas[k], z)
        v = v - h_ee
        g_theta = g_theta - h_te
        if k > 0 and w[k - 1] > 0:               # L at η(k), on step k's solve
            nll_k, gt_k, ge_k = problem_eval.grads_on(problem_tr, theta, etas[k])
            F, g_theta, v = F + w[k - 1] * nll_k, g_theta + w[k - 1] * gt_k, v + w[k - 1] * ge_k
    return UnrolledGradient(g_theta, v, g_log, F, eta)


def initial_steps(cfg: MetaConfig, omega: torch.Tensor,
                  log_step: torch.Tensor | None = None) -> torch.Tensor:
    """ℓ at the start of meta-training: ``log_step`` (shared sizes repeated for every step
    when ``cfg.step_sizes`` is 'per-step'), else log τ everywhere; shaped (P_c,) or (K − 1,
    P_c) as ``cfg.step_sizes`` says."""
    per_step = cfg.step_sizes == 'per-step'
    if log_step is None:
        log_step = torch.full_like(omega, float(np.log(cfg.tau)))
    log_step = log_step.detach().clone().to(omega.dtype)
    if per_step and log_step.dim() == 1:
        return log_step.expand(cfg.K - 1, -1).clone()
    want = (cfg.K - 1, omega.numel()) if per_step else (omega.numel(),)
    if tuple(log_step.shape) != want:
        raise ValueError(f'step sizes {tuple(log_step.shape)}, this run needs {want}')
    return log_step
