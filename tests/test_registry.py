"""The method registry: one record per learner; adding one is a class and a register line."""

import subprocess
import sys

import numpy as np
import pytest
from conftest import ros_env

from micrl_planner.evaluation import EvalConfig, evaluate, table_markdown, tasks_from_seed
from micrl_planner.learning import methods as M


class Untrained(M.Method):
    """A trivial learner: the networks' initialisation, no adaptation (0 solver calls)."""

    name, label = 'untrained-test', 'Untrained'
    uses_prior = False

    def run(self, problem, prior, config, budget):
        return problem.model.initial()


@pytest.fixture
def untrained():
    method = M.register(Untrained())
    yield method
    M.REGISTRY.pop(method.name)


def test_the_registered_learners():
    assert M.names() == ('micrl', 'micrl-paper', 'icrl', 'icrl-pre', 'meta-irl')
    assert M.names(trainable=True) == ('micrl', 'micrl-paper', 'icrl-pre', 'meta-irl')
    assert [M.get(n).uses_prior for n in M.names()] == [True, True, False, True, True]
    assert [M.get(n).learns_cost for n in M.names()] == [True, True, True, True, False]
    with pytest.raises(ValueError, match='unknown method'):
        M.get('nope')
    with pytest.raises(ValueError, match='name and a label'):
        M.register(M.Method())


def test_a_registered_method_runs_through_evaluate(tmp_path, untrained):
    """One class + one register line: `evaluate` adapts and flies it beside a built-in one."""
    cfg = EvalConfig(methods=('untrained-test', 'expert'), tasks=1, rollouts=2, seed=3)
    tasks = tasks_from_seed(cfg, tmp_path)
    results, models = evaluate(cfg, tasks, keep_models=True, progress=False)
    row = results['methods']['untrained-test']
    assert row['solver_calls'] == 1        # no adaptation: the final 0.1 m solve only
    assert 0.0 <= row['sr_mean'] <= 1.0 and 0.0 <= row['cvr_mean'] <= 1.0
    assert sum(e['method'] == 'untrained-test' for e in results['episodes']) == 3 * 2  # KINDS
    assert '| metric | Untrained | Expert |' in table_markdown(results)
    model = models[('untrained-test', tasks[0].task_id)]
    p = model.policy(np.array([[3.5, 1.0, 1.0]]))
    assert p.shape == (1, 8) and np.isclose(p.sum(), 1.0)
    assert M.load_default_prior('untrained-test') is None   # adapts from no prior


def test_the_commands_take_a_registered_method_from_the_registry(untrained):
    """`adapt` and `train` check --method against the registry itself: no list to extend."""
    from micrl_planner.cli import adapt_config as adapt
    from micrl_planner.cli import train as train_cli
    args = adapt.parser().parse_args(['b', '--method', 'untrained-test'])
    assert args.method == 'untrained-test'
    assert adapt.AdaptConfig(bag='b', method='untrained-test').method == 'untrained-test'
    with pytest.raises(adapt.AdaptError,
                       match="unknown method 'nope'; choose one of micrl, micrl-paper, icrl"):
        adapt.AdaptConfig(bag='b', method='nope')
    with pytest.raises(SystemExit):        # not trainable: no trainer
        train_cli.parse(['--data', 'd', '--out', 'o.pt', '--method', 'untrained-test'])
    assert 'untrained-test (Untrained)' in M.describe()


def test_importing_the_registry_does_not_load_torch():
    """adapt and train check options against the registry before torch loads; the names of
    micrl_planner.learning.prior re-exported by the registry load it on first use."""
    code = ('import sys; from micrl_planner.learning import methods; methods.names(); '
            'print("torch" in sys.modules); methods.Prior; print("torch" in sys.modules)')
    out = subprocess.run([sys.executable, '-c', code], env=ros_env(), capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.split() == ['False', 'True'], out.stderr
    with pytest.raises(AttributeError, match='no attribute'):
        M.nothing_here  # noqa: B018
