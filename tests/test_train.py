"""`train`: seeded and resumable (identical checkpoints), safe loading, bad input -> exit 2."""

from __future__ import annotations

import json
import signal

import pytest
import torch
from conftest import interrupt_training

from micrl_planner.cli.train import main
from micrl_planner.learning import checkpoint as ck
from micrl_planner.learning.methods import Prior

FAST = ['--resolution', '0.5', '--batch', '1', '--threads', '1', '--no-progress',
        '--save-every', '0']


@pytest.fixture
def dataset(tiny_dataset):
    return tiny_dataset


@pytest.mark.parametrize('method', ['micrl', 'icrl-pre', 'meta-irl'])
def test_two_runs_one_seed_identical(dataset, tmp_path, method):
    a, b = tmp_path / 'a.pt', tmp_path / 'b.pt'
    args = ['--data', str(dataset), '--method', method, '--iterations', '2'] + FAST
    assert main(args + ['--out', str(a)]) == 0
    assert main(args + ['--out', str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    prior = Prior.load(a, n_headings=8)
    assert prior.method == method and prior.metadata['iterations'] == 2
    assert len(prior.metadata['curve']) == 2 and prior.metadata['dataset']
    assert a.with_suffix('.png').stat().st_size > 1000
    if method == 'micrl':
        c = tmp_path / 'c.pt'
        assert main(args[:-len(FAST)] + ['--seed', '1'] + FAST + ['--out', str(c)]) == 0
        assert not torch.equal(Prior.load(c).theta, prior.theta)


def test_resume_equals_uninterrupted(dataset, tmp_path):
    full, part = tmp_path / 'full.pt', tmp_path / 'part.pt'
    base = ['--data', str(dataset), '--method', 'micrl'] + FAST
    assert main(base + ['--iterations', '3', '--out', str(full)]) == 0
    assert main(base + ['--iterations', '1', '--out', str(part)]) == 0
    assert main(base + ['--iterations', '3', '--resume', str(part), '--out', str(part)]) == 0
    a, b = Prior.load(full), Prior.load(part)
    assert torch.equal(a.theta, b.theta) and torch.equal(a.omega, b.omega)
    assert a.metadata['curve'] == b.metadata['curve']


def test_bad_input_one_line_exit_2(dataset, tmp_path, capsys):
    out = str(tmp_path / 'p.pt')
    assert main(['--data', str(tmp_path / 'missing.json'), '--out', out]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0 and 'missing.json' in err
    bad = tmp_path / 'bad.json'
    bad.write_text('{not json')
    assert main(['--data', str(bad), '--out', out]) == 2
    assert 'bad.json' in capsys.readouterr().err
    assert main(['--data', str(dataset), '--out', out, '--K', '0']) == 2
    assert capsys.readouterr().err.strip().count('\n') == 0
    for bad in (['--lr-theta', 'nan'], ['--tau', 'inf'], ['--gamma', 'nan'], ['--gamma', '1'],
                ['--seed', '-1'], ['--seed', str(2 ** 64)], ['--icrl-lr', 'nan']):
        assert main(['--data', str(dataset), '--out', out, *bad]) == 2, bad
        err = capsys.readouterr().err.strip()
        assert err.startswith('train:') and err.count('\n') == 0, (bad, err)
    assert not (tmp_path / 'p.pt').exists()              # refused before any work
    junk = tmp_path / 'junk.pt'
    junk.write_bytes(b'junk')
    assert main(['--data', str(dataset), '--out', out, '--resume', str(junk)] + FAST) == 2
    assert 'junk.pt' in capsys.readouterr().err


def test_checkpoint_metadata(dataset, tmp_path):
    out = tmp_path / 'p.pt'
    assert main(['--data', str(dataset), '--iterations', '1', '--out', str(out)] + FAST) == 0
    tensors, meta = ck.load_checkpoint(out, n_headings=8)
    assert {'theta', 'omega', 'state.theta'} <= set(tensors)
    assert meta['method'] == 'micrl' and meta['config']['meta']['K'] >= 1
    assert meta['arena']['x_max'] == 7.0 and len(meta['headings']) == 8
    assert meta['versions']['torch'] == torch.__version__
    json.dumps(meta)


def test_bad_option_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(['--data', 'x', '--out', 'y', '--method', 'bogus'])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('train:') and '\n' not in err


def test_adapt_settings_are_stored_in_the_prior(dataset, tmp_path, capsys):
    """--adapt-*: Algorithm 1 line 4's constants on a new task, kept in the prior and used by
    methods.adapt (K = 4: three lower-level calls, one for the reward step, one final)."""
    from micrl_planner.learning import methods as M
    from micrl_planner.training.data import load_dataset

    out = tmp_path / 'p.pt'
    assert main(['--data', str(dataset), '--iterations', '1', '--out', str(out),
                 '--adapt-K', '4', '--adapt-lower', 'adam', '--adapt-tau', '5e-3',
                 '--adapt-lam', '0'] + FAST) == 0
    prior = Prior.load(out)
    assert prior.config['adapt'] == {'K': 4, 'lower': 'adam', 'tau': 5e-3, 'lam': 0.0}
    mcfg = M.adapt_config(prior.config)
    assert (mcfg.K, mcfg.lower, mcfg.tau, mcfg.lam) == (4, 'adam', 5e-3, 0.0)
    assert M.meta_config(prior.config).K == 2                 # meta-training's own K
    demo = load_dataset(dataset).test_tasks[0].train[0]
    assert M.adapt('micrl', demo, prior).solver_calls == 4 + 1
    assert main(['--data', str(dataset), '--iterations', '1', '--out', str(out),
                 '--method', 'icrl-pre', '--adapt-K', '4'] + FAST) == 2
    assert 'do not apply to --method icrl-pre' in capsys.readouterr().err


def test_msgd_prior_trained_as_it_adapts(dataset, tmp_path, capsys):
    """--lower msgd (the shipped kind): the learned step sizes are trained, stored and resumed
    with θ, ω; --refine-tau (and --refine-lr-theta) is stored; adapt then runs exactly the
    trained procedure."""
    from micrl_planner.learning import methods as M
    from micrl_planner.training.data import load_dataset

    msgd = ['--lower', 'msgd', '--K', '3', '--tau', '5e-3', '--alpha', '0', '--lam', '0',
            '--lr-steps', '0.05', '--fourier', '2']
    full, part = tmp_path / 'full.pt', tmp_path / 'part.pt'
    base = ['--data', str(dataset), '--method', 'micrl'] + msgd + FAST
    assert main(base + ['--iterations', '3', '--refine-tau', '5e-3', '--out', str(full)]) == 0
    assert main(base + ['--iterations', '1', '--out', str(part)]) == 0
    assert main(base + ['--iterations', '3', '--resume', str(part), '--out', str(part)]) == 0
    a, b = Prior.load(full), Prior.load(part)
    assert torch.equal(a.log_step, b.log_step) and torch.equal(a.omega, b.omega)
    assert not torch.equal(a.log_step, torch.full_like(a.log_step, a.log_step[0]))
    assert a.config['refine'] == {'tau': 5e-3} and 'refine' not in b.config
    assert main(base + ['--iterations', '0', '--refine-tau', '5e-3', '--refine-lr-theta',
                        '5e-3', '--out', str(tmp_path / 'r.pt')]) == 0
    assert Prior.load(tmp_path / 'r.pt').config['refine'] == {'tau': 5e-3, 'lr_theta': 5e-3}
    assert main(base + ['--iterations', '0', '--refine-lr-theta', '5e-3',
                        '--out', str(tmp_path / 'r.pt')]) == 2
    assert 'needs --refine-tau' in capsys.readouterr().err
    demo = load_dataset(dataset).test_tasks[0].train[0]
    model = M.adapt('micrl', demo, a)
    assert model.solver_calls == 2 + 1 and torch.equal(model.theta, a.theta)
    for bad, words in ((['--alpha', '1e-3'], 'alpha = lam = 0'),
                       (['--adapt-K', '4'], 'no --adapt-*')):
        assert main(base + bad + ['--iterations', '1', '--out', str(full)]) == 2
        assert words in capsys.readouterr().err


def _copy_dataset(dataset, tmp_path):
    import shutil
    root = tmp_path / 'ds'
    shutil.copytree(dataset.parent, root)
    return root


def test_tampered_bag_refused(dataset, tmp_path, capsys):
    """A bag swapped for another valid bag since generate wrote it: refused by its SHA-256."""
    root = _copy_dataset(dataset, tmp_path)
    man = json.loads((root / 'manifest.json').read_text())
    a, b = (root / man['bags'][0]['path'], root / man['bags'][1]['path'])
    (mcap_a,), (mcap_b,) = a.glob('*.mcap'), b.glob('*.mcap')
    mcap_a.write_bytes(mcap_b.read_bytes())               # a valid bag, but not the one listed
    out = tmp_path / 'p.pt'
    assert main(['--data', str(root), '--out', str(out), '--iterations', '1'] + FAST) == 2
    err = capsys.readouterr().err.strip()
    assert '\n' not in err and 'does not match its sha256' in err
    assert man['bags'][0]['path'] in err and not out.exists()


def test_output_checked_before_work_and_never_overwritten(dataset, tmp_path, capsys):
    run = ['--data', str(dataset), '--iterations', '1'] + FAST
    folder = tmp_path / 'a_folder'
    folder.mkdir()
    assert main(run + ['--out', str(folder)]) == 2
    err = capsys.readouterr().err.strip()
    assert '\n' not in err and 'is a directory' in err and list(folder.iterdir()) == []
    assert not list(tmp_path.glob('*.tmp'))
    blocker = tmp_path / 'file'
    blocker.write_text('mine')
    assert main(run + ['--out', str(blocker / 'p.pt')]) == 2
    assert 'is a file, not a folder' in capsys.readouterr().err and blocker.read_text() == 'mine'
    out = tmp_path / 'p.pt'
    assert main(run + ['--out', str(out)]) == 0
    first = out.read_bytes()
    assert main(run + ['--seed', '5', '--out', str(out)]) == 2       # an earlier run's prior
    err = capsys.readouterr().err.strip()
    assert '\n' not in err and 'exists' in err and '--resume' in err
    assert out.read_bytes() == first
    assert main(run + ['--seed', '5', '--out', str(out), '--overwrite']) == 0
    assert out.read_bytes() != first


def test_bag_error_names_the_bag_once(dataset, tmp_path, capsys):
    root = _copy_dataset(dataset, tmp_path)
    man = json.loads((root / 'manifest.json').read_text())
    bag = root / man['bags'][0]['path']
    (mcap,) = bag.glob('*.mcap')
    mcap.write_bytes(mcap.read_bytes()[:200])                          # torn
    man['bags'][0]['sha256'] = __import__('demo_recorder.generate',
                                          fromlist=['bag_sha256']).bag_sha256(bag)
    (root / 'manifest.json').write_text(json.dumps(man))
    assert main(['--data', str(root), '--out', str(tmp_path / 'p.pt')] + FAST) == 2
    err = capsys.readouterr().err.strip()
    assert '\n' not in err and err.count(man['bags'][0]['path']) == 1


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_saves_a_resumable_checkpoint(dataset, tmp_path, signum):
    """SIGINT (or SIGTERM, what `timeout` and `docker stop` send) during training: the
    iteration finishes, the checkpoint is written (it loads and resumes), one line on stderr,
    exit 128 + the signal (130, 143); no traceback."""
    out = tmp_path / 'p.pt'
    code, err = interrupt_training(out, ['--data', str(dataset), '--iterations', '100000',
                                         '--save-every', '1', *FAST[:-2]], signum=signum)
    assert code == 128 + signum, err
    assert 'Traceback' not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and 'interrupted' in lines[0] and '--resume' in lines[0]
    done = Prior.load(out).metadata['iterations']
    assert done >= 1
    assert main(['--data', str(dataset), '--out', str(out), '--resume', str(out),
                 '--iterations', str(done + 1)] + FAST) == 0
    assert Prior.load(out).metadata['iterations'] == done + 1


def test_full_disk_keeps_the_last_checkpoint(dataset, tmp_path):
    """A full disk (a file-size limit: EFBIG) while saving: one line naming the checkpoint,
    exit 2, no temporary file, the earlier checkpoint intact and loadable."""
    import resource
    import subprocess
    import sys

    out = tmp_path / 'p.pt'
    assert main(['--data', str(dataset), '--out', str(out), '--iterations', '1'] + FAST) == 0
    before = out.read_bytes()

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (len(before) // 2, resource.RLIM_INFINITY))

    r = subprocess.run([sys.executable, '-m', 'micrl_planner.cli.train', '--data', str(dataset),
                        '--out', str(out), '--resume', str(out), '--iterations', '2'] + FAST,
                       capture_output=True, text=True, timeout=300, preexec_fn=small_files)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [f'train: {out}: cannot write (File too large)']
    assert out.read_bytes() == before and not list(tmp_path.glob('*.tmp'))
    assert Prior.load(out).metadata['iterations'] == 1


def test_the_light_parser_names_the_registry_s_trainable_methods():
    """cli.train parses before torch loads; its method list is the registry's."""
    from micrl_planner.cli.train import parse
    from micrl_planner.learning.methods import names

    assert parse(['--data', 'd', '--out', 'o.pt', '--method', 'icrl-pre']).method == 'icrl-pre'
    assert 'icrl' not in names(trainable=True)
    with pytest.raises(SystemExit):
        parse(['--data', 'd', '--out', 'o.pt', '--method', 'icrl'])


@pytest.mark.parametrize('method', ['micrl', 'micrl-paper', 'icrl-pre', 'meta-irl'])
def test_preset_shipped_is_the_recipe_of_the_shipped_prior(method):
    """`train --preset shipped` builds the very configuration the shipped prior carries
    (networks, lattice, every constant of its training and of its adaptation) and runs as many
    iterations; an option given on the command line still wins."""
    from micrl_planner.cli.train import parse
    from micrl_planner.learning.methods import load_default_prior
    from micrl_planner.learning.prior import meta_config as meta_of
    from micrl_planner.training.train import meta_config, prior_config

    args = parse(['--data', 'd', '--out', 'o.pt', '--method', method, '--preset', 'shipped'])
    config = json.loads(json.dumps(prior_config(args, meta_config(args), {})))  # as saved
    shipped = load_default_prior(method)
    for key in ('reward_net', 'cost_net', 'resolution', 'gamma', 'n_headings', 'icrl'):
        assert config[key] == shipped.config[key], key
    # a MetaConfig field an older prior does not store reads as its default
    assert meta_of(config) == meta_of(shipped.config)
    assert args.iterations == shipped.metadata['iterations']
    assert args.max_eval == shipped.config['train']['max_eval']
    assert parse(['--data', 'd', '--out', 'o.pt', '--method', method, '--preset', 'shipped',
                  '--iterations', '3']).iterations == 3


def test_held_out_tasks_are_not_trained_on_and_logged(dataset, tmp_path, capsys):
    """--val-tasks 1: the last training task is held out of every batch; its D_eval NLL
    under the method's own adaptation from its D_tr is logged every --val-every iterations
    and is exactly ``heldout_nll`` of the saved prior; a bad count is one line."""
    from micrl_planner.learning.icrl import CallCounter
    from micrl_planner.learning.methods import load_prior
    from micrl_planner.training.data import load_dataset
    from micrl_planner.training.train import heldout_nll, make_tasks

    out = tmp_path / 'v.pt'
    args = ['--data', str(dataset), '--method', 'micrl', '--iterations', '2', '--val-tasks',
            '1', '--val-every', '2', '--K', '3', '--lower', 'msgd', '--alpha', '0', '--lam',
            '0'] + FAST
    assert main(args + ['--out', str(out)]) == 0
    prior = load_prior(out)
    curve = prior.metadata['curve']
    assert 'val_nll' not in curve[0] and curve[1]['val_nll'] > 0
    _, tasks = make_tasks(load_dataset(dataset), prior.config, 'micrl', CallCounter())
    assert heldout_nll('micrl', tasks[-1:], prior.theta, prior.omega, prior.config,
                       prior.log_step) == pytest.approx(curve[1]['val_nll'], rel=1e-9)
    # the trainer saw one task only: batch 1 of 1, the same every iteration
    assert prior.config['train']['val_tasks'] == 1
    for bad in (['--val-tasks', '2'], ['--val-tasks', '-1'], ['--val-every', '0']):
        capsys.readouterr()
        assert main(args[:2] + bad + FAST + ['--out', str(tmp_path / 'b.pt')]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count('\n') == 0 and ('val-tasks' in err or 'val-every' in err), err


def test_paper_method_trains(dataset, tmp_path):
    """micrl-paper trains by Algorithm 2 (λ > 0, α > 0) and refuses Meta-SGD options."""
    out = tmp_path / 'paper.pt'
    base = ['--data', str(dataset), '--method', 'micrl-paper', '--iterations', '2', '--K', '3',
            '--lower', 'adam', '--tau', '5e-3', '--implicit', 'cg', '--lam', '1',
            '--alpha', '0.02'] + FAST
    assert main(base + ['--out', str(out)]) == 0
    prior = Prior.load(out)
    assert prior.method == 'micrl-paper' and prior.config['meta']['implicit'] == 'cg'
    assert prior.config['meta']['lam'] == 1.0 and prior.config['meta']['alpha'] == 0.02
    assert main(base + ['--lam', '0', '--out', str(tmp_path / 'x.pt')]) == 2


def test_a_curve_in_a_new_folder_is_written_with_the_checkpoint(dataset, tmp_path):
    curve = tmp_path / 'new' / 'deeper' / 'c.png'
    args = ['--data', str(dataset), '--method', 'meta-irl', '--iterations', '1'] + FAST
    assert main(args + ['--out', str(tmp_path / 'p.pt'), '--curve', str(curve)]) == 0
    assert curve.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert not [p for p in curve.parent.iterdir() if p.name != 'c.png']   # no temporary left
