"""Shared output helpers for the CLI: JSON with non-finite numbers as null, tables."""

from __future__ import annotations

import json
from typing import Any

from camval.fileio import json_safe
from camval.verdicts import verdict_of

__all__ = ["MARKS", "WORDS", "dumps_json", "format_table", "verdict_of"]


def dumps_json(value: Any) -> str:
    """JSON text; ``inf`` and ``nan`` become ``null`` (JSON has no infinities)."""
    return json.dumps(json_safe(value), indent=2, allow_nan=False)


def format_table(rows: list[tuple[str, str]]) -> str:
    """Two aligned columns."""
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


MARKS = {"pass": "ok  ", "fail": "FAIL", "inconclusive": "??  "}
"""The mark before a comparison in the text summary, by verdict."""

WORDS = {"pass": "PASSED", "fail": "FAILED", "inconclusive": "INCONCLUSIVE"}
"""A lens's or an entry's verdict in the text summary."""


def format_columns(header: list[str], rows: list[list[str]]) -> str:
    """Aligned columns under a header (the first left-aligned, the rest right-aligned)."""
    table = [header, *rows]
    widths = [max(len(r[k]) for r in table) for k in range(len(header))]
    return "\n".join(
        "  ".join(
            f"{cell:<{w}}" if k == 0 else f"{cell:>{w}}"
            for k, (cell, w) in enumerate(zip(row, widths, strict=True))
        ).rstrip()
        for row in table
    )
