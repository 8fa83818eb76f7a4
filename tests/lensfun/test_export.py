"""A prescription exported as a lensfun profile, checked with lensfun's own correction.

The exported file is read back by liblensfun (``lensfunpy.Database``) and by
camval's reader; lensfun's ``Modifier`` then undoes the distortion, the lateral
colour and the falloff that camval's tracer predicts for the same lens: real
chief-ray image points of a grid of field directions stand for the board corners
(a render would cost minutes and add detection error to what is tested here).
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from camval.cli import main
from camval.errors import FocusError
from camval.lensfun import LensfunError, find_profile
from camval.lensfun.export import export_profile, write_lensfun_xml
from camval.optics import load_lens, paraxial_analysis
from camval.optics.glass import LAMBDA_C_NM, LAMBDA_F_NM
from camval.trace.analysis import pupil_irradiance
from camval.trace.chief import trace_chief_rays
from camval.trace.tracer import lens_geometry

lensfunpy = pytest.importorskip("lensfunpy", reason="pip install 'camval[lensfun]'")

W_PX, H_PX = 1500, 1000
CROP = 1.0
APERTURES = (2.8, 4.0, 8.0)
DISTANCES_M = (1.0, math.inf)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The fit at the farthest distance: lensfun's correction is checked exactly there."""
    lens = load_lens("dgauss.50mm")
    e = export_profile(
        lens,
        CROP,
        APERTURES,
        DISTANCES_M,
        model="camval test dgauss 50",
        distortion_fit="farthest",
    )
    path = write_lensfun_xml(e, tmp_path_factory.mktemp("lf") / "dgauss.xml")
    return lens, e, path


@pytest.fixture(scope="module")
def joint(tmp_path_factory):
    """The default fit over 1 m and infinity: one ptlens of the least largest error."""
    lens = load_lens("dgauss.50mm")
    pitch_um = 1000.0 * (0.5 * 24.0 / CROP) / ((H_PX - 1) / 2)  # the test frame's pixels
    e = export_profile(
        lens, CROP, [4.0], DISTANCES_M, model="camval joint dgauss 50", pixel_pitch_um=pitch_um
    )
    path = write_lensfun_xml(e, tmp_path_factory.mktemp("lf") / "joint.xml")
    return lens, e, path


def _lensfun_lens(path):
    db = lensfunpy.Database(paths=[str(path)], load_common=False, load_bundled=False)
    (ln,) = db.lenses
    return ln


def _frame(e):
    """lensfun's pixel frame: centre ((w-1)/2, (h-1)/2), unit (h-1)/2 px (test_profile.py)."""
    cx, cy = (W_PX - 1) / 2, (H_PX - 1) / 2
    pitch_mm = e.distortion_unit_mm / ((H_PX - 1) / 2)
    return cx, cy, pitch_mm


def _grid():
    """Corrected-image pixels of a grid of field directions, corners included."""
    u = np.linspace(0, W_PX - 1, 16).round()
    v = np.linspace(0, H_PX - 1, 11).round()
    uu, vv = np.meshgrid(u, v)
    return uu.ravel(), vv.ravel()


def test_lensfun_reads_the_file(exported):
    path = exported[2]
    ln = _lensfun_lens(path)
    assert (ln.maker, ln.model, ln.mounts) == ("camval", "camval test dgauss 50", ["Generic"])
    assert ln.crop_factor == pytest.approx(CROP)
    assert ln.type == lensfunpy.LensType.RECTILINEAR
    assert len(ln.calib_distortion) == 1 and ln.calib_distortion[0].model.name == "PTLENS"
    assert len(ln.calib_tca) == 1 and ln.calib_tca[0].model.name == "POLY3"
    assert len(ln.calib_vignetting) == len(APERTURES) * len(DISTANCES_M)
    text = path.read_text()
    assert '<lensdatabase version="1">' in text and "real-focal-length" in text
    # lensfun 0.3.4 would reject the file for a real-focal attribute on <distortion>
    assert not re.search(r"<distortion[^>]*real-focal", text)


