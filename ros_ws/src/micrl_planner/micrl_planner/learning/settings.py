"""The constants of the learners as frozen dataclasses, without torch (so that ``train
--help`` and ``evaluate --help`` parse before the learning modules load). ``meta.MetaConfig``
and ``icrl.IcrlConfig`` are these."""

from __future__ import annotations

import dataclasses
import math

__all__ = ['MetaConfig', 'IcrlConfig', 'MAX_BUDGET', 'MAX_MARGIN', 'MAX_K', 'MAX_ITERATIONS',
           'MAX_STEP', 'MAX_LAM']

#: The most solver calls ``adapt --budget`` and ``evaluate --budget`` accept (ICRL's default
#: adaptation is 101 calls; a larger number is refused in one line rather than overflowing).
MAX_BUDGET = 100_000
#: The widest planning margin (m) by which the learned cost and the walls may be grown before
#: planning (``adapt --margin``, ``evaluate --margin``, a prior's config['plan']['margin']).
MAX_MARGIN = 1.0
#: Bounds on what a configuration (a prior's, or train's options) may ask for, checked when it
#: is built, before any work: K (lower-level steps + 1), ICRL's upper iterations and their
#: solves in all (≤ MAX_BUDGET), every step size, the proximal weight λ, the batch.
MAX_K = 1001
MAX_ITERATIONS = 1000
MAX_STEP = 1.0
MAX_LAM = 1e3
MAX_BATCH = 10_000


def _int_in(value, low: int, high: int) -> bool:
    """Whether ``value`` is an integer (not a bool) in [low, high]."""
    return isinstance(value, int) and not isinstance(value, bool) and low <= value <= high


def _finite_at_least(value, low: float) -> bool:
    """Whether ``value`` is a finite real number ≥ ``low`` (False for NaN, ∞, bools, text)."""
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value) and value >= low)


def outer_loss_steps(outer_loss, steps: int) -> set[int]:
    """The steps 'K1,K2,..' of an outer loss, each within 1 .. ``steps``; ValueError else."""
    try:
        at = {int(k) for k in str(outer_loss).split(',')}
    except ValueError:
        at = set()
    if not at or min(at) < 1 or max(at) > steps:
        raise ValueError(f"outer_loss must be last, every or steps within 1..{steps} such as "
                         f"'1,3,{steps}', got {outer_loss!r}")
    return at


def _check_steps(config, names) -> None:
    for name in names:
        if getattr(config, name) > MAX_STEP:
            raise ValueError(f'{name} must be at most {MAX_STEP:g}, got {getattr(config, name)}')


