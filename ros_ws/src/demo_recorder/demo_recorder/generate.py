"""`generate`: the expert flies sampled layouts; one bag per demonstration, plus a manifest.

    generate --out DIR [--train-tasks 50] [--eval-demos 50] [--test-tasks 10] [--seed 0]
             [--mode kinematic|dynamic] [--n-headings 8] [--jobs 1]
             [--eval-starts demo|generalize]

The paper's protocol (Appendix B.1): each training layout has one training demonstration
(role ``tr``, D_tr) and ``--eval-demos`` evaluation demonstrations (role ``eval``,
D_eval = D_h); each test layout has exactly one (role ``test``). Every demonstration
starts from the demonstration start distribution (``drone_sim.arena.sample_start``) unless
``--eval-starts generalize``: then the evaluation demonstrations start uniformly over
``drone_sim.arena.GENERALIZE_START_BOX`` (below the obstacle; the start is drawn from the
flight seed), so that a meta-objective on D_eval asks for the whole task, not only the
demonstrated corridor. D_tr and the test demonstrations keep the usual start. Bags are written by
``demo_recorder.bag.write_episode_bag``: the same rosbag2/MCAP format as ``record``, with
sim-time stamps (pose k of a flight at k · 0.1 s, the latched markers at 0).

Layouts: training layouts from ``sample_layouts``-style draws on the generator
``default_rng([seed, 0])``, test layouts from ``default_rng([seed, 1])``; a test draw that
comes within ``MIN_LAYOUT_SEPARATION`` (max-norm over goal and obstacle coordinates) of a
training layout is redrawn, so test layouts never coincide with training ones. Flight seeds
come from ``SeedSequence([seed, 2, layout_index, demo_index, attempt])``; a flight that does
not reach the goal is retried with the next attempt (the manifest stores the seed used);
every stream is in ``drone_sim.seeds``.
Everything is a function of the seed: the same seed gives the same bag bytes.

Resumable: each bag is written to ``<bag>.partial``, its manifest entry (with its SHA-256)
appended to ``DIR/progress.jsonl``, and then it is renamed into place; the manifest is
rewritten every few seconds with ``complete: false``. A rerun with the same arguments keeps
every bag whose checksum matches the manifest or journal and redoes the rest; the journal
is removed when the dataset is complete. A directory holding a dataset of other arguments
is refused.

Never deletes what it did not write: ``DIR`` must be new, empty, or hold a manifest of
generate's own; a non-empty directory without one is refused (one line, exit 2), and so is
anything at a bag's path that is not a bag the manifest or journal lists (a user's folder
at ``train_000/train_000_tr``, say: anything but the bag's ``metadata.yaml`` and ``.mcap``).
Only listed bags (checksum mismatch: redone) and ``.partial`` folders of this dataset are
ever removed. A failed write (a full disk) is one line naming the file.

One run at a time: a run holds an exclusive lock (``flock``) on ``DIR/.generate.lock`` from
before it reads the manifest until it ends, and a second run on the same ``DIR`` is refused at
once (one line, exit 2) instead of sharing its ``.partial`` folders. The lock file is created
once ``DIR`` is accepted and never removed; it is not part of the dataset (readers ignore it,
and a rerun accepts a ``DIR`` holding it).

The manifest (``DIR/manifest.json``): demo_recorder.manifest.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import pathlib
import shutil
import sys
import time

import numpy as np

from demo_recorder.bag import bag_sha256, write_episode_bag, write_error
from demo_recorder.manifest import (
    FORMAT_VERSION,
    JOURNAL,
    MANIFEST,
    ManifestError,
    read_journal,
    read_manifest,
)
from drone_sim.arena import (
    ARENA,
    DEFAULT_N_HEADINGS,
    SUPPORTED_N_HEADINGS,
    Layout,
    sample_generalize_start,
    sample_layout,
)
from drone_sim.cli import Parser
from drone_sim.errors import report
from drone_sim.files import is_temporary, replace_atomically, try_lock
from drone_sim.interfaces import MODES
from drone_sim.seeds import dataset_layout_rng, episode_rng, flight_seeds

log = logging.getLogger(__name__)

#: A test layout must differ from every training layout by more than this (m, max-norm).
MIN_LAYOUT_SEPARATION = 0.05
#: Flights tried per demonstration before giving up.
MAX_ATTEMPTS = 10
EVAL_STARTS = ('demo', 'generalize')
#: the lock file a run holds in DIR (module docstring)
LOCK = '.generate.lock'
_MANIFEST_PERIOD_S = 5.0


@dataclasses.dataclass(frozen=True)
class GenerateConfig:
    """The dataset's arguments; everything in the dataset is a function of them."""

    out: str
    train_tasks: int = 50
    eval_demos: int = 50
    test_tasks: int = 10
    seed: int = 0
    mode: str = 'kinematic'
    n_headings: int = DEFAULT_N_HEADINGS
    jobs: int = 1
    eval_starts: str = 'demo'

    def __post_init__(self):
        if self.eval_starts not in EVAL_STARTS:
            raise ValueError(f'--eval-starts must be one of {EVAL_STARTS}')
        for name in ('train_tasks', 'eval_demos', 'test_tasks'):
            if getattr(self, name) < 0:
                raise ValueError(f'--{name.replace("_", "-")} must be ≥ 0')
        if self.train_tasks + self.test_tasks == 0:
            raise ValueError('nothing to generate: --train-tasks and --test-tasks are both 0')
        if self.jobs < 1:
            raise ValueError('--jobs must be ≥ 1')

    def identity(self) -> dict:
        """The manifest fields that must match for a rerun to resume."""
        return {'seed': self.seed, 'mode': self.mode, 'n_headings': self.n_headings,
                'train_tasks': self.train_tasks, 'eval_demos': self.eval_demos,
                'test_tasks': self.test_tasks, 'eval_starts': self.eval_starts}


