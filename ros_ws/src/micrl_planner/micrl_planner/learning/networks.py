"""Bounded reward and cost networks (Appendix B.1, Assumption 1). Pure torch; no ROS.

Both networks are B.1's MLP: inputs (x, y, z, dx, dy, dz) normalised to [-1, 1]
(``features.features``), two hidden layers of 64 with ReLU, one output f. The outputs are
bounded (Assumption 1: |r| <= C_r, |c| <= C_c), because r and c enter the policy only through
r - c and drift apart without limit otherwise (only their difference is identified)::

    r = -(r_floor + (C_r - r_floor) * sigmoid(f_r))     in (-C_r, -r_floor)       (reward)
    c = C_c * sigmoid(f_c)                              in (0, C_c)               (cost)

* r_floor > log |A| (default 3 > log 16 = 2.77): every step costs more than the largest
  entropy bonus, so wandering forever is never optimal and the soft policy stays in the
  goal-reaching regime for any parameters; value iteration and Newton converge fast.
  A freshly initialised net (f ~ 0) gives r ~ -(r_floor + C_r) / 2 = -6.5 per step.
* The cost's output bias starts at ``init_bias`` (default -4): c ~ 0.9 per step at
  initialisation, i.e. no constraint known yet; C_c = 50 lets a learned constraint cost as
  much as ~10 extra steps of detour per step inside it (pi ratio e^-50).
* Defaults: C_r = 10, C_c = 50.

Functional forms for meta-learning: ``params(net)`` (dict of detached tensors),
``flatten`` / ``unflatten`` to and from flat vectors, and ``functional(net)`` which returns
f(params, inputs) built on ``torch.func.functional_call``.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn
from torch.func import functional_call

__all__ = ['NetConfig', 'RewardNet', 'CostNet', 'encode', 'params', 'flatten', 'unflatten',
           'functional', 'n_params']

#: network input width: (x, y, z, dx, dy, dz)
N_INPUTS = 6


#: Bounds on a network a configuration may ask for (checked when it is built): hidden layers,
#: units per layer, the output bound C and |init_bias| (the shipped nets: 2 × 64, C ≤ 50).
MAX_DEPTH = 8
MAX_WIDTH = 1024
MAX_BOUND = 1e3


@dataclasses.dataclass(frozen=True)
class NetConfig:
    """Architecture and output bound of one network.

    bound: C_r (reward) or C_c (cost); floor: r_floor (reward only); init_bias: the output
    layer's initial bias; hidden: widths of the ReLU hidden layers; seed: initial weights;
    fourier: octaves of the positional encoding of (x, y) appended to the six inputs
    (``encode``; 0 = B.1's plain inputs).
    """

    bound: float
    floor: float = 0.0
    init_bias: float = 0.0
    hidden: tuple[int, ...] = (64, 64)
    seed: int = 0
    fourier: int = 0

    def __post_init__(self):
        if not (MAX_BOUND >= self.bound > self.floor >= 0.0):       # False for NaN too
            raise ValueError(f'need {MAX_BOUND:g} >= bound > floor >= 0, got '
                             f'bound={self.bound}, floor={self.floor}')
        if not abs(self.init_bias) <= MAX_BOUND:
            raise ValueError(f'init_bias must lie in ±{MAX_BOUND:g}, got {self.init_bias}')
        if not 0 <= int(self.fourier) <= 8:
            raise ValueError(f'fourier octaves must lie in [0, 8], got {self.fourier}')
        if not 1 <= len(self.hidden) <= MAX_DEPTH \
                or any(not 1 <= int(h) <= MAX_WIDTH for h in self.hidden):
            raise ValueError(f'hidden must be 1 to {MAX_DEPTH} widths in [1, {MAX_WIDTH}], got '
                             f'{tuple(self.hidden)[:10]}{" ..." if len(self.hidden) > 10 else ""}')
        object.__setattr__(self, 'hidden', tuple(int(h) for h in self.hidden))

    @property
    def n_params(self) -> int:
        """Length of the flat parameter vector of a network of this architecture."""
        widths = (N_INPUTS + 4 * int(self.fourier), *self.hidden, 1)
        return sum(a * b + b for a, b in zip(widths[:-1], widths[1:], strict=True))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> 'NetConfig':
        d = dict(d)
        d['hidden'] = tuple(d.get('hidden', (64, 64)))
        return cls(**d)


def reward_config(C_r: float = 10.0, r_floor: float = 3.0, seed: int = 0, **kw) -> NetConfig:
    return NetConfig(bound=C_r, floor=r_floor, seed=seed, **kw)


def cost_config(C_c: float = 50.0, init_bias: float = -4.0, seed: int = 1, **kw) -> NetConfig:
    return NetConfig(bound=C_c, init_bias=init_bias, seed=seed, **kw)


def encode(inputs: torch.Tensor, octaves: int) -> torch.Tensor:
    """(..., 6) -> (..., 6 + 4·octaves): the inputs, then sin(2^k·π·x), cos(2^k·π·x),
    sin(2^k·π·y), cos(2^k·π·y) (k = 0 .. octaves − 1 within each group) of the normalised
    position.

    A ReLU MLP of six raw inputs is a smooth, global function of position: one gradient step
    on one demonstration moves its cost over the whole arena at once. The encoding (Tancik et
    al. 2020) lets a step change the cost near the states where demonstration and policy
    differ, at the obstacle's scale (4 octaves: the finest wavelength is 7/8 m in x, 12/8 m
    in y).
    """
    if octaves == 0:
        return inputs
    k = torch.pi * 2.0 ** torch.arange(octaves, dtype=inputs.dtype, device=inputs.device)
    xy = inputs[..., :2, None] * k                                   # (..., 2, octaves)
    enc = torch.cat([torch.sin(xy), torch.cos(xy)], dim=-1).flatten(-2)
    return torch.cat([inputs, enc], dim=-1)


class _BoundedMLP(nn.Module):
    """MLP (..., 6) -> (...) with a sigmoid-bounded output; see the module docstring."""

    sign = 1.0

    def __init__(self, cfg: NetConfig, dtype: torch.dtype = torch.float32):
        super().__init__()
        self.cfg = cfg
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)
            layers: list[nn.Module] = []
            width = N_INPUTS + 4 * int(cfg.fourier)
            for h in cfg.hidden:
                layers += [nn.Linear(width, h, dtype=dtype), nn.ReLU()]
                width = h
            out = nn.Linear(width, 1, dtype=dtype)
            with torch.no_grad():
                out.bias.fill_(cfg.init_bias)
            layers.append(out)
        self.body = nn.Sequential(*layers)

    def logits(self, inputs: torch.Tensor) -> torch.Tensor:
        """f (...) before the bound."""
        return self.body(encode(inputs, self.cfg.fourier)).squeeze(-1)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """Bounded output (...) for inputs (..., 6)."""
        cfg = self.cfg
        return self.sign * (cfg.floor + (cfg.bound - cfg.floor) * torch.sigmoid(
            self.logits(inputs)))


class RewardNet(_BoundedMLP):
    """r_theta(s, a) in (-C_r, -r_floor). ``RewardNet(C_r=10, r_floor=3)`` or a NetConfig."""

    sign = -1.0

    def __init__(self, cfg: NetConfig | None = None, *, C_r: float = 10.0,
                 r_floor: float = 3.0, seed: int = 0, dtype: torch.dtype = torch.float32):
        super().__init__(cfg or reward_config(C_r, r_floor, seed), dtype)


class CostNet(_BoundedMLP):
    """c_omega(s, a) in (0, C_c). ``CostNet(C_c=50)`` or a NetConfig."""

    sign = 1.0

    def __init__(self, cfg: NetConfig | None = None, *, C_c: float = 50.0,
                 init_bias: float = -4.0, seed: int = 1, dtype: torch.dtype = torch.float32):
        super().__init__(cfg or cost_config(C_c, init_bias, seed), dtype)


# --------------------------------------------------------------------------------------------
# Functional forms
# --------------------------------------------------------------------------------------------
def params(net: nn.Module) -> dict[str, torch.Tensor]:
    """Detached copies of the parameters, name -> tensor (for torch.func)."""
    return {k: v.detach().clone() for k, v in net.named_parameters()}


def n_params(net_or_params) -> int:
    p = (net_or_params if isinstance(net_or_params, dict)
         else dict(net_or_params.named_parameters()))
    return sum(v.numel() for v in p.values())


def flatten(p: dict[str, torch.Tensor]) -> torch.Tensor:
    """Concatenate a parameter dict into one flat vector (in the dict's order)."""
    return torch.cat([v.reshape(-1) for v in p.values()])


def unflatten(template, vec: torch.Tensor) -> dict[str, torch.Tensor]:
    """Split a flat vector into a dict shaped like ``template`` (a module or a dict)."""
    tpl = template if isinstance(template, dict) else dict(template.named_parameters())
    total = sum(v.numel() for v in tpl.values())
    if vec.numel() != total:
        raise ValueError(f'flat vector has {vec.numel()} entries, the network {total}')
    out, i = {}, 0
    for k, v in tpl.items():
        n = v.numel()
        out[k] = vec[i:i + n].reshape(v.shape)
        i += n
    return out


def functional(net: nn.Module):
    """f(p, inputs) = net(inputs) with parameters p (dict or flat vector), via functional_call.

    Differentiable in p (torch.func.grad / jvp / vjp, or autograd with create_graph).
    """

    def f(p, inputs: torch.Tensor) -> torch.Tensor:
        if isinstance(p, torch.Tensor):
            p = unflatten(net, p)
        return functional_call(net, p, (inputs,))

    return f
