"""Native lens files: round trips, importers and every error a user can make."""

from __future__ import annotations

import math

import pytest

from camval.errors import CamvalError, GlassError, LensFileError, PrescriptionError, UnitError
from camval.optics import (
    dumps_lens,
    load_lens,
    loads_lens,
    paraxial_analysis,
    read_lens,
    read_pbrt_dat,
    read_zemax_zmx,
    write_lens_toml,
)
from tests.conftest import DATA, PBRT_NAMES

GOOD = """\
schema = "camval.lens/1"
name = "t"
units = "mm"

[[surface]]
radius = inf
thickness = 2.0
semi_diameter = 4.0
stop = true

[[surface]]
radius = 50.0
thickness = 5.0
material = { n_d = 1.5, V_d = 60.0 }
semi_diameter = 10.0

[[surface]]
radius = -50.0
semi_diameter = 10.0
"""


def first_info(p):
    d = paraxial_analysis(p)
    return (d.efl_mm, d.bfl_mm, d.ffl_mm, d.entrance_pupil, d.exit_pupil, d.f_number)


@pytest.mark.parametrize("name", PBRT_NAMES)
def test_dat_to_toml_round_trip(name, pbrt_tables, tmp_path):
    dat = read_pbrt_dat(pbrt_tables / f"{name}.dat")
    out = write_lens_toml(dat, tmp_path / f"{name}.toml")
    back = read_lens(out)
    assert first_info(back) == first_info(dat)
    assert dumps_lens(back).replace(str(out), "") == dumps_lens(dat).replace(str(out), "")


@pytest.mark.parametrize("name", ["dgauss.50mm", "achromat.100mm", "fisheye.10mm"])
def test_toml_text_round_trip_is_exact(name):
    p = load_lens(name)
    again = loads_lens(dumps_lens(p))
    assert again.surfaces == tuple(
        s.__class__(**{**s.__dict__, "line": t.line})
        for s, t in zip(p.surfaces, again.surfaces, strict=True)
    )
    assert dumps_lens(again) == dumps_lens(p)


def test_zmx_to_toml_same_numbers(tmp_path):
    zmx = read_zemax_zmx(DATA / "dgauss50.zmx")
    ref = load_lens("dgauss.50mm")
    assert zmx.surfaces[5].is_stop
    for key in ("efl_mm", "bfl_mm", "f_number"):
        assert getattr(paraxial_analysis(zmx), key) == pytest.approx(
            getattr(paraxial_analysis(ref), key), rel=1e-12
        )
    back = read_lens(write_lens_toml(zmx, tmp_path / "z.toml"))
    assert first_info(back) == first_info(zmx)


def test_zmx_utf16_and_units(tmp_path):
    text = (DATA / "dgauss50.zmx").read_text()
    utf16 = tmp_path / "u16.zmx"
    utf16.write_bytes(text.encode("utf-16"))
    assert paraxial_analysis(read_zemax_zmx(utf16)).efl_mm == pytest.approx(50.358167, abs=1e-6)
    cm = tmp_path / "cm.zmx"
    cm.write_text(text.replace("UNIT MM", "UNIT CM"))
    assert paraxial_analysis(read_zemax_zmx(cm)).efl_mm == pytest.approx(503.58167, abs=1e-5)


def test_zmx_catalog_glass(tmp_path):
    text = (
        (DATA / "dgauss50.zmx")
        .read_text()
        .replace("GLAS ___BLANK 1 0 1.67 4.7E+1", "GLAS N-BK7 0 0 1.5168 64.17", 1)
    )
    f = tmp_path / "g.zmx"
    f.write_text(text)
    p = read_zemax_zmx(f)
    assert p.surfaces[0].material.glass == "N-BK7"


