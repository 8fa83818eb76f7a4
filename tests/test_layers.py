"""The package's layers import downward only (issue 19: two imports pointed the wrong way).

Each rule names a package and the camval packages it must never import, at module
level or inside a function: a lens model does not know the renderer, calibration
does not depend on rendering, and the renderer does not know the scene layer that
chooses and places what it renders.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "camval"

FORBIDDEN = {
    "fileio": ("camval.",),  # the bottom layer imports nothing of camval's
    "jitcache": ("camval.",),
    "optics": (
        "camval.trace",
        "camval.models",
        "camval.render",
        "camval.scene",
        "camval.calibrate",
        "camval.validate",
    ),
    "trace": (
        "camval.models",
        "camval.render",
        "camval.scene",
        "camval.calibrate",
        "camval.validate",
    ),
    "models": ("camval.render", "camval.scene", "camval.detect", "camval.validate"),
    "render": ("camval.scene", "camval.detect", "camval.calibrate", "camval.validate"),
    "detect": (
        "camval.render",
        "camval.scene",
        "camval.models",
        "camval.calibrate",
        "camval.validate",
    ),
    "calibrate": ("camval.render", "camval.scene", "camval.models", "camval.validate"),
}


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
    return out


def _within(module: str, prefix: str) -> bool:
    """Whether ``module`` is ``prefix`` or inside it (``camval.`` means any camval module)."""
    prefix = prefix.rstrip(".")
    return module == prefix or module.startswith(prefix + ".")


def _files(layer: str) -> list[Path]:
    p = PACKAGE / layer
    return [p.with_suffix(".py")] if p.with_suffix(".py").is_file() else sorted(p.rglob("*.py"))


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_layer_imports_point_down(layer):
    files = _files(layer)
    assert files, layer
    bad = [
        f"{f.relative_to(PACKAGE.parent)}:{line}: imports {name}"
        for f in files
        for line, name in _imports(f)
        if any(_within(name, prefix) for prefix in FORBIDDEN[layer])
    ]
    assert not bad, "\n".join(bad)


def test_the_rule_catches_a_wrong_import(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def g():\n    from camval.render.truth import image_points\n")
    assert (2, "camval.render.truth") in _imports(f)
    assert _within("camval.render.truth", "camval.render")
    assert not _within("camval.renderer", "camval.render")