@dataclasses.dataclass(frozen=True)
class BagJob:
    """One demonstration to fly and write."""

    path: str
    layout_id: str
    role: str
    layout: Layout
    seeds: tuple[int, ...]
    start: str = 'demo'


def _separated(a: Layout, b: Layout) -> bool:
    d = np.abs(np.array(a.goal + a.obstacle) - np.array(b.goal + b.obstacle)).max()
    return bool(d > MIN_LAYOUT_SEPARATION)


def plan_layouts(cfg: GenerateConfig) -> list[tuple[str, str, Layout]]:
    """[(id, split, Layout)]: training layouts, then test layouts distinct from them."""
    rng = dataset_layout_rng(cfg.seed, 'train')
    train = [sample_layout(rng) for _ in range(cfg.train_tasks)]
    rng = dataset_layout_rng(cfg.seed, 'test')
    test = []
    while len(test) < cfg.test_tasks:
        cand = sample_layout(rng)
        if all(_separated(cand, t) for t in train):
            test.append(cand)
    return ([(f'train_{i:03d}', 'train', lay) for i, lay in enumerate(train)]
            + [(f'test_{i:03d}', 'test', lay) for i, lay in enumerate(test)])


def plan_bags(cfg: GenerateConfig, layouts) -> list[BagJob]:
    """Every bag of the dataset, in manifest order."""
    jobs = []
    for li, (lid, split, layout) in enumerate(layouts):
        if split == 'train':
            demos = [('tr', f'{lid}_tr')] + [('eval', f'{lid}_eval_{k:03d}')
                                              for k in range(cfg.eval_demos)]
        else:
            demos = [('test', f'{lid}_test')]
        for di, (role, name) in enumerate(demos):
            start = cfg.eval_starts if role == 'eval' else 'demo'
            jobs.append(BagJob(path=f'{lid}/{name}', layout_id=lid, role=role, layout=layout,
                               seeds=flight_seeds(cfg.seed, li, di, MAX_ATTEMPTS),
                               start=start))
    return jobs


_ENV = None


def _worker_init(mode: str, n_headings: int) -> None:
    global _ENV
    from drone_sim.env import DroneEnv
    from drone_sim.sim_config import SimConfig
    _ENV = DroneEnv(SimConfig(mode=mode, n_headings=n_headings))