def test_find_profile_gives_back_the_fitted_terms(exported):
    _, e, path = exported
    p = find_profile(e.model, xml_path=path)
    focal = e.focals_mm[0]
    assert p.aspect_ratio == pytest.approx(1.5) and p.lens_type == "rectilinear"
    d = p.distortion(focal)
    assert d.model == "ptlens"
    assert d.terms == pytest.approx(e.written_distortion.ptlens, rel=1e-6, abs=1e-9)
    t = p.tca(focal)
    assert t.red == pytest.approx(e.tca.red, rel=1e-6, abs=1e-9)
    assert t.blue == pytest.approx(e.tca.blue, rel=1e-6, abs=1e-9)
    for v in e.vignetting:
        dist = 1000.0 if math.isinf(v.distance_m) else v.distance_m
        got = p.vignetting(focal, v.f_number, dist)
        assert got.k == pytest.approx(v.k, rel=1e-6, abs=1e-8)


def test_fit_residuals_meet_the_targets(exported):
    _, e, _ = exported
    d = e.written_distortion
    assert math.isinf(d.distance_m) and d.covers_sensor
    assert d.ptlens_residual_mm < 0.001  # 1 um at the distance written
    assert d.f_eq_mm / d.ptlens_focal_mm == pytest.approx(1 - sum(d.ptlens), rel=1e-3)
    # lensfun 0.3.4 keeps one distortion per focal length: with the fit at infinity only,
    # 1 m is off by focus breathing of the distortion itself (reported, 11 um on this
    # lens), not by the fit (the joint fit: test_the_joint_fit_lowers_...)
    assert all(f.ptlens_residual_mm < 0.001 for f in e.distortion)
    assert e.distortion_residual_mm[-1] == d.ptlens_residual_mm
    assert 0.001 < e.distortion_residual_mm[0] < 0.02
    assert d.poly3_residual_mm > d.ptlens_residual_mm  # ptlens is worth writing
    assert e.max_vignetting_residual < 0.02
    assert e.tca.residual_mm < 0.001
    assert abs(e.tca.corner_red_minus_blue_mm) > 0.05  # a lateral colour worth checking


def test_the_joint_fit_lowers_the_worst_distance_residual(exported, joint):
    far, e = exported[1], joint[1]
    assert far.distortion_fit == "farthest" and e.distortion_fit == "joint"
    assert e.max_distortion_residual_mm <= far.max_distortion_residual_mm
    # measured: 5.43 um at both distances against 11.0 um at 1 m (farthest only); the
    # issue's 0.01 mm is met at every exported distance only by the joint fit
    assert far.max_distortion_residual_mm > 0.01
    assert e.max_distortion_residual_mm < 0.01
    # the trade: infinity is worse than its own fit, 1 m far better
    assert e.distortion_residual_mm[1] > far.distortion_residual_mm[1]
    assert e.distortion_residual_mm[0] < 0.6 * far.distortion_residual_mm[0]
    # a minimax fit over two distances levels their largest residuals
    assert e.distortion_residual_mm[0] == pytest.approx(e.distortion_residual_mm[1], rel=0.01)
    d = e.written_distortion
    assert math.isinf(d.distance_m)
    assert d.ptlens_residual_mm == pytest.approx(e.max_distortion_residual_mm, rel=1e-6)
    assert d.poly3_residual_mm > d.ptlens_residual_mm
    assert e.tca.distance_m == d.distance_m


def test_each_distance_residual_is_reported(joint):
    _, e, path = joint
    assert [r.distance_m for r in e.distortion_residuals] == list(DISTANCES_M)
    pitch = e.pixel_pitch_mm
    for r, own in zip(e.distortion_residuals, e.distortion, strict=True):
        assert 0 < r.rms_mm <= r.max_mm
        assert r.max_px == pytest.approx(r.max_mm / pitch) and r.rms_px == pytest.approx(
            r.rms_mm / pitch
        )
        # focus breathing goes into the pinhole focal length, not the distortion
        assert r.pinhole_focal_mm == pytest.approx(own.ptlens_focal_mm, rel=2e-3)
    text = path.read_text()
    (comment,) = re.findall(r"<!--(.*?)-->", text, flags=re.S)
    assert "joint (minimax) fit over 1 m, infinity" in comment
    for r in e.distortion_residuals:
        name = "infinity" if math.isinf(r.distance_m) else f"{r.distance_m:g} m"
        assert (
            f"{name}: max {r.max_mm * 1000:.2f} um, RMS {r.rms_mm * 1000:.2f} um "
            f"({r.max_px:.3f} / {r.rms_px:.3f} px)"
        ) in comment
    ln = _lensfun_lens(path)  # lensfun loads it: one distortion entry, of the joint terms
    (dist,) = ln.calib_distortion
    assert dist.model.name == "PTLENS"
    assert tuple(dist.terms[:3]) == pytest.approx(e.written_distortion.ptlens, rel=1e-6)


