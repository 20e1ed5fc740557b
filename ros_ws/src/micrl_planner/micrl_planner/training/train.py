"""`train`: a dataset of demonstrations -> a prior checkpoint (M-ICRL or a baseline).

    train --data DIR/manifest.json --method micrl|icrl-pre|meta-irl --out PRIOR.pt
          [--seed 0] [--iterations N] [--resume CKPT] [--resolution 0.2] [--max-eval N]
          [--batch B] [--alpha A] [--lam L] [--K K] [--tau T] [--beta B] [--delta D]
          [--lr-theta LR] [--lr-omega LR] [--threads 2] [--curve PNG] [--save-every N]
          [--workers N]
          [--lower gd|adam|msgd] [--lr-steps LR] [--refine-tau T] [--refine-lr-theta A]
          [--fourier N] [--reward-bound C_r]

- micrl: Algorithm 1 with Algorithms 2–3 (``meta.MetaTrainer``), D_h = D_eval; with
  ``--lower msgd`` (the shipped prior) the inner loop is K − 1 learned-step cost steps on D_tr
  and the hyper-gradient is exact through them (``meta.unrolled_hyper_gradient``); the step
  sizes are learned with θ and ω, stored in the prior and used unchanged by ``adapt``.
- icrl-pre: joint pre-training on all demonstrations of all training tasks
  (``baselines.JointTrainer``).
- meta-irl: Algorithm 1 with no cost and K = 1, i.e. MAML on the MaxEnt-IRL reward.

The progress bar shows the objective (loss: discounted NLL of D_eval at the adapted
parameters) and the held-out NLL (−log π per step of
each batch task's D_eval under the model adapted from its D_tr alone). The checkpoint holds
θ, ω, the optimiser state and the learning curve, so ``--resume`` continues a run exactly
(same batches, same numbers); two runs with one seed write identical checkpoints. The
learning curve is saved as a PNG beside the checkpoint (``--curve``).
Bad input: one line on stderr, exit 2, before any work: options, an ``--out`` that cannot be
written, or one that exists and is not the ``--resume`` checkpoint (``--overwrite`` replaces
it), a missing, malformed or tampered dataset (every bag checked against its SHA-256).
Ctrl-C: the iteration under way finishes, the checkpoint is saved and the exit status is 130.

Several ranks (``learning.distributed``): ``--workers N`` on this machine, or one rank
per process under torchrun (``torchrun --nnodes M --nproc-per-node N --rdzv-backend c10d
--rdzv-endpoint HOST:PORT -m micrl_planner.cli.train ...``). Every rank loads the whole dataset
and draws the same batches (the same seeded generator); batch task j is computed by rank
j mod N, and the per-task hyper-gradients are exchanged by one gloo all_reduce a step (a
zero-padded table: exact), then summed in batch order on every rank, so the checkpoint is
bit-identical to a single process's at the same ``--threads``. Rank 0 alone writes the
checkpoints and the curve and draws the progress bar; ``--resume`` works with any number of
ranks. Each rank runs ``--threads`` torch threads (default 2 alone, 1 with several ranks).
"""

from __future__ import annotations

import dataclasses
import io
import logging
import os
import pathlib
import signal
import sys
import threading
import time

import numpy as np
import torch

from drone_sim.errors import OutputError, check_output, exit_130_on_interrupt, lock_output
from drone_sim.files import replace_atomically
from micrl_planner.learning import checkpoint as ck
from micrl_planner.learning import distributed
from micrl_planner.learning.icrl import CallCounter, IcrlConfig, Problem
from micrl_planner.learning.meta import MetaConfig, MetaTask
from micrl_planner.learning.methods import Prior, build_model, default_config, get, load_prior
from micrl_planner.training.data import DataError, Dataset, load_dataset

log = logging.getLogger(__name__)


