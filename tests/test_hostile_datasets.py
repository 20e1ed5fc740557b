"""Datasets and results files built to hurt their readers: edited layouts, symbolic links out
of the dataset, FIFOs, /dev/zero, oversized and deeply nested files, fields of the wrong type.
Each is one line naming the file, before any work, never a traceback."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import pytest
from conftest import executable, ros_env

from demo_recorder.manifest import MAX_MANIFEST_BYTES, ManifestError, read_journal, read_manifest
from demo_recorder.mcap_read import MAX_BAG_BYTES
from micrl_planner.evaluation.tasks import tasks_from_manifest
from micrl_planner.training.data import DataError, load_dataset


@pytest.fixture
def ds(tiny_dataset, tmp_path):
    """A copy of the session's tiny dataset, to be damaged."""
    out = tmp_path / 'ds'
    shutil.copytree(tiny_dataset.parent, out)
    return out


def edit(ds, change):
    m = json.loads((ds / 'manifest.json').read_text())
    change(m)
    (ds / 'manifest.json').write_text(json.dumps(m))


def moved(m, layout_id):
    lay = next(x for x in m['layouts'] if x['id'] == layout_id)
    lay['goal'], lay['obstacle'] = [1.0, 6.5], [3.5, 8.0]      # valid, and not the bags'


@pytest.mark.parametrize('split', ['train', 'test'])
def test_an_edited_layout_is_caught_against_the_bags_markers(ds, split):
    m = json.loads((ds / 'manifest.json').read_text())
    target = next(x['id'] for x in m['layouts'] if x['split'] == split)
    edit(ds, lambda m: moved(m, target))
    read_manifest(ds, verify=True)                 # the bags themselves are intact
    with pytest.raises(DataError, match='in its /arena/markers'):
        load_dataset(ds / 'manifest.json')
    if split == 'test':
        with pytest.raises(ManifestError, match='an edited manifest'):
            tasks_from_manifest(str(ds / 'manifest.json'), 1, 8)


def test_train_refuses_an_edited_layout_in_one_line(ds, tmp_path):
    edit(ds, lambda m: moved(m, m['layouts'][0]['id']))
    out = subprocess.run([str(executable('micrl_planner', 'train')), '--data',
                          str(ds / 'manifest.json'), '--iterations', '1', '--out',
                          str(tmp_path / 't.pt')], capture_output=True, text=True, timeout=120,
                         env=ros_env())
    assert out.returncode == 2 and out.stderr.count('\n') == 1, out.stderr
    assert 'in its /arena/markers' in out.stderr and not (tmp_path / 't.pt').exists()


def test_a_bag_linked_from_outside_the_dataset_is_refused(ds, tmp_path):
    first = read_manifest(ds)['bags'][0]['path']
    outside = tmp_path / 'outside'
    shutil.move(ds / first, outside)
    os.symlink(outside, ds / first)
    with pytest.raises(ManifestError, match='leads outside the dataset'):
        read_manifest(ds, verify=True)


def test_a_huge_file_in_a_bag_folder_is_not_hashed(ds):
    first = read_manifest(ds)['bags'][0]['path']
    with open(ds / first / 'extra.bin', 'wb') as f:
        f.truncate(MAX_BAG_BYTES + 1)
    with pytest.raises(ManifestError, match=f'extra.bin: {MAX_BAG_BYTES + 1} bytes, more'):
        read_manifest(ds, verify=True)


@pytest.mark.parametrize('make, phrase', [
    (lambda p: os.mkfifo(p), 'not a regular file'),
    (lambda p: os.symlink('/dev/zero', p), 'not a regular file'),
    (lambda p: open(p, 'wb').truncate(MAX_MANIFEST_BYTES + 1), 'more than the'),
    (lambda p: p.write_text('[' * 200_000 + ']' * 200_000), 'not a readable JSON manifest'),
])
def test_manifest_files_that_block_never_end_or_nest(ds, make, phrase):
    (ds / 'manifest.json').unlink()
    make(ds / 'manifest.json')
    with pytest.raises(ManifestError, match=phrase) as info:
        read_manifest(ds)
    assert '\n' not in str(info.value)


@pytest.mark.parametrize('change, phrase', [
    (lambda m: m['layouts'][0].update(id={'a': 1}), 'id and split must be strings'),
    (lambda m: m['layouts'][0].update(goal='55'), 'goal must be a list of two numbers'),
    (lambda m: m['layouts'][0].update(obstacle=[True, 1.0]), 'obstacle must be a list'),
    (lambda m: m['bags'][0].update(layout=['x']), 'must be strings'),
    (lambda m: m['bags'][0].update(path=7), 'must be strings'),
    (lambda m: m.update(layouts=m['layouts'] * 5000), 'at most 10000'),
    (lambda m: m.update(n_headings='x'), "field 'n_headings' is not int"),
    (lambda m: m.update(n_headings=7), 'n_headings 7, this reader knows 8, 16'),
    (lambda m: m.update(mode={'a': 1}), "field 'mode' is not str"),
    (lambda m: m.update(train_tasks={}), "field 'train_tasks' is not int"),
])
def test_fields_of_the_wrong_type_or_count(ds, change, phrase):
    edit(ds, change)
    with pytest.raises(ManifestError, match=phrase):
        read_manifest(ds)


def test_a_journal_that_is_a_fifo_is_refused(tmp_path):
    os.mkfifo(tmp_path / 'progress.jsonl')
    with pytest.raises(ManifestError, match='not a regular file'):
        read_journal(tmp_path / 'progress.jsonl')


@pytest.mark.parametrize('kind', ['fifo', 'zero', 'deep'])
def test_replay_results_that_block_or_never_end(tmp_path, ds, kind):
    results = tmp_path / 'r.json'
    if kind == 'fifo':
        os.mkfifo(results)
    elif kind == 'zero':
        os.symlink('/dev/zero', results)
    else:
        results.write_text('{"episodes": ' + '[' * 200_000 + ']' * 200_000 + '}')
    bag = ds / read_manifest(ds)['bags'][0]['path']
    out = subprocess.run([str(executable('demo_recorder', 'replay')), str(bag), '--results',
                          str(results), '--save', str(tmp_path / 'x.rrd')],
                         capture_output=True, text=True, timeout=60, env=ros_env())
    assert out.returncode == 2 and out.stderr.count('\n') == 1, out.stderr
    assert 'not a usable results file' in out.stderr or 'not a regular file' in out.stderr
