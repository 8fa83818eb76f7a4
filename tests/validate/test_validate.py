"""camval validate, check-model and the reports."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

from camval.cli import main
from camval.report.writer import build_report, write_report
from camval.trace.system import from_paraxial
from camval.validate.run import check_model, validate
from camval.validate.tolerances import DEFAULT_TOLERANCES

SCHEMA = Path(__file__).resolve().parents[2] / "camval" / "report" / "schema.json"


# Quality of the default double-Gauss run (seed 0), measured with issue 13's detector:
# fx 0.009 %, fy 0.001 %, principal point 0.40 px, mapping max 1.23 / RMS 0.30 px,
# projection max 1.40 / RMS 0.22 px, reprojection 0.095 px, non-centrality 0.052 px,
# falloff 0.0021 (with the previous detector: mapping max 0.44 / RMS 0.098, projection
# 0.85 / 0.23, reprojection 0.12). A 0.4 % focal bias (fx, fy x or / 1.004; 0.4 % of
# the 800 px half diagonal is 3.2 px) gives focal 0.39-0.46 %, mapping max 2.8-3.6 /
# RMS 1.7-1.9 px, projection max 2.7-4.0 / RMS 1.7-2.1 px: each bound is above the
# measured value and below those.
DEFAULT_QUALITY = {
    "focal_length_fx": 0.2,  # %; the calibration's std of fx is 0.053 %
    "focal_length_fy": 0.2,
    # std of (cx, cy) is (3.0, 1.9) px and a focal bias leaves it: 5 px, without the
    # 3-std widening
    "principal_point": 5.0,
    "distortion_mapping_max": 2.0,
    "distortion_mapping_rms": 0.6,
    "projection_difference_max": 2.0,
    "projection_difference_rms": 0.6,
    "reprojection_rms": 0.25,  # corner noise (a focal bias is absorbed by fx)
    "non_centrality": 0.15,  # from the prescription and the poses alone
    "falloff_vs_relative_illumination": 0.006,
}


@pytest.fixture(scope="module")
def dgauss_default():
    """The README's main job: the shipped double-Gauss with the default settings."""
    return validate("dgauss.50mm")


@pytest.mark.slow
def test_double_gauss_passes_with_defaults(dgauss_default):
    r = dgauss_default
    # the measured quality, from the report's dict, before the verdict: passing the
    # tolerances is not enough (a 0.4 % focal bias passes focal_length at 0.5 %)
    value = {c["name"]: c["value"] for c in r.as_dict()["comparisons"]}
    assert None not in value.values(), value  # None: not finite
    worse = {n: value[n] for n, b in DEFAULT_QUALITY.items() if not value[n] <= b}
    assert not worse, worse
    # nothing fails; a comparison the views cannot resolve (σ over a third of its
    # tolerance) is inconclusive and says so, and every other one passes
    verdicts = {c.name: c.verdict for c in r.comparisons}
    assert "fail" not in verdicts.values(), verdicts
    for c in r.comparisons:
        resolved = c.noise_sigma is None or c.noise_sigma <= c.tolerance / 3
        assert c.verdict == ("pass" if resolved else "inconclusive"), (c.name, c.detail)
    assert r.verdict == ("pass" if set(verdicts.values()) == {"pass"} else "inconclusive")
    # the designed board and views resolve every comparison: the 9 x 6 board's
    # views leave the principal point unresolved (σ 1 px with 40 of them)
    assert r.verdict == "pass", {c.name: c.detail for c in r.comparisons if not c.passed}
    assert (r.settings["target"], r.settings["board_fill"]) == ("checkerboard_21x14_20mm", 0.8)
    names = {c.name for c in r.comparisons}
    assert {
        "focal_length_fx",
        "focal_length_fy",
        "principal_point",
        "distortion_mapping_max",
        "projection_difference_rms",
        "falloff_vs_relative_illumination",
        "reprojection_rms",
        "non_centrality",
    } <= names
    assert r.settings["camera_model"] == "pinhole5"
    # calibration noise sets none of its limits: its 3 sigma is under each tolerance
    by = {c.name: c for c in r.comparisons}
    for name in ("distortion_mapping_max", "distortion_mapping_rms", "projection_difference_rms"):
        assert 0 < by[name].noise_sigma < DEFAULT_TOLERANCES[f"{name}_px"][0] / 3, name
        assert by[name].tolerance == DEFAULT_TOLERANCES[f"{name}_px"][0]