def _run_job(args) -> dict:
    """Fly one demonstration (retrying failed flights) and write its bag atomically."""
    from drone_sim.expert import ExpertFailure, demonstrate

    root, job = args
    ep = seed = None
    for seed in job.seeds:
        try:
            start = (sample_generalize_start(episode_rng(seed))
                     if job.start == 'generalize' else None)
            ep = demonstrate(_ENV, job.layout, seed=seed, start=start)
            break
        except ExpertFailure as err:
            log.warning('%s: %s; retrying', job.path, err)
    if ep is None:
        raise ExpertFailure(f'{job.path}: the expert failed {MAX_ATTEMPTS} flights on '
                            f'{job.layout}')
    final = pathlib.Path(root) / job.path
    partial = final.with_name(final.name + '.partial')
    if partial.exists():
        shutil.rmtree(partial)
    partial.parent.mkdir(parents=True, exist_ok=True)
    # The bag's name (and so its .mcap file name) is the final one: write under .partial/.
    tmp_bag = partial / final.name
    write_episode_bag(tmp_bag, ep, custom_data={'micrl_layout': job.layout_id,
                                                'micrl_role': job.role})
    entry = {'path': job.path, 'layout': job.layout_id, 'role': job.role, 'seed': int(seed),
             'event': str(ep.event), 'steps': int(len(ep.actions)),
             'sha256': bag_sha256(tmp_bag)}
    # Journal first, then rename: a bag at its final path is always listed (so a rerun may
    # replace it), even after a kill between the two. One short append per line (O_APPEND),
    # so worker processes never interleave.
    journal = pathlib.Path(root) / JOURNAL
    try:
        with journal.open('a') as f:
            f.write(json.dumps(entry) + '\n')
    except OSError as err:
        raise write_error(journal, err) from err
    os.replace(tmp_bag, final)
    partial.rmdir()
    return entry


def _write_json(path: pathlib.Path, data: dict) -> None:
    try:
        replace_atomically(path, json.dumps(data, indent=1) + '\n')
    except OSError as err:
        raise write_error(path, err) from err


def _check_ours(root: pathlib.Path) -> None:
    """ManifestError unless root holds a manifest, or nothing but its temporary files and
    the lock file."""
    if (root / MANIFEST).exists():
        return
    if any(not is_temporary(p.name, MANIFEST) and p.name != LOCK for p in root.iterdir()):
        raise ManifestError(root, f'is not empty and holds no {MANIFEST} of generate; not '
                                  'touching it: choose a new or empty --out')


def generate(cfg: GenerateConfig, progress: bool = True) -> dict:
    """Build (or complete) the dataset in cfg.out, holding its lock throughout; returns the
    manifest dict. ManifestError (one line) when another run holds the lock."""
    root = pathlib.Path(cfg.out)
    if root.exists() and not root.is_dir():
        raise ManifestError(root, 'exists and is not a directory')
    root.mkdir(parents=True, exist_ok=True)
    _check_ours(root)           # before the lock file is created in it
    lock = root / LOCK
    try:
        fd = try_lock(lock)
    except OSError as err:
        raise ManifestError(lock, f'cannot open the lock file ({err.strerror})') from None
    if fd is None:
        raise ManifestError(root, f'another generate is writing this dataset (lock {lock})')
    try:
        return _generate(cfg, root, progress)
    finally:
        os.close(fd)


def _generate(cfg: GenerateConfig, root: pathlib.Path, progress: bool) -> dict:
    from tqdm import tqdm

    _check_ours(root)
    mpath = root / MANIFEST
    known = {}
    if mpath.exists():
        old = read_manifest(mpath, allow_incomplete=True)
        # manifests written before --eval-starts existed hold 'demo' starts
        old.setdefault('eval_starts', 'demo')
        mismatch = {k: (old.get(k), v) for k, v in cfg.identity().items() if old.get(k) != v}
        if mismatch:
            k, (was, now) = next(iter(mismatch.items()))
            raise ManifestError(mpath, f'holds a dataset with {k}={was}, not {now}; '
                                       'choose another --out')
        known = {b['path']: b for b in old['bags']}
        known.update(read_journal(root / JOURNAL))
    layouts = plan_layouts(cfg)
    jobs = plan_bags(cfg, layouts)
    done, todo, redo = {}, [], []
    for job in jobs:
        final = root / job.path
        entry = known.get(job.path)
        ours = entry is not None and _is_bag_dir(final)
        if ours and bag_sha256(final) == entry['sha256']:
            done[job.path] = entry
            continue
        if ours:
            redo.append(final)
        elif final.exists() or final.is_symlink():
            raise ManifestError(final, f'exists and is not a bag that {mpath} lists; not '
                                       'overwriting it: move it away or choose another --out')
        todo.append(job)
    for final in redo:          # only after every path was checked: all or nothing
        log.info('%s: incomplete or checksum mismatch; redoing', final)
        shutil.rmtree(final)
    log.info('%d bags kept, %d to write', len(done), len(todo))

    def manifest(complete: bool) -> dict:
        return {'format_version': FORMAT_VERSION, **cfg.identity(), 'complete': complete,
                'layouts': [{'id': lid, 'split': split, **lay.to_dict()}
                            for lid, split, lay in layouts],
                'bags': [done[j.path] for j in jobs if j.path in done]}

    _write_json(mpath, manifest(False))
    last = time.monotonic()
    bar = tqdm(total=len(jobs), initial=len(done), unit='bag', desc='generate',
               disable=not progress)
    args = [(str(root), job) for job in todo]
    if cfg.jobs == 1 or len(todo) <= 1:
        _worker_init(cfg.mode, cfg.n_headings)
        results = map(_run_job, args)
        pool = None
    else:
        import multiprocessing as mp
        # fork, not spawn: spawned children re-run the parent's __main__, and a launcher
        # script without a __main__ guard (e.g. the venv's `micrl`) would run again in each.
        pool = mp.get_context('fork').Pool(cfg.jobs, _worker_init, (cfg.mode, cfg.n_headings))
        results = pool.imap_unordered(_run_job, args, chunksize=4)
    try:
        for entry in results:       # each one already journalled by _run_job
            done[entry['path']] = entry
            bar.update(1)
            if time.monotonic() - last > _MANIFEST_PERIOD_S:
                _write_json(mpath, manifest(False))
                last = time.monotonic()
    finally:
        bar.close()
        if pool is not None:
            pool.terminate()
        elif _ENV is not None:
            _ENV.close()
        final = manifest(len(done) == len(jobs))
        _write_json(mpath, final)
        if final['complete']:
            (root / JOURNAL).unlink(missing_ok=True)
    return final


