"""docs/architecture.md's layer diagram matches the package: every unit once, imports point down."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "camval"
PAGE = ROOT / "docs" / "architecture.md"
LAYERS = re.compile(r"<!-- camval: layers -->\s*```text\n(.*?)```", re.S)


def _rows() -> list[list[str]]:
    """The diagram's rows, top first: the units named before each row's description."""
    block = LAYERS.search(PAGE.read_text(encoding="utf-8"))
    assert block, f"{PAGE}: no layers diagram"
    rows = []
    for line in block.group(1).splitlines():
        names = re.split(r"\s{2,}", line.strip())[0]
        if names and names != "│":
            rows.append([n.strip() for n in names.split("·")])
    return rows


def _units() -> set[str]:
    """Subpackages and top-level modules of camval (the root's own files aside)."""
    out = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    out |= {p.stem for p in PACKAGE.glob("*.py") if p.stem not in ("__init__", "__main__")}
    # a folder of modules without __init__.py is a namespace package: a unit too
    out |= {p.name for p in PACKAGE.iterdir() if p.is_dir() and any(p.glob("*.py"))}
    return out


def _unit_of(path: Path) -> str:
    rel = path.relative_to(PACKAGE)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _imports(path: Path) -> set[str]:
    """The camval units a file imports (module level or inside functions)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        out |= {n.split(".")[1] for n in names if n.startswith("camval.")}
    return out


def test_every_unit_is_in_the_diagram_once():
    named = [n for row in _rows() for n in row]
    assert len(named) == len(set(named)), named
    assert set(named) == _units()


def test_every_import_points_to_a_lower_row():
    row_of = {n: i for i, row in enumerate(_rows()) for n in row}
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.parent == PACKAGE and path.stem in ("__init__", "__main__"):
            continue
        unit = _unit_of(path)
        for other in _imports(path) - {unit}:
            if row_of[other] <= row_of[unit]:
                upward.append(f"{path.relative_to(ROOT)} ({unit}) imports {other}")
    assert not upward, upward


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    # the checker itself: a fake package whose optics imports validate is caught
    fake = tmp_path / "camval"
    for unit in _units():
        (fake / unit).mkdir(parents=True)
        (fake / unit / "__init__.py").write_text("")
    (fake / "optics" / "bad.py").write_text("from camval.validate import run\n")
    monkeypatch.setattr(__import__(__name__), "PACKAGE", fake)
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    try:
        test_every_import_points_to_a_lower_row()
    except AssertionError as e:
        assert "optics" in str(e) and "validate" in str(e)
    else:
        raise AssertionError("an upward import went unseen")
