"""The method registry: one record per learner, read by train, adapt, evaluate and the benches.

    model = adapt(method, demo, prior=None, budget=None, seed=0)    # demo: one or a list
    model.policy(states (N, 3)) -> (N, A) probabilities      model.solution  (SoftSolution)
    model.reward_map() / model.cost_map() -> (ny, nx)        model.solver_calls
    model.adapt_seconds  (the inner loop alone, without the final 0.1 m solve)

A learner is a ``Method`` subclass: its label and published row (Table 1, drone), whether it
adapts from a prior, whether it learns a cost, how a solver-call budget cuts it short, how it
adapts (``run``) and, when it is trainable, how its prior is trained (``trainer``). Adding one
is a class and a ``register`` line (here, or in your own code before calling ``adapt`` or
``evaluate``); ``adapt``'s and ``train``'s options are checked against ``names()``. Importing
this module does not load torch: the learners import their mathematics when they run, and
the names of ``micrl_planner.learning.prior`` re-exported here load it on first use. The registered
learners (Appendix B):

- 'micrl':    M-ICRL with a Meta-SGD lower level, the shipped default: Algorithm 1
              line 4 on the new task, by the procedure the prior was
              meta-trained through. The shipped prior (lower 'msgd'): K − 1 steps on the
              cost from ω with its learned per-parameter step sizes (``meta.msgd_lower``),
              the reward kept at θ; K − 1 solver calls, no override at test time; a larger
              ``budget`` is not spent. A prior with config['refine'] = {'tau': τ'} spends
              it solving the lower level (3) from there by Adam steps of τ'; with
              'lr_theta': a > 0 by ICRL (problem (1), reward steps of a) from there. Older
              priors: η̂ = (K−1)-step lower level, φ = θ − α ∂L(θ, η̂)/∂θ (Algorithm 3),
              with the prior's config['adapt'] overrides (``adapt_config``).
              A ``budget`` b caps the steps at b (msgd) or K at b (the others).
- 'micrl-paper': the paper's M-ICRL, Algorithm 1 with Algorithms 2–3: η̂ = K − 1 steps on
              the lower level (3) with λ > 0 from ω (plain steps of τ, or Adam steps of τ on
              the same gradient), φ = θ − α ∂L(θ, η̂)/∂θ (Algorithm 3's partial gradient);
              K solver calls; a ``budget`` b caps K at b. Its prior is meta-trained by
              Algorithm 2's hyper-gradients (``first_order_only``: Algorithm 3's alone).
- 'icrl':     problem (1) from the networks' seeded initialisation (no prior).
- 'icrl-pre': problem (1) from the jointly pre-trained prior (θ, ω).
- 'meta-irl': MaxEnt IRL with a MAML reward prior (Xu et al. 2019), no cost: φ = θ − α∇_θL
              (2 solver calls; ``budget`` is ignored).
ICRL variants run ``IcrlConfig.iterations`` upper iterations, or until ``budget`` solver calls.

The goal box is the demonstration's layout's when known, else the rule of
``drone_sim.episode.goal_box_of``.
Priors, configurations and the adapted model: ``micrl_planner.learning.prior``.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import TYPE_CHECKING

from micrl_planner.learning.settings import IcrlConfig

if TYPE_CHECKING:
    import torch

    from micrl_planner.learning.icrl import Problem
    from micrl_planner.learning.prior import AdaptedModel, Prior
    from micrl_planner.learning.settings import MetaConfig

#: re-exported from ``micrl_planner.learning.prior`` on first use (``__getattr__``): the one import
#: for callers, and importing the registry stays free of torch (``adapt`` and ``train``
#: check their options against it before torch loads).
_FROM_PRIOR = ('DATA_DIR', 'POLICY_RESOLUTION', 'AdaptedModel', 'Prior', 'adapt_config',
               'build_model', 'default_config', 'icrl_config', 'lattice', 'meta_config')


def __getattr__(name: str):
    if name in _FROM_PRIOR:
        from micrl_planner.learning import prior
        return getattr(prior, name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


class Method:
    """One learner. Subclasses set the class attributes and implement ``run``."""

    name: str = ''
    label: str = ''
    #: Table 1, drone row: {'sr': (mean, std), 'cvr': (mean, std)}, or None
    published: dict | None = None
    uses_prior: bool = True      # adapts from a trained prior (else from the initialisation)
    learns_cost: bool = True     # a cost network (else c ≡ 0)
    #: κ, the planning weight of the learned cost where the config carries none
    #: (``plan_weight``; chosen on validation layouts, docs/results.md §14)
    cost_weight: float = 1.0
    #: the planning margin (m) by which the learned cost and the walls are grown where the
    #: config carries none (``plan_margin``; chosen on validation layouts in dynamic
    #: mode, docs/results.md §14)
    margin: float = 0.0

    @property
    def trainable(self) -> bool:
        return type(self).trainer is not Method.trainer

    def effective_budget(self, budget: int | None, config: dict) -> int | None:
        """``budget``, or None when it does not cut the adaptation short (one cache key)."""
        return budget

    def run(self, problem: Problem, prior: Prior | None, config: dict,
            budget: int | None) -> tuple[torch.Tensor, torch.Tensor]:
        """Adapt on ``problem`` (the new task's demonstrations); returns (θ', η')."""
        raise NotImplementedError

    # training (``micrl train``) -----------------------------------------------------------
    def check_train(self, mcfg: MetaConfig, adapt_overrides: dict) -> None:
        """ValueError for meta-training options this method does not take."""
        if adapt_overrides:
            raise ValueError(f'--adapt-* do not apply to --method {self.name}')
        if mcfg.lower == 'msgd':
            raise ValueError(f'--lower msgd does not apply to --method {self.name}')

    def train_demos(self, task) -> list:
        """The demonstrations of a training task that its lower problem ``tr`` is built on."""
        return task.train

    def trainer(self, tasks, theta, omega, mcfg: MetaConfig, seed: int, log_step=None):
        """The trainer (MetaTrainer's interface) of this method's prior."""
        raise NotImplementedError(f'{self.name} has no trainer')


def _icrl_budget(config: dict, budget: int | None) -> int | None:
    from micrl_planner.learning.prior import icrl_config

    cfg = icrl_config(config)
    return None if budget is None or budget >= cfg.iterations * (cfg.K - 1) else budget


def _line4_budget(config: dict, budget: int | None) -> int | None:
    """The budget of Algorithm 1 line 4 (K solver calls): None where K fits in it."""
    from micrl_planner.learning.prior import adapt_config

    return None if budget is None or budget >= adapt_config(config).K else budget


def _line4(problem, prior, config: dict, budget: int | None):
    """Algorithm 1 line 4 on the new task, K capped at ``budget``: η̂ = K − 1 steps on (3)
    from ω, φ = θ − α ∂L(θ, η̂)/∂θ (``meta.adapt_reward``); returns (φ, η̂)."""
    from micrl_planner.learning.meta import adapt_reward
    from micrl_planner.learning.prior import adapt_config

    dtype = problem.model.dtype
    mcfg = adapt_config(config)
    if budget is not None:
        mcfg = dataclasses.replace(mcfg, K=max(1, min(mcfg.K, int(budget))))
    theta, eta, _ = adapt_reward(problem, prior.theta.to(dtype), prior.omega.to(dtype), mcfg)
    return theta, eta


class Micrl(Method):
    name, label = 'micrl', 'M-ICRL (Meta-SGD)'
    published = None             # Table 1's M-ICRL is the paper's algorithm: micrl-paper's row
    cost_weight = 3.0            # bench/cost_weight.py on validation (seed 2), docs/results.md §14
    margin = 0.3                 # evaluate --margin, closed loop, dynamic + gusts, validation

    def effective_budget(self, budget, config):
        from micrl_planner.learning.prior import adapt_config

        mcfg = adapt_config(config)
        if mcfg.lower != 'msgd':
            return _line4_budget(config, budget)
        if budget is None:
            return None
        return budget if config.get('refine') or budget < mcfg.K - 1 else None

    def run(self, problem, prior, config, budget):
        from micrl_planner.learning.icrl import icrl
        from micrl_planner.learning.meta import lower_level, msgd_lower
        from micrl_planner.learning.prior import adapt_config

        mcfg = adapt_config(config)
        if mcfg.lower != 'msgd':
            return _line4(problem, prior, config, budget)
        dtype = problem.model.dtype
        theta, omega = prior.theta.to(dtype), prior.omega.to(dtype)
        steps = mcfg.K - 1 if budget is None else max(0, min(mcfg.K - 1, int(budget)))
        eta, _, _ = msgd_lower(problem, theta, omega, prior.log_step.to(dtype), steps)
        refine = config.get('refine')
        if refine and budget is not None and budget > steps:
            # anytime: calls beyond the meta-trained steps go on solving (3) from η by Adam,
            # and with refine['lr_theta'] > 0 problem (1) (ICRL from the adapted θ, η)
            rest = int(budget) - steps
            if refine.get('lr_theta', 0.0) > 0:
                theta, eta = icrl(problem, theta, eta,
                                  IcrlConfig(iterations=rest, tau=float(refine['tau']),
                                             lr_theta=float(refine['lr_theta'])), budget=rest)
            else:
                eta = lower_level(problem, theta, eta, rest + 1, float(refine['tau']), 0.0,
                                  'adam')
        return theta, eta

    def check_train(self, mcfg, adapt_overrides):
        if adapt_overrides and mcfg.lower == 'msgd':
            raise ValueError('--lower msgd adapts exactly as it was meta-trained: no --adapt-*')

    def trainer(self, tasks, theta, omega, mcfg, seed, log_step=None):
        from micrl_planner.learning.meta import MetaTrainer

        return MetaTrainer(tasks, theta, omega, mcfg, seed=seed,
                           log_step=log_step if mcfg.lower == 'msgd' else None)


class MicrlPaper(Method):
    """Algorithm 1 with Algorithms 2–3 as the paper states them (module docstring)."""

    name, label = 'micrl-paper', 'M-ICRL (paper)'
    published = {'sr': (0.96, 0.02), 'cvr': (0.02, 0.02)}
    cost_weight = 4.0            # bench/cost_weight.py on validation (seed 2), results.md §18
    margin = 0.0                 # not swept (results.md §18)

    def effective_budget(self, budget, config):
        return _line4_budget(config, budget)

    def run(self, problem, prior, config, budget):
        return _line4(problem, prior, config, budget)

    def check_train(self, mcfg, adapt_overrides):
        if mcfg.lower == 'msgd':
            raise ValueError('--method micrl-paper solves the lower level (3) by --lower gd '
                             'or adam; --lower msgd is the micrl variant')
        if not (mcfg.lam > 0 and mcfg.alpha > 0 and mcfg.K >= 2):
            raise ValueError('--method micrl-paper needs --lam > 0, --alpha > 0 and --K ≥ 2 '
                             '(the proximal lower level and the reward step of the paper)')
        if adapt_overrides:
            raise ValueError('--method micrl-paper adapts as it was meta-trained: no --adapt-*')

    def trainer(self, tasks, theta, omega, mcfg, seed, log_step=None):
        from micrl_planner.learning.meta import MetaTrainer

        return MetaTrainer(tasks, theta, omega, mcfg, seed=seed)


class Icrl(Method):
    name, label = 'icrl', 'ICRL'
    published = {'sr': (0.62, 0.07), 'cvr': (0.16, 0.10)}
    uses_prior = False
    margin = 0.1                 # the same sweep as M-ICRL's

    def effective_budget(self, budget, config):
        return _icrl_budget(config, budget)

    def run(self, problem, prior, config, budget):
        from micrl_planner.learning.icrl import icrl
        from micrl_planner.learning.prior import icrl_config

        theta0, omega0 = problem.model.initial()
        return icrl(problem, theta0, omega0, icrl_config(config), budget=budget)


class IcrlPre(Method):
    name, label = 'icrl-pre', 'ICRL(pre)'
    published = {'sr': (0.71, 0.06), 'cvr': (0.11, 0.08)}
    cost_weight = 1.5            # the same sweep (ICRL's best is 1, the default)
    margin = 0.1                 # the same sweep as M-ICRL's

    def effective_budget(self, budget, config):
        return _icrl_budget(config, budget)

    def run(self, problem, prior, config, budget):
        from micrl_planner.learning.icrl import icrl
        from micrl_planner.learning.prior import icrl_config

        dtype = problem.model.dtype
        return icrl(problem, prior.theta.to(dtype), prior.omega.to(dtype), icrl_config(config),
                    budget=budget)

    def train_demos(self, task):
        return task.train + task.eval      # Appendix B's pooled D_i

    def trainer(self, tasks, theta, omega, mcfg, seed, log_step=None):
        from micrl_planner.learning.baselines import JointTrainer

        return JointTrainer(tasks, theta, omega, mcfg, seed=seed)


class MetaIrl(Method):
    name, label = 'meta-irl', 'Meta-IRL'
    published = {'sr': (0.45, 0.10), 'cvr': (0.33, 0.12)}
    learns_cost = False

    def effective_budget(self, budget, config):
        return None                        # one reward step fits any budget

    def run(self, problem, prior, config, budget):
        from micrl_planner.learning.meta import adapt_reward
        from micrl_planner.learning.prior import adapt_config

        dtype = problem.model.dtype
        theta, eta, _ = adapt_reward(problem, prior.theta.to(dtype), prior.omega.to(dtype),
                                     dataclasses.replace(adapt_config(config), K=1))
        return theta, eta

    def trainer(self, tasks, theta, omega, mcfg, seed, log_step=None):
        from micrl_planner.learning.baselines import meta_irl_config
        from micrl_planner.learning.meta import MetaTrainer

        return MetaTrainer(tasks, theta, omega, meta_irl_config(mcfg), seed=seed)


REGISTRY: dict[str, Method] = {}


def register(method: Method) -> Method:
    """Add (or replace) a learner under ``method.name``; returns it."""
    if not method.name or not method.label:
        raise ValueError('a Method needs a name and a label')
    REGISTRY[method.name] = method
    return method


def get(name: str) -> Method:
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f'unknown method {name!r}; choose one of '
                         f'{", ".join(names())}') from None