def _is_bag_dir(path: pathlib.Path) -> bool:
    """True when path is a real directory holding nothing but a bag's two files (what
    write_episode_bag writes); anything else there is not generate's to delete."""
    if path.is_symlink() or not path.is_dir():
        return False
    return {p.name for p in path.iterdir()} <= {'metadata.yaml', f'{path.name}.mcap'}


def parse_args(argv):
    p = Parser('generate', 'The expert flies sampled layouts: one rosbag2/MCAP bag per '
               "demonstration, plus DIR/manifest.json\n(the paper's protocol; the same seed "
               'gives the same bag bytes; an interrupted run resumes).',
               example='generate --out data/paper --seed 0 --jobs 2')
    p.add_argument('--out', required=True, help='dataset directory (created or resumed)')
    p.add_argument('--train-tasks', type=int, default=50,
                   help='training layouts, each with one demonstration D_tr')
    p.add_argument('--eval-demos', type=int, default=50,
                   help='evaluation demonstrations D_eval per training layout')
    p.add_argument('--test-tasks', type=int, default=10,
                   help='test layouts, each with exactly one demonstration')
    p.add_argument('--seed', type=int, default=0, help='seed of the layouts and the flights')
    p.add_argument('--mode', choices=MODES, default='kinematic',
                   help='kinematic: exact 0.1 m moves; dynamic: PyBullet physics at 240 Hz')
    p.add_argument('--n-headings', type=int, choices=SUPPORTED_N_HEADINGS,
                   default=DEFAULT_N_HEADINGS, help='size of the heading set')
    p.add_argument('--jobs', type=int, default=1, help='worker processes')
    p.add_argument('--eval-starts', choices=EVAL_STARTS, default='demo',
                   help='where the evaluation demonstrations (D_eval) start: the demonstration '
                        'start distribution, or all over GENERALIZE_START_BOX')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    return p.parse_args(argv)


def main(argv=None) -> int:
    ns = parse_args(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=logging.WARNING, format='%(levelname)s %(name)s: %(message)s')
    from drone_sim.expert import ExpertFailure

    try:
        cfg = GenerateConfig(out=ns.out, train_tasks=ns.train_tasks, eval_demos=ns.eval_demos,
                             test_tasks=ns.test_tasks, seed=ns.seed, mode=ns.mode,
                             n_headings=ns.n_headings, jobs=ns.jobs,
                             eval_starts=ns.eval_starts)
        t0 = time.monotonic()
        m = generate(cfg, progress=not ns.quiet)
    except ExpertFailure as err:      # the expert failed every retry: exit 1, not bad input
        return report('generate', err)
    except (ValueError, RuntimeError, OSError) as err:
        return report('generate', err, 2)
    size = sum(f.stat().st_size for f in pathlib.Path(cfg.out).rglob('*') if f.is_file())
    print(f'generate: {len(m["bags"])} bags, {len(m["layouts"])} layouts in {cfg.out} '
          f'({size / 1e6:.1f} MB, {time.monotonic() - t0:.1f} s, step {ARENA.step} m)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
