"""Plant named one-point bugs in a copy of camval, one at a time, and see the tests catch each.

Each mutation (``tools/mutations/*.toml``) names a file, an exact text that occurs once
in it, the wrong text to put there, and the pytest arguments that must catch it::

    [[mutation]]
    name = "paraxial: refraction power with the indices swapped"
    file = "camval/optics/paraxial.py"
    find = "..."
    replace = "..."
    tests = ["tests/optics/test_paraxial_closed_form.py"]

The repository (tracked and untracked, not ignored files, with their times) is copied to
a temporary folder once, together with numba's compiled kernels so that only what a
mutation touches compiles again. For each mutation the file is changed there, its tests
run (``pytest -x``, the default lane), and the file is put back with its old time; the
kernels compiled while it ran are deleted so that no later mutation runs them.

A mutation is CAUGHT when at least one of its tests fails, SURVIVED when they all pass,
and ERROR when the run says nothing about the mutation (its text is not found exactly
once, the changed file does not compile, pytest stops at collection, or times out).

Usage::

    python tools/mutation_check.py                     # every file in tools/mutations/
    python tools/mutation_check.py tools/mutations/optics.toml --name paraxial
    python tools/mutation_check.py --list

Exit status: 0 when every mutation run is caught, 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTATIONS = ROOT / "tools" / "mutations"
KERNEL_SUFFIXES = (".nbi", ".nbc")


@dataclass(frozen=True)
class Mutation:
    """One planted bug: in ``file``, ``find`` (occurring once) becomes ``replace``."""

    name: str
    file: str
    find: str
    replace: str
    tests: tuple[str, ...]
    source: str  # the TOML file it came from


@dataclass(frozen=True)
class Outcome:
    """What the tests did with one mutation."""

    mutation: Mutation
    verdict: str  # CAUGHT | SURVIVED | ERROR
    detail: str
    seconds: float


def load_mutations(paths: list[Path]) -> list[Mutation]:
    """Read and check every ``[[mutation]]`` of ``paths``; names must be unique."""
    out: list[Mutation] = []
    for path in paths:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
        for i, row in enumerate(doc.get("mutation", [])):
            missing = {"name", "file", "find", "replace", "tests"} - set(row)
            if missing:
                raise SystemExit(f"{path}: mutation {i + 1} lacks {', '.join(sorted(missing))}")
            if row["find"] == row["replace"]:
                raise SystemExit(f"{path}: mutation {row['name']!r} changes nothing")
            out.append(
                Mutation(
                    name=row["name"],
                    file=row["file"],
                    find=row["find"],
                    replace=row["replace"],
                    tests=tuple(row["tests"]),
                    source=path.name,
                )
            )
    seen: set[str] = set()
    for m in out:
        if m.name in seen:
            raise SystemExit(f"mutation name {m.name!r} is used twice")
        seen.add(m.name)
    return out


def copy_repository(dest: Path) -> None:
    """Copy the files git sees (tracked and untracked, not ignored) and numba's kernels."""
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    files = [ROOT / p.decode() for p in listed if p]
    files += [p for p in (ROOT / "camval").rglob("*") if p.suffix in KERNEL_SUFFIXES]
    for src in files:
        if not src.is_file():
            continue  # deleted in the working tree
        target = dest / src.relative_to(ROOT)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, target)


def _kernel_files(copy: Path) -> dict[Path, float]:
    return {
        p: p.stat().st_mtime for p in (copy / "camval").rglob("*") if p.suffix in KERNEL_SUFFIXES
    }


def _summary(output: str) -> str:
    lines = [ln for ln in output.strip().splitlines() if ln.strip()]
    return lines[-1].strip("= ") if lines else "(no output)"