def names(trainable: bool = False, uses_prior: bool = False) -> tuple[str, ...]:
    """The registered names, in registration order; only the trainable ones, or only those
    that adapt from a prior, when asked."""
    return tuple(n for n, m in REGISTRY.items()
                 if (m.trainable or not trainable) and (m.uses_prior or not uses_prior))


def describe(trainable: bool = False) -> str:
    """'micrl (M-ICRL) | icrl (ICRL) | …': the registered names with their labels, for help."""
    return ' | '.join(f'{n} ({REGISTRY[n].label})' for n in names(trainable))


for _m in (Micrl(), MicrlPaper(), Icrl(), IcrlPre(), MetaIrl()):
    register(_m)


def plan_margin(config: dict, method: str) -> float:
    """The planning margin (m): config['plan']['margin'] where the prior carries one, else
    the method's validated default (``Method.margin``)."""
    plan = config.get('plan') or {}
    return float(plan.get('margin', get(method).margin))


def plan_weight(config: dict, method: str) -> float:
    """κ: config['plan']['cost_weight'] where the prior carries one, else the method's
    validated default (``Method.cost_weight``)."""
    plan = config.get('plan') or {}
    return float(plan.get('cost_weight', get(method).cost_weight))


def rebuild(method: str, config: dict, theta, eta, goal_box, solver_calls: int) -> AdaptedModel:
    """The AdaptedModel of ``method`` from its adapted parameters, planned by the method's
    rules (``plan_weight``, ``plan_margin``) unless the prior's config carries its own."""
    from micrl_planner.learning.prior import AdaptedModel

    return AdaptedModel.from_params(method, config, theta, eta, goal_box, solver_calls,
                                    learns_cost=get(method).learns_cost,
                                    cost_weight=plan_weight(config, method),
                                    margin=plan_margin(config, method))


