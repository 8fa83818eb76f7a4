"""camval.compare_real and camval compare-real on real photographs (the LifeCam set).

The reference is plain OpenCV, computed here: findChessboardCornersSB with
CALIB_CB_ACCURACY and calibrateCamera on the same images (tests/data/real-captures/SOURCES.md).
"""

from __future__ import annotations

import json
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

import camval
from camval.cli import main
from tests.conftest import REAL_CAPTURES, ROOT

SCHEMA = ROOT / "camval" / "report" / "schema.json"
BOARD = (10, 10)  # inner corners (SOURCES.md)
SQUARE_MM = 25.4
# the webcam's prescription is unknown: hold it against the double-Gauss at a pitch that
# puts its focal length (2517.9 px at 20 um) near the webcam's 709 px; the lens comparisons
# are not expected to pass, the calibration is what is checked
LENS, PIXEL_UM = "dgauss.50mm", 71.0
CLI_IMAGES = ("img0.png", "img1.png", "img2.png", "img3.png")


def board_toml(path: Path, inner=BOARD) -> Path:
    path.write_text(
        'schema = "camval.target/1"\nkind = "checkerboard"\n'
        f"inner_corners = [{inner[0]}, {inner[1]}]\nsquare_size_mm = {SQUARE_MM}\n"
    )
    return path


@pytest.fixture(scope="module")
def checkerboard_dir() -> Path:
    d = REAL_CAPTURES / "lifecam-checkerboard-640x480"
    assert len(list(d.glob("*.png"))) == 14, d
    return d


@pytest.fixture(scope="module")
def board(tmp_path_factory) -> Path:
    return board_toml(tmp_path_factory.mktemp("board") / "lifecam_10x10.toml")


@pytest.fixture(scope="module")
def real(checkerboard_dir, board):
    images = sorted(checkerboard_dir.glob("*.png"))
    return camval.compare_real(
        LENS, images, target=board, pixel_um=PIXEL_UM, camera_model="pinhole5"
    )


@pytest.fixture(scope="module")
def plain(checkerboard_dir):
    """Plain OpenCV, independent of camval: its own reading, finder flags and calibration."""
    obj = np.zeros((BOARD[0] * BOARD[1], 3), np.float32)
    obj[:, :2] = np.mgrid[0 : BOARD[0], 0 : BOARD[1]].T.reshape(-1, 2) * SQUARE_MM
    found = {}
    for f in sorted(checkerboard_dir.glob("*.png")):
        gray = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        ok, corners = cv2.findChessboardCornersSB(gray, BOARD, flags=cv2.CALIB_CB_ACCURACY)
        if ok:
            found[f.name] = corners
    rms, K, dist, _, _ = cv2.calibrateCamera(
        [obj] * len(found), list(found.values()), gray.shape[::-1], None, None
    )
    return {"found": found, "rms": rms, "K": K, "dist": dist.ravel(), "obj": obj}


def test_compare_real_calibration_against_plain_opencv(real, plain):
    cal = real.settings["calibration"]
    views = {v["image"]: v for v in cal["views"]}
    assert len(views) == 14 and real.settings["image_size"] == [640, 480]
    # plain OpenCV finds every board (SOURCES.md: 14 of 14, RMS 0.220 px, fx 709.3)
    assert len(plain["found"]) == 14
    assert plain["rms"] == pytest.approx(0.220, abs=0.005)
    assert plain["K"][0, 0] == pytest.approx(709.3, abs=0.5)
    # issue 13's figures: at least as many boards, RMS no worse, fx within 1 %. Measured:
    # 14 of 14, RMS 0.209 px (one corner at 1.92 px dropped as an outlier; 0.216 px with
    # it) against 0.220, fx 708.1 against 709.3 (-0.17 %)
    found = [name for name, v in views.items() if v["found"]]
    assert len(found) >= len(plain["found"]) and set(found) == set(plain["found"])
    assert cal["rms_px"] <= plain["rms"]
    dropped = [n for n in cal["notes"] if "dropped" in n]
    assert len(dropped) == 1, dropped
    assert re.fullmatch(
        r"img0\.png: corner\(s\) 64 \(1\.9\d px\) dropped, beyond 8 sigma \(0\.9\d\d px\)",
        dropped[0],
    ), dropped
    # corner by corner (a 10 x 10 board's order is ambiguous: either end first): both
    # finders localise with SB's accuracy pass, camval in the board's region only
    diff = []
    for u in real.data["residuals"]:
        a, b = np.array(u["uv"]), plain["found"][u["image"]].reshape(-1, 2)
        if len(a) < len(b):  # the dropped corner
            continue
        diff.append(min(a - b, a - b[::-1], key=lambda d: np.abs(d).max()))
    diff = np.concatenate(diff)
    assert np.hypot(*diff.mean(axis=0)) <= 0.02
    assert np.sqrt(np.mean(np.sum(diff**2, axis=1))) <= 0.1
    K = plain["K"]
    assert abs(cal["fx"] / K[0, 0] - 1) <= 0.010
    assert abs(cal["fy"] / K[1, 1] - 1) <= 0.010
    assert np.hypot(cal["cx"] - K[0, 2], cal["cy"] - K[1, 2]) <= 2.0


