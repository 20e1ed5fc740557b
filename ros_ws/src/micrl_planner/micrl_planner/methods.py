"""One interface to every learner: adapt a prior to one demonstration (issue 5 calls this).

    model = adapt(method, demo, prior=None, budget=None, seed=0)    # demo: one or a list
    model.policy(states (N, 3)) -> (N, A) probabilities      model.solution  (SoftSolution)
    model.reward_map() / model.cost_map() -> (ny, nx)        model.solver_calls
    model.adapt_seconds  (the inner loop alone, without the final 0.1 m solve)
    model.map_extent() -> (x0, x1, y0, y1) for imshow(origin='lower')

Methods (Appendix B):
- 'micrl':    Algorithm 1 line 4 on the new task, by the procedure the prior was
              meta-trained through. The shipped prior (lower 'msgd'): K − 1 steps on the
              cost from ω with its learned per-parameter step sizes (``meta.msgd_lower``),
              the reward kept at θ; K − 1 solver calls, no override at test time. With
              config['refine'] = {'tau': τ'} a ``budget`` beyond K − 1 goes on solving the
              lower level (3) from there by Adam steps of τ' (the anytime curve). Older
              priors: η̂ = (K−1)-step lower level, φ = θ − α ∂L(θ, η̂)/∂θ (Algorithm 3),
              with the prior's config['adapt'] overrides (``adapt_config``).
              A ``budget`` b caps the steps at b (msgd) or K at b (the others).
- 'icrl':     problem (1) from the networks' seeded initialisation (no prior).
- 'icrl-pre': problem (1) from the jointly pre-trained prior (θ, ω).
- 'meta-irl': MaxEnt IRL with a MAML reward prior (Xu et al. 2019), no cost: φ = θ − α∇_θL
              (2 solver calls; ``budget`` is ignored).
ICRL variants run ``IcrlConfig.iterations`` upper iterations, or until ``budget`` solver calls.

The adaptation runs on the prior's training lattice (``resolution``, default 0.2 m: the steps
the prior was meta-trained for); the adapted networks are then solved once on the 0.1 m
lattice (``policy_resolution``) that ``policy`` and the maps use (+1 solver call).
The goal box is the demonstration's layout's when known, else ``data.goal_box_of``'s rule.
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib
import time

import numpy as np
import torch

from drone_sim.arena import DEFAULT_N_HEADINGS
from micrl_planner import checkpoint as ck
from micrl_planner import solver as sv
from micrl_planner.data import goal_box_of
from micrl_planner.icrl import CallCounter, IcrlConfig, Model, Problem, icrl
from micrl_planner.lattice import Lattice
from micrl_planner.meta import MetaConfig, adapt_reward, lower_level, msgd_lower
from micrl_planner.networks import CostNet, NetConfig, RewardNet, cost_config, reward_config

METHODS = ('micrl', 'icrl', 'icrl-pre', 'meta-irl')
DATA_DIR = pathlib.Path(__file__).resolve().parent / 'data'
POLICY_RESOLUTION = 0.1


@dataclasses.dataclass(frozen=True)
class Prior:
    """Learned meta-priors θ (P_r,), ω (P_c,) with everything needed to use them.

    config: {'reward_net', 'cost_net' (NetConfig dicts), 'resolution', 'gamma',
    'n_headings', 'meta' (MetaConfig dict), 'icrl' (IcrlConfig dict), 'train' (run args)}.
    """

    method: str
    theta: torch.Tensor
    omega: torch.Tensor
    config: dict
    metadata: dict = dataclasses.field(default_factory=dict)
    log_step: torch.Tensor | None = None   # (P_c,) learned step sizes of lower 'msgd'

    def __post_init__(self):
        if self.log_step is not None and self.log_step.shape != self.omega.shape:
            raise ck.CheckpointError(f'log_step {tuple(self.log_step.shape)} does not match '
                                     f'ω {tuple(self.omega.shape)}')
        if self.config.get('meta', {}).get('lower') == 'msgd' and self.log_step is None:
            raise ck.CheckpointError('a prior with lower msgd needs its step sizes (log_step)')

    def save(self, path, extra_tensors: dict | None = None, extra_meta: dict | None = None):
        tensors = {'theta': self.theta, 'omega': self.omega}
        if self.log_step is not None:
            tensors['log_step'] = self.log_step
        tensors.update(extra_tensors or {})
        meta = {'method': self.method, 'config': self.config}
        meta.update(extra_meta or {})
        return ck.save_checkpoint(path, tensors, meta, self.config['n_headings'])

    @classmethod
    def load(cls, path, n_headings: int | None = None) -> 'Prior':
        tensors, meta = ck.load_checkpoint(path, n_headings)
        try:
            return cls(method=meta['method'], theta=tensors['theta'], omega=tensors['omega'],
                       config=meta['config'], metadata=meta, log_step=tensors.get('log_step'))
        except KeyError as exc:
            raise ck.CheckpointError(f'{path}: prior lacks {exc}') from None


def default_config(resolution: float = 0.2, gamma: float = 0.99,
                   n_headings: int = DEFAULT_N_HEADINGS, seed: int = 0,
                   meta: MetaConfig | None = None, icrl_cfg: IcrlConfig | None = None,
                   fourier: int = 0) -> dict:
    return {'reward_net': reward_config(seed=seed, fourier=fourier).to_dict(),
            'cost_net': cost_config(seed=seed + 1, fourier=fourier).to_dict(),
            'resolution': float(resolution), 'gamma': float(gamma),
            'n_headings': int(n_headings),
            'meta': dataclasses.asdict(meta or MetaConfig()),
            'icrl': dataclasses.asdict(icrl_cfg or IcrlConfig())}


@functools.lru_cache(maxsize=8)
def lattice(resolution: float, n_headings: int) -> Lattice:
    return Lattice.build(resolution, n_headings)


def build_model(config: dict, resolution: float | None = None, use_cost: bool = True,
                dtype=torch.float32) -> Model:
    res = config['resolution'] if resolution is None else resolution
    rn = RewardNet(NetConfig.from_dict(config['reward_net']), dtype=dtype)
    cn = CostNet(NetConfig.from_dict(config['cost_net']), dtype=dtype)
    return Model(lattice(float(res), int(config['n_headings'])), rn, cn, dtype=dtype,
                 use_cost=use_cost)


def meta_config(config: dict) -> MetaConfig:
    return MetaConfig(**config['meta'])


def adapt_config(config: dict) -> MetaConfig:
    """Algorithm 1 line 4's constants on a new task: the meta-training MetaConfig with the
    prior's config['adapt'] overrides (e.g. {'K': 101, 'lower': 'adam', 'tau': 5e-3})."""
    return dataclasses.replace(meta_config(config), **config.get('adapt', {}))


