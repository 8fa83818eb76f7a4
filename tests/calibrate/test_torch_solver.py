"""camval's kornia/torch calibrator against OpenCV on the same detections."""

from __future__ import annotations

import numpy as np
import pytest

from camval.calibrate.opencv import CalibrationError, calibrate_opencv
from camval.targets.poses import generate_poses
from tests.calibrate.test_opencv import BOARD, K_TRUE, SIZE, synthetic

pytest.importorskip("kornia")

from camval.calibrate.torch_solver import calibrate_torch, zhang_initialisation


def test_zhang_initialisation_is_exact_without_noise_and_distortion():
    dets = synthetic(K_TRUE, np.zeros(5), noise=0.0)
    obj = [BOARD.corners_mm for _ in dets]
    K, _, tvecs = zhang_initialisation(obj, [d.corners_px for d in dets])
    assert np.allclose(K, K_TRUE, rtol=1e-6, atol=1e-4)
    assert all(t[2] > 0 for t in tvecs)


def test_parity_with_opencv_pinhole5():
    dets = synthetic(K_TRUE, np.array([-0.12, 0.05, 0.0003, -0.0002, 0.01]))
    a = calibrate_opencv(dets, BOARD.corners_mm, SIZE)
    b = calibrate_torch(dets, BOARD.corners_mm, SIZE)
    assert b.solver == "torch"
    assert np.allclose(b.K, a.K, rtol=1e-9)
    assert np.allclose(b.dist, a.dist, atol=1e-6)
    assert b.rms_px == pytest.approx(a.rms_px, rel=1e-9)
    for name in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"):
        assert b.std[name] == pytest.approx(a.std[name], rel=1e-4), name
    assert [v.rms_px for v in b.views] == pytest.approx([v.rms_px for v in a.views], rel=1e-6)


def test_rational8_reaches_opencv_fit_or_better():
    # the rational coefficients are not identifiable from these views: compare fits, not coefficients
    dets = synthetic(K_TRUE, np.array([-0.12, 0.05, 0.0003, -0.0002, 0.01, 0.02, 0.01, 0.005]))
    a = calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model="rational8")
    b = calibrate_torch(dets, BOARD.corners_mm, SIZE, camera_model="rational8")
    assert b.rms_px <= a.rms_px * (1 + 1e-9)
    # with non-identifiable coefficients the two optima differ, within the uncertainty
    assert abs(b.fx - a.fx) < a.std["fx"]


def test_parity_with_opencv_fisheye():
    K = np.array([[500.0, 0, 639.5], [0, 500.0, 479.5], [0, 0, 1]])
    poses = generate_poses(
        BOARD, count=15, distance_mm=300, f_eq_mm=10, sensor_size_mm=(25.6, 19.2), seed=1
    )
    dets = synthetic(K, np.array([0.05, -0.01, 0.002, -0.0005]), fisheye=True, poses=poses)
    a = calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model="fisheye")
    b = calibrate_torch(dets, BOARD.corners_mm, SIZE, camera_model="fisheye")
    assert np.allclose(b.K, a.K, rtol=1e-8)
    assert np.allclose(b.dist, a.dist, atol=1e-7)
    assert set(b.std) == {
        "fx",
        "fy",
        "cx",
        "cy",
        "k1",
        "k2",
        "k3",
        "k4",
    }  # torch gives the fisheye std too


def test_torch_solver_degenerate_sets():
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate_torch(synthetic(K_TRUE, np.zeros(5), n=2), BOARD.corners_mm, SIZE)


def test_torch_solver_refuses_omnidir():
    with pytest.raises(CalibrationError, match="OpenCV's only"):
        calibrate_torch(
            synthetic(K_TRUE, np.zeros(5)), BOARD.corners_mm, SIZE, camera_model="omnidir"
        )
