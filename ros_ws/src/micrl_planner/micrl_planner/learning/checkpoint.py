"""Safe prior checkpoints: tensors plus JSON metadata, never a pickled object.

File layout (one ``torch.save`` zip archive, read back with ``torch.load(weights_only=True)``)::

    {'format': 'micrl-prior', 'format_version': 1,
     'metadata': '<JSON text>',            # method, config, arena, headings, versions, dataset
     'tensors': {name: torch.Tensor}}      # e.g. 'theta' (P_r,), 'omega' (P_c,)

``weights_only=True`` refuses every global other than tensors and Python primitives, so a
file from elsewhere never executes code; anything such a load refuses raises CheckpointError.
A checkpoint made for another arena geometry, heading set or format version is refused
with a one-line message.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import io
import json
import pathlib

import torch

from drone_sim.arena import ARENA, DEFAULT_N_HEADINGS, SUPPORTED_N_HEADINGS, headings
from drone_sim.errors import MicrlError
from drone_sim.files import replace_atomically

FORMAT = 'micrl-prior'
FORMAT_VERSION = 1


class CheckpointError(MicrlError, ValueError):
    """A checkpoint that cannot be used here; the message is one line naming the file."""


def package_version() -> str:
    try:
        return importlib.metadata.version('micrl_planner')
    except importlib.metadata.PackageNotFoundError:
        return 'unknown'


def arena_metadata(n_headings: int) -> dict:
    """Arena geometry and heading set this checkpoint's numbers are only valid for."""
    arena = {k: (list(v) if isinstance(v, tuple) else v)
             for k, v in dataclasses.asdict(ARENA).items()}
    return {'arena': arena, 'n_headings': int(n_headings),
            'headings': headings(n_headings).round(12).tolist()}


def save_checkpoint(path, tensors: dict, metadata: dict, n_headings: int) -> pathlib.Path:
    """Write tensors (name -> Tensor) and JSON-serialisable metadata to ``path``.

    The arena geometry, heading set, package and torch versions are added to the metadata.
    Writes to a temporary file first, then renames, so a crash never leaves half a prior;
    a write that fails (a full disk) removes the temporary file, keeps an earlier ``path``
    and raises CheckpointError naming ``path``.
    """
    path = pathlib.Path(path)
    meta = dict(metadata)
    meta.update(arena_metadata(n_headings))
    meta['versions'] = {'micrl_planner': package_version(), 'torch': torch.__version__}
    bad = [k for k, v in tensors.items() if not isinstance(v, torch.Tensor)]
    if bad:
        raise CheckpointError(f'{path}: only tensors can be saved, not {bad}')
    payload = {'format': FORMAT, 'format_version': FORMAT_VERSION,
               'metadata': json.dumps(meta, sort_keys=True),
               'tensors': {k: v.detach().cpu().clone().contiguous()
                           for k, v in sorted(tensors.items())}}
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()   # a buffer, so the archive's inner name never depends on the file's
    torch.save(payload, buf)
    try:      # a full disk: no half-written file left, the old one kept
        replace_atomically(path, buf.getvalue())
    except OSError as exc:
        raise CheckpointError(f'{path}: cannot write ({exc.strerror or exc})') from None
    return path


def load_checkpoint(path, n_headings: int | None = None) -> tuple[dict, dict]:
    """(tensors, metadata) of a checkpoint, after checking it fits this arena.

    Raises CheckpointError (one line, naming the file) when the file is missing, holds a
    pickled object or anything but tensors and primitives, has another format version, or
    was made for another arena geometry or (when ``n_headings`` is given) heading set.
    """
    path = pathlib.Path(path)
    if path.is_dir():
        raise CheckpointError(f'{path}: is a directory, not a checkpoint file')
    if not path.is_file():
        raise CheckpointError(f'{path}: no such checkpoint file')
    try:
        payload = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as exc:  # noqa: BLE001 - whatever the safe unpickler rejects is refused
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f'{path}: refused, not a safe tensor-only checkpoint '
                              f'({first[:160]})') from None
    if not isinstance(payload, dict) or payload.get('format') != FORMAT:
        raise CheckpointError(f'{path}: not a micrl prior checkpoint')
    if payload.get('format_version') != FORMAT_VERSION:
        raise CheckpointError(f'{path}: format version {payload.get("format_version")!r}, '
                              f'this micrl reads version {FORMAT_VERSION}')
    try:
        meta = json.loads(payload['metadata'])
        tensors = dict(payload['tensors'])
    except (KeyError, TypeError, ValueError, RecursionError) as exc:
        first = (str(exc).splitlines() or [type(exc).__name__])[0][:160]
        raise CheckpointError(f'{path}: damaged metadata ({type(exc).__name__}: {first})') \
            from None
    if not isinstance(meta, dict):
        raise CheckpointError(f'{path}: damaged metadata (a JSON {type(meta).__name__}, not '
                              'an object)')
    if not all(isinstance(v, torch.Tensor) and v.layout == torch.strided
               for v in tensors.values()):
        raise CheckpointError(f'{path}: tensor table holds non-tensors or sparse tensors')
    here = arena_metadata(meta['n_headings'] if meta.get('n_headings') in SUPPORTED_N_HEADINGS
                          else DEFAULT_N_HEADINGS)
    if meta.get('arena') != here['arena']:
        arena = meta['arena'] if isinstance(meta.get('arena'), dict) else {}
        diff = sorted(k for k in here['arena'] if arena.get(k) != here['arena'][k])
        raise CheckpointError(f'{path}: made for another arena (differs in {", ".join(diff)})')
    if meta.get('headings') != here['headings']:
        raise CheckpointError(f'{path}: heading set does not match its n_headings')
    if n_headings is not None and meta.get('n_headings') != n_headings:
        raise CheckpointError(f'{path}: made for {meta.get("n_headings")} headings, '
                              f'{n_headings} requested')
    return tensors, meta
