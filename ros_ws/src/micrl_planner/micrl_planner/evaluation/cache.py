"""The adapted-model cache: every adaptation stored as a safe checkpoint, keyed by everything
that changes it (``cache_key``: method, demonstrations, the prior's θ, ω, learned step sizes
and configuration, budget and seed), so other protocols and modes only fly.

The planning rules (config['plan']: κ, ``methods.plan_weight``, and the margin) do not change
the adaptation: they are left out of the key, and a stored model plans with the current
prior's."""

from __future__ import annotations

import hashlib
import json
import logging
import pathlib
import time

import numpy as np

from micrl_planner.evaluation.tasks import TestTask

log = logging.getLogger(__name__)


def _digest(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(np.ascontiguousarray(p, dtype=np.float64).tobytes())
        elif hasattr(p, 'detach'):
            h.update(p.detach().double().numpy().tobytes())
        else:
            h.update(json.dumps(p, sort_keys=True, default=str).encode())
    return h.hexdigest()


def cache_key(method: str, task: TestTask, prior, budget, seed: int) -> str:
    """The hex digest naming one adaptation: every input that changes it (``budget`` as
    ``effective_budget`` returns it), none of the planning rules."""
    from micrl_planner.learning.methods import default_config

    demo_parts = [np.concatenate([d.states.ravel(), d.actions.ravel()]) for d in task.demos]
    if prior is None:     # no prior (ICRL): the networks' initialisation is default_config's
        prior_parts = [default_config(seed=seed)]
    else:
        prior_parts = [prior.theta, prior.omega,
                       {k: v for k, v in prior.config.items() if k != 'plan'}]
        if prior.log_step is not None:                 # M-ICRL's learned step sizes
            prior_parts.append(prior.log_step)
    return _digest(method, budget, seed, *demo_parts, *prior_parts)


def _stored(path: pathlib.Path, key: str, plan: dict, build):
    """(model, seconds) of the cache entry at ``path`` when it is whole and of ``key``, else
    None: a missing, unreadable or damaged entry (wrong fields, shapes or types, values that
    are not finite) is logged and adapted again, then overwritten."""
    import torch

    from drone_sim.errors import MicrlError
    from micrl_planner.learning import checkpoint as ck

    if not path.is_file():
        return None
    try:
        tensors, meta = ck.load_checkpoint(path)
        if meta.get('key') != key:
            return None
        if not all(torch.isfinite(tensors[k]).all() for k in ('theta', 'eta')):
            raise ValueError('theta or eta is not finite')
        config = {k: v for k, v in meta['config'].items() if k != 'plan'}
        if plan:
            config['plan'] = plan
        seconds = float(meta['adapt_s'])
        if not (np.isfinite(seconds) and seconds >= 0):
            raise ValueError(f'adapt_s {seconds}')
        return build(config, tensors, meta), seconds
    except (MicrlError, KeyError, TypeError, ValueError, AttributeError, RuntimeError) as exc:
        log.warning('%s: damaged cache entry, adapting again (%s: %s)', path,
                    type(exc).__name__, ' '.join(str(exc).split())[:160])
        return None


def adapt_cached(method: str, task: TestTask, prior, budget, seed: int,
                 cache: pathlib.Path | None):
    """``methods.adapt`` on the task's demonstrations, or its stored result from ``cache``.

    Returns (AdaptedModel, adaptation seconds as measured when it was adapted)."""
    from micrl_planner.learning import checkpoint as ck
    from micrl_planner.learning.methods import adapt, effective_budget, rebuild

    budget = effective_budget(method, prior, budget, seed)
    key = None
    if cache is not None:
        plan = {} if prior is None else prior.config.get('plan', {})
        key = cache_key(method, task, prior, budget, seed)
        path = cache / f'{method}-{task.task_id}-{key[:16]}.pt'
        stored = _stored(path, key, plan, lambda c, t, m: rebuild(
            method, c, t['theta'], t['eta'], m['goal_box'], m['solver_calls'] - 1))
        if stored is not None:
            return stored
    t0 = time.perf_counter()
    model = adapt(method, task.demos, prior, budget=budget, seed=seed)
    secs = time.perf_counter() - t0
    if key is not None:
        cache.mkdir(parents=True, exist_ok=True)
        ck.save_checkpoint(path, {'theta': model.theta, 'eta': model.eta},
                           {'key': key, 'method': method, 'config': model.config,
                            'goal_box': list(model.goal_box),
                            'solver_calls': model.solver_calls, 'adapt_s': secs},
                           model.config['n_headings'])
    return model, secs
