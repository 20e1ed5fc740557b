"""`train`'s command line, parsed before torch loads (``--help`` in well under a second);
the work is ``train.main``. ``--method`` takes the registry's trainable methods
(``methods.names(trainable=True)``; importing the registry does not load torch)."""

from __future__ import annotations

import sys

from drone_sim.cli import Parser
from micrl_planner.learning import methods
from micrl_planner.learning.settings import IcrlConfig, MetaConfig

#: ``--preset shipped``: the options each shipped prior (micrl_planner/data/<method>.pt) was
#: trained with, on a dataset of ``generate --train-tasks 50 --eval-demos 50 --test-tasks 10
#: --seed 0 --eval-starts generalize`` (docs/reproducing.md); options given still win.
PRESETS = {
    'micrl': dict(iterations=200, max_eval=10, save_every=10, threads=1, seed=0, fourier=4,
                  lower='msgd', K=11, tau=2.5e-3, alpha=0.0, lam=0.0, lr_theta=3e-3,
                  lr_omega=3e-3, lr_steps=2e-2),
    'micrl-paper': dict(iterations=120, max_eval=10, save_every=10, threads=1, seed=0,
                        fourier=4, lower='adam', K=11, tau=5e-3, implicit='cg', lam=1.0,
                        alpha=0.02, lr_theta=3e-3, lr_omega=3e-3),
    'icrl-pre': dict(iterations=150, max_eval=10, save_every=10, threads=1, seed=0,
                     lr_theta=5e-3, lr_omega=5e-3, icrl_lr=2e-2),
    'meta-irl': dict(iterations=150, max_eval=10, save_every=10, threads=1, seed=0,
                     reward_bound=25.0),
}


