"""Locate camval's bundled data folders (lenses/, synthetic_targets/).

A wheel carries them under ``camval/_data/``; an editable install or a source
checkout finds them at the repository root.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["data_dir"]

_PACKAGE = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    """Return the folder of bundled data ``name`` (e.g. ``"lenses"``)."""
    for candidate in (_PACKAGE / "_data" / name, _PACKAGE.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"camval's bundled folder {name!r} is missing from this install")