@pytest.mark.slow
def test_telephoto_resolves_all_but_its_principal_point():
    """A 3° field: the principal point is nearly a rotation of the camera; the rest resolves."""
    r = validate("telephoto.250mm")
    by = {c.name: c for c in r.comparisons}
    assert not [n for n, c in by.items() if c.verdict == "fail"]
    assert r.verdict == "inconclusive" and r.exit_code == 3
    assert (r.settings["target"], r.settings["board_fill"]) == ("checkerboard_21x14_20mm", 0.8)
    pp = by["principal_point"]
    # the tolerance as asked; σ over a third of it: inconclusive, with what would resolve it
    assert pp.tolerance == DEFAULT_TOLERANCES["principal_point_px"][0]
    assert pp.noise_sigma > pp.tolerance / 3 and pp.verdict == "inconclusive", pp.detail
    assert "view design: predicted σ" in pp.detail and "views to resolve" in pp.detail
    assert all(c.verdict == "pass" for n, c in by.items() if n != "principal_point"), {
        n: c.detail for n, c in by.items() if not c.passed
    }
    f_px = r.settings["f_eq_mm"] / r.settings["pixel_pitch_mm"]
    corner_px = 0.5 * math.hypot(*r.settings["image_size"])
    fx_sigma_px = by["focal_length_fx"].noise_sigma / 100 * f_px
    # the mapping's spread at the corner is at least the focal length's share of it
    assert by["distortion_mapping_max"].noise_sigma >= 0.9 * fx_sigma_px * corner_px / f_px
    # and the σ is what these views and this noise give, not overstated: the view
    # design's prediction for the same poses (its own Jacobian, at the camera that
    # holds the lens), scaled from its assumed corner noise to the residuals' (per axis)
    plan = r.settings["view_plan"]
    noise_px = r.settings["calibration"]["rms_px"] / math.sqrt(2)
    for p in plan["predicted"]:
        if p["name"] in ("focal_length_fx", "distortion_mapping_rms", "projection_difference_rms"):
            expected = p["sigma"] * noise_px / plan["corner_noise_px"]
            assert by[p["name"]].noise_sigma == pytest.approx(expected, rel=0.15), p["name"]


@pytest.mark.slow
def test_report_files(dgauss_default, tmp_path):
    import jsonschema

    out = write_report(
        build_report([dgauss_default], command=["camval", "validate", "dgauss.50mm"]),
        tmp_path / "rep",
    )
    report = json.loads((out / "report.json").read_text())
    jsonschema.validate(report, json.loads(SCHEMA.read_text()))
    assert report["verdict"] == dgauss_default.verdict != "fail"
    assert report["passed"] is (report["verdict"] == "pass")
    assert report["lenses"][0]["settings"]["lens"]["sha256"]
    junit = ET.parse(out / "junit.xml").getroot()
    suite = junit.find("testsuite")
    assert suite.get("name") == "dgauss.50mm"
    assert (
        len(suite.findall("testcase")) == len(report["comparisons"])
        and suite.get("failures") == "0"
    )
    html = (out / "index.html").read_text()
    assert html.count("data:image/png;base64,") >= 5  # lens drawing + four plots
    assert "Projection difference" in html and "Falloff" in html
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    # camval report re-renders the HTML from the JSON alone
    (out / "index.html").unlink()
    assert main(["report", str(out / "report.json")]) == 0
    assert (out / "index.html").read_text().count("data:image/png;base64,") >= 5