def test_lensfun_undistorts_each_distance_within_the_reported_residual(joint):
    """lensfun's own correction of the joint terms, at each distance's pinhole focal."""
    lens, e, path = joint
    ln = _lensfun_lens(path)
    cx, cy, pitch = _frame(e)
    assert pitch == pytest.approx(e.pixel_pitch_mm)
    uu, vv = _grid()
    du, dv = uu - cx, vv - cy
    r_px = np.hypot(du, dv)
    m = lensfunpy.Modifier(ln, CROP, W_PX, H_PX)
    m.initialize(e.focals_mm[0], 4.0, 1000.0, scale=1.0, flags=lensfunpy.ModifyFlags.DISTORTION)
    got = np.array(
        [
            m.apply_geometry_distortion(int(u), int(v), 1, 1)[0, 0]
            for u, v in zip(uu, vv, strict=True)
        ],
        dtype=float,
    )
    for r in e.distortion_residuals:
        par = paraxial_analysis(lens, focus_mm=1000.0 * r.distance_m)
        theta = np.arctan(r_px * pitch / r.pinhole_focal_mm)
        rays = trace_chief_rays(lens_geometry(lens, par), par, theta)
        assert rays.found.all()
        h_px = np.abs(rays.image_height_mm) / pitch
        scale = np.where(r_px > 0, h_px / np.where(r_px > 0, r_px, 1), 1.0)
        want = np.stack([cx + du * scale, cy + dv * scale], axis=-1)
        err_px = np.hypot(*(got - want).T)
        # the grid's radii lie between the fitted ones; lensfun's float path adds 0.02 px
        assert err_px.max() <= r.max_px + 0.05, r.distance_m
        assert err_px.max() > 0.5 * r.max_px  # the report is what lensfun does


def test_distortion_fit_defaults_and_bad_values():
    lens = load_lens("dgauss.50mm")
    one = export_profile(lens, CROP, [4.0], [math.inf], samples=16)
    assert one.distortion_fit == "farthest" and len(one.distortion_residuals) == 1
    assert one.distortion_residuals[0].max_px is None
    assert one.distortion_residual_mm == (one.written_distortion.ptlens_residual_mm,)
    chosen = export_profile(lens, CROP, [4.0], DISTANCES_M, distortion_distance_m=1.0, samples=16)
    assert chosen.distortion_fit == "farthest"
    assert chosen.written_distortion.distance_m == 1.0 and chosen.tca.distance_m == 1.0
    with pytest.raises(LensfunError, match="not one of joint, farthest"):
        export_profile(lens, CROP, [4.0], DISTANCES_M, distortion_fit="best", samples=16)
    with pytest.raises(LensfunError, match="pixel pitch"):
        export_profile(lens, CROP, [4.0], DISTANCES_M, pixel_pitch_um=0.0, samples=16)


