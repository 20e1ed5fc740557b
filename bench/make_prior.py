"""Controls for the meta-prior: a prior's (θ, ω) with M-ICRL's fast procedure (lower 'msgd').

    python bench/make_prior.py --from PRIOR.pt --out OUT.pt --steps N (--tau A | --steps-of P.pt)
    python bench/make_prior.py --from PRIOR.pt --out OUT.pt --icrl-lr A
    python bench/make_prior.py --from init --seed 2 --out OUT.pt --icrl-lr A --plan 1,0

Writes an M-ICRL prior file whose reward and cost priors are those of ``--from`` (e.g. the
pooled ICRL(pre) prior, or ``init`` for the networks' initialisation) and whose procedure is
N learned-step cost steps: the step sizes of ``--steps-of`` (an msgd prior: "the pooled prior
with M-ICRL's exact procedure") or one scalar ``--tau`` for every parameter (the untrained
procedure, used on the validation split to choose the initial step size). ``evaluate --prior
micrl=OUT.pt`` then flies it exactly as it flies the shipped prior.

``--icrl-lr A`` instead writes an ICRL(pre) prior (``evaluate --prior icrl-pre=OUT.pt``) with
the same (θ, ω) whose ICRL fine-tuning on a new task takes Adam steps of A (θ and η): the
baselines' test-time step size, tuned on the validation split like M-ICRL's. From
``init --seed S`` it is ICRL's own start under ``evaluate --seed S`` (``methods.Icrl`` adapts
from ``default_config(seed=S)``'s networks), so the file flies ICRL with another step size
(``--fourier N``: ICRL on networks with the variant's encoding of N octaves instead).
``--plan KAPPA,MARGIN`` stores the planning weight κ and margin (m) the file is planned with
(``config['plan']``), e.g. ``1,0`` for the paper's policy.
"""

from __future__ import annotations

import argparse
import copy
import math
import sys

import torch

from micrl_planner.learning import methods as M


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--from', dest='src', required=True, help="prior file, or 'init'")
    p.add_argument('--out', required=True)
    p.add_argument('--steps', type=int)
    p.add_argument('--seed', type=int, default=0,
                   help="with --from init: the seed of the networks' initialisation")
    p.add_argument('--fourier', type=int, default=0,
                   help="with --from init: octaves of the networks' encoding of (x, y)")
    p.add_argument('--plan', help='KAPPA,MARGIN: plan with cost weight KAPPA and margin (m)')
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument('--icrl-lr', type=float)
    g.add_argument('--tau', type=float)
    g.add_argument('--steps-of', help='msgd prior whose learned step sizes are used')
    args = p.parse_args(argv)
    if args.src == 'init':
        config = M.default_config(seed=args.seed, fourier=args.fourier)
        theta, omega = M.build_model(config).initial()
    else:
        src = M.Prior.load(args.src)
        config, theta, omega = copy.deepcopy(src.config), src.theta, src.omega
    if args.plan is not None:
        try:
            kappa, margin = (float(v) for v in args.plan.split(','))
        except ValueError:
            p.error(f'--plan: KAPPA,MARGIN, got {args.plan!r}')
        config['plan'] = {'cost_weight': kappa, 'margin': margin}
    if args.icrl_lr is not None:
        config['icrl'] = dict(config['icrl'], lr_theta=args.icrl_lr, tau=args.icrl_lr)
        kept = {} if args.src == 'init' else {
            k: v for k, v in src.metadata.items() if k not in ('method', 'config')}
        M.Prior('icrl-pre', theta, omega, config).save(args.out, extra_meta=kept)
        print(f'wrote {args.out}')
        return 0
    if args.steps is None:
        p.error('--steps is required with --tau or --steps-of')
    config.pop('refine', None)
    if args.steps_of:
        ref = M.Prior.load(args.steps_of)
        log_step, tau = ref.log_step, ref.config['meta']['tau']
        if ref.config.get('refine'):
            config['refine'] = dict(ref.config['refine'])
    else:
        log_step, tau = torch.full_like(omega, math.log(args.tau)), args.tau
    config['meta'] = dict(config['meta'], lower='msgd', K=args.steps + 1, tau=tau, alpha=0.0,
                          lam=0.0)
    config.pop('adapt', None)
    config['train'] = dict(config.get('train', {}), control=f'make_prior from {args.src}',
                           steps_of=args.steps_of)
    M.Prior('micrl', theta, omega, config, log_step=log_step).save(args.out)
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