def test_compare_real_calibrates_its_own_corners_as_opencv_does(real, plain):
    # the calibration stage alone, exactly: camval's detected corners (the report's
    # residual data) through plain calibrateCamera give camval's intrinsics
    used = real.data["residuals"]
    assert len(used) == sum(v["found"] for v in real.settings["calibration"]["views"])
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    views = [v for v in real.settings["calibration"]["views"] if v["rms_px"] is not None]
    obj = [np.delete(plain["obj"], v["dropped_corners"], axis=0) for v in views]
    rms, K, _, _, _ = cv2.calibrateCamera(
        obj,
        [np.array(u["uv"], np.float32) for u in used],
        (640, 480),
        None,
        None,
        criteria=crit,
    )
    cal = real.settings["calibration"]
    # float32 corners against camval's float64: agreement to 1e-5 (a 0.4 % bias is 400x that)
    assert np.array(cal["camera_matrix"]) == pytest.approx(K, rel=1e-5, abs=1e-3)
    assert cal["rms_px"] == pytest.approx(rms, rel=1e-4)
    # residuals are model minus detection: their RMS is the reported one
    res = np.concatenate([np.array(u["residual"]) for u in used])
    assert np.sqrt(np.mean(np.sum(res**2, axis=1))) == pytest.approx(cal["rms_px"], rel=1e-6)


def test_compare_real_holds_the_calibration_against_the_lens(real):
    value = {c.name: c for c in real.comparisons}
    assert set(value) == {
        "focal_length_fx",
        "focal_length_fy",
        "principal_point",
        "distortion_mapping_max",
        "distortion_mapping_rms",
        "projection_difference_max",
        "projection_difference_rms",
        "reprojection_rms",
    }  # no flat field given: no falloff comparison
    cal = real.settings["calibration"]
    assert value["reprojection_rms"].value == cal["rms_px"] and value["reprojection_rms"].passed
    # the focal comparison is against f_eq / pitch of the lens asked for
    f_true = real.settings["f_eq_mm"] / real.settings["pixel_pitch_mm"]
    assert value["focal_length_fx"].value == pytest.approx(100 * abs(cal["fx"] / f_true - 1))
    # the webcam is not a double-Gauss: its distortion (k1 0.2, k2 -1.8) fails the mapping
    assert not real.passed and not value["distortion_mapping_max"].passed
    assert all(len(i["sha256"]) == 64 for i in real.settings["images"])


@pytest.fixture(scope="module")
def cli_run(checkerboard_dir, board, tmp_path_factory):
    # four of the boards keep the run short (detection dominates: about 0.2 s a board)
    tmp = tmp_path_factory.mktemp("compare-real")
    images = tmp / "images"
    images.mkdir()
    for name in CLI_IMAGES:
        shutil.copy(checkerboard_dir / name, images / name)
    (images / "notes.txt").write_text("not an image: skipped")
    out = tmp / "rep"
    args = ["--images", str(images), "--target", str(board), "--pixel-um", str(PIXEL_UM)]
    return main(["compare-real", LENS, *args, "-o", str(out)]), out


def test_compare_real_cli_writes_the_report(cli_run, real, board):
    import jsonschema

    code, out = cli_run
    assert code == 1  # a check failed (the lens comparisons), not bad input
    report = json.loads((out / "report.json").read_text())
    jsonschema.validate(report, json.loads(SCHEMA.read_text()))
    assert report["kind"] == "compare-real" and report["passed"] is False
    lens = report["lenses"][0]
    settings = lens["settings"]
    assert lens["lens"] == LENS
    assert [Path(i["path"]).name for i in settings["images"]] == sorted(CLI_IMAGES)
    # the default camera model (auto) picks the pinhole the API test asks for
    assert settings["camera_model"] == "pinhole5"
    cal = settings["calibration"]
    assert [v["found"] for v in cal["views"]] == [True] * len(CLI_IMAGES)
    # the options reach the API (four boards calibrate poorly: no check on fx here)
    assert settings["pixel_pitch_mm"] == pytest.approx(PIXEL_UM / 1000)
    assert settings["target"] == board.stem and settings["image_size"] == [640, 480]
    assert [c["name"] for c in report["comparisons"]] == [c.name for c in real.comparisons]
    value = {c["name"]: c["value"] for c in report["comparisons"]}
    assert value["reprojection_rms"] == pytest.approx(cal["rms_px"])
    suite = ET.parse(out / "junit.xml").getroot().find("testsuite")
    failures = sum(not c["passed"] for c in report["comparisons"])
    assert suite.get("failures") == str(failures) and 0 < failures < len(value)
    assert "data:image/png;base64," in (out / "index.html").read_text()


