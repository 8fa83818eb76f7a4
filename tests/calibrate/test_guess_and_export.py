"""calibrate reads another tool's camera file as its start (--guess) and writes theirs (--export)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from camval.calibrate.opencv import InitialIntrinsics, calibrate_opencv
from camval.calibrate.robust import calibrate_once
from camval.cli import main
from camval.models.camera_export import read_camera
from tests.calibrate.test_opencv import (
    BOARD,
    FISHEYE_DIST,
    FISHEYE_K,
    K_TRUE,
    SIZE,
    fisheye_poses,
    synthetic,
)

DIST = np.array([-0.12, 0.05, 0.0003, -0.0002, 0.01])


@pytest.mark.parametrize("model", ["pinhole5", "fisheye"])
def test_a_guess_at_the_solution_converges_to_the_same_model(model):
    if model == "fisheye":
        dets = synthetic(FISHEYE_K, FISHEYE_DIST, fisheye=True, poses=fisheye_poses())
    else:
        dets = synthetic(K_TRUE, DIST)
    free = calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model=model)
    # a start 2 % off in focal length and 3 px off in the principal point
    K0 = free.K.copy()
    K0[0, 0] *= 1.02
    K0[1, 1] *= 1.02
    K0[:2, 2] += 3.0
    guessed = calibrate_opencv(
        dets, BOARD.corners_mm, SIZE, camera_model=model, guess=InitialIntrinsics(K0, free.dist)
    )
    np.testing.assert_allclose(guessed.K, free.K, rtol=1e-6)
    np.testing.assert_allclose(guessed.dist, free.dist, rtol=1e-4, atol=1e-7)
    assert guessed.rms_px == pytest.approx(free.rms_px, rel=1e-6)


def test_the_guess_reaches_opencv(monkeypatch):
    """The guess is passed with OpenCV's intrinsic-guess flag, padded to the family's terms."""
    seen = {}
    real = cv2.calibrateCameraExtended

    def spy(obj, img, size, K, dist, flags=0, criteria=None):
        seen.update(K=None if K is None else K.copy(), dist=dist, flags=flags)
        return real(obj, img, size, K, dist, flags=flags, criteria=criteria)

    monkeypatch.setattr(cv2, "calibrateCameraExtended", spy)
    dets = synthetic(K_TRUE, DIST)
    guess = InitialIntrinsics(K_TRUE * [[1.01], [1.01], [1]], np.array([-0.1, 0.04]))
    calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model="rational8", guess=guess)
    assert seen["flags"] & cv2.CALIB_USE_INTRINSIC_GUESS
    np.testing.assert_array_equal(seen["K"], guess.K)
    np.testing.assert_array_equal(seen["dist"], [-0.1, 0.04, 0, 0, 0, 0, 0, 0])
    calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model="rational8")
    assert not seen["flags"] & cv2.CALIB_USE_INTRINSIC_GUESS and seen["K"] is None


def test_the_torch_solver_starts_from_the_guess_and_agrees_with_opencv():
    dets = synthetic(K_TRUE, DIST, n=10)
    ref = calibrate_opencv(dets, BOARD.corners_mm, SIZE)
    K0 = ref.K * [[1.02], [1.02], [1]]
    r = calibrate_once(
        dets, BOARD.corners_mm, SIZE, solver="torch", guess=InitialIntrinsics(K0, ref.dist)
    )
    np.testing.assert_allclose(r.K, ref.K, rtol=1e-5)
    assert r.rms_px == pytest.approx(ref.rms_px, rel=1e-4)


@pytest.fixture(scope="module")
def board_images(tmp_path_factory):
    out = tmp_path_factory.mktemp("set")
    # calibrate's input and output are under test, not the lens: the thick model renders
    # the same boards' geometry in a fraction of the geometric trace's time
    args = ["render", "dgauss.50mm", "--target", "checkerboard_9x6_20mm", "--poses", "8"]
    args += ["--f-number", "5.6", "--spp", "8", "--size", "640x480", "--pixel-um", "40"]
    args += ["--model", "thick"]
    assert main([*args, "-o", str(out), "--quiet", "--seed", "3"]) == 0
    return sorted(str(p) for p in out.glob("view_*.png"))


def _calibrate(images, out, *extra):
    return main(["calibrate", *images, "--target", "checkerboard_9x6_20mm", *extra, "-o", str(out)])


@pytest.mark.slow
def test_cli_exports_and_reads_back_its_calibration(board_images, tmp_path, capsys):
    cal = tmp_path / "cal"
    assert _calibrate(board_images, cal, "--export", "opencv,colmap,mrcal", "--pixel-um", "40") == 0
    doc = json.loads((cal / "calibration.json").read_text())
    K = np.array([[doc["fx"], 0, doc["cx"]], [0, doc["fy"], doc["cy"]], [0, 0, 1]])
    for name, native in (("cameras.txt", "FULL_OPENCV"), ("calibration.cameramodel", None)):
        f = read_camera(cal / name)
        assert native is None or f.native_model == native
        np.testing.assert_allclose(f.camera.K, K, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(f.camera.dist[:5], doc["dist"], rtol=1e-12, atol=1e-15)
        assert tuple(f.camera.image_size) == (640, 480)
    assert read_camera(cal / "calibration.yaml").camera.camera_model == "pinhole5"
    capsys.readouterr()
    # the mrcal file as the start of a new calibration of the same images: its model
    # (LENSMODEL_OPENCV5 = pinhole5) is taken, and the same minimum is found
    again = tmp_path / "again"
    assert _calibrate(board_images, again, "--guess", str(cal / "calibration.cameramodel")) == 0
    doc2 = json.loads((again / "calibration.json").read_text())
    assert doc2["camera_model"] == "pinhole5"
    assert doc2["guess"]["format"] == "mrcal"
    for key in ("fx", "fy", "cx", "cy"):
        assert doc2[key] == pytest.approx(doc[key], rel=1e-6)


def test_cli_refuses_what_it_cannot_do_before_any_work(board_images, tmp_path, capsys):
    out = tmp_path / "cal"
    assert _calibrate(board_images, out, "--export", "kalibr") == 2
    err = capsys.readouterr().err
    assert "kalibr cannot hold a calibrated pinhole5" in err and "Traceback" not in err
    assert not out.exists()
    assert _calibrate(board_images, out, "--export", "tiff") == 2
    assert "unknown format 'tiff'" in capsys.readouterr().err
    # a guess for another camera
    other = tmp_path / "other.txt"
    other.write_text("1 SIMPLE_RADIAL 1280 960 1300.0 640.0 480.0 -0.1\n")
    assert _calibrate(board_images, out, "--guess", str(other)) == 2
    err = capsys.readouterr().err
    assert str(other) in err and "1280 x 960" in err and "640 x 480" in err
    assert not out.exists()


def test_a_starting_matrix_that_is_not_a_camera_matrix_is_refused():
    from camval.calibrate.results import CalibrationError

    good = np.array([[1000.0, 0.0, 640.0], [0.0, 1000.0, 480.0], [0.0, 0.0, 1.0]])
    for K, message in (
        (2 * good, r"divide it by K\[2, 2\]"),
        (good[:2], "3 x 3 and finite"),
        (np.where(good == 640.0, np.nan, good), "3 x 3 and finite"),
        (good * [[-1], [1], [1]], "fx, fy > 0"),
    ):
        with pytest.raises(CalibrationError, match=message):
            InitialIntrinsics(K, np.zeros(5))
    with pytest.raises(CalibrationError, match="distortion must be finite"):
        InitialIntrinsics(good, np.array([0.1, np.inf]))
    InitialIntrinsics(good, np.zeros(5))  # a camera matrix is taken