def icrl_config(config: dict) -> IcrlConfig:
    return IcrlConfig(**config['icrl'])


class AdaptedModel:
    """Adapted reward θ' and cost η' with their soft policy on the 0.1 m lattice."""

    def __init__(self, method: str, model: Model, theta: torch.Tensor, eta: torch.Tensor,
                 goal_box, gamma: float, solver_calls: int):
        self.method = method
        self.model = model
        self.theta = theta.detach()
        self.eta = eta.detach()
        self.goal_box = tuple(goal_box)
        self.task = sv.Task.build(model.lattice, goal_box, gamma)
        with torch.no_grad():
            r, c = self._maps()
        self.solution = sv.soft_solve(r, c, self.task)
        self.solver_calls = int(solver_calls) + 1

    @classmethod
    def from_params(cls, method: str, config: dict, theta: torch.Tensor, eta: torch.Tensor,
                    goal_box, solver_calls: int) -> 'AdaptedModel':
        """Rebuild an adapted model from its parameters (``solver_calls`` as ``adapt``
        counted them, the final 0.1 m solve excluded)."""
        fine = build_model(config, resolution=POLICY_RESOLUTION,
                           use_cost=method != 'meta-irl')
        out = cls(method, fine, theta.to(fine.dtype), eta.to(fine.dtype), goal_box,
                  config['gamma'], solver_calls)
        out.config = config
        return out

    def _maps(self):
        F = self.model.F
        return self.model.r(self.theta, F), self.model.c(self.eta, F)

    def r_fn(self, f):
        return self.model.r(self.theta, f)

    def c_fn(self, f):
        return self.model.c(self.eta, f)

    def policy(self, states) -> np.ndarray:
        """π(a | s) (N, A) at continuous states (N, 3) (rows sum to 1)."""
        s = np.atleast_2d(np.asarray(states, dtype=float))
        with torch.no_grad():
            p = sv.policy_at(self.solution, self.r_fn, self.c_fn, s).double().numpy()
        return p / p.sum(axis=1, keepdims=True)

    def _grid(self, m: torch.Tensor, reduce: str) -> np.ndarray:
        m = m.detach().double().masked_fill(torch.as_tensor(self.model.lattice.blocked),
                                            float('nan'))
        a = m.numpy()
        out = np.nanmax(a, axis=1) if reduce == 'max' else np.nanmean(a, axis=1)
        return out.reshape(self.model.lattice.shape)

    def reward_map(self, reduce: str = 'max') -> np.ndarray:
        """r(s, ·) over the lattice, max (or mean) over actions, (ny, nx)."""
        with torch.no_grad():
            return self._grid(self._maps()[0], reduce)

    def cost_map(self, reduce: str = 'max') -> np.ndarray:
        """c(s, ·) over the lattice, max (or mean) over actions, (ny, nx)."""
        with torch.no_grad():
            return self._grid(self._maps()[1], reduce)

    def map_extent(self) -> tuple[float, float, float, float]:
        lat = self.model.lattice
        h = lat.resolution / 2
        return (lat.xs[0] - h, lat.xs[-1] + h, lat.ys[0] - h, lat.ys[-1] + h)


