"""The ``camval`` command line: a thin layer over the Python API.

Exit codes: 0 success (every comparison passes), 1 a comparison failed, 2 bad input
or usage, 3 none failed but one is inconclusive (the measurement could not tell),
4 an internal error in a catalog entry. A user mistake is reported as one line on
stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import sys

from camval import __version__
from camval.errors import CamvalError

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser with every subcommand registered."""
    from camval.cli import calibrate, glass, lens, plan, render, validate
    from camval.cli import lensfun as lensfun_cli

    parser = argparse.ArgumentParser(
        prog="camval",
        description="Validate camera models against real lens designs.",
    )
    parser.add_argument("--version", action="version", version=f"camval {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    lens.register(sub)
    render.register(sub)
    calibrate.register(sub)
    validate.register(sub)
    plan.register(sub)
    glass.register(sub)
    lensfun_cli.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args))
    except CamvalError as exc:
        print(f"camval: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
