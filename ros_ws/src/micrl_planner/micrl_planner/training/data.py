"""Training data for the meta-learner: tasks and their demonstration splits.

A training task holds D_tr (the one demonstration adaptation sees) and D_eval (the
demonstrations the hyper-gradient is computed on); D_h = D_eval (the paper, Appendix B.1).
A test task holds exactly one demonstration (its D_tr) and, when the dataset has them,
held-out demonstrations used only to report NLL.

Goal rule: drone_sim.episode.goal_box_of. No ROS, no torch.
"""

from __future__ import annotations

import dataclasses
import hashlib
import pathlib

import numpy as np

from drone_sim.arena import DEFAULT_N_HEADINGS, Layout
from drone_sim.episode import goal_box_of
from drone_sim.errors import MicrlError


class DataError(MicrlError, ValueError):
    """A dataset that cannot be used; the message is one line naming the file."""


@dataclasses.dataclass(frozen=True)
class TaskData:
    """One task: its layout (or None), D_tr and D_eval (tuples of Demonstration)."""

    task_id: str
    layout: Layout | None
    train: tuple
    eval: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, 'train', tuple(self.train))
        object.__setattr__(self, 'eval', tuple(self.eval))
        if not self.train:
            raise DataError(f'task {self.task_id}: no training demonstration')

    def goal_box(self) -> tuple[float, float, float, float]:
        if self.layout is not None:
            return self.layout.goal_box()
        return goal_box_of(self.train[0])


@dataclasses.dataclass(frozen=True)
class Dataset:
    """Training tasks (D_tr, D_eval) and test tasks (one demonstration each)."""

    train_tasks: tuple
    test_tasks: tuple
    digest: str
    source: str = ''

    def __post_init__(self):
        object.__setattr__(self, 'train_tasks', tuple(self.train_tasks))
        object.__setattr__(self, 'test_tasks', tuple(self.test_tasks))


def demos_digest(tasks) -> str:
    """sha256 over every demonstration's states and actions, in task order (float64 bytes)."""
    h = hashlib.sha256()
    for t in tasks:
        h.update(t.task_id.encode())
        for d in t.train + t.eval:
            h.update(np.ascontiguousarray(d.states, dtype=np.float64).tobytes())
            h.update(np.ascontiguousarray(d.actions, dtype=np.float64).tobytes())
    return h.hexdigest()


def load_dataset(manifest, max_eval: int | None = None,
                 max_train_tasks: int | None = None,
                 n_headings: int = DEFAULT_N_HEADINGS) -> Dataset:
    """Tasks of a dataset written by ``generate`` (``demo_recorder.manifest.read_manifest``).

    Bags of role 'tr' form D_tr, 'eval' D_eval (= D_h), 'test' a test task's one
    demonstration; each is read with ``demo_recorder.loader.load_demonstration``.
    ``max_eval`` keeps the first N evaluation demonstrations of each training task (fewer
    solver calls per hyper-gradient); ``max_train_tasks`` the first N training tasks.
    Every bag is checked against the SHA-256 its manifest records before it is read (a bag
    swapped or edited since ``generate`` wrote it is refused).
    Raises DataError (one line naming the file) for a missing, malformed or tampered dataset.
    """
    from demo_recorder.loader import BagError, load_demonstration
    from demo_recorder.manifest import ManifestError, check_layout, read_manifest

    path = pathlib.Path(manifest)
    try:
        man = read_manifest(path, verify=True)
    except ManifestError as exc:
        raise DataError(str(exc).splitlines()[0]) from None
    root = pathlib.Path(man['root'])
    bags: dict[str, dict[str, list]] = {}
    for b in man['bags']:
        bags.setdefault(b['layout'], {}).setdefault(b['role'], []).append(b['path'])
    train, test = [], []

    def load(rel, layout):
        try:
            demo = load_demonstration(root / rel, n_headings=n_headings)
            check_layout(path, rel, layout, demo.layout)
            return demo
        except (BagError, ManifestError) as exc:      # its message names the bag already
            raise DataError(str(exc).splitlines()[0]) from None
        except (OSError, ValueError) as exc:
            raise DataError(f'{root / rel}: {" ".join(str(exc).split())}') from None

    for lay in man['layouts']:
        layout = Layout.from_dict(lay)
        roles = bags.get(lay['id'], {})
        if lay['split'] == 'train':
            if max_train_tasks is not None and len(train) >= max_train_tasks:
                continue
            ev = sorted(roles.get('eval', []))
            if max_eval is not None:
                ev = ev[:max_eval]
            train.append(TaskData(lay['id'], layout,
                                  [load(p, layout) for p in roles.get('tr', [])],
                                  [load(p, layout) for p in ev]))
        else:
            test.append(TaskData(lay['id'], layout,
                                 [load(p, layout) for p in roles.get('test', [])]))
    if not train and not test:
        raise DataError(f'{path}: manifest lists no tasks')
    return Dataset(train_tasks=train, test_tasks=test, digest=demos_digest(train + test),
                   source=str(path))


def expert_dataset(train_tasks: int, eval_demos: int, test_tasks: int, seed: int = 0,
                   n_headings: int = DEFAULT_N_HEADINGS) -> Dataset:
    """A dataset flown by the expert pilot in memory (kinematic mode), no bags.

    Layouts from ``seeds.dataset_layout_rng`` (training, test); flight k of a layout is
    flown with ``seeds.memory_demo_seed``. For tests and benchmarks; training
    for real reads bags through ``load_dataset``.
    """
    from drone_sim.arena import sample_layout
    from drone_sim.env import DroneEnv
    from drone_sim.expert import demonstrate
    from drone_sim.seeds import dataset_layout_rng, memory_demo_seed
    from drone_sim.sim_config import SimConfig

    out = {'train': [], 'test': []}
    with DroneEnv(SimConfig(n_headings=n_headings)) as env:
        for split, n, k_eval in (('train', train_tasks, eval_demos), ('test', test_tasks, 0)):
            rng = dataset_layout_rng(seed, split)
            for i in range(n):
                layout = sample_layout(rng)
                demos = [demonstrate(env, layout, seed=memory_demo_seed(seed, i, k, split))
                         .demonstration('expert')
                         for k in range(1 + k_eval)]
                out[split].append(TaskData(f'{split}_{i:03d}', layout, demos[:1], demos[1:]))
    return Dataset(train_tasks=out['train'], test_tasks=out['test'],
                   digest=demos_digest(out['train'] + out['test']),
                   source=f'expert:{train_tasks}/{eval_demos}/{test_tasks}/seed{seed}')
