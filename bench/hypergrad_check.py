"""Is the paper's hyper-gradient a descent direction of the meta-objective it is used on?

    python bench/hypergrad_check.py --data DIR/manifest.json [--prior micrl-paper.pt]
        [--tasks 0,1,...] [--set K=11,lam=1 ...] [--eps 3e-3,1e-2] [--objective] [--init]
        [--json OUT.json]

For each training task i of ``--data`` (its D_tr and its first 10 D_eval demonstrations) and
each setting of the lower level (``--set``: MetaConfig fields over the prior's own), the
meta-objective of Algorithm 1 is the deterministic function of the prior

    F_i(θ, ω) = L(φ, η̂(φ, ω, D_eval, K); D_eval),  φ = θ − α Δ_θ(θ, ω, D_tr, D_tr)

(``meta.adapt_reward`` then ``meta.partial_gradient``: what ``MetaTrainer`` logs as its
loss). Printed per task: the residual ‖∇(3)‖ of the lower level (3) at η̂ against its value
at η = ω (how far the K − 1 steps got), and the slope of F_i along the unit direction of
Algorithm 2's hyper-gradient g = (∇_θ, ∇_ω): predicted (‖g‖) and measured by central finite
differences of F_i at each ``--eps`` (solver tolerance 1e-10). A measured slope ≤ 0 means
that the meta-step −g does not descend F_i. The same two slopes for Algorithm 3's ∂F/∂φ on
its own (the reward part before the ±δ correction) isolate the implicit term.
``--objective`` prints only each F_i and their mean (``--init``: at the networks'
initialisation): whether meta-training lowered the objective on a fixed set of tasks.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib

import numpy as np
import torch

from micrl_planner.learning import meta
from micrl_planner.learning.icrl import CallCounter, Problem
from micrl_planner.learning.methods import Prior, build_model, get, load_default_prior
from micrl_planner.training.data import load_dataset


def parse_set(spec: str, base: meta.MetaConfig) -> meta.MetaConfig:
    """'K=51,lam=100' -> ``base`` with those fields (typed as ``base``'s)."""
    cfg = base
    for kv in filter(None, spec.split(',')):
        k, _, v = kv.partition('=')
        cfg = dataclasses.replace(cfg, **{k: type(getattr(base, k))(v)})
    return cfg


def objective(tr, ev, theta, omega, cfg) -> float:
    phi, _, _ = meta.adapt_reward(tr, theta, omega, cfg)
    return meta.partial_gradient(ev, ev, phi, omega, cfg).nll


def slopes(f, x0, direction, eps) -> list[float]:
    """Central differences of f along the unit ``direction`` at each step in ``eps``."""
    return [(f(x0 + e * direction) - f(x0 - e * direction)) / (2 * e) for e in eps]


def check_task(tr, ev, theta, omega, cfg, eps) -> dict:
    phi, _, _ = meta.adapt_reward(tr, theta, omega, cfg)
    part = meta.partial_gradient(ev, ev, phi, omega, cfg)      # η̂ on D_eval and ∂F/∂φ
    res0 = float(ev.grad_eta(phi, omega).norm())
    res = float((ev.grad_eta(phi, part.eta) + cfg.lam * (part.eta - omega)).norm())
    hg = meta.hyper_gradient(tr, ev, ev, theta, omega, phi, cfg)
    g = torch.cat([hg.g_theta, hg.g_omega])
    n_t = theta.numel()
    u = g / g.norm()
    full = slopes(lambda x: objective(tr, ev, x[:n_t], x[n_t:], cfg),
                  torch.cat([theta, omega]), u, eps)
    v = part.d_theta / part.d_theta.norm()
    inner = slopes(lambda p: meta.partial_gradient(ev, ev, p, omega, cfg).nll, phi, v, eps)
    return {'F': float(hg.nll_eval), 'residual': res, 'residual_at_omega': res0,
            'predicted': float(g.norm()), 'measured': full,
            'phi_predicted': float(part.d_theta.norm()), 'phi_measured': inner}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--data', required=True, help='training dataset manifest')
    ap.add_argument('--prior', help='micrl-paper prior (default: the shipped one)')
    ap.add_argument('--tasks', default='0,5,10,15,20,25,30,35,40,45')
    ap.add_argument('--set', action='append', default=[], metavar='FIELD=V,...',
                    help="lower-level settings over the prior's MetaConfig ('' = as shipped)")
    ap.add_argument('--eps', default='3e-3,1e-2')
    ap.add_argument('--objective', action='store_true',
                    help='only F_i of each task and their mean (no slopes): the objective itself')
    ap.add_argument('--init', action='store_true',
                    help="the networks' initialisation in place of the prior's θ, ω")
    ap.add_argument('--json', default='')
    args = ap.parse_args(argv)
    prior = Prior.load(args.prior) if args.prior else load_default_prior('micrl-paper')
    cfg = prior.config
    base = meta.MetaConfig(**cfg['meta'])
    data = load_dataset(args.data, max_eval=10)
    model = build_model(cfg, use_cost=True)
    theta, omega = (model.initial() if args.init else
                    (prior.theta.to(model.dtype), prior.omega.to(model.dtype)))
    eps = [float(e) for e in args.eps.split(',')]
    out = {}
    for spec in args.set or ['']:
        mc = parse_set(spec, base)
        rows = []
        for i in (int(t) for t in args.tasks.split(',')):
            t = data.train_tasks[i]
            tr = Problem(model, t.goal_box(), get(prior.method).train_demos(t),
                         gamma=cfg['gamma'], counter=CallCounter(), tol=1e-10)
            ev = Problem(model, t.goal_box(), t.eval, gamma=cfg['gamma'], counter=tr.counter,
                         task=tr.task, tol=1e-10)
            if args.objective:
                rows.append({'task': t.task_id, 'F': objective(tr, ev, theta, omega, mc)})
                continue
            r = dict(check_task(tr, ev, theta, omega, mc, eps), task=t.task_id)
            rows.append(r)
            print(f"{spec or 'shipped':<22} {t.task_id}: residual {r['residual']:7.3g} "
                  f"(at ω {r['residual_at_omega']:.3g})  slope along g: predicted "
                  f"{r['predicted']:+.4g}, measured " +
                  ', '.join(f'{s:+.4g}' for s in r['measured']) +
                  f"  | ∂F/∂φ: {r['phi_predicted']:+.4g}, measured " +
                  ', '.join(f'{s:+.4g}' for s in r['phi_measured']), flush=True)
        if args.objective:
            print(f"{spec or 'shipped':<22} mean F over {len(rows)} tasks "
                  f"{np.mean([r['F'] for r in rows]):.3f}", flush=True)
            out[spec or 'shipped'] = {'config': dataclasses.asdict(mc), 'tasks': rows}
            continue
        m = np.array([r['measured'] for r in rows])
        ratio = np.array([r['residual'] / r['residual_at_omega'] for r in rows])
        rel = m[:, 0] / np.array([r['predicted'] for r in rows])
        print(f"{spec or 'shipped':<22} descends on {int((m > 0).all(axis=1).sum())} of "
              f'{len(rows)} tasks at every ε; residual ratio median {np.median(ratio):.2f}; '
              f'measured/predicted slope median {np.median(rel):+.3f}')
        out[spec or 'shipped'] = {'config': dataclasses.asdict(mc), 'eps': eps, 'tasks': rows}
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(out, indent=1) + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
