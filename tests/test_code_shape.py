"""The package keeps its shape: functions read as steps, modules hold one job."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location("code_shape", ROOT / "tools" / "code_shape.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks itself up there
    spec.loader.exec_module(module)
    return module


def test_functions_and_modules_stay_short():
    shape = _tool().measure()
    long = [f"{n} {f}" for n, f in shape.functions if n > 80]
    assert len(long) <= 8, long
    assert not [f for f in long if int(f.split()[0]) > 120], long
    assert not [f"{n} {m}" for n, m in shape.modules if n > 700]


def test_the_tool_measures_a_function_from_def_to_its_last_line(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    body = "\n".join(f"    x{i} = {i}" for i in range(85))
    (pkg / "m.py").write_text(f"@staticmethod\ndef long():\n{body}\n\n\ndef short():\n    pass\n")
    shape = _tool().measure(pkg)
    assert shape.functions[0] == (86, "pkg/m.py:2 long")
    assert shape.functions[1] == (2, "pkg/m.py:90 short")
    assert shape.modules == [(91, "pkg/m.py")]
    assert _tool().main([]) in (0, 1)
