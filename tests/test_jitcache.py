"""numba's cached kernels are dropped when a file they compile in changes (camval.jitcache)."""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import textwrap
from pathlib import Path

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


KERNEL_MODULES = ("camval.trace.fused", "camval.render.fused")


@functools.cache
def _camval_imports(module_file: Path) -> dict[str, tuple[Path, str]]:
    """``name -> (file, name there)`` of every ``from camval... import`` in a file."""
    import ast
    import importlib.util

    found = {}
    for node in ast.walk(ast.parse(module_file.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("camval"):
            origin = Path(importlib.util.find_spec(node.module).origin).resolve()
            for alias in node.names:
                found[alias.asname or alias.name] = (origin, alias.name)
    return found


def _defining_file(module_file: Path, name: str) -> Path:
    """The file that defines ``name`` for a module, followed through its imports."""
    while name in _camval_imports(module_file):
        module_file, name = _camval_imports(module_file)[name]
    return module_file


def _compiled_in(module) -> set[Path]:
    """Files whose functions or constants the module's numba kernels compile in.

    From the kernels themselves: every global a compiled function loads (its nested
    code included), followed into the functions and kernels it calls; a function
    counts by the file that defines it, a constant (numba freezes globals) by the file
    that assigns it, through the imports.
    """
    import dis
    import inspect

    from numba.core.dispatcher import Dispatcher

    package = Path(inspect.getfile(drop_stale_kernels)).resolve().parent
    files: set[Path] = set()
    seen: set[object] = set()

    def codes(code):
        yield code
        for const in code.co_consts:
            if inspect.iscode(const):
                yield from codes(const)

    def walk(func):
        if func in seen:
            return
        seen.add(func)
        own = Path(inspect.getfile(func)).resolve()
        files.add(own)
        for code in codes(func.__code__):
            for ins in dis.get_instructions(code):
                if ins.opname not in ("LOAD_GLOBAL", "LOAD_NAME"):
                    continue
                value = func.__globals__.get(ins.argval, seen)
                if value is seen or inspect.ismodule(value):
                    continue  # a builtin, or math / numpy / numba
                target = value.py_func if isinstance(value, Dispatcher) else value
                if inspect.isfunction(target):
                    walk(target)
                else:
                    files.add(_defining_file(own, ins.argval))

    kernels = [v for v in vars(module).values() if isinstance(v, Dispatcher)]
    assert kernels, module.__name__
    for kernel in kernels:
        walk(kernel.py_func)
    return {f for f in files if f.is_relative_to(package)}


def _declared(module_name: str) -> tuple[Path, list[Path]]:
    """What a fresh import of the module hands to drop_stale_kernels."""
    import importlib.util

    import camval.jitcache

    origin = importlib.util.find_spec(module_name).origin
    spec = importlib.util.spec_from_file_location("_fresh_" + module_name.replace(".", "_"), origin)
    calls = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(
            camval.jitcache,
            "drop_stale_kernels",
            lambda module_file, depends_on: calls.append((module_file, list(depends_on))) or [],
        )
        spec.loader.exec_module(importlib.util.module_from_spec(spec))
    (call,) = calls
    return Path(call[0]).resolve(), [Path(p).resolve() for p in call[1]]


@pytest.mark.parametrize("module_name", KERNEL_MODULES)
def test_each_kernel_module_names_every_file_it_compiles_in(module_name):
    """The dependency list of drop_stale_kernels against the files the kernels inline.

    Derived from the compiled functions: the tracer kernels inline tracer.py (its
    Newton constants, the status codes, _asphere_start); the render kernels the
    fused tracer and, through it, tracer.py.
    """
    import importlib

    module = importlib.import_module(module_name)
    own = Path(module.__file__).resolve()
    inlined = _compiled_in(module) - {own}
    trace = own.parents[1] / "trace"
    assert {trace / "tracer.py"} <= inlined  # the walk finds what the module docs say
    if module_name == "camval.render.fused":
        assert {trace / "fused.py", trace / "tracer.py"} <= inlined
    module_file, depends_on = _declared(module_name)
    assert module_file == own
    assert all(p.is_file() for p in depends_on), depends_on  # a missing file disables it
    assert inlined <= set(depends_on), sorted(str(p) for p in inlined - set(depends_on))