def compare_real_cli(capsys, images, target, *extra):
    code = main(["compare-real", LENS, "--images", str(images), "--target", str(target), *extra])
    err = capsys.readouterr().err
    return code, err


def test_compare_real_cli_bad_input(checkerboard_dir, board, tmp_path, capsys):
    px = ["--pixel-um", str(PIXEL_UM), "-o", str(tmp_path / "rep")]

    def fails(images, target, *words):
        code, err = compare_real_cli(capsys, images, target, *px)
        assert code == 2, err
        # one line naming the problem, never a traceback
        assert err.startswith("camval: error: ") and err.count("\n") == 1, err
        assert "Traceback" not in err and all(w in err for w in words), err

    fails(tmp_path / "missing", board, str(tmp_path / "missing"), "not a folder")
    (tmp_path / "empty").mkdir()
    fails(tmp_path / "empty", board, "no images")
    fails(checkerboard_dir, tmp_path / "nosuch.toml", "nosuch.toml", "no such file")
    # a wrong board size (one image keeps it short): the message names the image, the
    # grid it saw and the grid the target says
    one = tmp_path / "one"
    one.mkdir()
    shutil.copy(checkerboard_dir / "img0.png", one / "img0.png")
    fails(one, board_toml(tmp_path / "b20.toml", (20, 20)), "img0.png", "10x10", "20x20")
    # images of different sizes: the odd one out is named
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    shutil.copy(checkerboard_dir / "img0.png", mixed / "img0.png")
    shutil.copy(
        next((REAL_CAPTURES / "lifecam-charuco-1280x720").glob("*.jpg")), mixed / "wide.jpg"
    )
    fails(mixed, board, "wide.jpg", "(1280, 720)")
    assert not (tmp_path / "rep").exists()
    # a missing required option is a usage error (argparse), naming the option
    with pytest.raises(SystemExit) as exc:
        main(["compare-real", LENS, "--images", str(mixed), "--target", str(board)])
    assert exc.value.code == 2 and "--pixel-um" in capsys.readouterr().err


def test_compare_real_takes_corners_found_elsewhere(plain, board, tmp_path, capsys):
    # plain OpenCV's corners, written as a detections file: camval calibrates them as
    # OpenCV does (an 8-sigma outlier dropped: within 0.5 % of its fx)
    from camval.detect.checkerboard import Detection
    from camval.detect.corner_files import write_detections
    from camval.targets.definitions import load_target

    dets = [
        Detection(name, True, c.reshape(-1, 2).astype(float), np.arange(100), "", (640, 480))
        for name, c in plain["found"].items()
    ]
    path = write_detections(tmp_path / "detections.json", dets, load_target(board), (640, 480))
    r = camval.compare_real(
        LENS, target=board, pixel_um=PIXEL_UM, corners=path, camera_model="pinhole5"
    )
    cal = r.settings["calibration"]
    assert cal["fx"] == pytest.approx(plain["K"][0, 0], rel=0.005)
    assert r.settings["images"] == [] and r.settings["corners"]["sha256"]
    assert r.data["thumbnails"] == []
    # the CLI, from mrgingham's corners of the same set
    vnl = ROOT / "tests" / "data" / "corners" / "lifecam_mrgingham.vnl"
    args = ["--corners", str(vnl), "--size", "640x480", "--target", str(board)]
    code, out = _compare(tmp_path / "vnl", *args, "--pixel-um", str(PIXEL_UM))
    assert code in (0, 1, 3) and (out / "report.json").is_file()
    report = json.loads((out / "report.json").read_text())
    assert report["lenses"][0]["settings"]["corners"]["path"] == str(vnl)
    # images and corners together, or neither: refused before any work
    capsys.readouterr()
    base = ["compare-real", LENS, "--target", str(board), "--pixel-um", "71"]
    no = ["-o", str(tmp_path / "no")]
    assert main([*base, *no]) == 2
    assert "give --images DIR or --corners FILE, one of them" in capsys.readouterr().err
    assert main([*base, "--images", str(tmp_path), "--corners", str(vnl), *no]) == 2
    assert "one of them" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()


def _compare(out, *args):
    return main(["compare-real", LENS, *args, "-o", str(out)]), out