@pytest.mark.parametrize(
    ("edit", "error", "match"),
    [
        (lambda t: t.replace("DIAM 12.6 1", "DIAM 0 1", 1), LensFileError, "no DIAM"),
        (lambda t: t.replace("UNIT MM X W X CM MR CPMM\n", ""), UnitError, "missing UNIT"),
        (
            lambda t: t.replace(
                "GLAS ___BLANK 1 0 1.67 4.7E+1 0 0 0 0 0 0", "GLAS UNOBTAINIUM 0 0", 1
            ),
            GlassError,
            "unknown glass 'UNOBTAINIUM'",
        ),
        (
            lambda t: t.replace("SURF 1\n  TYPE STANDARD", "SURF 1\n  TYPE TOROIDAL", 1),
            LensFileError,
            "TYPE TOROIDAL",
        ),
        (
            lambda t: t.replace("GLAS ___BLANK 1 0 1.67 4.7E+1", "GLAS MIRROR", 1),
            LensFileError,
            "mirror",
        ),
        (
            lambda t: t.replace("CURV 3.39270568278201845E-02", "CURV abc", 1),
            LensFileError,
            "CURV needs a number",
        ),
    ],
)
def test_zmx_errors(tmp_path, edit, error, match):
    f = tmp_path / "bad.zmx"
    f.write_text(edit((DATA / "dgauss50.zmx").read_text()))
    with pytest.raises(error, match=match) as info:
        read_zemax_zmx(f)
    assert str(f) in str(info.value)


def write(tmp_path, text, name="bad.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


@pytest.mark.parametrize(
    ("edit", "error", "match", "line"),
    [
        (
            lambda t: t.replace("radius = 50.0", "radius = fifty"),
            LensFileError,
            "not valid TOML",
            12,
        ),
        (
            lambda t: t.replace("radius = 50.0", 'radius = "50"'),
            LensFileError,
            "radius must be a number",
            11,
        ),
        (lambda t: t.replace("stop = true\n", ""), PrescriptionError, "no aperture stop", None),
        (
            lambda t: t.replace("radius = -50.0\n", "radius = -50.0\nstop = true\n"),
            PrescriptionError,
            "surfaces 1, 3 are all marked as the stop",
            None,
        ),
        (
            lambda t: t.replace("thickness = 5.0", "thickness = -1.0"),
            PrescriptionError,
            "negative, so surfaces 2 and 3 cross",
            11,
        ),
        (
            lambda t: t.replace("thickness = 5.0", "thickness = 1.0"),
            PrescriptionError,
            "negative edge thickness",
            11,
        ),
        (
            lambda t: t.replace(
                "semi_diameter = 10.0\n\n[[surface]]\nradius = -50.0\nsemi_diameter = 10.0",
                "semi_diameter = 50.0\n\n[[surface]]\nradius = -50.0\nsemi_diameter = 10.0",
            ),
            PrescriptionError,
            "is not below \\|radius\\|",
            11,
        ),
        (lambda t: t.replace("n_d = 1.5", "n_d = 0.9"), PrescriptionError, "below 1", 11),
        (
            lambda t: t.replace("{ n_d = 1.5, V_d = 60.0 }", '"N-BK77"'),
            GlassError,
            "unknown glass 'N-BK77' \\(did you mean N-BK7",
            11,
        ),
        (lambda t: t.replace('units = "mm"\n', ""), UnitError, "missing units", None),
        (
            lambda t: t.replace('units = "mm"', 'units = "furlong"'),
            UnitError,
            "unknown units",
            None,
        ),
        (
            lambda t: t.replace("semi_diameter = 4.0", "semi_diamter = 4.0"),
            LensFileError,
            "unknown key",
            5,
        ),
        (lambda t: t.replace("radius = inf\n", ""), LensFileError, "missing radius", 5),
    ],
)
def test_toml_errors_name_file_and_line(tmp_path, edit, error, match, line):
    f = write(tmp_path, edit(GOOD))
    with pytest.raises(error, match=match) as info:
        read_lens(f)
    msg = str(info.value)
    assert msg.startswith(str(f))
    if line is not None:
        assert msg.startswith(f"{f}:{line}:"), msg
    assert isinstance(info.value, CamvalError) and isinstance(info.value, ValueError)


def test_good_file_reads(tmp_path):
    p = read_lens(write(tmp_path, GOOD, "good.toml"))
    assert p.stop_index == 0 and p.path.name == "good.toml"


def test_units_are_converted(tmp_path):
    cm = read_lens(write(tmp_path, GOOD.replace('units = "mm"', 'units = "cm"'), "cm.toml"))
    mm = read_lens(write(tmp_path, GOOD, "mm.toml"))
    assert paraxial_analysis(cm).efl_mm == pytest.approx(
        10 * paraxial_analysis(mm).efl_mm, rel=1e-12
    )


def test_flat_surface_inf_equals_huge_radius(tmp_path):
    flat = read_lens(write(tmp_path, GOOD.replace("radius = -50.0", "radius = inf"), "a.toml"))
    huge = read_lens(write(tmp_path, GOOD.replace("radius = -50.0", "radius = -1e12"), "b.toml"))
    assert paraxial_analysis(flat).efl_mm == pytest.approx(
        paraxial_analysis(huge).efl_mm, rel=1e-10
    )
    assert math.isinf(flat.surfaces[2].radius_mm)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("1 2 3\n4 5 6 7\n", "3 values on this row"),
        ("10 2 1.5 x\n0 2 0 3\n-10 0 1 5\n", "'x' is not a number"),
        ("10 0 1.5 5\n0 2 0 3\n-10 4 1 5\n", "separation BEFORE"),
        ("10 2 1.5 5\n0 2 1.6 3\n-10 0 1 5\n", "stop row"),
        ("10 2 1.5 5\n-10 0 1 5\n", "no aperture stop"),
    ],
)
def test_dat_errors(tmp_path, text, match):
    f = write(tmp_path, text, "x.dat")
    with pytest.raises(LensFileError, match=match) as info:
        read_pbrt_dat(f)
    assert str(f) in str(info.value)


