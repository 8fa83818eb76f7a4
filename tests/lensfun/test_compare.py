"""check-model --lensfun: a lensfun profile against the prescription.

Profiles made here from the prescription itself (fitted in the test, written as lensfun
XML, read back through liblensfun) must agree with it to their fit residual, and one
with the distortion reversed must fail; the shipped EF 50 mm patent against lensfun's
EF 50 mm f/1.8 MkII profile is a real comparison, pinned to what it measured.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from camval.cli import main
from camval.lensfun.compare import check_lensfun
from camval.optics import load_lens
from camval.trace.analysis import distortion_curve, relative_illumination

pytest.importorskip("lensfunpy", reason="pip install 'camval[lensfun]'")

LENS = "canon.ef50mm.f1.8"
HALF_SHORT_MM = 12.0  # crop 1, 3:2: half of 24 mm
HALF_DIAG_MM = 0.5 * math.hypot(36.0, 24.0)


def _xml(path, focal, *, ptlens=None, pa=None, distance_m=1000):
    cal = []
    if ptlens is not None:
        a, b, c = ptlens
        cal.append(f'<distortion model="ptlens" focal="{focal}" a="{a!r}" b="{b!r}" c="{c!r}"/>')
    if pa is not None:
        k1, k2, k3 = pa
        cal.append(
            f'<vignetting model="pa" focal="{focal}" aperture="8" distance="{distance_m}" '
            f'k1="{k1!r}" k2="{k2!r}" k3="{k3!r}"/>'
        )
    path.write_text(
        '<lensdatabase version="1"><lens><maker>camval</maker><model>fitted</model>'
        "<mount>Canon EF</mount><cropfactor>1.0</cropfactor><calibration>"
        + "".join(cal)
        + "</calibration></lens></lensdatabase>"
    )
    return path


def _ptlens_fit(focus_mm=None):
    """ptlens terms fitted to the traced mapping in lensfun's units (linear least squares)."""
    p = load_lens(LENS)
    curve = distortion_curve(p, field_deg=np.linspace(0.5, 22.9, 80), focus_mm=focus_mm)
    keep = curve.image_height_mm <= HALF_DIAG_MM
    ideal = curve.ideal_height_mm[keep]
    h = curve.image_height_mm[keep]
    # ptlens maps r_u = 1 onto itself: its rectilinear radius is scaled so that the
    # image at half the short side is undistorted (lensfun's real-focal, rarely given)
    scale = float(np.interp(HALF_SHORT_MM, h, h / ideal))
    r_u = scale * ideal / HALF_SHORT_MM
    ratio = h / (scale * ideal)
    A = np.stack([r_u**3 - 1, r_u**2 - 1, r_u - 1], axis=1)
    terms, *_ = np.linalg.lstsq(A, ratio - 1, rcond=None)
    resid_mm = np.abs(A @ terms - (ratio - 1)) * scale * ideal
    return tuple(float(t) for t in terms), float(resid_mm.max()), curve.f_eq_mm, scale


def test_a_profile_fitted_to_the_prescription_agrees_with_it(tmp_path):
    terms, resid_mm, f_eq, scale = _ptlens_fit()
    xml = _xml(tmp_path / "fit.xml", round(f_eq, 2), ptlens=terms)
    r = check_lensfun(LENS, "fitted", xml_path=xml)
    d = r.data["lensfun"]["distortion"]
    assert d["model"] == "ptlens"
    # the fit's own residual (1.2e-3 mm), sampled on other heights and with the scale
    # refitted by least squares (lensfun keeps the terms in single precision)
    assert d["max_difference_mm"] <= 2 * resid_mm + 2e-5
    assert d["focal_scale"] == pytest.approx(scale, abs=2e-5) and scale < 0.999
    assert r.passed and [c.name for c in r.comparisons][:2] == [
        "lensfun_distortion_max",
        "lensfun_distortion_rms",
    ]
    # the curve in the JSON: the prescription's own distortion, and lensfun's on it
    last = d["curve"][-1]
    assert last["image_height_mm"] == pytest.approx(HALF_DIAG_MM, rel=1e-9)
    # both against the same f_eq tan θ: they differ by the shape difference only
    for q in d["curve"][1:]:
        assert q["lensfun_pct"] == pytest.approx(
            q["prescription_pct"], abs=100 * 2 * resid_mm / q["image_height_mm"] + 1e-4
        )


def test_a_profile_with_the_distortion_reversed_fails(tmp_path):
    terms, _, f_eq, _ = _ptlens_fit()
    xml = _xml(tmp_path / "flip.xml", round(f_eq, 2), ptlens=tuple(-t for t in terms))
    r = check_lensfun(LENS, "fitted", xml_path=xml)
    by = {c.name: c for c in r.comparisons}
    assert not by["lensfun_distortion_max"].passed
    assert by["lensfun_distortion_max"].value > 0.1


