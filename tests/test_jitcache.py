"""numba's cached kernels are dropped when a file they compile in changes (camval.jitcache)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from camval.jitcache import drop_stale_kernels


def _touch(path, mtime):
    path.write_text(path.read_text() if path.exists() else "x\n")
    os.utime(path, (mtime, mtime))


def test_only_indexes_older_than_a_dependency_are_dropped(tmp_path):
    module, dep = tmp_path / "kern.py", tmp_path / "dep.py"
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    old, fresh, other = (
        cache / "kern.f-10.py311.nbi",
        cache / "kern.g-20.py311.nbi",
        cache / "other.f-1.py311.nbi",
    )
    for p, t in ((module, 1000), (old, 1000), (fresh, 3000), (other, 1000), (dep, 2000)):
        _touch(p, t)
    assert drop_stale_kernels(module, [dep]) == [old]
    assert not old.exists() and fresh.exists() and other.exists()
    # nothing newer: nothing dropped; a missing dependency: nothing dropped, no error
    assert drop_stale_kernels(module, [dep]) == []
    assert drop_stale_kernels(module, [tmp_path / "missing.py"]) == []


def test_a_kernel_inlining_a_changed_file_is_recompiled(tmp_path):
    """The failure it guards against: numba alone would run the old inlined code."""
    pytest.importorskip("numba")
    (tmp_path / "dep.py").write_text(
        "import numba\n\n@numba.njit(inline='always')\ndef k():\n    return 1\n"
    )
    (tmp_path / "kern.py").write_text(
        textwrap.dedent(
            """
            import sys
            from pathlib import Path
            import numba
            from dep import k
            if sys.argv[1] == "guard":
                from camval.jitcache import drop_stale_kernels
                drop_stale_kernels(__file__, [Path(__file__).with_name("dep.py")])

            @numba.njit(cache=True)
            def f():
                return k()
            """
        )
    )

    def value(mode):
        code = f"import sys; sys.argv = ['', '{mode}']; import kern; print(kern.f())"
        out = subprocess.run(
            [sys.executable, "-c", code],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            check=True,
            env={**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])},
        )
        return out.stdout.strip()

    assert value("plain") == "1"
    dep = tmp_path / "dep.py"
    dep.write_text(dep.read_text().replace("return 1", "return 2"))
    st = (tmp_path / "kern.py").stat()
    os.utime(dep, (st.st_mtime + 10, st.st_mtime + 10))
    assert value("plain") == "1"  # numba's own check: the stale kernel
    assert value("guard") == "2"  # dropped and compiled again