def test_unknown_suffix(tmp_path):
    with pytest.raises(LensFileError, match="unknown lens file type"):
        read_lens(write(tmp_path, "x", "lens.txt"))


def test_not_a_lens_name():
    with pytest.raises(LensFileError, match=r"shipped lenses: .*dgauss\.50mm"):
        load_lens("dgauss.55mm")


# -- [estimates]: which numbers of a file are estimates, and by how much ---------------

ESTIMATED = """
[estimates]
semi_diameter_rel_sigma = 0.05
reason = "derived apertures, not the maker's"
"""


def _with(text):
    """The shipped singlet with ``text`` before its first table (or at the top: a key)."""
    good = (DATA.parent.parent / "lenses" / "singlet.bk7.toml").read_text(encoding="utf-8")
    if not text.lstrip().startswith("["):
        return text + good
    at = good.index("\n[") + 1
    return good[:at] + text + "\n" + good[at:]


def test_estimates_are_read_and_written_back():
    p = loads_lens(_with(ESTIMATED))
    assert p.semi_diameter_rel_sigma == 0.05 and "maker" in p.estimates_reason
    again = loads_lens(dumps_lens(p))
    assert (again.semi_diameter_rel_sigma, again.estimates_reason) == (0.05, p.estimates_reason)
    assert loads_lens(_with("")).semi_diameter_rel_sigma == 0.0


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[estimates]\nsemi_diameter_sigma = 0.05\nreason = 'x'\n", "unknown key"),
        ("[estimates]\nsemi_diameter_rel_sigma = 5\nreason = 'x'\n", r"\[0, 0.5\)"),
        ("[estimates]\nsemi_diameter_rel_sigma = 0.05\n", "needs a reason"),
        ("estimates = 3\n", "must be a table"),
    ],
)
def test_estimates_errors(text, match):
    with pytest.raises(LensFileError, match=match):
        loads_lens(_with(text))


def test_the_patent_lenses_say_their_apertures_are_estimates():
    # every shipped file whose clear apertures were derived, not transcribed, says so
    for path in sorted((DATA.parent.parent / "lenses").glob("*.toml")):
        text = path.read_text(encoding="utf-8")
        derived = 'semi_diameters = "Semi-diameters derived here' in text
        assert (load_lens(path).semi_diameter_rel_sigma > 0) is derived, path.name