def test_report_files_of_a_small_run(tmp_path):
    """The report files of a small validation (the default one is the slow lane's)."""
    import jsonschema

    r = validate("dgauss.50mm", size=(320, 240), pixel_um=80.0, poses=6, spp=4, f_number=5.6)
    out = write_report(
        build_report([r], command=["camval", "validate", "dgauss.50mm"]), tmp_path / "rep"
    )
    report = json.loads((out / "report.json").read_text())
    jsonschema.validate(report, json.loads(SCHEMA.read_text()))
    verdicts = [c["verdict"] for c in report["comparisons"]]
    assert report["passed"] is (set(verdicts) == {"pass"})
    assert report["verdict"] == r.verdict == report["lenses"][0]["verdict"]
    # the small run's views cannot resolve everything: some comparisons say so, and
    # how many views of this design would (sigma falls as 1 / sqrt(views))
    assert "inconclusive" in verdicts
    views = sum(v["found"] for v in r.settings["calibration"]["views"])
    unresolved = [
        c for c in report["comparisons"] if c["sigma"] and c["sigma"] > c["tolerance"] / 3
    ]
    assert unresolved
    for c in unresolved:
        if c["name"] == "falloff_vs_relative_illumination":
            # the flat field's noise: more light, not more views, resolves it
            factor = math.ceil((3 * c["sigma"] / c["tolerance"]) ** 2)
            assert f"about {factor} flat fields like this one averaged" in c["detail"], c
            continue
        needed = math.ceil(views * (3 * c["sigma"] / c["tolerance"]) ** 2)
        assert f"about {needed} views of this design would resolve it" in c["detail"], c
    for c in report["comparisons"]:
        assert c["passed"] is (c["verdict"] == "pass")
        asked = {"focal_length_fx": "focal_length_pct", "focal_length_fy": "focal_length_pct"}
        asked["falloff_vs_relative_illumination"] = "falloff_max_abs"
        key = asked.get(c["name"], f"{c['name']}_px")
        assert c["tolerance"] == r.settings["tolerances"][key]  # as asked, never raised
    suite = ET.parse(out / "junit.xml").getroot().find("testsuite")
    assert suite.get("name") == "dgauss.50mm"
    assert len(suite.findall("testcase")) == len(report["comparisons"])
    assert suite.get("failures") == str(verdicts.count("fail"))
    assert suite.get("skipped") == str(verdicts.count("inconclusive"))
    skipped = [t.get("name") for t in suite.findall("testcase") if t.find("skipped") is not None]
    assert skipped == [c["name"] for c in report["comparisons"] if c["verdict"] == "inconclusive"]
    html = (out / "index.html").read_text()
    assert html.count("data:image/png;base64,") >= 5  # lens drawing + four plots
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    (out / "index.html").unlink()
    assert main(["report", str(out / "report.json")]) == 0
    assert (out / "index.html").read_text().count("data:image/png;base64,") >= 5


def claimed_yaml(path, K, dist, size, pitch_mm):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", size[0])
    fs.write("image_height", size[1])
    fs.write("camera_matrix", np.asarray(K, float))
    fs.write("distortion_coefficients", np.asarray(dist, float).reshape(1, -1))
    fs.write("pixel_pitch_mm", pitch_mm)
    fs.release()
    return path


