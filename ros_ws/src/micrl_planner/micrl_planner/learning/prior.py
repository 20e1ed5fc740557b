"""What a learned prior is and what adapting one yields; the learners live in ``methods``.

    Prior          θ, ω (and learned step sizes) with the configuration they were made under
    AdaptedModel   θ', η' on the 0.1 m lattice: ``policy``, ``reward_map``, ``cost_map``
    build_model / default_config / lattice / meta_config / adapt_config / icrl_config

The adaptation runs on the prior's training lattice (``resolution``, default 0.2 m); the
adapted networks are then solved once on the 0.1 m lattice (``POLICY_RESOLUTION``) that
``policy`` and the maps use (+1 solver call).

Planning with the learned constraint weighted (config['plan'] = {'cost_weight': κ}): the
policy the vehicle flies is the soft policy of r − κ·c, not of r − c. The learners fit c by
the likelihood of the demonstrations, which ranks the obstacle well but keeps its cost
small (a wall that blocks the demonstrated path costs the likelihood far more than a soft
one), so from a start below the obstacle crossing it is cheaper than the detour. κ is a
safety factor of the planner, like the cost scaling of a navigation costmap, chosen on
validation layouts per method (docs/method.md, "Planning with the constraint weighted"); the maps
(``cost_map``) and the constraint scores stay those of the learned c.
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib

import numpy as np
import torch

from drone_sim.arena import ARENA, DEFAULT_N_HEADINGS
from micrl_planner.learning import checkpoint as ck
from micrl_planner.learning import solver as sv
from micrl_planner.learning.features import state_features
from micrl_planner.learning.icrl import IcrlConfig, Model
from micrl_planner.learning.lattice import Lattice
from micrl_planner.learning.meta import MetaConfig
from micrl_planner.learning.networks import (
    CostNet,
    NetConfig,
    RewardNet,
    cost_config,
    reward_config,
)
from micrl_planner.learning.policy import policy_at
from micrl_planner.learning.settings import MAX_MARGIN

DATA_DIR = pathlib.Path(__file__).resolve().parent.parent / 'data'
POLICY_RESOLUTION = 0.1
#: ``Prior.load`` refuses a parameter beyond ±MAX_PARAM (trained ones are O(1)) and a log
#: step size beyond ±MAX_LOG_STEP (exp overflows float32 past ~88)
MAX_PARAM = 1e4
MAX_LOG_STEP = 30.0
#: the largest planning weight κ a prior may carry
MAX_COST_WEIGHT = 100.0


def margin_offsets(margin: float) -> np.ndarray:
    """The offsets (K, 2) over which ``AdaptedModel`` grows the learned cost by ``margin``
    (m): the vectors of the 0.1 m lattice no longer than the margin, the origin first (so a
    lattice state's grown cost is the largest over the lattice states within the margin)."""
    n = int(np.floor(margin / POLICY_RESOLUTION + 1e-9))
    k = np.arange(-n, n + 1)
    ij = np.stack(np.meshgrid(k, k), axis=-1).reshape(-1, 2)
    ij = ij[(ij ** 2).sum(1) <= n * n + 1e-9]
    ij = ij[np.argsort((ij ** 2).sum(1), kind='stable')]
    return POLICY_RESOLUTION * ij.astype(float)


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
    log_step: torch.Tensor | None = None   # learned step sizes of lower 'msgd': (P_c,), or
    #                                        (K − 1, P_c) with step_sizes 'per-step'

    def __post_init__(self):
        if self.log_step is not None and self.log_step.shape[-1:] != self.omega.shape:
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
        """The prior in ``path``, checked before use (``check``); CheckpointError otherwise."""
        tensors, meta = ck.load_checkpoint(path, n_headings)
        if not (isinstance(meta.get('method'), str) and isinstance(meta.get('config'), dict)):
            raise ck.CheckpointError(f'{path}: damaged metadata (method must be a name and '
                                     'config an object)')
        try:
            prior = cls(method=meta['method'], theta=tensors['theta'], omega=tensors['omega'],
                        config=meta['config'], metadata=meta, log_step=tensors.get('log_step'))
        except KeyError as exc:
            raise ck.CheckpointError(f'{path}: prior lacks {exc}') from None
        except ck.CheckpointError as exc:
            raise ck.CheckpointError(f'{path}: {exc}') from None
        problem = prior.problem()
        if problem:
            raise ck.CheckpointError(f'{path}: refused, {problem}')
        return prior

    def problem(self) -> str | None:
        """What makes this prior unusable (a config that does not build, tensors of the
        wrong shape, not finite or absurdly large), or None."""
        cfg = self.config
        try:
            nets = [NetConfig.from_dict(cfg[k]) for k in ('reward_net', 'cost_net')]
            meta_config(cfg), icrl_config(cfg), adapt_config(cfg)
            plan = cfg.get('plan') or {}
            kappa = float(plan.get('cost_weight', 1.0))
            if not 0.0 < kappa <= MAX_COST_WEIGHT:      # False for NaN too
                return f'planning cost weight {kappa} outside (0, {MAX_COST_WEIGHT:g}]'
            margin = float(plan.get('margin', 0.0))
            if not 0.0 <= margin <= MAX_MARGIN:
                return f'planning margin {margin} m outside [0, {MAX_MARGIN:g}]'
            if not (0.05 <= float(cfg['resolution']) <= 1.0 and 0 < float(cfg['gamma']) < 1):
                return 'resolution or gamma out of range'
        except (KeyError, TypeError, ValueError) as exc:
            return f'bad configuration ({" ".join(str(exc).split())[:120]})'
        mcfg = meta_config(cfg)
        named = [('theta', self.theta, (nets[0].n_params,)),
                 ('omega', self.omega, (nets[1].n_params,))]
        if self.log_step is not None:
            rows = (mcfg.K - 1,) if mcfg.step_sizes == 'per-step' else ()
            named.append(('log_step', self.log_step, (*rows, nets[1].n_params)))
        for name, t, shape in named:
            if t.dtype not in (torch.float32, torch.float64) or tuple(t.shape) != shape:
                return f'{name} is {t.dtype} {tuple(t.shape)}, its network needs {shape} floats'
            if not torch.isfinite(t).all():
                return f'{name} holds NaN or infinite values'
            big = MAX_LOG_STEP if name == 'log_step' else MAX_PARAM
            if t.abs().max().item() > big:
                return f'{name} holds values beyond ±{big:g}'
        return None


def default_config(resolution: float = 0.2, gamma: float = 0.99,
                   n_headings: int = DEFAULT_N_HEADINGS, seed: int = 0,
                   meta: MetaConfig | None = None, icrl_cfg: IcrlConfig | None = None,
                   fourier: int = 0, reward_bound: float | None = None) -> dict:
    """The configuration of a fresh prior; ``reward_bound``: C_r (the reward lies in
    (−C_r, −r_floor), ``networks.py``; None: ``reward_config``'s)."""
    bound = {} if reward_bound is None else {'C_r': float(reward_bound)}
    return {'reward_net': reward_config(seed=seed, fourier=fourier, **bound).to_dict(),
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
    """Adapted reward θ' and cost η' with their soft policy on the 0.1 m lattice; the
    policy plans with the cost weighted by ``cost_weight`` κ (module docstring)."""

    def __init__(self, method: str, model: Model, theta: torch.Tensor, eta: torch.Tensor,
                 goal_box, gamma: float, solver_calls: int, cost_weight: float = 1.0,
                 margin: float = 0.0):
        if not 0.0 <= margin <= MAX_MARGIN:             # False for NaN too
            raise ValueError(f'planning margin {margin} m outside [0, {MAX_MARGIN:g}]')
        self.method = method
        self.model = model
        self.theta = theta.detach()
        self.eta = eta.detach()
        self.goal_box = tuple(goal_box)
        self.gamma = float(gamma)
        self.cost_weight = float(cost_weight)
        self.margin = float(margin)
        self.task = sv.Task.build(model.lattice, goal_box, gamma)
        with torch.no_grad():
            r = self.model.r(self.theta, self.model.F)
            c = self._lattice_c()
        self.solution = sv.soft_solve(r, self.cost_weight * c, self.task)
        self.solver_calls = int(solver_calls) + 1

    def with_margin(self, margin: float) -> 'AdaptedModel':
        """The same adapted networks planned with another margin (one more 0.1 m solve, not
        counted: the margin is the vehicle's, not the learner's)."""
        if margin == self.margin:
            return self
        out = AdaptedModel(self.method, self.model, self.theta, self.eta, self.goal_box,
                           self.gamma, self.solver_calls - 1, self.cost_weight, margin)
        out.__dict__.update({k: v for k, v in self.__dict__.items() if k not in out.__dict__})
        return out

    @property
    def wall_cost(self) -> float:
        """What a point beyond the free arena's edge costs in the grown cost: C_c, the most
        the learned cost can say of any state (the walls are a constraint known for sure)."""
        return float(self.model.cost_net.cfg.bound)

    def _inflated_c(self, states) -> torch.Tensor:
        """c(s, a) (N, A) at states (N, ≥2), or with a margin m the largest c(s + o, a) over
        the offsets o of ``margin_offsets(m)``, an offset beyond the free arena's edge (the
        hull in a wall) counting as ``wall_cost``: the learned cost grown by m, and the walls
        by m, as a costmap's inflation grows an obstacle, so that plans keep m from what it
        marks as costly and from the walls."""
        s = np.asarray(states, dtype=float)
        offsets = margin_offsets(self.margin)
        moved = np.repeat(s[None], len(offsets), axis=0)            # (K, N, d), one batch
        moved[:, :, :2] += offsets[:, None, :]
        f = state_features(moved.reshape(-1, s.shape[1]), self.model.lattice.heading,
                           self.model.F.dtype)
        c = self.model.c(self.eta, f).reshape(len(offsets), len(s), -1)
        if len(offsets) > 1:
            x_lo, x_hi, y_lo, y_hi = ARENA.free_bounds()
            eps = 1e-9
            out = ~((moved[..., 0] >= x_lo - eps) & (moved[..., 0] <= x_hi + eps)
                    & (moved[..., 1] >= y_lo - eps) & (moved[..., 1] <= y_hi + eps))
            c = c.masked_fill(torch.as_tensor(out)[..., None], self.wall_cost)
        return c.amax(0)

    def _lattice_c(self) -> torch.Tensor:
        """``_inflated_c`` at every lattice state (S, A), from one network pass: the grown
        cost is the largest over shifted copies of the (ny, nx, A) grid (the 0.1 m lattice
        spans the free arena, so a copy shifted in from beyond the grid's edge brings the
        walls: ``wall_cost``)."""
        c = self.model.c(self.eta, self.model.F)
        if self.margin == 0.0:
            return c
        lat = self.model.lattice
        if lat.resolution != POLICY_RESOLUTION:
            return self._inflated_c(lat.centres)
        ny, nx = lat.shape
        grid = c.reshape(ny, nx, -1)
        out = grid.clone()
        for dx, dy in np.rint(margin_offsets(self.margin) / POLICY_RESOLUTION).astype(int):
            shifted = torch.full_like(grid, self.wall_cost)
            ys, yd = slice(max(dy, 0), ny + min(dy, 0)), slice(max(-dy, 0), ny + min(-dy, 0))
            xs, xd = slice(max(dx, 0), nx + min(dx, 0)), slice(max(-dx, 0), nx + min(-dx, 0))
            shifted[yd, xd] = grid[ys, xs]        # shifted[i, j] = grid[i + dy, j + dx]
            out = torch.maximum(out, shifted)
        return out.reshape(ny * nx, -1)

    @classmethod
    def from_params(cls, method: str, config: dict, theta: torch.Tensor, eta: torch.Tensor,
                    goal_box, solver_calls: int, *, learns_cost: bool, cost_weight: float,
                    margin: float) -> 'AdaptedModel':
        """Rebuild an adapted model from its parameters (``solver_calls`` as ``adapt``
        counted them, the final 0.1 m solve excluded) and the method's planning rules
        (``methods.rebuild`` fills them in from the registry)."""
        fine = build_model(config, resolution=POLICY_RESOLUTION, use_cost=learns_cost)
        out = cls(method, fine, theta.to(fine.dtype), eta.to(fine.dtype), goal_box,
                  config['gamma'], solver_calls, cost_weight, margin)
        out.config = config
        return out

    def r_fn(self, f):
        return self.model.r(self.theta, f)

    def c_fn(self, f):
        return self.model.c(self.eta, f)

    def policy(self, states) -> np.ndarray:
        """π(a | s) (N, A) at continuous states (N, 3) (rows sum to 1), of r − κ·c (c grown
        by the margin)."""
        s = np.atleast_2d(np.asarray(states, dtype=float))
        with torch.no_grad():
            planned = self.cost_weight * self._inflated_c(s)     # of these states (N, A)
            p = policy_at(self.solution, self.r_fn, lambda f: planned, s).double().numpy()
        return p / p.sum(axis=1, keepdims=True)

    def _grids(self, net) -> dict[str, np.ndarray]:
        """{'max', 'mean'}: ``net`` (r_fn or c_fn) over the lattice, one evaluation, reduced
        over the actions that are not blocked, (ny, nx) each."""
        lat = self.model.lattice
        with torch.no_grad():
            m = net(self.model.F).detach().double()
        a = m.masked_fill(torch.as_tensor(lat.blocked), float('nan')).numpy()
        return {'max': np.nanmax(a, axis=1).reshape(lat.shape),
                'mean': np.nanmean(a, axis=1).reshape(lat.shape)}

    def reward_maps(self) -> dict[str, np.ndarray]:
        """{'max', 'mean'} over actions of r(s, ·) over the lattice, (ny, nx) each."""
        return self._grids(self.r_fn)

    def cost_maps(self) -> dict[str, np.ndarray]:
        """{'max', 'mean'} over actions of c(s, ·) over the lattice, (ny, nx) each."""
        return self._grids(self.c_fn)

    def reward_map(self, reduce: str = 'max') -> np.ndarray:
        """r(s, ·) over the lattice, max (or mean) over actions, (ny, nx)."""
        return self.reward_maps()[reduce]

    def cost_map(self, reduce: str = 'max') -> np.ndarray:
        """c(s, ·) over the lattice, max (or mean) over actions, (ny, nx)."""
        return self.cost_maps()[reduce]

    def map_extent(self) -> tuple[float, float, float, float]:
        lat = self.model.lattice
        h = lat.resolution / 2
        return (lat.xs[0] - h, lat.xs[-1] + h, lat.ys[0] - h, lat.ys[-1] + h)
