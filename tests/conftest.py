from __future__ import annotations

import math
from pathlib import Path

import pytest

from camval.optics import Material, Prescription, Surface

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
# pbrt-v4-scenes lens tables and real board photographs: provenance and licence beside them
PBRT_TABLES = DATA / "reference-lenses"
REAL_CAPTURES = DATA / "real-captures"
PBRT_NAMES = ["dgauss.50mm", "telephoto.250mm", "wide.22mm", "fisheye.10mm"]


def pytest_configure(config):
    """Compile numba's kernels once, in parallel, before the test workers need them.

    Only where the tests run in several workers (``-n``), each of which would compile
    them; a run in one process (``-n 0``, as the mutation checks use) compiles only the
    kernels its tests call, when they call them.
    """
    if hasattr(config, "workerinput") or config.option.collectonly:
        return  # an xdist worker: the controller has done it
    if not getattr(config.option, "numprocesses", 0):
        return
    from tests.warm_kernels import warm

    warm()


def make_lens(rows, stop_first=True, stop_semi=2.0, stop_gap=1.0, name="test"):
    """Build a Prescription from (radius, thickness, n_d, semi) rows, stop in front."""
    surfaces = []
    if stop_first:
        surfaces.append(Surface(math.inf, stop_gap, Material(1.0), stop_semi, is_stop=True))
    for radius, thickness, n_d, semi in rows:
        surfaces.append(
            Surface(radius, thickness, Material(n_d) if n_d != 1 else Material(1.0), semi)
        )
    return Prescription(name=name, surfaces=tuple(surfaces))


@pytest.fixture
def pbrt_tables() -> Path:
    """The pbrt lens tables, as copied from pbrt-v4-scenes (tests/data/reference-lenses)."""
    return PBRT_TABLES


def tiny_render_args(out_dir: Path, lens: str = "dgauss.50mm") -> list[str]:
    """``camval render`` arguments for one small checkerboard view (fast CLI tests)."""
    return [
        "render",
        lens,
        "--target",
        "checkerboard_9x6_20mm",
        "--poses",
        "1",
        "--size",
        "64x48",
        "--pixel-um",
        "400",
        "-o",
        str(out_dir),
        "--quiet",
    ]


def system_mrcal(code: str) -> str:
    """Run ``code`` under the system Python with Debian's python3-mrcal; return its stdout.

    Skips the test where mrcal is not installed, unless ``CAMVAL_REQUIRE_MRCAL`` is
    set (``.ci/run`` sets it, having installed it): then a missing mrcal fails.
    """
    import os
    import subprocess

    import pytest

    run = subprocess.run(["/usr/bin/python3", "-c", code], capture_output=True, text=True)
    if run.returncode != 0 and "No module named 'mrcal'" in run.stderr:
        if os.environ.get("CAMVAL_REQUIRE_MRCAL"):
            pytest.fail("CAMVAL_REQUIRE_MRCAL is set but mrcal is not installed")
        pytest.skip("mrcal is not installed for the system python")
    assert run.returncode == 0, run.stderr
    return run.stdout