def run_mutation(m: Mutation, copy: Path, timeout_s: float) -> Outcome:
    """Apply ``m`` in ``copy``, run its tests, restore the file; never leaves it changed."""
    start = time.monotonic()
    target = copy / m.file
    if not target.is_file():
        return Outcome(m, "ERROR", f"no file {m.file}", 0.0)
    original = target.read_text(encoding="utf-8")
    count = original.count(m.find)
    if count != 1:
        return Outcome(m, "ERROR", f"the text to change occurs {count} times in {m.file}", 0.0)
    stat = target.stat()
    kernels_before = _kernel_files(copy)
    try:
        target.write_text(original.replace(m.find, m.replace), encoding="utf-8")
        if target.suffix == ".py":
            try:
                compile(target.read_text(encoding="utf-8"), str(target), "exec")
            except SyntaxError as exc:
                return Outcome(m, "ERROR", f"does not compile: {exc}", 0.0)
        env = {**os.environ, "PYTHONPATH": str(copy), "PYTHONDONTWRITEBYTECODE": "1"}
        cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-n", "0", "-p", "no:cacheprovider"]
        cmd += m.tests
        try:
            proc = subprocess.run(
                cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=timeout_s
            )
        except subprocess.TimeoutExpired:
            return Outcome(m, "ERROR", f"timed out after {timeout_s:.0f} s", timeout_s)
        output = proc.stdout + proc.stderr
        seconds = time.monotonic() - start
        if proc.returncode == 0:
            return Outcome(m, "SURVIVED", _summary(output), seconds)
        if proc.returncode == 1 and re.search(r"\b\d+ failed\b", output):
            return Outcome(m, "CAUGHT", _summary(output), seconds)
        return Outcome(m, "ERROR", f"pytest exit {proc.returncode}: {_summary(output)}", seconds)
    finally:
        target.write_text(original, encoding="utf-8")
        os.utime(target, ns=(stat.st_atime_ns, stat.st_mtime_ns))
        # kernels compiled from the mutated code must not serve a later mutation
        for path, mtime in _kernel_files(copy).items():
            if kernels_before.get(path) != mtime:
                path.unlink(missing_ok=True)


def check_copy_is_imported(copy: Path) -> None:
    """Fail early when ``import camval`` in the copy would load another checkout."""
    env = {**os.environ, "PYTHONPATH": str(copy)}
    where = subprocess.run(
        [sys.executable, "-c", "import camval; print(camval.__file__)"],
        cwd=copy,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    if not Path(where).resolve().is_relative_to(copy.resolve()):
        raise SystemExit(f"the copy's camval is not the one imported ({where})")


def main(argv: list[str] | None = None) -> int:
    """Run the mutations named on the command line (all by default) and print a table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="*", type=Path, help="mutation TOML files")
    parser.add_argument("--name", action="append", default=[], help="only names containing this")
    parser.add_argument("--list", action="store_true", help="list the mutations and stop")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per mutation")
    args = parser.parse_args(argv)
    files = args.files or sorted(MUTATIONS.glob("*.toml"))
    mutations = load_mutations([f.resolve() for f in files])
    if args.name:
        mutations = [m for m in mutations if any(s in m.name for s in args.name)]
    if args.list:
        for m in mutations:
            print(f"{m.source:20s} {m.name}")
        print(f"{len(mutations)} mutations")
        return 0
    if not mutations:
        print("no mutation selected", file=sys.stderr)
        return 1
    outcomes = []
    with tempfile.TemporaryDirectory(prefix="camval-mutants-") as tmp:
        copy = Path(tmp) / "repo"
        copy_repository(copy)
        check_copy_is_imported(copy)
        for i, m in enumerate(mutations, 1):
            outcome = run_mutation(m, copy, args.timeout)
            outcomes.append(outcome)
            print(
                f"[{i:2d}/{len(mutations)}] {outcome.verdict:8s} {outcome.seconds:6.1f} s  "
                f"{m.name}  ({outcome.detail})",
                flush=True,
            )
    caught = sum(o.verdict == "CAUGHT" for o in outcomes)
    minutes = sum(o.seconds for o in outcomes) / 60
    print(f"\n{caught} of {len(outcomes)} mutations caught ({minutes:.1f} min)")
    for o in outcomes:
        if o.verdict != "CAUGHT":
            print(f"  {o.verdict}: {o.mutation.name} [{o.mutation.source}] {o.detail}")
    # the closing line in the plain form: a caught mutation is a check passed
    print(f"mutations: {caught} passed, {len(outcomes) - caught} failed")
    return 0 if caught == len(outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