def test_lensfun_undistorts_real_chief_rays_onto_the_pinhole(exported):
    lens, e, path = exported
    ln = _lensfun_lens(path)
    cx, cy, pitch = _frame(e)
    uu, vv = _grid()
    du, dv = uu - cx, vv - cy
    r_px = np.hypot(du, dv)
    f_u = e.written_distortion.ptlens_focal_mm
    theta = np.arctan(r_px * pitch / f_u)  # the pinhole's direction of each pixel
    par = paraxial_analysis(lens)
    rays = trace_chief_rays(lens_geometry(lens, par), par, theta)
    assert rays.found.all()
    h_px = np.abs(rays.image_height_mm) / pitch
    scale = np.where(r_px > 0, h_px / np.where(r_px > 0, r_px, 1), 1.0)
    want = np.stack([cx + du * scale, cy + dv * scale], axis=-1)
    m = lensfunpy.Modifier(ln, CROP, W_PX, H_PX)
    m.initialize(e.focals_mm[0], 8.0, 1000.0, scale=1.0, flags=lensfunpy.ModifyFlags.DISTORTION)
    # one pixel per call: liblensfun 0.3.4 takes its plain-float path (its SSE path for
    # runs of pixels takes the radius from a 12-bit reciprocal square root, up to
    # 4.4e-4 of the radius: see test_profile.py; measured 0.018 px here, 0.039 px SSE)
    got = np.array(
        [
            m.apply_geometry_distortion(int(u), int(v), 1, 1)[0, 0]
            for u, v in zip(uu, vv, strict=True)
        ],
        dtype=float,
    )
    err_px = np.hypot(*(got - want).T)
    assert err_px.max() < 0.1
    # the lens distorts by far more than that, and lensfun removes it
    assert np.abs(h_px - r_px).max() > 1.0
    # the whole frame at once (SSE): within that path's precision
    full = m.apply_geometry_distortion().astype(float)[vv.astype(int), uu.astype(int)]
    assert np.all(np.hypot(*(full - want).T) <= 2.0**-11 * h_px + 0.1)


def test_real_focal_length_element_leaves_the_correction_alone(exported, tmp_path):
    _, e, path = exported
    bare = tmp_path / "bare.xml"
    bare.write_text(re.sub(r"\s*<real-focal-length[^>]*/>", "", path.read_text()))
    maps = []
    for f in (path, bare):
        m = lensfunpy.Modifier(_lensfun_lens(f), CROP, W_PX, H_PX)
        m.initialize(e.focals_mm[0], 8.0, 1000.0, scale=1.0, flags=lensfunpy.ModifyFlags.DISTORTION)
        maps.append(m.apply_geometry_distortion())
    assert "real-focal-length" not in bare.read_text()
    assert np.array_equal(maps[0], maps[1])


def test_lensfun_lateral_colour_follows_the_red_and_blue_chief_rays(exported):
    lens, e, path = exported
    ln = _lensfun_lens(path)
    cx, cy, pitch = _frame(e)
    uu, vv = _grid()
    du, dv = uu - cx, vv - cy
    r_px = np.hypot(du, dv)
    par = paraxial_analysis(lens)
    g = lens_geometry(lens, par)
    # the field whose green (reference) chief ray lands on each pixel
    table = np.linspace(0.0, math.radians(e.written_distortion.max_field_deg) * 1.02, 4001)
    h_tab = trace_chief_rays(g, par, table).image_height_mm / pitch
    theta = np.interp(r_px, h_tab, table)
    m = lensfunpy.Modifier(ln, CROP, W_PX, H_PX)
    m.initialize(e.focals_mm[0], 8.0, 1000.0, scale=1.0, flags=lensfunpy.ModifyFlags.TCA)
    got = np.array(
        [
            m.apply_subpixel_distortion(int(u), int(v), 1, 1)[0, 0]
            for u, v in zip(uu, vv, strict=True)
        ],
        dtype=float,
    )
    for channel, lam in ((0, LAMBDA_C_NM), (2, LAMBDA_F_NM)):
        h = trace_chief_rays(g, par, theta, wavelength_nm=lam).image_height_mm / pitch
        scale = np.where(r_px > 0, h / np.where(r_px > 0, r_px, 1), 1.0)
        want = np.stack([cx + du * scale, cy + dv * scale], axis=-1)
        assert np.hypot(*(got[:, channel] - want).T).max() < 0.1
        assert np.abs(h - r_px).max() > 1.0  # lateral colour of several pixels


