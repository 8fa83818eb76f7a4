"""The shipped pbrt lenses against an established optical design engine (Optiland),
the figures of tests/data/reference-lenses/SOURCES.md, and the pbrt source tables."""

from __future__ import annotations

import json
import re

import pytest

from camval.errors import LensFileError
from camval.optics import load_lens, paraxial_analysis, read_pbrt_dat
from camval.resources import data_dir
from tests.conftest import DATA, PBRT_NAMES

REFERENCE = json.loads((DATA / "reference_paraxial.json").read_text())


@pytest.mark.parametrize("name", PBRT_NAMES)
def test_against_optiland(name):
    ref = REFERENCE["lenses"][name]
    d = paraxial_analysis(load_lens(name))
    assert abs(d.efl_mm - ref["efl_mm"]) < 1e-4
    assert abs(d.bfl_mm - ref["bfl_mm"]) < 1e-4
    assert abs(d.f_number - ref["f_number"]) < 1e-3
    assert abs(d.entrance_pupil.z_mm - ref["entrance_pupil_z_mm"]) < 1e-4
    assert abs(d.entrance_pupil.diameter_mm - ref["entrance_pupil_diameter_mm"]) < 1e-4


# SOURCES.md: EFL, BFL, f/# (stop), f/# with clear apertures, glass-air surfaces k
SOURCES = {
    "dgauss.50mm": (50.358, 36.106, 2.03, 2.07, 8),
    "telephoto.250mm": (249.567, 105.070, 5.42, 5.42, 4),
    "wide.22mm": (22.023, 14.318, 2.68, 2.68, 10),
    "fisheye.10mm": (9.991, 23.161, 3.95, 3.98, 10),
}


@pytest.mark.parametrize("name", PBRT_NAMES)
def test_against_sources_table(name):
    efl, bfl, fno, fno_clear, k = SOURCES[name]
    p = load_lens(name)
    d = paraxial_analysis(p)
    assert round(d.efl_mm, 3) == efl
    assert round(d.bfl_mm, 3) == bfl
    assert round(d.f_number, 2) == fno
    assert round(d.axial_clear_f_number, 2) == fno_clear
    assert p.n_glass_air_surfaces == k


@pytest.mark.parametrize("name", PBRT_NAMES)
def test_shipped_toml_equals_pbrt_table(name, pbrt_tables):
    shipped = load_lens(name)
    table = read_pbrt_dat(pbrt_tables / f"{name}.dat")
    assert len(shipped.surfaces) == len(table.surfaces)
    for a, b in zip(shipped.surfaces, table.surfaces, strict=True):
        assert (a.radius_mm, a.semi_diameter_mm, a.is_stop, a.material.n_d) == (
            b.radius_mm,
            b.semi_diameter_mm,
            b.is_stop,
            b.material.n_d,
        )
    for a, b in zip(shipped.surfaces[:-1], table.surfaces[:-1], strict=True):
        assert a.thickness_mm == b.thickness_mm
    # every glass has an Abbe number, and the file says where it came from
    for s in shipped.surfaces:
        if not s.material.is_air:
            assert 20 < s.material.V_d < 90
            assert "nearest catalog glass" in s.material.note


@pytest.mark.parametrize("name", PBRT_NAMES)
def test_unscaled_axpos_files(name, pbrt_tables):
    stem = name.split(".")[0]
    unscaled = pbrt_tables / f"{stem}.dat"
    with pytest.raises(LensFileError, match="separation BEFORE"):
        read_pbrt_dat(unscaled)
    converted = paraxial_analysis(read_pbrt_dat(unscaled, convention="separation-before"))
    scaled = paraxial_analysis(load_lens(name))
    factor = converted.efl_mm / scaled.efl_mm
    # SOURCES.md: each unscaled file is its scaled sibling x (100 / f)
    assert factor == pytest.approx(100.0 / float(re.search(r"(\d+)mm", name).group(1)), rel=2e-3)
    assert converted.bfl_mm == pytest.approx(scaled.bfl_mm * factor, rel=2e-3)
    assert converted.f_number == pytest.approx(scaled.f_number, rel=2e-3)


def test_scaled_file_with_axpos_header_is_read_as_pbrt_does(pbrt_tables):
    # dgauss.50mm.dat's header says "axpos" but its numbers follow pbrt's convention
    assert "axpos" in (pbrt_tables / "dgauss.50mm.dat").read_text()
    d = paraxial_analysis(read_pbrt_dat(pbrt_tables / "dgauss.50mm.dat"))
    assert d.efl_mm == pytest.approx(50.358, abs=1e-3)


def test_lens_readme_table_matches():
    text = (data_dir("lenses") / "README.md").read_text()
    from camval.optics.library import library_table

    assert library_table() in text
