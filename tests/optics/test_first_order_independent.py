"""Numbers other tests pin, computed here without camval: first-order optics by hand.

Some tests hold camval to figures that camval itself printed earlier: the triplet's
focal length 40.469194 mm (``test_zemax_real.py``), the lens table of
``lenses/README.md`` (``test_reference_lenses.py`` keeps it equal to what camval
computes), and the shipped pbrt lens files that ``camval lens convert`` wrote
(compared with camval's own reading of the pbrt tables). Here each is held to an
independent source: the lens files read with ``tomllib``, the pbrt tables split by
hand, glass indices from the manufacturers' Sellmeier coefficients through
``opticalglass``, a paraxial 2 x 2 matrix trace written below, and Optiland's
figures (``tests/data/reference_paraxial.json``).
"""

from __future__ import annotations

import functools
import json
import math
import re
import tomllib
import warnings

import numpy as np
import pytest

from camval.optics import paraxial_analysis, read_lens, read_zemax_zmx
from camval.resources import data_dir
from tests.conftest import DATA, PBRT_NAMES, PBRT_TABLES

D_LINE_NM = 587.5618  # helium d line
# the catalogs the lens files' glass names come from (Schott's N- glasses, Ohara's S-)
CATALOG = {"N-BK7": "Schott", "N-SF5": "Schott", "S-LAH58": "Ohara"}


@functools.cache
def index(material: str) -> float:
    """The d-line index of a catalog glass from its Sellmeier coefficients, without camval."""
    # the catalog spreadsheets' readers (xlrd through pandas) warn of their own
    # deprecations; none of it concerns the numbers
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from opticalglass import glassfactory

        glass = glassfactory.create_glass(material, CATALOG[material])
    return float(glass.rindex(D_LINE_NM))


def index_of(material) -> float:
    """The d-line index of a lens file's material (air, {n_d = ...} or a glass name)."""
    if material == "air":
        return 1.0
    if isinstance(material, dict):
        return float(material["n_d"])
    return index(material)


def surfaces_of(toml_path) -> list[tuple[float, float, float, float, bool]]:
    """(radius, thickness after, index after, semi-diameter, stop) of a lens file, by tomllib."""
    doc = tomllib.loads(toml_path.read_text(encoding="utf-8"))
    return [
        (
            float(s["radius"]),
            float(s.get("thickness", 0.0)),
            index_of(s["material"]),
            float(s["semi_diameter"]),
            bool(s.get("stop", False)),
        )
        for s in doc["surface"]
    ]


def first_order(surfaces) -> dict[str, float]:
    """EFL, BFL and wide-open f-number by 2 x 2 matrices on (y, n u), object at infinity.

    Refraction at curvature c from index n to n': [[1, 0], [-(n' - n) c, 1]]; transfer
    over t in index n: [[1, t / n], [0, 1]]. With the system matrix [[A, B], [C, D]],
    EFL = -1 / C and BFL = -A / C (the image in air). A ray parallel to the axis at
    height h meets the stop at h times the A of the matrix up to the stop, so the
    entrance pupil's radius is the stop's over that A, and f/# = EFL / (2 radius).
    """
    m = np.eye(2)
    n_before = 1.0
    pupil = None
    last = len(surfaces) - 1
    for k, (radius, thickness, n_after, semi, stop) in enumerate(surfaces):
        c = 0.0 if math.isinf(radius) else 1.0 / radius
        m = np.array([[1.0, 0.0], [-(n_after - n_before) * c, 1.0]]) @ m
        if stop:
            pupil = semi / abs(m[0, 0])
        if k < last:
            m = np.array([[1.0, thickness / n_after], [0.0, 1.0]]) @ m
        n_before = n_after
    (a, _), (c_sys, _) = m
    efl = -1.0 / c_sys
    return {"efl_mm": efl, "bfl_mm": -a / c_sys, "f_number": efl / (2.0 * pupil)}