@dataclasses.dataclass(frozen=True)
class MetaConfig:
    """Every constant of Algorithms 1–3.

    alpha: reward adaptation step α (φ = θ − α ∂L/∂θ, eq. 2).
    lam: proximal weight λ of the lower level (3).
    K: iterations; the lower level and Algorithm 3 each run K − 1 gradient steps.
    tau: lower-level step size τ.  beta: Algorithm 3 step size β.
    delta: perturbation δ of Algorithm 2 (eqs. 6–7).
    batch: tasks per meta-iteration B.  lr_theta, lr_omega: meta step sizes (line 8).
    optimizer: 'sgd' (line 8 exactly) or 'adam' (same direction, adaptive scale).
    clip: largest norm of a task's hyper-gradient (0 = no clipping).
    implicit: how Algorithm 3 solves problem (10) in its K − 1 steps: 'gd' (lines 3–4 as
    written, step β) or 'cg' (conjugate gradients on the same system, no β; stops at
    non-positive curvature).
    lower: how the lower level steps: 'gd' (eq. 3 as written), 'adam', or 'msgd' (learned
    per-parameter steps, exact unrolled hyper-gradient; module docstring): then τ is the
    initial step size, λ and α must be 0, and lr_steps is the meta step size of ℓ = log a.
    step_sizes (msgd): 'shared' (one ℓ (P_c,) for every step) or 'per-step' (ℓ (K − 1, P_c),
    row k for step k).
    outer_loss (msgd): 'last' (the outer loss at η(K − 1)), 'every' (its mean over
    η(1) .. η(K − 1): each prefix of the steps is itself an adaptation) or steps 'K1,K2,..'
    (its mean over η(K1), η(K2), ..).
    """

    alpha: float = 0.02
    lam: float = 1.0
    K: int = 2
    tau: float = 0.02
    beta: float = 0.02
    delta: float = 1e-2
    batch: int = 3
    lr_theta: float = 1e-3
    lr_omega: float = 1e-3
    optimizer: str = 'adam'
    clip: float = 0.0
    first_order_only: bool = False
    lower: str = 'gd'
    lr_steps: float = 0.0
    implicit: str = 'gd'
    step_sizes: str = 'shared'
    outer_loss: str = 'last'

    def __post_init__(self):
        if not _int_in(self.K, 1, MAX_K):
            raise ValueError(f'K must be an integer in [1, {MAX_K}], got {self.K!r}')
        if not _int_in(self.batch, 1, MAX_BATCH):
            raise ValueError(f'batch must be an integer in [1, {MAX_BATCH}], got {self.batch!r}')
        if self.optimizer not in ('sgd', 'adam'):
            raise ValueError(f'optimizer must be sgd or adam, got {self.optimizer!r}')
        if self.lower not in ('gd', 'adam', 'msgd'):
            raise ValueError(f'lower must be gd, adam or msgd, got {self.lower!r}')
        if self.implicit not in ('gd', 'cg'):
            raise ValueError(f'implicit must be gd or cg, got {self.implicit!r}')
        if self.step_sizes not in ('shared', 'per-step'):
            raise ValueError(f'step_sizes must be shared or per-step, got {self.step_sizes!r}')
        if self.outer_loss not in ('last', 'every'):
            outer_loss_steps(self.outer_loss, self.K - 1)
        if self.lower != 'msgd' and (self.step_sizes, self.outer_loss) != ('shared', 'last'):
            raise ValueError('step_sizes and outer_loss are options of lower msgd')
        if self.lower == 'msgd' and (self.alpha != 0 or self.lam != 0):
            raise ValueError('lower msgd adapts the cost only, from ω: needs alpha = lam = 0')
        for name in ('alpha', 'lam', 'tau', 'beta', 'lr_theta', 'lr_omega', 'lr_steps', 'clip'):
            if not _finite_at_least(getattr(self, name), 0.0):        # NaN and ∞ too
                raise ValueError(f'{name} must be a finite number ≥ 0, got {getattr(self, name)}')
        _check_steps(self, ('alpha', 'tau', 'beta', 'lr_theta', 'lr_omega', 'lr_steps', 'delta'))
        if self.lam > MAX_LAM:
            raise ValueError(f'lam must be at most {MAX_LAM:g}, got {self.lam}')
        if not (_finite_at_least(self.delta, 0.0) and self.delta > 0):
            raise ValueError(f'delta must be a finite number > 0, got {self.delta}')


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
        if not _int_in(self.K, 2, MAX_K):
            raise ValueError(f'ICRL needs K an integer in [2, {MAX_K}] (at least one lower-level '
                             f'step), got {self.K!r}')
        if not _int_in(self.iterations, 0, MAX_ITERATIONS):
            raise ValueError(f'iterations must be an integer in [0, {MAX_ITERATIONS}], got '
                             f'{self.iterations!r}')
        if self.iterations * (self.K - 1) > MAX_BUDGET:
            raise ValueError(f'iterations × (K − 1) = {self.iterations * (self.K - 1)} solves, '
                             f'more than {MAX_BUDGET}')
        for name in ('lr_theta', 'tau', 'lam'):
            if not _finite_at_least(getattr(self, name), 0.0):
                raise ValueError(f'{name} must be a finite number ≥ 0, got {getattr(self, name)}')
        _check_steps(self, ('lr_theta', 'tau'))
        if self.lam > MAX_LAM:
            raise ValueError(f'lam must be at most {MAX_LAM:g}, got {self.lam}')
        if self.lower not in ('adam', 'gd'):
            raise ValueError(f"lower must be 'adam' or 'gd', got {self.lower!r}")