def make_tasks(dataset: Dataset, config: dict, method: str, counter: CallCounter):
    """MetaTask per training task: Problems on D_tr, D_eval (D_h = D_eval) on one lattice;
    ``tr`` holds the method's ``train_demos`` (ICRL(pre) pools D_tr ∪ D_eval)."""
    learner = get(method)
    model = build_model(config, use_cost=learner.learns_cost)
    out = []
    for t in dataset.train_tasks:
        if not t.eval:
            raise DataError(f'{dataset.source}: training task {t.task_id} has no evaluation '
                            f'demonstrations (D_eval)')
        goal = t.goal_box()
        tr = Problem(model, goal, learner.train_demos(t), gamma=config['gamma'], counter=counter)
        ev = Problem(model, goal, t.eval, gamma=config['gamma'], counter=counter, task=tr.task)
        out.append(MetaTask(tr=tr, eval=ev, h=ev))
    return model, out


def heldout_nll(method: str, val: list[MetaTask], theta, omega, config: dict,
                log_step=None) -> float:
    """Mean NLL per step of each held-out task's D_eval under the model ``method`` adapts
    from that task's D_tr alone, by its own test-time procedure (``Method.run``)."""
    prior = Prior(method, theta, omega, config, log_step=log_step)
    out = []
    for task in val:
        task.tr.reset()
        task.eval.reset()
        th, eta = get(method).run(task.tr, prior, config, None)
        out.append(task.eval.nll(th, eta))
        task.tr.reset()
        task.eval.reset()
    return float(np.mean(out))


def _dataset_name(source: str) -> str:
    """The dataset's folder name for a plot title (no machine path): DIR of DIR/manifest.json."""
    p = pathlib.PurePath(source)
    return p.parent.name if p.name == 'manifest.json' else p.name


