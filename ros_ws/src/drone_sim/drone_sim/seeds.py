"""Every random stream of the stack, derived from the seed of the run that draws it.

One place to read where a random number comes from. A numpy stream is a Generator made by
``numpy.random.default_rng(entropy)`` (a ``SeedSequence(entropy)`` underneath): the run's
seed, then the stream's key and its indices. Streams with different keys or indices are
independent; the same seed gives the same numbers, on every machine.

Streams (function: derivation; who draws it):
- ``layout_rng(N)``: default_rng(N); the layout named by seed N: sim ``layout_seed``,
  ``fly --seed``, launch ``layout:=N``, ``arena.sample_layouts(n, N)``.
- ``episode_rng(s)``: default_rng(s); an episode of seed s, its start (when not given) and
  gusts: ``DroneEnv.reset(seed=s)``; a generated ``generalize`` flight's start; ``micrl
  demo``'s rollout starts.
- ``policy_rng(s)``: default_rng([s, 1]); the policy in that episode: ``env.fly``.
- ``node_episode_seed(seed, k)``: seed + k; the sim node's episode k (one more per
  ``~/reset``), ``micrl demo``'s rollout k.
- ``dataset_layout_rng(seed, split)``: default_rng([seed, 0 | 1]); a dataset's training /
  test layouts: ``generate``, ``data.expert_dataset``.
- ``flight_seeds(seed, layout, demo, attempts)``: SeedSequence([seed, 2, layout, demo,
  attempt]); a generated demonstration's flights, one per attempt: ``generate``.
- ``memory_demo_seed(i, k, split)``: 1000 i + k (+ 500 for test); an in-memory dataset's
  demonstration k of task i: ``data.expert_dataset``.
- ``batch_rng(seed, iteration)``: default_rng([seed, iteration]); a meta-training batch.
- ``eval_layouts_seed(seed)``: seed + EVAL_LAYOUT_OFFSET; an evaluation's test layouts.
- ``eval_demo_seed(seed, i)``: 1000 seed + i; the demonstration of test task i.
- ``eval_starts_rng(seed, i)``: default_rng([seed, i, 7]); the rollout starts of task i.
- ``eval_rollout_seed(seed, i, k)``: 100 003 seed + 1009 i + k; rollout k of task i (and
  the greedy and closed-loop flights from start k), every row alike.
- ``eval_extra_demo_rng(seed, i, k)``: default_rng([seed, i, k, 11]); extra demonstration k
  of task i (``evaluate --demos``).
- ``demo_layout_seed(seed)``: seed + DEMO_LAYOUT_OFFSET; ``micrl demo``'s layout.
- networks: torch.manual_seed(seed), the cost network's seed + 1 (``networks``, ``prior``,
  ``train``).

These derivations are the ones every published figure was drawn with, gathered here
unchanged. They are not yet one tree: the integer formulas (sums and products) are not keyed,
and some entropies coincide. default_rng([s, 1]) is ``policy_rng(s)``,
``dataset_layout_rng(s, 'test')`` and ``batch_rng(s, 1)``; and since numpy's SeedSequence
reads a trailing 0 as absent, default_rng([s, 0]) is default_rng(s): ``dataset_layout_rng(s,
'train')`` and ``batch_rng(s, 0)`` are ``layout_rng(s)`` (``sample_layouts(n, 0)`` draws the
training layouts of a seed-0 dataset, and a meta-training run with the dataset's seed draws its
first batch from the numbers that drew them). Streams of different runs; ``tests/test_seeds.py``
pins these overlaps. Keying every stream
(``SeedSequence([seed, KEY, ...])``) is a change of this module alone, and moves every table
of the README that flies an evaluation or trains a prior, so it waits for their re-measurement.
"""

from __future__ import annotations

import numpy as np

#: Added to an evaluation's seed for its test layouts, so that they are not the layouts a
#: plain seed names.
EVAL_LAYOUT_OFFSET = 1_000_003
#: Added to ``make demo``'s seed for its layout.
DEMO_LAYOUT_OFFSET = 424_242


def layout_rng(seed: int) -> np.random.Generator:
    """The generator of the layout (or layouts) that seed N names."""
    return np.random.default_rng(int(seed))


def episode_rng(seed: int) -> np.random.Generator:
    """An episode's generator: its start (when not given) and its gusts."""
    return np.random.default_rng(int(seed))


def policy_rng(seed: int) -> np.random.Generator:
    """The policy's generator for an episode of ``seed``, independent of the episode's."""
    return np.random.default_rng([int(seed), 1])


def node_episode_seed(seed: int, episode: int) -> int:
    """The sim node's episode ``episode`` (0 first, one more per reset)."""
    return int(seed) + int(episode)


def dataset_layout_rng(seed: int, split: str) -> np.random.Generator:
    """The layouts of a dataset's 'train' or 'test' split."""
    return np.random.default_rng([int(seed), {'train': 0, 'test': 1}[split]])


def flight_seeds(seed: int, layout_index: int, demo_index: int, attempts: int) -> tuple[int, ...]:
    """The flight seeds (31-bit) of one generated demonstration, one per attempt."""
    return tuple(int(np.random.SeedSequence([int(seed), 2, layout_index, demo_index, a])
                     .generate_state(1)[0] >> 1) for a in range(attempts))


def memory_demo_seed(task_index: int, demo_index: int, split: str) -> int:
    """The expert flight seed of an in-memory dataset's demonstration."""
    return 1000 * int(task_index) + (0 if split == 'train' else 500) + int(demo_index)


def batch_rng(seed: int, iteration: int) -> np.random.Generator:
    """The tasks of one meta-training batch."""
    return np.random.default_rng([int(seed), int(iteration)])


def eval_layouts_seed(seed: int) -> int:
    """The layout seed of an evaluation's test layouts."""
    return int(seed) + EVAL_LAYOUT_OFFSET


def eval_demo_seed(seed: int, task_index: int) -> int:
    """The expert's demonstration flight of an evaluation's test task."""
    return int(seed) * 1000 + int(task_index)


def eval_starts_rng(seed: int, task_index: int) -> np.random.Generator:
    """The rollout starts of an evaluation's test task (the same for every row)."""
    return np.random.default_rng([int(seed), int(task_index), 7])


def eval_rollout_seed(seed: int, task_index: int, k: int) -> int:
    """The episode seed of rollout k of a test task: the sampled, greedy and closed-loop
    flights from start k, for every row alike."""
    return int(seed) * 100_003 + int(task_index) * 1009 + int(k)


def eval_extra_demo_rng(seed: int, task_index: int, k: int) -> np.random.Generator:
    """The start and flight seed of extra demonstration k (≥ 1) of a test task."""
    return np.random.default_rng([int(seed), int(task_index), int(k), 11])


def demo_layout_seed(seed: int) -> int:
    """The layout seed of ``make demo`` / ``micrl demo --seed``."""
    return int(seed) + DEMO_LAYOUT_OFFSET