def load_prior(path, n_headings: int | None = None) -> Prior:
    """``Prior.load`` (every check of the file), refused as well when its method is not
    registered; CheckpointError (one line) otherwise."""
    from micrl_planner.learning.checkpoint import CheckpointError
    from micrl_planner.learning.prior import Prior

    prior = Prior.load(path, n_headings)
    if prior.method not in REGISTRY:
        raise CheckpointError(f'{path}: refused, unknown method {prior.method!r}')
    return prior


@functools.lru_cache(maxsize=8)
def load_default_prior(method: str) -> Prior | None:
    """The shipped prior of ``method`` (micrl_planner/data/<method>.pt); None for a method
    that adapts from no prior (ICRL)."""
    from micrl_planner.learning.checkpoint import CheckpointError
    from micrl_planner.learning.prior import DATA_DIR

    if not get(method).uses_prior:
        return None
    path = DATA_DIR / f'{method}.pt'
    if not path.is_file():
        raise CheckpointError(f'{path}: no shipped prior for {method!r} '
                                 f'(train one with `micrl train --method {method}`)')
    return load_prior(path)


def effective_budget(method: str, prior: Prior | None, budget: int | None,
                     seed: int = 0) -> int | None:
    """``budget``, or None when it does not cut the method short (ICRL variants that finish
    their ``IcrlConfig.iterations`` within it, M-ICRL when its K fits; Meta-IRL ignores a
    budget): the same adaptation, so one key for it."""
    from micrl_planner.learning.prior import default_config

    config = prior.config if prior is not None else default_config(seed=seed)
    return get(method).effective_budget(budget, config)


