"""calibration.yaml as OpenCV reads it, against the camera the corners came from.

The CLI tests read calibration.yaml back for fx and the image width only (and
camval's own reader for the model name). Here a calibration of corners projected
through a known camera (1280 x 960, so that width and height differ) is written,
calibration.yaml is read with ``cv2.FileStorage`` and calibration.json with
``json``, and every field is held to the camera, the inputs, or the other file.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from camval.calibrate.io import write_calibration
from camval.calibrate.opencv import calibrate_opencv
from tests.calibrate.test_opencv import BOARD, K_TRUE, SIZE, synthetic

DIST_TRUE = np.array([-0.12, 0.05, 0.0003, -0.0002, 0.01])


def test_calibration_yaml_read_by_opencv_holds_the_camera_and_the_inputs(tmp_path):
    dets = synthetic(K_TRUE, DIST_TRUE, n=15, noise=0.02, seed=5)
    result = calibrate_opencv(dets, BOARD.corners_mm, SIZE)
    yaml_path, json_path = write_calibration(result, tmp_path / "cal", pixel_pitch_mm=0.02)
    assert sorted(p.name for p in (tmp_path / "cal").iterdir()) == [
        "calibration.json",
        "calibration.yaml",
    ]
    fs = cv2.FileStorage(str(yaml_path), cv2.FILE_STORAGE_READ)
    size = (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real()))
    K = fs.getNode("camera_matrix").mat()
    dist = fs.getNode("distortion_coefficients").mat()
    model = fs.getNode("camera_model").string()
    pitch = fs.getNode("pixel_pitch_mm").real()
    rms = fs.getNode("rms_px").real()
    fs.release()
    # what was given: the image size (width first) and the pixel pitch
    assert size == SIZE == (1280, 960)
    assert pitch == 0.02 and model == "pinhole5"
    # the camera the corners were projected through (0.02 px noise, 15 views: measured
    # fx +0.013 %, fy +0.014 %, principal point (0.22, -0.33) px, k1 +0.0014 off)
    assert K.shape == (3, 3) and dist.shape == (1, 5)
    assert K[0, 0] == pytest.approx(K_TRUE[0, 0], rel=3e-4)
    assert K[1, 1] == pytest.approx(K_TRUE[1, 1], rel=3e-4)
    assert np.hypot(K[0, 2] - K_TRUE[0, 2], K[1, 2] - K_TRUE[1, 2]) < 0.8
    assert (K[0, 1], K[1, 0], K[2, 0], K[2, 1], K[2, 2]) == (0, 0, 0, 0, 1)
    assert abs(dist[0, 0] - DIST_TRUE[0]) < 0.004
    # the RMS of 0.02 px noise in x and y is 0.02 sqrt(2) = 0.028 px less the fitted
    # parameters' share (measured 0.027)
    assert 0.024 < rms < 0.03
    # and the JSON, read with json, says the same
    doc = json.loads(json_path.read_text())
    assert doc["image_size"] == list(SIZE) and doc["pixel_pitch_mm"] == 0.02
    assert (doc["fx"], doc["fy"], doc["cx"], doc["cy"]) == (K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    np.testing.assert_array_equal(doc["camera_matrix"], K)
    np.testing.assert_array_equal(doc["dist"], dist.ravel())
    assert doc["rms_px"] == rms and len(doc["views"]) == 15
