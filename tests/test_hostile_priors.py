"""Priors that pass the archive's checks but ask for years of work, gigabytes, or overflow:
K = 10⁹, 20,000 layers, 400,000 units, bounds of 1e308, step sizes of 1e300, metadata of the
wrong shape, sparse tensors. Each is refused by Prior.load in one line naming the bound, and
by adapt and evaluate before any work."""

from __future__ import annotations

import copy
import json
import subprocess
import time

import pytest
import torch
from conftest import executable, ros_env

from micrl_planner.learning import checkpoint as ck
from micrl_planner.learning.prior import DATA_DIR, Prior

GOOD = DATA_DIR / 'micrl.pt'


def with_config(change):
    def make(path):
        good = Prior.load(GOOD)
        config = copy.deepcopy(good.config)
        change(config)
        return Prior('micrl', good.theta, good.omega, config, log_step=good.log_step).save(path)
    return make


def raw(metadata_text=None, tensors=None):
    """A tensor-only archive as save_checkpoint writes it, with its metadata text or tensors
    replaced."""
    def make(path):
        payload = torch.load(GOOD, weights_only=True)
        if metadata_text is not None:
            payload['metadata'] = metadata_text(payload['metadata'])
        if tensors is not None:
            payload['tensors'] = tensors(payload['tensors'])
        torch.save(payload, path)
        return path
    return make


def _set(path, value):
    def change(config):
        *keys, last = path
        d = config
        for k in keys:
            d = d.setdefault(k, {})
        d[last] = value
    return change


def _sparse(tensors):
    return {**tensors, 'theta': tensors['theta'].to_sparse()}


CASES = {
    'K 1e9': (with_config(_set(('meta', 'K'), 10**9)), 'K must be an integer in [1, 1001]'),
    'adapt K 1e9': (with_config(_set(('adapt', 'K'), 10**9)), 'K must be an integer'),
    'icrl iterations 1e9': (with_config(_set(('icrl', 'iterations'), 10**9)),
                            'iterations must be an integer in [0, 1000]'),
    '20000 layers': (with_config(_set(('reward_net', 'hidden'), [1] * 20000)),
                     'hidden must be 1 to 8 widths in [1, 1024]'),
    '400000 units': (with_config(_set(('cost_net', 'hidden'), [400000])),
                     'hidden must be 1 to 8 widths'),
    'bound 1e308': (with_config(_set(('reward_net', 'bound'), 1e308)), 'need 1000 >= bound'),
    'tau 1e300': (with_config(_set(('meta', 'tau'), 1e300)), 'tau must be at most 1'),
    'metadata a list': (raw(lambda m: json.dumps([1, 2])), 'damaged metadata (a JSON list'),
    'metadata a number': (raw(lambda m: '7'), 'damaged metadata (a JSON int'),
    'metadata nested': (raw(lambda m: '[' * 100_000 + ']' * 100_000), 'damaged metadata'),
    'config a string': (raw(lambda m: json.dumps({**json.loads(m), 'config': 'x'})),
                        'config an object'),
    'sparse theta': (raw(tensors=_sparse), 'sparse tensors'),
}


@pytest.mark.parametrize('case', list(CASES))
def test_a_hostile_prior_is_refused_naming_its_bound(tmp_path, case):
    make, words = CASES[case]
    path = make(tmp_path / 'p.pt')
    t0 = time.monotonic()
    with pytest.raises(ck.CheckpointError) as info:
        Prior.load(path)
    assert time.monotonic() - t0 < 10.0
    text = str(info.value)
    assert '\n' not in text and text.startswith(f'{path}: ') and words in text, text


def test_the_shipped_priors_are_within_every_bound():
    for name in ('micrl', 'micrl-paper', 'icrl-pre', 'meta-irl', 'pooled-control'):
        assert Prior.load(DATA_DIR / f'{name}.pt').problem() is None


@pytest.mark.parametrize('command', ['adapt', 'evaluate'])
def test_commands_refuse_a_prior_that_would_run_for_years(tmp_path, tiny_dataset, command):
    path = CASES['K 1e9'][0](tmp_path / 'k.pt')
    if command == 'adapt':
        from demo_recorder.manifest import read_manifest

        bag = tiny_dataset.parent / read_manifest(tiny_dataset)['bags'][0]['path']
        args = [str(bag), '--once', '--prior', str(path)]
    else:
        args = ['--data', str(tiny_dataset), '--methods', 'micrl', '--tasks', '1',
                '--rollouts', '1', '--prior', f'micrl={path}', '--out', str(tmp_path / 'r.json')]
    out = subprocess.run([str(executable('micrl_planner', command)), *args],
                         capture_output=True, text=True, timeout=120, env=ros_env())
    assert out.returncode == 2 and out.stderr.count('\n') == 1, out.stderr
    assert 'K must be an integer in [1, 1001]' in out.stderr


def test_a_singular_or_non_finite_bellman_system_is_one_line():
    import numpy as np
    import scipy.sparse as sp

    from micrl_planner.learning.linearisation import SolverError, _splu

    with pytest.raises(SolverError, match='singular'):
        _splu(sp.csc_matrix(np.zeros((3, 3))))
    with pytest.raises(SolverError, match='not finite'):
        _splu(sp.csc_matrix(np.diag([1.0, np.nan, 1.0])))


def _damaged_entries():
    def put(path, tensors=None, meta=None):
        t, m = ck.load_checkpoint(path)
        t.update(tensors or {})
        m.update(meta or {})
        payload = torch.load(path, weights_only=True)
        payload['metadata'] = json.dumps(m)
        payload['tensors'] = t
        torch.save(payload, path)
    return {
        'no config': lambda p: put(p, meta={'config': None}),
        'config a list': lambda p: put(p, meta={'config': [1]}),
        'solver calls text': lambda p: put(p, meta={'solver_calls': 'x'}),
        'theta short': lambda p: put(p, tensors={'theta': ck.load_checkpoint(p)[0]['theta'][:3]}),
        'theta NaN': lambda p: put(p, tensors={
            'theta': torch.full_like(ck.load_checkpoint(p)[0]['theta'], float('nan'))}),
        'goal box': lambda p: put(p, meta={'goal_box': [1, 2]}),
        'adapt_s NaN': lambda p: put(p, meta={'adapt_s': float('nan')}),
        'garbage': lambda p: p.write_bytes(b'garbage'),
    }


@pytest.mark.parametrize('damage', list(_damaged_entries()))
def test_a_damaged_cache_entry_is_adapted_again(tmp_path, tiny_dataset, damage, caplog):
    from micrl_planner.evaluation.cache import adapt_cached
    from micrl_planner.evaluation.tasks import tasks_from_manifest
    from micrl_planner.learning.methods import load_default_prior

    task = tasks_from_manifest(str(tiny_dataset), 1, 8)[0]
    prior = load_default_prior('meta-irl')
    first, _ = adapt_cached('meta-irl', task, prior, None, 0, tmp_path)
    (entry,) = tmp_path.glob('meta-irl-*.pt')
    _damaged_entries()[damage](entry)
    again, _ = adapt_cached('meta-irl', task, prior, None, 0, tmp_path)
    assert torch.equal(again.theta, first.theta) and torch.equal(again.eta, first.eta)
    assert 'damaged cache entry' in caplog.text or 'refused' in caplog.text, caplog.text
    third, _ = adapt_cached('meta-irl', task, prior, None, 0, tmp_path)   # overwritten: whole
    assert torch.equal(third.theta, first.theta)
