"""Commands run the wrong way: two `generate` runs on one dataset, `replay` sinks that cannot
start, `fly` seeds out of range. Each is one line on stderr and exit 2, never a traceback."""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import sys
import time

import pytest
from conftest import executable, ros_env

from demo_recorder.generate import main as generate
from demo_recorder.manifest import read_manifest

LOCK = '.generate.lock'

ARGS = ['--train-tasks', '4', '--eval-demos', '20', '--test-tasks', '2', '--seed', '5',
        '--quiet']


def one_line(stderr: str, prog: str) -> str:
    assert 'Traceback' not in stderr, stderr
    line = stderr.strip()
    assert '\n' not in line and line.startswith(f'{prog}: '), stderr
    return line


def test_second_generate_on_the_same_out_is_refused(tmp_path):
    out = tmp_path / 'race'
    cmd = [sys.executable, str(executable('demo_recorder', 'generate')), '--out', str(out),
           *ARGS]
    first = subprocess.Popen(cmd, env=ros_env(), stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (out / 'manifest.json').exists():     # written once the lock is held
            assert first.poll() is None, first.communicate()[1]
            assert time.monotonic() < deadline, 'generate wrote no manifest within 60 s'
            time.sleep(0.01)
        second = subprocess.run(cmd, env=ros_env(), capture_output=True, text=True,
                                timeout=60)
        assert second.returncode == 2, second.stderr
        assert one_line(second.stderr, 'generate') == (
            f'generate: {out}: another generate is writing this dataset '
            f'(lock {out / LOCK})')
        assert first.poll() is None, 'the first run ended before the second was refused'
        assert first.wait(timeout=120) == 0, first.communicate()[1]
    finally:
        first.kill()
        first.wait()
    assert len(read_manifest(out, verify=True)['bags']) == 4 * 21 + 2
    assert (out / LOCK).is_file()


def test_a_left_behind_lock_file_does_not_stop_a_rerun(tmp_path, tiny_dataset):
    from micrl_planner.training.data import load_dataset

    ds = tmp_path / 'ds'
    shutil.copytree(tiny_dataset.parent, ds)
    (ds / LOCK).touch()
    tiny = ['--train-tasks', '2', '--eval-demos', '2', '--test-tasks', '1', '--seed', '3',
            '--quiet']
    assert generate(['--out', str(ds), *tiny]) == 0      # a complete dataset: all kept
    assert read_manifest(ds, verify=True)['bags'] == read_manifest(tiny_dataset)['bags']
    assert len(load_dataset(ds / 'manifest.json').train_tasks) == 2
    empty = tmp_path / 'empty'                   # a run killed before its first manifest
    empty.mkdir()
    (empty / LOCK).touch()
    assert generate(['--out', str(empty), *tiny]) == 0
    assert read_manifest(empty, verify=True)['bags'] == read_manifest(tiny_dataset)['bags']


def test_a_refused_folder_gets_no_lock_file(tmp_path, capsys):
    (tmp_path / 'notes.txt').write_text('mine')
    assert generate(['--out', str(tmp_path), '--quiet']) == 2
    assert 'is not empty' in one_line(capsys.readouterr().err, 'generate')
    assert sorted(p.name for p in tmp_path.iterdir()) == ['notes.txt']


def a_bag(tiny_dataset: pathlib.Path) -> pathlib.Path:
    return tiny_dataset.parent / read_manifest(tiny_dataset)['bags'][0]['path']


@pytest.mark.parametrize('args, words', [
    (['--port', '70000', '--serve'], '--port must lie in [0, 65535], got 70000'),
    (['--port', '-1', '--serve'], '--port must lie in [0, 65535], got -1'),
    (['--bind', 'not.a.host', '--serve'], '--bind not.a.host'),
    (['--save', 'MISSING/x.rrd'], 'does not exist'),
    (['--save', 'TMP'], 'is a directory'),
])
def test_replay_sinks_that_cannot_start(tmp_path, tiny_dataset, args, words):
    args = [a.replace('MISSING', str(tmp_path / 'missing')).replace('TMP', str(tmp_path))
            for a in args]
    words = words.replace('MISSING', str(tmp_path / 'missing'))
    r = subprocess.run([sys.executable, str(executable('demo_recorder', 'replay')),
                        str(a_bag(tiny_dataset)), *args], env=ros_env(), capture_output=True,
                       text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert words in one_line(r.stderr, 'replay')
    assert not (tmp_path / 'missing').exists()


def test_replay_reports_an_error_of_rerun_as_a_sink_starts(tiny_dataset):
    from demo_recorder.replay import ReplayError, replay

    with pytest.raises(ReplayError, match="cannot start the recording's sink"):
        replay([a_bag(tiny_dataset)], serve=True, port=70000)   # past parse_args's check


def test_replay_resolves_a_host_name_for_rerun():
    """--bind localhost names an address rerun accepts (rerun itself takes only addresses)."""
    from demo_recorder.replay import resolve_bind

    assert resolve_bind('localhost', 0) in ('127.0.0.1', '::1')


@pytest.mark.parametrize('seed', ['-1', str(2 ** 32)])
def test_fly_refuses_a_seed_out_of_range(seed):
    r = subprocess.run([str(executable('drone_sim', 'fly')), '--seed', seed], env=ros_env(),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert one_line(r.stderr, 'fly') == f'fly: --seed must lie in [0, 2^32), got {seed}'
    assert r.stdout == ''


def test_fly_takes_the_largest_seed():
    r = subprocess.run([str(executable('drone_sim', 'fly')), '--seed', str(2 ** 32 - 1)],
                       env=ros_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode in (0, 1) and 'event:' in r.stdout, r.stderr


@pytest.mark.parametrize('command', ['train', 'evaluate'])
def test_a_second_writer_of_one_out_is_refused(tmp_path, tiny_dataset, command):
    """While one run holds OUT's lock (.OUT.lock beside it), another train or evaluate on the
    same --out is refused in one line before any work; the lock is free again after."""
    import os

    from drone_sim.errors import lock_output

    out = tmp_path / ('t.pt' if command == 'train' else 'r.json')
    args = (['--data', str(tiny_dataset), '--iterations', '0', '--out', str(out)]
            if command == 'train' else
            ['--data', str(tiny_dataset), '--methods', 'expert', '--tasks', '1',
             '--rollouts', '1', '--plots', '', '--out', str(out)])
    held = lock_output(out, 'test')
    try:
        res = subprocess.run([str(executable('micrl_planner', command)), *args],
                             capture_output=True, text=True, timeout=120, env=ros_env())
    finally:
        os.close(held)
    assert res.returncode == 2 and res.stderr.count('\n') == 1, res.stderr
    assert f'another {command} is writing it' in res.stderr and not out.exists()
    res = subprocess.run([str(executable('micrl_planner', command)), *args],
                         capture_output=True, text=True, timeout=300, env=ros_env())
    assert res.returncode == 0, res.stderr
