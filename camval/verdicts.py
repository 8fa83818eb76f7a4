"""Verdicts: pass, fail or inconclusive, and the exit codes they give.

A comparison passes only where the measurement could have told otherwise: the
value within its tolerance and its 1σ at most a third of it. It fails where the
value exceeds the tolerance by more than 3σ. Anything else is inconclusive, and
says why. This module imports nothing of camval's, so the CLI can use it before
it loads the heavy layers.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["EXIT_CODES", "VERDICTS", "judge", "overall_verdict", "verdict_of"]


VERDICTS = ("pass", "fail", "inconclusive")
"""What a comparison can say: within tolerance and resolved, outside it beyond doubt, or neither."""

EXIT_CODES = {"pass": 0, "fail": 1, "inconclusive": 3}
"""Exit code of a run by its verdict (2 is a usage or input error)."""


def judge(value: float, tolerance: float, sigma: float | None, unit: str) -> tuple[str, str]:
    """Return the verdict of a value against its tolerance given its 1σ, and why if inconclusive.

    ``pass``: the value is within the tolerance and its σ at most a third of it (the
    measurement could have told otherwise). ``fail``: the value exceeds the
    tolerance by more than 3σ (or is not finite). Anything else is ``inconclusive``;
    the reason says which (a σ None counts as 0: a value known exactly).
    """
    s = 0.0 if sigma is None else float(sigma)
    if not math.isfinite(value):
        return "fail", ""
    if value <= tolerance and s <= tolerance / 3:
        return "pass", ""
    if value - tolerance > 3 * s:
        return "fail", ""
    if value <= tolerance:
        return "inconclusive", (
            f"inconclusive: within {tolerance:g} {unit}, but its σ {s:.3g} {unit} is more than a "
            f"third of the tolerance, so the measurement could not have told otherwise"
        )
    return "inconclusive", (
        f"inconclusive: {value - tolerance:.3g} {unit} over the tolerance {tolerance:g} {unit}, "
        f"which is within 3σ (σ {s:.3g} {unit})"
    )


def overall_verdict(verdicts: list[str]) -> str:
    """Return ``fail`` if any verdict fails, else ``inconclusive`` if any is, else ``pass``."""
    if "fail" in verdicts:
        return "fail"
    return "inconclusive" if "inconclusive" in verdicts else "pass"


def verdict_of(item: Any) -> str:
    """Return the verdict of a comparison, lens or entry (a dict or an object).

    Reports written before verdicts existed have ``passed`` only: pass or fail.
    """
    get = item.get if isinstance(item, dict) else lambda k, d=None: getattr(item, k, d)
    verdict = get("verdict")
    if verdict:
        return str(verdict)
    comparisons = get("comparisons")
    if comparisons:
        return overall_verdict([verdict_of(c) for c in comparisons])
    return "pass" if get("passed") else "fail"
