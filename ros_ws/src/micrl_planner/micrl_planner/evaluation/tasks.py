"""Test tasks: a layout and its demonstration(s), from a dataset manifest or from a seed."""

from __future__ import annotations

import dataclasses
import pathlib
import tempfile

from drone_sim.arena import Layout, sample_generalize_start, sample_layouts, sample_start
from drone_sim.seeds import (
    eval_demo_seed,
    eval_extra_demo_rng,
    eval_layouts_seed,
    eval_starts_rng,
)
from micrl_planner.evaluation.config import EvalConfig, EvaluateError


@dataclasses.dataclass(frozen=True)
class TestTask:
    """One test layout and its single demonstration (None: a task another rank makes)."""

    task_id: str
    layout: Layout
    demo: object  # drone_sim.episode.Demonstration, or None
    extra: tuple = ()  # more demonstrations of the task (``--demos``)

    @property
    def demos(self) -> list:
        return [self.demo, *self.extra]


def starts(cfg: EvalConfig, task_index: int) -> list[tuple[float, float, float]]:
    """The rollout starts of one task; the same for every method (common random numbers)."""
    rng = eval_starts_rng(cfg.seed, task_index)
    draw = sample_start if cfg.protocol == 'paper' else sample_generalize_start
    return [draw(rng) for _ in range(cfg.rollouts)]


def _wanted(only, i: int) -> bool:
    """Whether task ``i`` is made here: ``only`` is None (all) or the indices of one rank."""
    return only is None or i in only


def tasks_from_manifest(manifest_path: str, n: int, n_headings: int,
                        only=None) -> list[TestTask]:
    """The first ``n`` test bags of a manifest; only the bags of the indices in ``only`` are
    read (the others' tasks carry their layout and ``demo=None``)."""
    from demo_recorder.loader import load_demonstration
    from demo_recorder.manifest import check_layout, read_manifest

    manifest = read_manifest(manifest_path, verify=True)   # every bag against its SHA-256
    root = pathlib.Path(manifest['root'])
    layouts = {entry['id']: entry for entry in manifest['layouts']}
    out = []
    for bag in manifest['bags']:
        if bag['role'] != 'test':
            continue
        i = len(out)
        layout = Layout.from_dict(layouts[bag['layout']])
        demo = None
        if _wanted(only, i):
            demo = load_demonstration(root / bag['path'], n_headings=n_headings)
            check_layout(manifest_path, bag['path'], layout, demo.layout)
        out.append(TestTask(str(bag['layout']), layout, demo))
        if len(out) == n:
            break
    if not out:
        raise EvaluateError(f'{manifest_path}: no test bags in the manifest')
    return out


def tasks_from_seed(cfg: EvalConfig, workdir: pathlib.Path, only=None) -> list[TestTask]:
    """Sample test layouts, fly one expert demonstration each, write and reload it as a bag.
    ``only``: the indices whose demonstrations are flown (a rank's share; each is seeded by
    its index alone, so a share is the same as in the whole); the others get ``demo=None``."""
    from demo_recorder.bag import write_episode_bag
    from demo_recorder.loader import load_demonstration
    from drone_sim.env import DroneEnv
    from drone_sim.expert import demonstrate
    from drone_sim.sim_config import SimConfig

    layouts = sample_layouts(cfg.tasks, eval_layouts_seed(cfg.seed))
    out = []
    with DroneEnv(SimConfig(mode='kinematic', n_headings=cfg.n_headings)) as env:
        for i, layout in enumerate(layouts):
            if not _wanted(only, i):
                out.append(TestTask(f'test_{i:03d}', layout, None))
                continue
            ep = demonstrate(env, layout, seed=eval_demo_seed(cfg.seed, i))
            bag = workdir / f'test_{i:03d}'
            write_episode_bag(bag, ep)
            out.append(TestTask(f'test_{i:03d}', layout,
                                load_demonstration(bag, n_headings=cfg.n_headings)))
    return out


def _expert_bag(env, layout, seed, start, bag):
    from demo_recorder.bag import write_episode_bag
    from demo_recorder.loader import load_demonstration
    from drone_sim.expert import demonstrate

    write_episode_bag(bag, demonstrate(env, layout, seed=seed, start=start))
    return load_demonstration(bag, n_headings=env.config.n_headings)


def with_extra_demos(cfg: EvalConfig, tasks: list[TestTask],
                     workdir: pathlib.Path) -> list[TestTask]:
    """Each task with cfg.demos − 1 more expert demonstrations (bags, read back), seeded by
    (seed, task, k) and started from the demonstration start distribution; a task without its
    demonstration (another rank's) gets none."""
    if cfg.demos == 1:
        return tasks
    from drone_sim.env import DroneEnv
    from drone_sim.sim_config import SimConfig

    out = []
    workdir = pathlib.Path(tempfile.mkdtemp(prefix=f'demos{cfg.demos}-', dir=workdir))
    with DroneEnv(SimConfig(mode='kinematic', n_headings=cfg.n_headings)) as env:
        for ti, task in enumerate(tasks):
            if task.demo is None:
                out.append(task)
                continue
            extra = []
            for k in range(1, cfg.demos):
                rng = eval_extra_demo_rng(cfg.seed, ti, k)
                seed = int(rng.integers(2 ** 31))
                extra.append(_expert_bag(env, task.layout, seed, sample_start(rng),
                                         workdir / f'{task.task_id}_extra_{k:02d}'))
            out.append(dataclasses.replace(task, extra=tuple(extra)))
    return out
