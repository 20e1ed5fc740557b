"""A dataset's manifest (``DIR/manifest.json``), its journal, and their reader.

Manifest ``DIR/manifest.json`` (format version 1)::

    {
      "format_version": 1,
      "seed": 0, "mode": "kinematic", "n_headings": 8,
      "train_tasks": 50, "eval_demos": 50, "test_tasks": 10, "eval_starts": "demo",
      "complete": true,
      "layouts": [{"id": "train_000", "split": "train" | "test",
                   "goal": [x, y], "obstacle": [x, y]}, ...],
      "bags": [{"path": "train_000/train_000_tr",      # bag directory, relative to DIR
                "layout": "train_000", "role": "tr" | "eval" | "test",
                "seed": 123, "event": "goal", "steps": 97,
                "sha256": "<hex of demo_recorder.bag.bag_sha256(bag)>"}, ...]
    }

``goal`` is the goal centre and ``obstacle`` the obstacle's lower-left corner (metres, map
frame), as in ``drone_sim.arena.Layout``. ``read_manifest`` validates all of it.

While generate runs, every finished bag's entry is appended to ``DIR/progress.jsonl``
(``JOURNAL``; removed once the dataset is complete).
"""

from __future__ import annotations

import json
import pathlib

from demo_recorder.bag import bag_sha256
from drone_sim.arena import DEFAULT_N_HEADINGS, SUPPORTED_N_HEADINGS, Layout, LayoutError
from drone_sim.errors import MicrlError
from drone_sim.files import InputFileError, read_regular

FORMAT_VERSION = 1
MANIFEST = 'manifest.json'
#: Append-only record of finished bags while generate runs (removed once complete).
JOURNAL = 'progress.jsonl'
ROLES = {'tr': 'train', 'eval': 'train', 'test': 'test'}
#: Bounds on what a manifest may declare: its size (bytes), layouts and bags; the shipped
#: recipe's is about 150 kB with 60 layouts and 2,560 bags.
MAX_MANIFEST_BYTES = 64 * 2**20
MAX_LAYOUTS = 10_000
MAX_BAGS = 1_000_000