def test_vignetting_fitted_to_the_relative_illumination_agrees(tmp_path):
    terms, _, f_eq, _ = _ptlens_fit()
    p = load_lens(LENS)
    ri = relative_illumination(p, heights=21, max_height_mm=HALF_DIAG_MM, f_number=8.0)
    r2 = (ri.image_height_mm / HALF_DIAG_MM) ** 2
    k, *_ = np.linalg.lstsq(
        np.stack([r2, r2**2, r2**3], 1), ri.relative_illumination - 1, rcond=None
    )
    xml = _xml(tmp_path / "vig.xml", round(f_eq, 2), ptlens=terms, pa=tuple(float(x) for x in k))
    r = check_lensfun(LENS, "fitted", xml_path=xml)
    (v,) = r.data["lensfun"]["vignetting"]
    assert v["f_number"] == 8.0 and v["distance_m"] == 1000.0
    assert v["max_difference"] < 0.005
    by = {c.name: c for c in r.comparisons}
    assert by["lensfun_vignetting_f8_1000m"].passed


def test_the_ef50_patent_against_lensfuns_ef50_profile():
    """JP S62-087922 Ex. 1 against lensfun's EF 50 mm f/1.8 MkII (same optics), full frame.

    Measured: distortion shape 0.014 mm max / 0.008 mm RMS after a focal scale of
    0.9953; falloff at f/8 0.05 from the traced RI, at f/1.8 0.21 (lensfun darker at
    the corner: 0.23 against 0.42; the patent gives no clear apertures, the file's are
    estimates, and a camera adds its sensor's angular response).
    """
    r = check_lensfun(LENS, "Canon EF 50mm f/1.8 MkII", crop_factor=1.0)
    d = r.data["lensfun"]["distortion"]
    assert d["max_difference_mm"] < 0.03
    assert 0.99 < d["focal_scale"] < 1.0
    vig = {v["f_number"]: v["max_difference"] for v in r.data["lensfun"]["vignetting"]}
    assert vig[8.0] < 0.08 < vig[min(vig)]
    # wide open the file's estimated apertures leave the falloff uncertain by more
    # than the difference's margin: inconclusive; at f/8 they do not matter: pass
    by = {c.name: c for c in r.comparisons}
    wide, f8 = by["lensfun_vignetting_f1.8_1000m"], by["lensfun_vignetting_f8_1000m"]
    assert wide.verdict == "inconclusive" and wide.value - wide.tolerance < 3 * wide.noise_sigma
    assert f8.verdict == "pass" and f8.noise_sigma < f8.tolerance / 3
    # the same apertures taken as the design's: the difference is a failure
    exact = replace(load_lens(LENS), semi_diameter_rel_sigma=0.0, estimates_reason="")
    r = check_lensfun(exact, "Canon EF 50mm f/1.8 MkII", crop_factor=1.0, f_number=1.8)
    assert {c.verdict for c in r.comparisons if "vignetting" in c.name} == {"fail"}
    assert r.data["lensfun"]["tca"]["red"]["wavelength_nm"] == pytest.approx(656.2725)


def test_cli_check_model_lensfun(capsys, tmp_path):
    code = main(
        [
            "check-model",
            LENS,
            "--lensfun",
            "Canon EF 50mm f/1.8 MkII",
            "--crop",
            "1",
            "--f-number",
            "8",
            "--json",
        ]
    )
    doc = json.loads(capsys.readouterr().out)
    assert code == 0 and doc["passed"]
    assert {"lens", "crop_factor", "distortion", "vignetting", "tca"} <= set(doc["lensfun"])
    assert {"model", "focal_scale", "max_difference_mm", "rms_difference_mm", "curve"} <= set(
        doc["lensfun"]["distortion"]
    )
    (v,) = {(x["f_number"], x["distance_m"]) for x in doc["lensfun"]["vignetting"]} - {(8.0, 10.0)}
    assert v[0] == 8.0
    # wide open, the falloff differs by 0.21 > 0.1, within 3σ of what the file's
    # estimated clear apertures leave uncertain: inconclusive, exit 3
    assert (
        main(
            [
                "check-model",
                LENS,
                "--lensfun",
                "Canon EF 50mm f/1.8 MkII",
                "--crop",
                "1",
                "--f-number",
                "1.8",
                "-o",
                str(tmp_path / "rep"),
            ]
        )
        == 3
    )
    assert (tmp_path / "rep" / "junit.xml").is_file()
    report = json.loads((tmp_path / "rep" / "report.json").read_text())
    (wide,) = [c for c in report["comparisons"] if c["name"] == "lensfun_vignetting_f1.8_1000m"]
    assert wide["verdict"] == "inconclusive" and wide["sigma"] > 0.1 / 3
    assert "estimates" in wide["detail"] and report["verdict"] == "inconclusive"
    capsys.readouterr()
    # an unknown lens: one line naming the closest, exit 2
    assert main(["check-model", LENS, "--lensfun", "Canon EF 50mm f/1.9"]) == 2
    err = capsys.readouterr().err
    assert "closest: Canon EF 50mm f/1.8" in err and "Traceback" not in err
    # a zoom needs its focal length
    assert main(["check-model", LENS, "--lensfun", "Canon EF 24-105mm f/4L IS USM"]) == 2
    assert "--focal" in capsys.readouterr().err


