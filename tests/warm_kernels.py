"""Compile numba's cached kernels before the tests start, two at a time.

A cold cache costs about two minutes of compiling (the tracer's kernel about 60 s,
the geometric render kernel 18 s, the per-sample render kernel 40 s, on this 2-core
box), and every test worker that meets a kernel first compiles it again by itself.
Compiled here once, the tracer and the geometric render kernel in one process and the
per-sample render kernel in another at the same time, the workers load them from the
cache. Kernels whose cache is fresh (newer than every file they compile in, as
:mod:`camval.jitcache` judges it) are not touched.

Run as a script, ``python tests/warm_kernels.py trace|render`` compiles one family.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TRACE = ROOT / "camval" / "trace"
RENDER = ROOT / "camval" / "render"
_TRACE_SOURCES = (TRACE / "fused.py", TRACE / "fused_asphere.py", TRACE / "tracer.py")
_RENDER_SOURCES = (RENDER / "fused.py", *_TRACE_SOURCES)
# family: the kernels one process compiles, each (module file, name, the files it
# compiles in). The geometric render kernel calls the tracer's kernel, so the two go
# together; the per-sample render kernel (pinhole, thin, thick, mapped) needs neither
FAMILIES = {
    "trace": (
        (TRACE / "fused.py", "_kernel_blocks", _TRACE_SOURCES),
        (RENDER / "fused.py", "_geometric_rows", _RENDER_SOURCES),
    ),
    "render": ((RENDER / "fused.py", "_kernel", _RENDER_SOURCES),),
}


def is_fresh(family: str) -> bool:
    """Whether every kernel of ``family`` has a cache index newer than its sources."""
    for module, name, sources in FAMILIES[family]:
        newest = max(p.stat().st_mtime for p in sources)
        indexes = (module.parent / "__pycache__").glob(f"{module.stem}.{name}-*.nbi")
        if not any(p.stat().st_mtime >= newest for p in indexes):
            return False
    return True


def _render(model: str) -> None:
    from camval.cli import main

    with tempfile.TemporaryDirectory() as out:
        args = ["render", "dgauss.50mm", "--target", "checkerboard_9x6_20mm", "--poses", "1"]
        args += ["--size", "32x24", "--pixel-um", "800", "--model", model]
        main([*args, "-o", out, "--quiet"])


def compile_family(family: str) -> None:
    """Compile ``family``'s kernels through the calls the tracer and the renderer make."""
    if family == "trace":
        import numpy as np

        from camval.optics import load_lens, paraxial_analysis
        from camval.trace.fused import trace_rays_fused
        from camval.trace.tracer import lens_geometry

        p = load_lens("dgauss.50mm")
        par = paraxial_analysis(p)
        o = np.tile([0.0, 0.0, -1.0], (8, 1))
        d = np.tile([0.0, 0.0, 1.0], (8, 1))
        trace_rays_fused(lens_geometry(p, par), o, d, wavelength_nm=587.6, to_z_mm=10.0)
        _render("geometric")
    else:
        _render("thick")


def warm(timeout_s: float = 900.0) -> list[str]:
    """Compile the stale families in parallel subprocesses; return the ones compiled."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return []
    if os.environ.get("NUMBA_DISABLE_JIT") == "1" or os.environ.get("NUMBA_CACHE_DIR"):
        return []  # no cache, or one elsewhere: is_fresh reads the one beside the modules
    stale = [f for f in FAMILIES if not is_fresh(f)]
    procs = [
        subprocess.Popen(
            [sys.executable, __file__, family],
            cwd=ROOT,
            env={**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *sys.path])},
            stdout=subprocess.DEVNULL,
        )
        for family in stale
    ]
    for proc in procs:
        proc.wait(timeout=timeout_s)  # a failure shows again, as a test failure
    return stale


if __name__ == "__main__":
    compile_family(sys.argv[1])