@pytest.mark.slow
def test_check_model_names_the_failing_comparison(dgauss_default, tmp_path):
    # a claimed model as a simulator would hold it: the calibrated focal lengths and
    # distortion, with the principal point on the axis
    cal = dgauss_default.settings["calibration"]
    K, dist = np.array(cal["camera_matrix"]), np.array(cal["dist"])
    size, pitch = tuple(cal["image_size"]), dgauss_default.settings["pixel_pitch_mm"]
    K[0, 2], K[1, 2] = (size[0] - 1) / 2, (size[1] - 1) / 2
    focus = dgauss_default.settings["focus_mm"]
    # a calibrated model carries its calibration's noise (mapping max ~0.5 px here):
    # held to validate's tolerances, which budget for it, not to check-model's own

    budget = tmp_path / "validate_tolerances.toml"
    budget.write_text(
        "[tolerances]\n" + "".join(f"{k} = {v[0]}\n" for k, v in DEFAULT_TOLERANCES.items())
    )
    good = check_model(
        "dgauss.50mm",
        claimed_yaml(tmp_path / "good.yaml", K, dist, size, pitch),
        focus_mm=focus,
        tolerances=budget,
    )
    assert good.passed, [c.name for c in good.comparisons if not c.passed]
    long = K.copy()
    long[0, 0] *= 1.01
    long[1, 1] *= 1.01
    bad = check_model(
        "dgauss.50mm",
        claimed_yaml(tmp_path / "focal.yaml", long, dist, size, pitch),
        focus_mm=focus,
    )
    failed = {c.name for c in bad.comparisons if not c.passed}
    assert not bad.passed and {"focal_length_fx", "focal_length_fy"} <= failed
    flipped = check_model(
        "dgauss.50mm", claimed_yaml(tmp_path / "sign.yaml", K, -dist, size, pitch), focus_mm=focus
    )
    failed = {c.name for c in flipped.comparisons if not c.passed}
    assert not flipped.passed and "distortion_mapping_max" in failed
    assert "focal_length_fx" not in failed
    # the CLI: exit 1 on a failed check, exit 2 on a bad file, JSON on request
    assert (
        main(
            [
                "check-model",
                "dgauss.50mm",
                "--claimed",
                str(tmp_path / "focal.yaml"),
                "--focus-mm",
                str(focus),
            ]
        )
        == 1
    )
    assert main(["check-model", "dgauss.50mm", "--claimed", str(tmp_path / "missing.yaml")]) == 2


# check-model's documented default tolerances (camval/validate/tolerances.py, README):
# its own, tighter than validate's (it calibrates nothing, so carries no calibration noise)
CHECK_TOLERANCES = {
    "focal_length_fx": 0.1,
    "focal_length_fy": 0.1,
    "principal_point": 2.0,
    "distortion_mapping_max": 0.5,
    "distortion_mapping_rms": 0.2,
    "projection_difference_max": 0.5,
    "projection_difference_rms": 0.2,
}