def test_lensfun_vignetting_correction_matches_the_relative_illumination(exported):
    lens, e, path = exported
    ln = _lensfun_lens(path)
    cx, cy, pitch = _frame(e)
    # pixels along the diagonal from the centre to the corner; RI at their own radii
    i = np.linspace(cx, W_PX - 1, 19).round().astype(int)
    j = np.round(cy + (i - cx) * (H_PX - 1) / (W_PX - 1)).astype(int)
    r_mm = np.hypot(i - cx, j - cy) * pitch
    flat = np.ones((H_PX, W_PX, 3), np.float32)
    for f_number in APERTURES:
        for distance_m in DISTANCES_M:
            focus_mm = 1000.0 * distance_m
            par = paraxial_analysis(lens, f_number=f_number, focus_mm=focus_mm)
            e_sr = pupil_irradiance(lens_geometry(lens, par), par, r_mm, samples=128, seed=7)
            ri = e_sr / pupil_irradiance(
                lens_geometry(lens, par), par, np.array([0.0]), samples=128, seed=7
            )
            m = lensfunpy.Modifier(ln, CROP, W_PX, H_PX)
            m.initialize(
                e.focals_mm[0],
                f_number,
                1000.0 if math.isinf(distance_m) else distance_m,
                scale=1.0,
                flags=lensfunpy.ModifyFlags.VIGNETTING,
                pixel_format=np.float32,
            )
            img = flat.copy()
            assert m.apply_color_modification(img)
            falloff = 1.0 / img[j, i, 1]  # lensfun divides by its falloff
            assert np.abs(falloff - ri).max() < 0.02, (f_number, distance_m)
            assert ri[-1] < 0.85  # a falloff worth checking