def parse(argv):
    d = MetaConfig()
    p = Parser('train', 'A dataset of demonstrations -> a prior checkpoint (M-ICRL, '
               'Algorithm 1, or a baseline);\nresumable, bit-identical for one seed.',
               example='train --data data/paper/manifest.json --method micrl --preset shipped '
                       '--out out/micrl.pt')
    p.add_argument('--data', required=True, help='dataset manifest (DIR/manifest.json or DIR)')
    p.add_argument('--method', default='micrl', choices=methods.names(trainable=True),
                   help=f'the learner whose prior is trained: {methods.describe(True)}')
    p.add_argument('--out', required=True, help='checkpoint to write (.pt)')
    p.add_argument('--preset', choices=('shipped',),
                   help="shipped: every option below at the recipe of --method's shipped "
                        f'prior ({", ".join(PRESETS)}); an option given on the command line '
                        'wins')
    p.add_argument('--seed', type=int, default=0, help='seed of the batches and the networks')
    p.add_argument('--iterations', type=int, default=300, help='meta-iterations')
    p.add_argument('--resume', help='checkpoint of an earlier run to continue')
    p.add_argument('--overwrite', action='store_true',
                   help='replace an existing --out (refused otherwise, unless it is --resume)')
    p.add_argument('--init', help="prior whose θ, ω initialise this run (Algorithm 1's "
                                  'θ(0), ω(0)), e.g. an icrl-pre prior')
    p.add_argument('--resolution', type=float, default=0.2, help='training lattice (m)')
    p.add_argument('--gamma', type=float, default=0.99, help='discount factor γ')
    p.add_argument('--reward-bound', type=float, default=None,
                   help='C_r: the reward lies in (-C_r, -3) (default: networks.reward_config)')
    p.add_argument('--fourier', type=int, default=0,
                   help="octaves of the networks' positional encoding of (x, y) (0 = none)")
    p.add_argument('--max-eval', type=int, default=None, help='D_eval demos kept per task')
    p.add_argument('--max-tasks', type=int, default=None, help='training tasks kept')
    meanings = {'alpha': 'reward adaptation step α (φ = θ − α ∂L/∂θ, eq. 2)',
                'lam': 'proximal weight λ of the lower level (eq. 3)',
                'tau': 'lower-level step size τ', 'beta': 'Algorithm 3 step size β',
                'delta': 'perturbation δ of Algorithm 2 (eqs. 6-7)',
                'lr_theta': 'meta step size of θ (Algorithm 1, line 8)',
                'lr_omega': 'meta step size of ω (Algorithm 1, line 8)',
                'clip': "largest norm of a task's hyper-gradient (0 = no clipping)"}
    for name, meaning in meanings.items():
        p.add_argument('--' + name.replace('_', '-'), type=float, default=getattr(d, name),
                       help=meaning)
    p.add_argument('--K', type=int, default=d.K,
                   help='iterations K: the lower level and Algorithm 3 each run K − 1 steps')
    p.add_argument('--lower', choices=('gd', 'adam', 'msgd'), default=d.lower,
                   help='lower-level steps during meta-training (gd: eq. 3; msgd: '
                        'learned per-parameter steps from --tau, used unchanged at test time)')
    p.add_argument('--implicit', choices=('gd', 'cg'), default=d.implicit,
                   help='how Algorithm 3 solves problem (10): gd (its steps of --beta) or cg '
                        '(conjugate gradients on the same system)')
    p.add_argument('--first-order', action='store_true',
                   help="hyper-gradients by Algorithm 3's partial gradients alone (without "
                        "Algorithm 2's ±δ correction of the reward step)")
    p.add_argument('--lr-steps', type=float, default=d.lr_steps,
                   help='msgd: meta step size of the log step sizes')
    p.add_argument('--step-sizes', choices=('shared', 'per-step'), default=d.step_sizes,
                   help='msgd: one learned step size vector for every step, or one per step')
    p.add_argument('--outer-loss', default=d.outer_loss,
                   help="msgd: last (the outer loss at the last step's adaptation), every (its "
                        'mean over every step: each budget an adaptation of its own) or steps '
                        "such as 1,3,10 (its mean over those)")
    p.add_argument('--refine-tau', type=float,
                   help='msgd: Adam step with which a budget beyond the K − 1 learned steps '
                        'goes on solving the lower level (stored in the prior)')
    p.add_argument('--refine-lr-theta', type=float, default=None,
                   help='with --refine-tau: the refinement runs ICRL, reward Adam steps of A')
    p.add_argument('--adapt-K', type=int, help='M-ICRL on a new task: K (default --K)')
    p.add_argument('--adapt-tau', type=float, help='... its lower-level step (default --tau)')
    p.add_argument('--adapt-lam', type=float, help='... its proximal weight (default --lam)')
    p.add_argument('--adapt-lower', choices=('gd', 'adam'),
                   help='... its lower-level steps (default --lower)')
    p.add_argument('--batch', type=int, default=d.batch, help='tasks per meta-iteration B')
    p.add_argument('--icrl-lr', type=float, default=IcrlConfig().lr_theta,
                   help='step size (θ and η) of the ICRL fine-tuning a prior gets on a new '
                        'task (stored in the prior; used by icrl-pre at adaptation)')
    p.add_argument('--threads', type=int, default=None,
                   help='torch threads of each rank (default 2; 1 per rank with several)')
    p.add_argument('--workers', type=int, default=1,
                   help='ranks on this machine (torch.distributed, gloo), each computing its '
                        'share of every batch; under torchrun leave it out')
    p.add_argument('--val-tasks', type=int, default=0,
                   help='the last N training tasks are held out: not trained on; their D_eval '
                        'NLL under the adaptation from their D_tr is logged (val_nll)')
    p.add_argument('--val-every', type=int, default=10,
                   help='log the held-out tasks every N iterations')
    p.add_argument('--curve', help='learning-curve PNG (default: OUT with .png)')
    p.add_argument('--save-every', type=int, default=25,
                   help='write the checkpoint every N iterations')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    if _given(argv, '--preset') == 'shipped':
        method = _given(argv, '--method') or 'micrl'
        if method not in PRESETS:
            p.error(f'--preset shipped: no shipped prior of {method} '
                    f'(one of {", ".join(PRESETS)})')
        p.set_defaults(**PRESETS[method])
    return p.parse_args(argv)


def _given(argv, option: str) -> str | None:
    """The value given to ``option`` in ``argv`` (``--x V`` or ``--x=V``; the last wins), or
    None: read before parsing, so that a preset sets the defaults the parse then uses."""
    value = None
    for i, arg in enumerate(argv):
        if arg == option and i + 1 < len(argv):
            value = argv[i + 1]
        elif arg.startswith(option + '='):
            value = arg.split('=', 1)[1]
    return value


def main(argv=None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    from micrl_planner.training import train
    return train.main(args=args)


if __name__ == '__main__':
    sys.exit(main())