def save_curve(curve: list[dict], path: pathlib.Path, title: str, method: str = '') -> None:
    """The training curve: the meta-objective and the training tasks' D_eval NLL per step
    under the adaptation from their own D_tr, every iteration (thin) and a running mean, with
    the held-out tasks' (``val_nll``, ``--val-tasks``) where the curve has them."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from drone_sim import style

    it = np.array([c['iteration'] for c in curve])
    colour = style.mpl(method) if method else 'C0'
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for a, key, label in ((ax[0], 'loss', "meta-objective: discounted NLL of the batch's "
                           'D_eval'),
                          (ax[1], 'heldout_nll', "NLL per step of the training tasks' D_eval,\n"
                           'adapted from their own D_tr (not a held-out task)')):
        y = np.array([c[key] for c in curve], dtype=float)
        a.plot(it, y, lw=0.8, color=colour, alpha=0.4, label='each iteration')
        k = max(1, min(10, len(y) // 5))
        if len(y) >= k:
            a.plot(it[k - 1:], np.convolve(y, np.ones(k) / k, mode='valid'), lw=1.8,
                   color=colour, label=f'running mean of {k}')
        if key == 'heldout_nll':
            val = [(c['iteration'], c['val_nll']) for c in curve if 'val_nll' in c]
            if val:
                a.plot([v[0] for v in val], [v[1] for v in val], 'o-', ms=3, lw=1.2, color='0.2',
                       label="held-out tasks' D_eval, adapted from their D_tr")
        a.legend(fontsize=7)
        a.set_xlabel('meta-iteration')
        a.set_ylabel(label, fontsize=8)
        a.grid(alpha=0.3)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=100, format='png')
    plt.close(fig)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)     # as the checkpoint's folder is made
    replace_atomically(path, buf.getvalue())


class _StopOnInterrupt:
    """Within ``with``: the first SIGINT or SIGTERM (what ``timeout``, systemd and ``docker
    stop`` send) only sets ``requested`` and ``signum`` (the iteration finishes and the loop
    saves a resumable checkpoint, then exits 128 + the signal's number); a second one
    interrupts at once."""

    requested = False
    signum = signal.SIGINT
    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def _handler(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested, self.signum = True, signum

    def __enter__(self):
        self._old = {}
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.signal(s, self._handler) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc):
        for s, old in self._old.items():
            signal.signal(s, old)
        return False


def _fail(msg: str) -> int:
    print(f'train: {msg}', file=sys.stderr)
    return 2


INTERRUPTED = 'train: interrupted; nothing more written (an earlier save, if any, is intact)'


def main(args) -> int:
    """Train from the parsed options ``args`` (micrl_planner.cli.train parses them).
    Ctrl-C: the running iteration finishes, the checkpoint is saved (resumable) and the exit
    status is 130; a second Ctrl-C (or one before training starts) stops at once, leaving the
    last saved checkpoint, if any, untouched."""
    return exit_130_on_interrupt(lambda: _main(args), INTERRUPTED)


def _main(args) -> int:
    try:
        distributed.check_workers(args.workers)
        mcfg = meta_config(args)
        adapt = {k: v for k, v in (('K', args.adapt_K), ('tau', args.adapt_tau),
                                   ('lam', args.adapt_lam), ('lower', args.adapt_lower))
                 if v is not None}
        get(args.method).check_train(mcfg, adapt)
        dataclasses.replace(mcfg, **adapt)          # validates them
        if args.iterations < 0 or not (0.05 <= args.resolution <= 1.0):
            raise ValueError('need --iterations ≥ 0 and 0.05 ≤ --resolution ≤ 1')
        if not 0.0 < args.gamma < 1.0:                                # False for NaN too
            raise ValueError(f'--gamma must lie in (0, 1), got {args.gamma}')
        if args.val_every < 1:
            raise ValueError(f'--val-every must be ≥ 1, got {args.val_every}')
        if not 0 <= args.seed < 2 ** 32:
            raise ValueError(f'--seed must lie in [0, 2^32), got {args.seed}')
        IcrlConfig(lr_theta=args.icrl_lr, tau=args.icrl_lr)          # validates --icrl-lr
        if args.refine_tau is not None and (args.lower != 'msgd' or not args.refine_tau > 0):
            raise ValueError('--refine-tau needs --lower msgd and a positive step')
        if args.refine_lr_theta and args.refine_tau is None:
            raise ValueError('--refine-lr-theta needs --refine-tau')
        out = check_output(args.out)
        check_output(args.curve if args.curve else out.with_suffix('.png'), '--curve')
    except (ValueError, OutputError) as exc:
        return _fail(str(exc))
    same = args.resume and pathlib.Path(args.resume).resolve() == out.resolve()
    if out.exists() and not same and not args.overwrite:
        return _fail(f'{out} exists (an earlier run?): continue it with --resume {out}, or '
                     f'pass --overwrite to replace it')
    try:
        # two runs on one --out: the second refused (under torchrun rank 0 holds the lock)
        lock = lock_output(out, 'train') if distributed.writes_outputs() else None
    except OutputError as exc:
        return _fail(str(exc))
    try:
        return distributed.run(_train, args.workers, args, mcfg, adapt, out,
                               interrupted=INTERRUPTED)
    finally:
        if lock is not None:
            os.close(lock)


def prior_config(args, mcfg: MetaConfig, adapt: dict) -> dict:
    """The configuration a prior trained with the options ``args`` carries (networks,
    lattice, ``mcfg``, the ICRL fine-tuning of icrl-pre, test-time overrides); ValueError
    for options that build none."""
    config = default_config(resolution=args.resolution, gamma=args.gamma, seed=args.seed,
                            meta=mcfg, icrl_cfg=IcrlConfig(lr_theta=args.icrl_lr,
                                                           tau=args.icrl_lr),
                            fourier=args.fourier, reward_bound=args.reward_bound)
    if adapt:
        config['adapt'] = adapt
    if args.refine_tau is not None:
        config['refine'] = {'tau': float(args.refine_tau)}
        if args.refine_lr_theta:
            config['refine']['lr_theta'] = float(args.refine_lr_theta)
    return config


def meta_config(args) -> MetaConfig:
    """The MetaConfig of the options ``args`` (ValueError for values it refuses)."""
    return MetaConfig(alpha=args.alpha, lam=args.lam, K=args.K, tau=args.tau, beta=args.beta,
                      delta=args.delta, batch=args.batch, lr_theta=args.lr_theta,
                      lr_omega=args.lr_omega, clip=args.clip, lower=args.lower,
                      lr_steps=args.lr_steps, step_sizes=args.step_sizes,
                      outer_loss=args.outer_loss,
                      first_order_only=args.first_order, implicit=args.implicit)


def _setup(args, mcfg: MetaConfig, adapt: dict):
    """(dataset, config, counter, trainer, curve) ready to train (resumed when asked), or
    the one-line message of what is wrong with the input."""
    try:
        dataset = load_dataset(args.data, max_eval=args.max_eval,
                               max_train_tasks=args.max_tasks)
    except DataError as exc:
        return str(exc)
    if not dataset.train_tasks:
        return f'{args.data}: no training tasks'
    try:
        config = prior_config(args, mcfg, adapt)
    except ValueError as exc:
        return str(exc)
    config['train'] = {'method': args.method, 'seed': args.seed, 'data': str(args.data),
                       'max_eval': args.max_eval, 'max_tasks': args.max_tasks}
    counter = CallCounter()
    try:
        model, tasks = make_tasks(dataset, config, args.method, counter)
    except DataError as exc:
        return str(exc)
    if not 0 <= args.val_tasks < len(tasks):
        return (f'--val-tasks {args.val_tasks}: needs 0 ≤ N < the {len(tasks)} training '
                f'tasks')
    n_train = len(tasks) - args.val_tasks
    tasks, val = tasks[:n_train], tasks[n_train:]
    held = CallCounter()             # their solves are not training's (the curve's calls)
    for task in val:
        task.tr.counter = task.eval.counter = held
    config['train']['val_tasks'] = args.val_tasks
    theta, omega = model.initial()
    init_steps = None
    if args.init:
        try:
            init = load_prior(args.init, config['n_headings'])
        except ck.CheckpointError as exc:
            return str(exc)
        if init.theta.shape != theta.shape or init.omega.shape != omega.shape:
            return f'{args.init}: networks of another shape'
        theta, omega = init.theta.to(theta.dtype), init.omega.to(omega.dtype)
        init_steps = init.log_step
        config['train']['init'] = {'path': str(args.init), 'method': init.method,
                                   'dataset': init.metadata.get('dataset'),
                                   'iterations': init.metadata.get('iterations')}
    try:
        trainer = get(args.method).trainer(tasks, theta, omega, mcfg, args.seed, init_steps)
    except ValueError as exc:
        return f'{args.init}: {exc}'
    curve: list[dict] = []
    if args.resume:
        try:
            tensors, meta = ck.load_checkpoint(args.resume, config['n_headings'])
        except ck.CheckpointError as exc:
            return str(exc)
        if meta.get('method') != args.method or meta.get('dataset') != dataset.digest:
            return f'{args.resume}: made by another method or on another dataset'
        try:
            same = MetaConfig(**meta.get('config', {}).get('meta', {})) == mcfg
        except (TypeError, ValueError):
            same = False
        if (not same
                or meta['config'].get('train', {}).get('val_tasks', 0) != args.val_tasks):
            return f'{args.resume}: made with another configuration'
        try:
            trainer.load_state({k[6:]: v for k, v in tensors.items() if k.startswith('state.')})
        except KeyError as exc:
            return f'{args.resume}: no resumable training state ({exc})'
        curve = list(meta.get('curve', []))
        counter.calls = int(curve[-1]['solver_calls']) if curve else 0
    return dataset, config, counter, trainer, curve, val


def _train(world: distributed.World, args, mcfg: MetaConfig, adapt: dict,
           out: pathlib.Path) -> int:
    """Training on one rank of ``world`` (every rank holds the whole dataset and draws the
    same batches; each computes its share of a batch; rank 0 writes and reports)."""
    threads = args.threads if args.threads is not None else (2 if world.size == 1 else 1)
    torch.set_num_threads(max(1, threads))
    torch.manual_seed(args.seed)
    ready = _setup(args, mcfg, adapt)
    # every rank has read its input (and --resume) here, before rank 0 writes anything
    errors = world.errors(ready if isinstance(ready, str) else None)
    if errors:
        if world.lead:
            for msg in errors:
                _fail(msg)
        return 2
    dataset, config, counter, trainer, curve, val = ready
    trainer.world = world
    curve_png = pathlib.Path(args.curve) if args.curve else out.with_suffix('.png')

    def save():
        if not world.lead:
            return
        prior = Prior(args.method, trainer.theta, trainer.omega, config,
                      log_step=getattr(trainer, 'log_step', None))
        prior.save(out, extra_tensors={f'state.{k}': v for k, v in trainer.state().items()},
                   extra_meta={'dataset': dataset.digest, 'dataset_source': dataset.source,
                               'iterations': trainer.iteration, 'curve': curve})
        if curve:
            try:
                save_curve(curve, curve_png, f'{args.method} on the dataset '
                           f'{_dataset_name(dataset.source)}', args.method)
            except OSError as exc:
                raise ck.CheckpointError(f'{curve_png}: cannot write '
                                         f'({exc.strerror or exc})') from None

    def validate() -> dict:
        if not (val and world.lead and trainer.iteration % args.val_every == 0):
            return {}
        return {'val_nll': heldout_nll(args.method, val, trainer.theta, trainer.omega,
                                       config, getattr(trainer, 'log_step', None))}

    try:
        return _loop(args, trainer, curve, counter, save, out, world, validate)
    except ck.CheckpointError as exc:        # a full disk: the last good checkpoint is kept
        return _fail(str(exc))


def _loop(args, trainer, curve, counter, save, out, world, validate) -> int:
    from tqdm import tqdm

    t0 = time.perf_counter()
    bar = tqdm(total=args.iterations, initial=min(trainer.iteration, args.iterations),
               desc=f'train {args.method}', file=sys.stderr,
               disable=args.no_progress or not world.lead)
    with _StopOnInterrupt() as stop:
        while trainer.iteration < args.iterations:
            calls = counter.calls
            out_step = trainer.step()
            if world.size > 1:              # every rank's calls, not only this rank's
                counter.calls = calls + trainer.last_calls
            rec = {'iteration': trainer.iteration, 'loss': out_step['nll_eval'],
                   'heldout_nll': out_step['heldout_nll'], 'solver_calls': counter.calls,
                   **validate()}
            curve.append(rec)
            bar.set_postfix(loss=f"{rec['loss']:.2f}", nll=f"{rec['heldout_nll']:.3f}")
            bar.update()
            if not np.isfinite(rec['loss']):     # the same loss on every rank
                bar.close()
                return _fail(f'training diverged at iteration {trainer.iteration} '
                             f'(loss {rec["loss"]}); lower the step sizes') if world.lead else 2
            if world.any(stop.requested):
                bar.close()
                save()
                if world.lead:
                    print(f'train: interrupted; {out} holds iteration {trainer.iteration} '
                          f'(continue with --resume {out})', file=sys.stderr)
                return 128 + int(stop.signum)
            if args.save_every and trainer.iteration % args.save_every == 0:
                save()
    bar.close()
    save()
    log.info('trained %s for %d iterations in %.1f s (%d solver calls)', args.method,
             trainer.iteration, time.perf_counter() - t0, counter.calls)
    return 0