def test_an_exported_profile_passes_check_model_on_its_own_lens(tmp_path):
    """lensfun export, then check-model --lensfun-xml of the same lens: the loop closes."""
    import xml.etree.ElementTree as ET

    from camval.lensfun.export import export_profile, write_lensfun_xml

    out = write_lensfun_xml(
        export_profile("dgauss.50mm", 1.0, [4.0, 8.0], [math.inf]), tmp_path / "dg.xml"
    )
    model = ET.parse(out).getroot().find("lens").findtext("model")
    r = check_lensfun("dgauss.50mm", model, xml_path=out)
    by = {c.name: c for c in r.comparisons}
    assert r.passed, {n: c.value for n, c in by.items() if not c.passed}
    # the export's ptlens fit at infinity is 0.4 um; the comparison refits the scale
    assert by["lensfun_distortion_max"].value < 0.002
    assert all(c.value < 0.02 for n, c in by.items() if n.startswith("lensfun_vignetting"))


def test_distance_m_sets_the_focus_of_every_comparison(tmp_path, capsys):
    """--distance-m 0.45: a profile of the prescription focused at 450 mm agrees with it.

    Its ptlens terms are fitted to the chief rays traced at 450 mm and its falloff to
    the relative illumination there (the optics API directly). Focused at 450 mm the
    lens distorts by -2.32 % at 21.6 mm image height against -1.79 % at infinity, its
    f_eq is 58.76 mm (51.57 at infinity), and the RI at f/8 in the corner is 0.854
    (0.804 at infinity): a run that ignored --distance-m, or read it as millimetres,
    compares another setting and says so in the numbers below.
    """
    focus_mm = 450.0
    p = load_lens(LENS)
    terms, resid_mm, _, scale = _ptlens_fit(focus_mm)
    ri = relative_illumination(
        p, heights=21, max_height_mm=HALF_DIAG_MM, f_number=8.0, focus_mm=focus_mm
    )
    r2 = (ri.image_height_mm / HALF_DIAG_MM) ** 2
    k, *_ = np.linalg.lstsq(
        np.stack([r2, r2**2, r2**3], 1), ri.relative_illumination - 1, rcond=None
    )
    focal = round(distortion_curve(p, field_deg=[1.0]).f_eq_mm, 2)  # 51.57: the lens's own
    pa = tuple(float(x) for x in k)
    xml = _xml(tmp_path / "near.xml", focal, ptlens=terms, pa=pa, distance_m=0.45)
    out = tmp_path / "rep"
    argv = ["check-model", LENS, "--lensfun", "fitted", "--lensfun-xml", str(xml)]
    code = main([*argv, "--distance-m", "0.45", "--json", "-o", str(out)])
    doc = json.loads(capsys.readouterr().out)
    assert code == 0 and doc["passed"]
    settings = json.loads((out / "report.json").read_text())["lenses"][0]["settings"]
    near = distortion_curve(p, field_deg=np.linspace(0.0, 24.0, 481), focus_mm=focus_mm)
    far = distortion_curve(p, field_deg=np.linspace(0.0, 24.0, 481))
    assert settings["focus_mm"] == focus_mm
    assert settings["f_eq_mm"] == pytest.approx(near.f_eq_mm, rel=1e-12)
    assert near.f_eq_mm > far.f_eq_mm + 7.0  # 58.76 against 51.57 mm
    # the prescription's distortion in the report is the lens's at 450 mm
    d = doc["lensfun"]["distortion"]
    heights = np.array([q["image_height_mm"] for q in d["curve"][1:]])
    reported = np.array([q["prescription_pct"] for q in d["curve"][1:]])

    def pct(c):
        h = c.image_height_mm[1:]
        return np.interp(heights, h, 100 * (h / c.ideal_height_mm[1:] - 1))

    assert np.abs(reported - pct(near)).max() < 1e-4  # measured 2.1e-5 %
    assert np.abs(pct(near) - pct(far)).max() > 0.4  # 0.53 % apart at the corner
    # the profile made at 450 mm matches there to its fit residual (1.3e-3 mm, the
    # fit's 1.2e-3 mm)
    assert d["max_difference_mm"] <= 2 * resid_mm + 2e-5
    assert d["focal_scale"] == pytest.approx(scale, abs=2e-5)
    # the falloff comparison at that distance, against the RI traced at 450 mm
    (v,) = doc["lensfun"]["vignetting"]
    assert (v["f_number"], v["distance_m"]) == (8.0, 0.45)
    assert v["max_difference"] < 0.003  # measured 0.0013
    corner = relative_illumination(p, heights=2, max_height_mm=HALF_DIAG_MM, f_number=8.0)
    assert ri.relative_illumination[-1] - corner.relative_illumination[-1] > 0.04  # 0.050
