"""What the tests of the documents' figures share: the results files and docs/results.md's
sections, each read once per session (the tests only read them)."""

from __future__ import annotations

import functools
import json
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / 'docs' / 'results'


@functools.cache
def load(name: str) -> dict:
    """docs/results/NAME.json."""
    return json.loads((RESULTS / f'{name}.json').read_text())


@functools.cache
def section(n: int) -> str:
    """The text of docs/results.md's section n, heading to the next heading."""
    text = (ROOT / 'docs' / 'results.md').read_text()
    start = text.index(f'\n## {n}. ')
    end = text.find('\n## ', start + 1)
    return text[start:end if end > 0 else None]
