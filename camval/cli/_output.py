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