def test_check_model_tolerances_hold_at_their_edges(tmp_path):
    """Claimed models at 0.7x and 1.3x of each tolerance, their values known in closed form.

    A tolerance off by a factor 2, or held against the wrong quantity, fails here; the
    controls above sit at about twice the tolerance.
    """
    from camval.optics.library import load_lens
    from camval.optics.paraxial import paraxial_analysis
    from camval.sensor.spec import SensorModel
    from camval.trace.mapping import lens_truth

    # check-model's truth (infinity focus), and a pinhole5 model fitted to its chief-ray
    # mapping with f = f_eq / pitch and the principal point on the axis
    w, h, pitch = 1280, 960, 0.02
    p = load_lens("dgauss.50mm")
    sensor = SensorModel(width_px=w, height_px=h, pixel_pitch_um=1000 * pitch)
    truth = lens_truth(from_paraxial(p, paraxial_analysis(p, focus_mm=None, f_number=None)), sensor)
    f, (cu, cv) = truth.f_eq_px, truth.principal_point_px
    keep = (truth.height_px <= 800) & (truth.field_rad > 0)
    t, r_true = np.tan(truth.field_rad[keep]), truth.height_px[keep]
    k = np.linalg.lstsq(f * np.stack([t**3, t**5, t**7], -1), r_true - f * t, rcond=None)[0]
    fit = f * t * (1 + k[0] * t**2 + k[1] * t**4 + k[2] * t**6)
    assert np.abs(fit - r_true).max() < 1e-3  # px: the base model is the truth
    dist = [k[0], k[1], 0.0, 0.0, k[2]]

    def check(name, sx=1.0, sy=1.0, dpp=0.0):
        # focal lengths scaled by sx, sy; principal point moved dpp px along (0.6, 0.8)
        K = np.array([[f * sx, 0, cu + 0.6 * dpp], [0, f * sy, cv + 0.8 * dpp], [0, 0, 1]])
        r = check_model(
            "dgauss.50mm", claimed_yaml(tmp_path / f"{name}.yaml", K, dist, (w, h), pitch)
        )
        comps = {c.name: c for c in r.comparisons}
        assert {n: c.tolerance for n, c in comps.items()} == CHECK_TOLERANCES
        return r, comps

    def at(c, expected, q, rel=1e-6):
        assert c.value == pytest.approx(expected, rel=rel, abs=1e-9), c
        assert c.passed == (q < 1), c

    # fx out and fy in, then the reverse (an axis mixed up fails); the principal point
    # along a diagonal (a distance from one coordinate alone fails)
    f_pct, pp_px = CHECK_TOLERANCES["focal_length_fx"], CHECK_TOLERANCES["principal_point"]
    for q_x, q_y, q_pp in ((1.3, 0.7, 1.3), (0.7, 1.3, 0.7)):
        _, c = check(f"focal{q_x}", 1 + q_x * f_pct / 100, 1 + q_y * f_pct / 100, q_pp * pp_px)
        at(c["focal_length_fx"], q_x * f_pct, q_x)
        at(c["focal_length_fy"], q_y * f_pct, q_y)
        at(c["principal_point"], q_pp * pp_px, q_pp)
    # issue 13: a focal length 0.2 % off, or a mapping 1 px off at the sensor corner,
    # fails check-model at its defaults
    r, c = check("focal0.2pct", 1.002, 1.002)
    assert not r.passed and not c["focal_length_fx"].passed
    r, c = check("corner1px", 1 + 1.0 / 800, 1 + 1.0 / 800)
    assert not r.passed and not c["distortion_mapping_max"].passed
    # a focal scale s moves every pixel radially by s times its radius, which no rotation
    # takes back: max s x 799.3 px at the grid's corner, RMS s x 461.5 px over the sensor;
    # the mapping out to the 800 px half diagonal: max s x 800, RMS s x 800 / sqrt(3).
    # 5 %: the comparisons' own sampling (grid, field angles) against these continua
    corner = np.hypot((w - 1) / 2, (h - 1) / 2)
    rms_radius = np.sqrt(((w - 1) ** 2 + (h - 1) ** 2) / 12)
    p_max, p_rms = (
        CHECK_TOLERANCES["projection_difference_max"],
        CHECK_TOLERANCES["projection_difference_rms"],
    )
    for q in (0.7, 1.3):
        s = q * p_max / corner
        _, c = check(f"max{q}", 1 + s, 1 + s)
        at(c["projection_difference_max"], q * p_max, q, rel=0.05)
        at(c["distortion_mapping_max"], s * 800, q, rel=0.05)
        s = q * p_rms / rms_radius
        r, c = check(f"rms{q}", 1 + s, 1 + s)
        at(c["projection_difference_rms"], q * p_rms, q, rel=0.05)
        at(c["distortion_mapping_rms"], s * 800 / np.sqrt(3), q, rel=0.05)
        # the RMS controls keep the maxima in: at 0.7x the whole model passes
        assert c["projection_difference_max"].passed and c["distortion_mapping_max"].passed
        assert r.passed == (q < 1)


@pytest.mark.slow
def test_fisheye_with_a_pinhole_model_fails():
    r = validate(
        "fisheye.10mm", size=(640, 480), pixel_um=40.0, camera_model="pinhole5", poses=10, spp=8
    )
    assert not r.passed
    failed = {c.name for c in r.comparisons if not c.passed}
    assert {"distortion_mapping_max", "projection_difference_max"} <= failed


