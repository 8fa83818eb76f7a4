"""Shared output helpers for the CLI: JSON with non-finite numbers as null, tables."""

from __future__ import annotations

import json
import math
from typing import Any

__all__ = ["dumps_json", "format_table"]


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def dumps_json(value: Any) -> str:
    """JSON text; ``inf`` and ``nan`` become ``null`` (JSON has no infinities)."""
    return json.dumps(_clean(value), indent=2, allow_nan=False)


def format_table(rows: list[tuple[str, str]]) -> str:
    """Two aligned columns."""
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
