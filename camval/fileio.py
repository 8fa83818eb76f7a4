"""Files written whole or not at all, and JSON without non-finite numbers.

The lowest layer of the package: rendering, calibration, reports and the CLI write
through it, and it imports nothing of camval's.
"""

from __future__ import annotations

import json
import math
import os
import secrets
from pathlib import Path
from typing import Any

__all__ = ["atomic_write_bytes", "file_path_problem", "json_safe", "temporary_name", "write_json"]


def temporary_name(path: Path, suffix: str = ".tmp") -> Path:
    """Return a new hidden name beside ``path`` for a temporary file (not created).

    The process id and a random token keep it apart from any other writer's; the
    writer creates it, so it gets the user's umask as a plain ``open`` gives a file
    (``mkstemp``'s 0600 left reports and camera files unreadable to the user's group).
    """
    parent = path.parent if str(path.parent) else Path(".")
    return parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{suffix}"


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder.

    An interrupted write leaves the old file (or none), never a half-written one.
    The file gets the user's umask (:func:`temporary_name`).
    """
    tmp = temporary_name(path)
    try:
        with open(tmp, "xb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def file_path_problem(path: Path, *, folder_hint: str | None = None) -> str | None:
    """Say why a file cannot be written at ``path``, or return None.

    Checks only what the name says: that its folder exists and is a folder, and
    that ``path`` is not itself a folder (whether the folder is writable is left to
    the caller, or to the write).

    Parameters
    ----------
    path : Path
        Where the file is to be written.
    folder_hint : str, optional
        Added after ``"; "`` to the message where ``path`` is a folder (what to give
        instead).

    Returns
    -------
    str or None
        The message, starting ``"{path}: "``; None when none of these is the case.
    """
    parent = path.parent if str(path.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        return f"{path}: {parent} is a file, not a folder"
    if not parent.is_dir():
        return f"{path}: the folder {parent} does not exist"
    if path.is_dir():
        return f"{path}: is a folder" + ("" if folder_hint is None else f"; {folder_hint}")
    return None


def json_safe(value: Any) -> Any:
    """Return ``value`` with every non-finite float (``nan``, ``inf``) as None.

    JSON has no infinities or NaN; dicts, lists and tuples are walked (tuples
    become lists).
    """
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def write_json(path: Path, doc: Any) -> None:
    """Write JSON atomically (non-finite numbers are refused: pass them through :func:`json_safe`)."""
    atomic_write_bytes(path, (json.dumps(doc, indent=2, allow_nan=False) + "\n").encode())