@pytest.mark.slow
def test_fisheye_with_auto_fails_nothing_and_leaves_its_focal_length_undecided():
    """The shipped fisheye with the defaults: auto picks the angle-based model and the large board.

    Its entrance pupil moves 3.3 mm over the field, and boards at 0.6-0.9 m bias a
    central model's focal length by 0.18 %: within the 0.5 % tolerance, but more
    than a third of it, so its focal lengths are inconclusive and say why.
    """
    r = validate("fisheye.10mm")
    by = {c.name: c for c in r.comparisons}
    undecided = {n for n, c in by.items() if c.verdict != "pass"}
    assert undecided == {"focal_length_fx", "focal_length_fy"}, undecided
    for name in undecided:
        c = by[name]
        assert c.verdict == "inconclusive" and c.value <= c.tolerance
        assert "boards' spread in distance alone" in c.detail
    assert r.settings["camera_model"] == "fisheye"
    # the 20 mm board's squares would image at 20 px where a central model holds
    assert r.settings["target"] == "checkerboard_9x6_60mm"
    value = {c.name: c.value for c in r.comparisons}
    assert value["non_centrality"] <= 0.8
    # boards reach the image circle: the mapping is compared out to 74°
    assert max(r.data["distortion"]["field_deg"]) > 70.0


@pytest.mark.slow
def test_validate_with_the_auto_model_records_its_choice(tmp_path, capsys):
    r = validate(
        "wide.22mm",
        model="auto",
        tolerance_px=3.0,
        size=(640, 480),
        pixel_um=40.0,
        poses=8,
        spp=8,
    )
    choice = r.settings["model_choice"]
    assert r.settings["model"] == choice["model"] != "geometric"
    assert [q["model"] for q in choice["predictions"]][-1] == "spectral"
    assert choice["reason"].startswith(choice["model"])
    # the samples the choice was made for are the ones rendered (auto never lowers them)
    assert r.settings["spp"] == choice["spp"] >= choice["requested_spp"] == 8
    # the report's JSON holds it (no NaN) and its page shows every rung's prediction
    out = write_report(build_report([r], command=["camval", "validate"]), tmp_path / "rep")
    assert json.loads((out / "report.json").read_text())["lenses"][0]["settings"]["model_choice"]
    page = (out / "index.html").read_text()
    assert "Lens model (auto)" in page and all(q["model"] in page for q in choice["predictions"])
    args = ["validate", "wide.22mm", "--size", "64x48", "--pixel-um", "400", "-o", str(tmp_path)]
    assert main([*args, "--model", "auto"]) == 2
    assert "--tolerance-px" in capsys.readouterr().err


def test_top_level_python_api(tmp_path):
    import camval
    from camval.validate.run import LensValidation

    # camval.validate(...) is the validate function; its submodules stay importable
    assert callable(camval.validate) and camval.validate.run.validate is validate
    with pytest.raises(camval.CamvalError, match="no such file"):
        camval.validate("no-such-lens")
    claimed = tmp_path / "claimed.yaml"
    fs = cv2.FileStorage(str(claimed), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 1280)
    fs.write("image_height", 960)
    fs.write("camera_matrix", np.array([[2600.0, 0, 639.5], [0, 2600.0, 479.5], [0, 0, 1]]))
    fs.write("distortion_coefficients", np.zeros(5))
    fs.release()
    r = camval.check_model("dgauss.50mm", claimed, pixel_um=20.0)
    assert isinstance(r, LensValidation) and not r.passed


def test_the_cli_exit_code_and_marks_follow_the_verdicts(tmp_path, capsys):
    args = ["--size", "320x240", "--pixel-um", "80", "--poses", "6", "--spp", "4"]
    code = main(["validate", "dgauss.50mm", *args, "--f-number", "5.6", "-o", str(tmp_path / "r")])
    out = capsys.readouterr().out
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    assert code == {"pass": 0, "fail": 1, "inconclusive": 3}[report["verdict"]]
    word = {"pass": "PASSED", "fail": "FAILED", "inconclusive": "INCONCLUSIVE"}
    assert f"dgauss.50mm: {word[report['verdict']]}" in out
    marks = {"pass": "ok  ", "fail": "FAIL", "inconclusive": "??  "}
    for c in report["comparisons"]:
        assert f"  {marks[c['verdict']]} {c['name']}" in out, c["name"]
