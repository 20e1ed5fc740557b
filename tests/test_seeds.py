"""drone_sim.seeds: every random stream derived in one place, deterministic and independent."""

import ast
import re

import numpy as np
from conftest import ROOT

from drone_sim import seeds

STREAMS = {
    'layout_rng': (3,), 'episode_rng': (3,), 'policy_rng': (3,),
    'dataset_layout_rng': (3, 'test'), 'batch_rng': (3, 4), 'eval_starts_rng': (3, 4),
    'eval_extra_demo_rng': (3, 4, 1),
}


def test_the_same_seed_gives_the_same_numbers_and_only_the_documented_streams_coincide():
    draws = {}
    for name, args in STREAMS.items():
        f = getattr(seeds, name)
        a, b = f(*args).random(4), f(*args).random(4)
        assert np.array_equal(a, b), name
        draws[name] = tuple(a)
    same = {frozenset((m, n)) for m in draws for n in draws if m < n and draws[m] == draws[n]}
    # one seed names a layout and an episode alike; the overlap the module docstring states
    # (default_rng([s, 1]) is an episode's policy and a dataset's test layouts)
    assert same == {frozenset(('layout_rng', 'episode_rng')),
                    frozenset(('policy_rng', 'dataset_layout_rng'))}
    # numpy's SeedSequence reads a trailing 0 as absent: [s, 0] is s
    first = seeds.layout_rng(3).random()
    assert seeds.dataset_layout_rng(3, 'train').random() == first == seeds.batch_rng(3, 0).random()
    assert not np.array_equal(seeds.eval_starts_rng(3, 4).random(4),
                              seeds.eval_starts_rng(3, 5).random(4))


def test_integer_seeds_are_distinct_over_an_evaluation():
    """Rollout seeds of 100 tasks x 10 starts never collide, nor do the flight seeds of a
    generated demonstration's attempts (31-bit, for PyBullet and numpy alike)."""
    rollouts = {seeds.eval_rollout_seed(1, i, k) for i in range(100) for k in range(10)}
    assert len(rollouts) == 1000
    fs = seeds.flight_seeds(0, 5, 2, 10)
    assert len(set(fs)) == 10 and all(0 <= s < 2 ** 31 for s in fs)
    assert fs == seeds.flight_seeds(0, 5, 2, 10) != seeds.flight_seeds(0, 5, 3, 10)
    assert seeds.eval_demo_seed(1, 7) != seeds.eval_demo_seed(2, 7)
    assert seeds.memory_demo_seed(3, 1, 'train') != seeds.memory_demo_seed(3, 1, 'test')


def test_every_stream_is_documented_and_drawn_through_seeds():
    """The module docstring names every stream function, and no package module makes a
    numpy generator or seed sequence of its own."""
    doc = seeds.__doc__
    funcs = [n.name for n in ast.parse((ROOT / 'ros_ws/src/drone_sim/drone_sim/seeds.py')
                                       .read_text()).body if isinstance(n, ast.FunctionDef)]
    assert funcs and all(f'``{f}(' in doc for f in funcs)
    own = re.compile(r'default_rng\(|SeedSequence\(')
    offenders = [f'{p.relative_to(ROOT)}:{i}'
                 for p in sorted(ROOT.glob('ros_ws/src/*/*/*.py')) + sorted(
                     ROOT.glob('ros_ws/src/*/*/*/*.py'))
                 if p.name != 'seeds.py'
                 for i, line in enumerate(p.read_text().splitlines(), 1)
                 if own.search(line.split('#')[0]) and '``' not in line]
    assert offenders == []