def test_the_triplets_pinned_focal_length_is_its_first_order_optics():
    independent = first_order(surfaces_of(DATA / "triplet_catalog.toml"))["efl_mm"]
    # the figure test_zemax_real.py pins (to 1e-6 mm) is the prescription's own
    assert independent == pytest.approx(40.469194, abs=5e-7)  # 40.46919415
    # and camval's, from the TOML and from OpticStudio's UTF-16 file (measured 4e-15 mm)
    for p in (
        read_lens(DATA / "triplet_catalog.toml"),
        read_zemax_zmx(DATA / "triplet_catalog_utf16.zmx"),
    ):
        assert paraxial_analysis(p).efl_mm == pytest.approx(independent, abs=1e-9)


def _readme_rows() -> dict[str, tuple[float, float, float]]:
    """The lens table of lenses/README.md: name -> (EFL mm, BFL mm, f/# wide open)."""
    text = (data_dir("lenses") / "README.md").read_text(encoding="utf-8")
    rows = {}
    for line in text.splitlines():
        m = re.match(r"\| `([^`]+)` \|.*\| ([-\d.]+) \| ([-\d.]+) \| ([\d.]+) \|$", line)
        if m:
            rows[m.group(1)] = tuple(float(m.group(k)) for k in (2, 3, 4))
    return rows


def test_the_lens_readme_table_against_optiland_and_a_matrix_trace():
    rows = _readme_rows()
    assert len(rows) >= 15
    # the pbrt lenses against Optiland (printed to 4 and 3 decimals)
    ref = json.loads((DATA / "reference_paraxial.json").read_text())["lenses"]
    for name in PBRT_NAMES:
        efl, bfl, f_number = rows[name]
        assert efl == pytest.approx(ref[name]["efl_mm"], abs=5.1e-5), name
        assert bfl == pytest.approx(ref[name]["bfl_mm"], abs=5.1e-5), name
        assert f_number == pytest.approx(ref[name]["f_number"], abs=5.1e-4), name
    # the lenses of catalog glass, spherical, against the matrix trace of their files
    for name in ("singlet.bk7", "achromat.100mm"):
        fo = first_order(surfaces_of(data_dir("lenses") / f"{name}.toml"))
        efl, bfl, f_number = rows[name]
        assert efl == pytest.approx(fo["efl_mm"], abs=5.1e-5), name
        assert bfl == pytest.approx(fo["bfl_mm"], abs=5.1e-5), name
        assert f_number == pytest.approx(fo["f_number"], abs=5.1e-4), name


def _pbrt_rows(path) -> list[tuple[float, float, float, float]]:
    """The four columns of a pbrt lens table, split by hand."""
    rows = []
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        fields = line.partition("#")[0].split()
        if fields:
            rows.append(tuple(float(f) for f in fields))
    return rows


@pytest.mark.parametrize("name", PBRT_NAMES)
def test_the_shipped_pbrt_lens_files_hold_the_tables_numbers(name):
    shipped = surfaces_of(data_dir("lenses") / f"{name}.toml")
    table = _pbrt_rows(PBRT_TABLES / f"{name}.dat")
    assert len(shipped) == len(table)
    for k, ((radius, thickness, n, semi, stop), (r, t, n_table, aperture)) in enumerate(
        zip(shipped, table, strict=True)
    ):
        # pbrt: radius 0 is the stop (flat), index 0 or 1 is air, the aperture a diameter
        assert stop == (r == 0.0) and radius == (math.inf if r == 0.0 else r), k
        assert n == (1.0 if n_table in (0.0, 1.0) else n_table), k
        assert semi == aperture / 2.0, k
        if k < len(table) - 1:
            assert thickness == t, k
    # and the first-order optics of what was shipped is Optiland's (measured 3e-14 mm)
    ref = json.loads((DATA / "reference_paraxial.json").read_text())["lenses"][name]
    fo = first_order(shipped)
    assert fo["efl_mm"] == pytest.approx(ref["efl_mm"], abs=1e-10)
    assert fo["bfl_mm"] == pytest.approx(ref["bfl_mm"], abs=1e-10)
