"""The camval exception family.

Every error camval raises on purpose subclasses :class:`CamvalError`, and also the
builtin that describes it best (``ValueError`` for bad input), so that callers can
catch either. Messages name the file, the line or surface, and what to change.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "CamvalError",
    "FocusError",
    "GlassError",
    "LensFileError",
    "PrescriptionError",
    "UnitError",
]


class CamvalError(Exception):
    """Base class of every error camval raises on purpose."""


class LensFileError(CamvalError, ValueError):
    """A lens file cannot be read: syntax, a missing key, a value of the wrong kind.

    Parameters
    ----------
    path : str or Path or None
        The file, or None when the prescription did not come from a file.
    message : str
        What is wrong and what to change.
    line : int, optional
        1-based line number in the file, where known.
    """

    def __init__(self, path: str | Path | None, message: str, line: int | None = None):
        self.path = None if path is None else Path(path)
        self.line = line
        self.detail = message
        where = "" if path is None else str(path)
        if line is not None:
            where += f":{line}"
        super().__init__(f"{where}: {message}" if where else message)


class PrescriptionError(LensFileError):
    """A lens is readable but not physical: no stop, crossing surfaces, index < 1."""


class GlassError(PrescriptionError):
    """An unknown catalog glass or an impossible (n_d, V_d) pair."""


class UnitError(LensFileError):
    """Missing or unknown length units in a lens file."""


class FocusError(CamvalError, ValueError):
    """A focus or aperture request the lens cannot meet (too close, too fast)."""