class ManifestError(MicrlError, ValueError):
    """A manifest that cannot be used; str() is one line naming the file and the problem."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        super().__init__(f'{self.path}: {" ".join(str(problem).split())}')


def read_journal(path: pathlib.Path) -> dict:
    """path → entry of the bags an interrupted run finished (a torn last line is skipped)."""
    out = {}
    if path.exists():
        try:
            text = read_regular(path, MAX_MANIFEST_BYTES).decode(errors='replace')
        except InputFileError as err:
            raise ManifestError(path, str(err)) from None
        for line in text.splitlines():
            try:
                entry = json.loads(line)
                out[entry['path']] = entry
            except (json.JSONDecodeError, KeyError, TypeError):
                continue
    return out


def _fail(path, problem):
    raise ManifestError(path, problem)


def _read_json(path: pathlib.Path):
    """The JSON document of a regular file of at most MAX_MANIFEST_BYTES (ManifestError)."""
    if not path.exists():
        _fail(path, 'no such file')
    try:
        return json.loads(read_regular(path, MAX_MANIFEST_BYTES))
    except InputFileError as err:
        _fail(path, str(err))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        first = (str(err).splitlines() or [type(err).__name__])[0]
        _fail(path, f'not a readable JSON manifest ({type(err).__name__}: {first})')


def read_manifest(path, allow_incomplete: bool = False, verify: bool = False) -> dict:
    """Load and validate a dataset manifest (the file, or the dataset directory).

    Checks that it is a regular file within MAX_MANIFEST_BYTES, the format version, the
    fields and types of every layout and bag (within MAX_LAYOUTS and MAX_BAGS), that layout
    ids are unique, that every bag names a known layout with a role matching its split, and
    (unless allow_incomplete) that the dataset is complete. verify=True also checks that
    every bag exists inside the dataset once symbolic links are followed and matches its
    SHA-256 (reads every byte). The layouts are checked against each bag's /arena/markers
    where the bags are loaded (``check_layout``). Returns the manifest dict
    plus 'root': the dataset directory (bag paths are relative to it). Raises ManifestError.
    """
    path = pathlib.Path(path)
    if path.is_dir():
        path = path / MANIFEST
    data = _read_json(path)
    if not isinstance(data, dict):
        _fail(path, 'manifest must be a JSON object')
    if data.get('format_version') != FORMAT_VERSION:
        _fail(path, f'format_version {data.get("format_version")!r}, this reader knows '
                    f'{FORMAT_VERSION}')
    for key, kind in (('seed', int), ('layouts', list), ('bags', list), ('complete', bool)):
        if not isinstance(data.get(key), kind):
            _fail(path, f'field {key!r} missing or not {kind.__name__}')
    for key, kind in (('mode', str), ('eval_starts', str), ('n_headings', int),
                      ('train_tasks', int), ('eval_demos', int), ('test_tasks', int)):
        if key in data and (not isinstance(data[key], kind) or isinstance(data[key], bool)):
            _fail(path, f'field {key!r} is not {kind.__name__}')
    if data.get('n_headings', DEFAULT_N_HEADINGS) not in SUPPORTED_N_HEADINGS:
        _fail(path, f'n_headings {data["n_headings"]}, this reader knows '
                    f'{", ".join(map(str, SUPPORTED_N_HEADINGS))}')
    if not allow_incomplete and not data['complete']:
        _fail(path, 'dataset is incomplete (generate was interrupted); rerun generate')
    if len(data['layouts']) > MAX_LAYOUTS or len(data['bags']) > MAX_BAGS:
        _fail(path, f'{len(data["layouts"])} layouts and {len(data["bags"])} bags: at most '
                    f'{MAX_LAYOUTS} and {MAX_BAGS}')
    splits = {}
    for i, lay in enumerate(data['layouts']):
        if not isinstance(lay, dict) or not {'id', 'split', 'goal', 'obstacle'} <= lay.keys():
            _fail(path, f'layout {i} lacks id/split/goal/obstacle')
        if not (isinstance(lay['id'], str) and isinstance(lay['split'], str)):
            _fail(path, f'layout {i}: id and split must be strings')
        if lay['split'] not in ('train', 'test'):
            _fail(path, f'layout {lay["id"]!r} has split {lay["split"]!r}')
        if lay['id'] in splits:
            _fail(path, f'layout id {lay["id"]!r} appears twice')
        try:
            Layout.from_dict(lay)
        except (LayoutError, TypeError, ValueError) as err:
            _fail(path, f'layout {lay["id"]!r}: {err}')
        splits[lay['id']] = lay['split']
    root = path.parent
    for i, bag in enumerate(data['bags']):
        if not isinstance(bag, dict) or not {'path', 'layout', 'role', 'sha256'} <= bag.keys():
            _fail(path, f'bag {i} lacks path/layout/role/sha256')
        if not all(isinstance(bag[k], str) for k in ('path', 'layout', 'role')):
            _fail(path, f'bag {i}: path, layout and role must be strings')
        if bag['layout'] not in splits:
            _fail(path, f'bag {bag["path"]!r} names unknown layout {bag["layout"]!r}')
        if ROLES.get(bag['role']) != splits[bag['layout']]:
            _fail(path, f'bag {bag["path"]!r} has role {bag["role"]!r} on a '
                        f'{splits[bag["layout"]]} layout')
        p = pathlib.PurePosixPath(bag['path'])
        if p.is_absolute() or '..' in p.parts:
            _fail(path, f'bag path {bag["path"]!r} must be relative and inside the dataset')
        sha = bag['sha256']
        if not (isinstance(sha, str) and len(sha) == 64
                and all(c in '0123456789abcdef' for c in sha)):
            _fail(path, f'bag {bag["path"]!r} has no valid sha256')
        if verify:
            where = root / p
            if not where.resolve().is_relative_to(root.resolve()):
                _fail(path, f'bag {bag["path"]!r} leads outside the dataset (a symbolic link)')
            if not where.is_dir():
                _fail(path, f'bag {bag["path"]!r} is missing')
            try:
                digest = bag_sha256(where)
            except ValueError as err:
                _fail(path, f'bag {bag["path"]!r}: {err}')
            if digest != sha:
                _fail(path, f'bag {bag["path"]!r} does not match its sha256')
    data['root'] = str(root)
    return data


def check_layout(manifest_path, bag_path: str, layout: Layout, bag_layout) -> None:
    """ManifestError unless the manifest's ``layout`` of a bag is the one its /arena/markers
    hold (``bag_layout``, the loaded demonstration's; None when the bag has none): the bags'
    SHA-256 protects the markers, so an edited manifest is caught here."""
    if bag_layout is None or not layout.same_as(bag_layout):
        found = 'none' if bag_layout is None else f'{bag_layout.to_dict()}'
        raise ManifestError(manifest_path, f'the layout of bag {bag_path!r} is '
                                           f'{layout.to_dict()} in the manifest and {found} in '
                                           'its /arena/markers (an edited manifest?)')