def _run(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_exports_a_profile_lensfun_reads(tmp_path, capsys):
    out = tmp_path / "ef50.xml"
    rc, text, err = _run(
        [
            "lensfun",
            "export",
            "canon.ef50mm.f1.8",
            "--crop",
            "1.6",
            "--apertures",
            "4",
            "--distances",
            "inf",
            "--focals",
            "50",
            "--maker",
            "Canon",
            "--model",
            "camval EF 50mm f/1.8",
            "--mount",
            "Canon EF",
            "-o",
            str(out),
        ],
        capsys,
    )
    assert rc == 0, err
    assert "max residuals" in text
    p = find_profile("camval EF 50mm f/1.8", xml_path=out)
    assert p.maker == "Canon" and p.crop_factor == pytest.approx(1.6)
    assert p.distortion(50.0).model == "ptlens"
    assert p.vignetting(50.0, 4.0, 1000.0) is not None
    assert [x.name for x in tmp_path.iterdir()] == ["ef50.xml"]


def test_cli_reports_each_distance_residual(tmp_path, capsys):
    import json

    out = tmp_path / "dg.xml"
    base = ["lensfun", "export", "dgauss.50mm", "--crop", "1", "--apertures", "4"]
    base += ["--distances", "1,inf", "--samples", "16", "--pixel-pitch", "4", "-o", str(out)]
    rc, text, err = _run([*base, "--json"], capsys)
    assert rc == 0, err
    doc = json.loads(text)["distortion"]
    assert doc["fit"] == "joint" and doc["pixel_pitch_mm"] == pytest.approx(0.004)
    rows = doc["per_distance"]
    assert [r["distance_m"] for r in rows] == [1.0, None]  # JSON has no infinity
    for r in rows:
        assert 0 < r["written_rms_mm"] <= r["written_residual_mm"] < 0.01
        assert r["written_residual_px"] == pytest.approx(r["written_residual_mm"] / 0.004)
    rc, text, err = _run([*base, "--distortion-fit", "farthest"], capsys)
    assert rc == 0, err
    assert "fit at inf" in text
    lines = [ln for ln in text.splitlines() if "written ptlens residual" in ln]
    assert len(lines) == 2 and all("RMS" in ln and " px)" in ln for ln in lines)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["nosuch.lens", "--apertures", "4"], "not a shipped lens"),
        (["dgauss.50mm", "--apertures", "2.8,,4"], "--apertures: '' is not a number"),
        (["dgauss.50mm", "--apertures", "f/4"], "is not a number"),
        (["dgauss.50mm", "--apertures", "-4"], "not a positive number"),
        (["dgauss.50mm", "--apertures", "1.4"], "faster than the lens's wide-open"),
        (["dgauss.50mm", "--apertures", "4,4"], "repeated"),
        (["dgauss.50mm", "--apertures", "4", "--distances", "0.05"], "closer than"),
        (["dgauss.50mm", "--apertures", "4", "--crop", "0"], "crop factor"),
        (["dgauss.50mm", "--apertures", "4", "--distortion-distance", "3"], "not one of"),
        (["dgauss.50mm", "--apertures", "4", "--distortion-fit", "best"], "not one of"),
        (["dgauss.50mm", "--apertures", "4", "--pixel-pitch", "-3"], "pixel pitch"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2_and_no_file(tmp_path, capsys, args, message):
    out = tmp_path / "p.xml"
    argv = ["lensfun", "export", *args, "-o", str(out)]
    if "--crop" not in args:
        argv += ["--crop", "1"]
    rc, _, err = _run(argv, capsys)
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("camval: error: ") and message in err
    assert list(tmp_path.iterdir()) == []


def test_cli_unwritable_output(tmp_path, capsys):
    base = ["lensfun", "export", "dgauss.50mm", "--crop", "1", "--apertures", "4", "-o"]
    rc, _, err = _run([*base, str(tmp_path / "missing" / "p.xml")], capsys)
    assert rc == 2 and "does not exist" in err and err.count("\n") == 1
    rc, _, err = _run([*base, str(tmp_path)], capsys)
    assert rc == 2 and "is a folder" in err
    # a "folder" that is a file: refused before any work, for every user (root too)
    afile = tmp_path / "afile"
    afile.write_text("keep")
    rc, _, err = _run([*base, str(afile / "p.xml")], capsys)
    assert rc == 2 and f"{afile} is a file, not a folder" in err and err.count("\n") == 1
    assert afile.read_text() == "keep" and [x.name for x in tmp_path.iterdir()] == ["afile"]


def test_a_write_that_fails_for_every_user_is_one_error_and_leaves_nothing(exported, tmp_path):
    _, e, _ = exported
    # a name of 255 bytes, the most a folder entry holds: its temporary file's name is
    # longer, so the write itself fails (ENAMETOOLONG), as root as for anyone
    out = tmp_path / ("p" * 251 + ".xml")
    with pytest.raises(LensfunError, match="cannot write") as exc:
        write_lensfun_xml(e, out)
    assert str(exc.value).count("\n") == 0 and "too long" in str(exc.value)
    assert list(tmp_path.iterdir()) == []
    # the same profile written where it can be: whole, and readable by lensfun
    good = write_lensfun_xml(e, tmp_path / "p.xml")
    assert [x.name for x in tmp_path.iterdir()] == ["p.xml"]
    assert _lensfun_lens(good).model == "camval test dgauss 50"


def test_a_rejected_write_leaves_no_partial_file(exported, tmp_path, monkeypatch):
    import camval.lensfun.xml_writer as ex

    _, e, _ = exported
    out = tmp_path / "keep.xml"
    out.write_text("old")

    def reject(tmp, export):
        raise LensfunError("lensfun rejects the exported profile (test)")

    monkeypatch.setattr(ex, "_validate", reject)
    with pytest.raises(LensfunError, match="rejects"):
        write_lensfun_xml(e, out)
    assert out.read_text() == "old"
    assert [x.name for x in tmp_path.iterdir()] == ["keep.xml"]


def test_an_aperture_marked_a_hair_faster_than_wide_open_is_traced_wide_open():
    lens = load_lens("dgauss.50mm")
    wide = paraxial_analysis(lens).f_number_wide_open  # f/2.0302
    e = export_profile(lens, 1.5, [0.995 * wide], [math.inf], samples=32)
    (v,) = e.vignetting
    assert v.f_number == pytest.approx(0.995 * wide) and v.traced_f_number == wide
    assert e.to_xml().count("<vignetting ") == 1
    with pytest.raises(FocusError, match="faster than"):
        export_profile(lens, 1.5, [0.98 * wide], [math.inf], samples=32)