def adapt(method: str, demo, prior: Prior | None = None, budget: int | None = None,
          seed: int = 0, config: dict | None = None) -> AdaptedModel:
    """Adapt ``method`` to one demonstration, or to a list of demonstrations of one task
    (module docstring); returns an AdaptedModel."""
    return next(adapt_anytime(method, demo, prior, (budget,), seed, config))


def adapt_anytime(method: str, demo, prior: Prior | None = None, budgets=(None,),
                  seed: int = 0, config: dict | None = None):
    """``adapt`` at each of ``budgets`` in turn (increasing; None: the method's own), yielding
    one AdaptedModel per budget. One Problem serves them all: its cache of solves
    (``Problem.KEEP``) hands a budget's solves to the next, so the model at budget B costs,
    beyond the one before it, the calls between the two (M-ICRL's steps are its prefixes) and
    its own final solve; ``solver_calls`` and ``adapt_seconds`` count from the start."""
    import torch

    from drone_sim.episode import goal_box_of
    from micrl_planner.learning.icrl import CallCounter, Problem
    from micrl_planner.learning.prior import build_model, default_config

    demos = list(demo) if isinstance(demo, (list, tuple)) else [demo]
    if not demos:
        raise ValueError('adapt needs at least one demonstration')
    learner = get(method)
    torch.manual_seed(seed)
    t0 = time.perf_counter()
    if learner.uses_prior and prior is None:
        prior = load_default_prior(method)
    cfg = prior.config if prior is not None else (config or default_config(seed=seed))
    model = build_model(cfg, use_cost=learner.learns_cost)
    counter = CallCounter()
    goal = goal_box_of(demos[0])
    problem = Problem(model, goal, demos, gamma=cfg['gamma'], counter=counter)
    for budget in budgets:
        theta, eta = learner.run(problem, prior, cfg, budget)
        inner = time.perf_counter() - t0
        out = rebuild(method, cfg, theta, eta, goal, counter.calls)
        out.adapt_seconds = inner
        yield out
