"""camval validate, check-model and the reports."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

from camval.cli import main
from camval.report.writer import build_report, write_report
from camval.validate.run import check_model, validate

SCHEMA = Path(__file__).resolve().parents[2] / "camval" / "report" / "schema.json"


@pytest.fixture(scope="module")
def dgauss_default():
    """The README's main job: the shipped double-Gauss with the default settings."""
    return validate("dgauss.50mm")


def test_double_gauss_passes_with_defaults(dgauss_default):
    r = dgauss_default
    failed = [c.name for c in r.comparisons if not c.passed]
    assert r.passed, failed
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


def test_report_files(dgauss_default, tmp_path):
    import jsonschema

    out = write_report(
        build_report([dgauss_default], command=["camval", "validate", "dgauss.50mm"]),
        tmp_path / "rep",
    )
    report = json.loads((out / "report.json").read_text())
    jsonschema.validate(report, json.loads(SCHEMA.read_text()))
    assert report["passed"] is True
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


def claimed_yaml(path, K, dist, size, pitch_mm):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", size[0])
    fs.write("image_height", size[1])
    fs.write("camera_matrix", np.asarray(K, float))
    fs.write("distortion_coefficients", np.asarray(dist, float).reshape(1, -1))
    fs.write("pixel_pitch_mm", pitch_mm)
    fs.release()
    return path


def test_check_model_names_the_failing_comparison(dgauss_default, tmp_path):
    # a claimed model as a simulator would hold it: the calibrated focal lengths and
    # distortion, with the principal point on the axis
    cal = dgauss_default.settings["calibration"]
    K, dist = np.array(cal["camera_matrix"]), np.array(cal["dist"])
    size, pitch = tuple(cal["image_size"]), dgauss_default.settings["pixel_pitch_mm"]
    K[0, 2], K[1, 2] = (size[0] - 1) / 2, (size[1] - 1) / 2
    focus = dgauss_default.settings["focus_mm"]
    good = check_model(
        "dgauss.50mm", claimed_yaml(tmp_path / "good.yaml", K, dist, size, pitch), focus_mm=focus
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


def test_fisheye_with_a_pinhole_model_fails():
    r = validate(
        "fisheye.10mm", size=(640, 480), pixel_um=40.0, camera_model="pinhole5", poses=10, spp=8
    )
    assert not r.passed
    failed = {c.name for c in r.comparisons if not c.passed}
    assert {"distortion_mapping_max", "projection_difference_max"} <= failed


def test_fisheye_passes_with_auto():
    """The shipped fisheye with the defaults: auto picks the angle-based model and the large board."""
    r = validate("fisheye.10mm")
    failed = {c.name: c.value for c in r.comparisons if not c.passed}
    assert r.passed, failed
    assert r.settings["camera_model"] == "fisheye"
    # the 20 mm board's squares would image at 20 px where a central model holds
    assert r.settings["target"] == "checkerboard_9x6_60mm"
    value = {c.name: c.value for c in r.comparisons}
    assert value["non_centrality"] <= 0.8
    # boards reach the image circle: the mapping is compared out to 74°
    assert max(r.data["distortion"]["field_deg"]) > 70.0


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