@functools.lru_cache(maxsize=8)
def load_default_prior(method: str) -> Prior | None:
    """The shipped prior of ``method`` (micrl_planner/data/<method>.pt); None for 'icrl'."""
    if method == 'icrl':
        return None
    path = DATA_DIR / f'{method}.pt'
    if not path.is_file():
        raise ck.CheckpointError(f'{path}: no shipped prior for {method!r} '
                                 f'(train one with `micrl train --method {method}`)')
    return Prior.load(path)


def effective_budget(method: str, prior: Prior | None, budget: int | None,
                     seed: int = 0) -> int | None:
    """``budget``, or None when it does not cut the method short (ICRL variants that finish
    their ``IcrlConfig.iterations`` within it, M-ICRL when its K fits; Meta-IRL ignores a
    budget): the same adaptation, so one key for it."""
    if budget is None or method == 'meta-irl':
        return None
    config = prior.config if prior is not None else default_config(seed=seed)
    if method == 'micrl':
        mcfg = adapt_config(config)
        if mcfg.lower == 'msgd':
            return budget if config.get('refine') or budget < mcfg.K - 1 else None
        return None if budget >= mcfg.K else budget
    cfg = icrl_config(config)
    return None if budget >= cfg.iterations * (cfg.K - 1) else budget


def adapt(method: str, demo, prior: Prior | None = None, budget: int | None = None,
          seed: int = 0, config: dict | None = None) -> AdaptedModel:
    """Adapt ``method`` to one demonstration, or to a list of demonstrations of one task
    (module docstring); returns an AdaptedModel."""
    demos = list(demo) if isinstance(demo, (list, tuple)) else [demo]
    if not demos:
        raise ValueError('adapt needs at least one demonstration')
    if method not in METHODS:
        raise ValueError(f'unknown method {method!r}; choose one of {METHODS}')
    torch.manual_seed(seed)
    t0 = time.perf_counter()
    if method != 'icrl' and prior is None:
        prior = load_default_prior(method)
    cfg = prior.config if prior is not None else (config or default_config(seed=seed))
    use_cost = method != 'meta-irl'
    model = build_model(cfg, use_cost=use_cost)
    counter = CallCounter()
    goal = goal_box_of(demos[0])
    problem = Problem(model, goal, demos, gamma=cfg['gamma'], counter=counter)
    mcfg = adapt_config(cfg)
    if method == 'micrl' and mcfg.lower == 'msgd':
        steps = mcfg.K - 1
        steps = steps if budget is None else max(0, min(steps, int(budget)))
        theta = prior.theta.to(model.dtype)
        eta, _, _ = msgd_lower(problem, theta, prior.omega.to(model.dtype),
                               prior.log_step.to(model.dtype), steps)
        refine = cfg.get('refine')
        if refine and budget is not None and budget > steps:
            # anytime: calls beyond the meta-trained steps go on solving (3) from η by Adam
            eta = lower_level(problem, theta, eta, int(budget) - steps + 1,
                              float(refine['tau']), 0.0, 'adam')
    elif method in ('micrl', 'meta-irl'):
        if method == 'meta-irl':
            mcfg = dataclasses.replace(mcfg, K=1)
        elif budget is not None:
            mcfg = dataclasses.replace(mcfg, K=max(1, min(mcfg.K, int(budget))))
        theta, eta, _ = adapt_reward(problem, prior.theta.to(model.dtype),
                                     prior.omega.to(model.dtype), mcfg)
    else:
        if prior is None:
            theta0, omega0 = model.initial()
        else:
            theta0, omega0 = prior.theta.to(model.dtype), prior.omega.to(model.dtype)
        theta, eta = icrl(problem, theta0, omega0, icrl_config(cfg), budget=budget)
    inner = time.perf_counter() - t0
    out = AdaptedModel.from_params(method, cfg, theta, eta, goal, counter.calls)
    out.adapt_seconds = inner
    return out
