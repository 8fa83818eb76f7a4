"""The default validation's figures of each pbrt lens, recorded or checked.

A change that should move no number (a refactoring, a faster kernel) runs this
before and after::

    python tools/validate_figures.py --record before.json   # on the old tree
    python tools/validate_figures.py --check before.json    # on the new tree

``--record`` writes every comparison's measured value and noise sigma and the
numeric settings of ``camval.validate(lens)`` with its defaults, for the four pbrt
lenses. ``--check`` runs the same validations and prints each figure that differs
by more than ``--rtol`` (relative, default 1e-9); it exits 1 if any does. What a
comparison concludes from its figures (tolerance, verdict, passed) is not a
figure and is not compared: a change of the verdict rules moves no number.
``tests/data/validate_figures.json`` holds the record the tests compare against.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

PBRT_LENSES = ("dgauss.50mm", "telephoto.250mm", "wide.22mm", "fisheye.10mm")
# what a comparison measured (its tolerance and verdict are conclusions from these)
MEASURED = ("value", "noise_sigma")
# keys of records made before: conclusions, not figures, so not compared
CONCLUSIONS = ("tolerance", "passed", "verdict")
# settings that name files or measure the machine, not the lens
SKIPPED_SETTINGS = ("sha256", "path", "seconds", "elapsed", "version", "command")


def _numbers(value: Any, prefix: str) -> dict[str, Any]:
    """Flatten ``value`` into ``{dotted.key: scalar}``, skipping machine-dependent keys."""
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            if any(s in str(k) for s in SKIPPED_SETTINGS):
                continue
            out.update(_numbers(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(value, (list, tuple)):
        out = {}
        for i, v in enumerate(value):
            out.update(_numbers(v, f"{prefix}[{i}]"))
        return out
    if hasattr(value, "item"):  # a numpy scalar
        value = value.item()
    return {prefix: value}


def figures(lens: str) -> dict[str, Any]:
    """Every comparison and numeric setting of the default validation of ``lens``."""
    from camval.validate.run import validate

    r = validate(lens).as_dict()
    out: dict[str, Any] = {}
    for c in r["comparisons"]:
        for key in MEASURED:
            out.update(_numbers(c[key], f"{c['name']}.{key}"))
    out.update(_numbers(r["settings"], "settings"))
    return out


def differences(old: dict[str, Any], new: dict[str, Any], rtol: float) -> list[str]:
    """The keys whose values differ (or that only one side has), one line each."""
    lines = []
    keys = {k for k in set(old) | set(new) if k.rsplit(".", 1)[-1] not in CONCLUSIONS}
    for key in sorted(keys):
        a, b = old.get(key, "<missing>"), new.get(key, "<missing>")
        both_numbers = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in (a, b))
        if both_numbers:
            same = a == b or (
                math.isfinite(a) and math.isfinite(b) and abs(a - b) <= rtol * max(abs(a), abs(b))
            )
        else:
            same = a == b
        if not same:
            lines.append(f"{key}: {a!r} -> {b!r}")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument("--record", type=Path, help="write the figures to this JSON file")
    group.add_argument("--check", type=Path, help="compare with the figures of this JSON file")
    ap.add_argument("--lens", action="append", help="only this lens (repeatable)")
    ap.add_argument("--rtol", type=float, default=1e-9)
    args = ap.parse_args(argv)
    lenses = tuple(args.lens or PBRT_LENSES)
    new = {}
    for lens in lenses:
        new[lens] = figures(lens)
        print(f"{lens}: {len(new[lens])} figures", flush=True)
    if args.record:
        args.record.write_text(json.dumps(new, indent=1, sort_keys=True) + "\n", encoding="utf-8")
        print(f"wrote {args.record}")
        return 0
    old = json.loads(args.check.read_text(encoding="utf-8"))
    failed = 0
    for lens in lenses:
        lines = differences(old[lens], new[lens], args.rtol)
        failed += bool(lines)
        print(f"{lens}: {'same' if not lines else f'{len(lines)} figures differ'}")
        for line in lines:
            print("   ", line)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
