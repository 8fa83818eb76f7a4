"""The shape of camval's code: long functions and long modules.

Prints every function (or method, nested ones included) longer than
``--long`` lines (default 80) and every module longer than ``--module`` lines
(default 700), longest first, then one summary line::

    python tools/code_shape.py
    shape: 6 functions over 80 lines (limit 8), 0 over 120, 0 modules over 700

It exits 1 when more than ``--allowed-long`` functions are over ``--long``
lines, any is over ``--max`` (120), or any module is over ``--module`` lines.
A function's length runs from its ``def`` (decorators excluded) to its last
line, docstring and comments included. ``tests/test_code_shape.py`` holds the
package to these limits.
"""

from __future__ import annotations

import argparse
import ast
import sys
from dataclasses import dataclass
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "camval"


@dataclass(frozen=True)
class Shape:
    """Lengths of the package's functions and modules.

    Attributes
    ----------
    functions : list of (int, str)
        ``(lines, "path:line name")`` of every function, longest first.
    modules : list of (int, str)
        ``(lines, path)`` of every module, longest first.
    """

    functions: list[tuple[int, str]]
    modules: list[tuple[int, str]]


def measure(package: Path = PACKAGE) -> Shape:
    """Measure every ``.py`` file under ``package``."""
    functions, modules = [], []
    for path in sorted(package.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        rel = str(path.relative_to(package.parent))
        modules.append((len(text.splitlines()), rel))
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                functions.append((length, f"{rel}:{node.lineno} {node.name}"))
    return Shape(sorted(functions, reverse=True), sorted(modules, reverse=True))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--long", type=int, default=80, help="a long function has more lines")
    ap.add_argument("--allowed-long", type=int, default=8, help="how many may be long")
    ap.add_argument("--max", type=int, default=120, help="no function has more lines")
    ap.add_argument("--module", type=int, default=700, help="no module has more lines")
    args = ap.parse_args(argv)
    shape = measure()
    long = [(n, f) for n, f in shape.functions if n > args.long]
    too_long = [(n, f) for n, f in long if n > args.max]
    big = [(n, m) for n, m in shape.modules if n > args.module]
    for n, f in long:
        print(f"{n:5d}  {f}{'  (over the maximum)' if n > args.max else ''}")
    for n, m in big:
        print(f"{n:5d}  {m}  (module)")
    print(
        f"shape: {len(long)} functions over {args.long} lines (limit {args.allowed_long}), "
        f"{len(too_long)} over {args.max}, {len(big)} modules over {args.module}"
    )
    return 1 if len(long) > args.allowed_long or too_long or big else 0


if __name__ == "__main__":
    sys.exit(main())
