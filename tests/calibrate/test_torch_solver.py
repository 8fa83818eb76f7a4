"""camval's kornia/torch calibrator against OpenCV on the same detections."""

from __future__ import annotations

import functools

import kornia  # noqa: F401  (required by the test install: missing, it must fail, not skip)
import numpy as np
import pytest
import torch  # noqa: F401

from camval.calibrate.opencv import CalibrationError, calibrate_opencv
from camval.calibrate.torch_solver import calibrate_torch, zhang_initialisation
from tests.calibrate import least_squares as lsq
from tests.calibrate.test_opencv import (
    BOARD,
    DIST5,
    FISHEYE_DIST,
    FISHEYE_K,
    FISHEYE_NAMES,
    K_TRUE,
    PINHOLE5_NAMES,
    SIZE,
    assert_std_describes_the_scatter,
    at_true_noise,
    fisheye_poses,
    opencv_fisheye_std,
    pose_vectors,
    scatter_case,
    synthetic,
    true_case,
)


def test_zhang_initialisation_is_exact_without_noise_and_distortion():
    dets = synthetic(K_TRUE, np.zeros(5), noise=0.0)
    obj = [BOARD.corners_mm for _ in dets]
    K, _, tvecs = zhang_initialisation(obj, [d.corners_px for d in dets])
    assert np.allclose(K, K_TRUE, rtol=1e-6, atol=1e-4)
    assert all(t[2] > 0 for t in tvecs)


@functools.cache
def pinhole_case():
    """The pinhole5 detections (seed 0) with OpenCV's and camval's fits (shared)."""
    dets = synthetic(K_TRUE, DIST5)
    a = calibrate_opencv(dets, BOARD.corners_mm, SIZE)
    b = calibrate_torch(dets, BOARD.corners_mm, SIZE)
    return dets, a, b


def test_parity_with_opencv_pinhole5():
    _, a, b = pinhole_case()
    assert b.solver == "torch"
    assert np.allclose(b.K, a.K, rtol=1e-9)
    assert np.allclose(b.dist, a.dist, atol=1e-6)
    assert b.rms_px == pytest.approx(a.rms_px, rel=1e-9)
    for name in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"):
        assert b.std[name] == pytest.approx(a.std[name], rel=1e-4), name
    assert [v.rms_px for v in b.views] == pytest.approx([v.rms_px for v in a.views], rel=1e-6)


@pytest.mark.slow
def test_rational8_reaches_opencv_fit_or_better():
    # the rational coefficients are not identifiable from these views: compare fits, not coefficients
    dets = synthetic(K_TRUE, np.array([-0.12, 0.05, 0.0003, -0.0002, 0.01, 0.02, 0.01, 0.005]))
    a = calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model="rational8")
    b = calibrate_torch(dets, BOARD.corners_mm, SIZE, camera_model="rational8")
    assert b.rms_px <= a.rms_px * (1 + 1e-9)
    # with non-identifiable coefficients the two optima differ, within the uncertainty
    assert abs(b.fx - a.fx) < a.std["fx"]


@functools.cache
def fisheye_case():
    """The fisheye detections with OpenCV's and camval's fits (one torch fit, ~3 s, shared)."""
    dets = synthetic(FISHEYE_K, FISHEYE_DIST, fisheye=True, poses=fisheye_poses())
    a = calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model="fisheye")
    b = calibrate_torch(dets, BOARD.corners_mm, SIZE, camera_model="fisheye")
    return dets, a, b


def test_parity_with_opencv_fisheye():
    dets, a, b = fisheye_case()
    assert np.allclose(b.K, a.K, rtol=1e-8)
    assert np.allclose(b.dist, a.dist, atol=1e-7)
    # OpenCV returns no fisheye std: hold camval's (autograd through kornia at its own
    # optimum) to the one from OpenCV's fit and analytic Jacobian; they agree to 2e-7
    ref = opencv_fisheye_std(a, dets)
    assert set(b.std) == set(ref)
    for name, v in ref.items():
        assert b.std[name] == pytest.approx(v, rel=1e-5), name


def test_pinhole5_std_describes_the_scatter_over_noise_seeds():
    # camval's std (σ² (JᵀJ)⁻¹ by autograd through kornia, column-scaled pinv) of one
    # fit against the least-squares fits of the same views under 100 other noise draws
    # (test_opencv.POOLED_WINDOW); measured: pooled 1.0067 (x1.46 covariance: 0.833,
    # / 1.46: 1.216), each parameter 0.84-1.02
    _, _, b = pinhole_case()
    _, _, m, n = scatter_case(False)[1:]
    assert_std_describes_the_scatter(at_true_noise(b.std, PINHOLE5_NAMES, b.rms_px, m, n), False)


def test_fisheye_std_describes_the_scatter_over_noise_seeds():
    # camval's fisheye std against the scatter of the fit over 100 noise seeds on the
    # same poses (least-squares refits, OpenCV's Jacobian; the optimum OpenCV's and
    # camval's solvers reach, checked below). Measured: pooled 1.0036 (x1.46
    # covariance: 0.831, / 1.46: 1.213), each parameter 0.87-1.05
    dets, a, b = fisheye_case()
    _, _, m, n = scatter_case(True)[1:]
    std = at_true_noise(b.std, FISHEYE_NAMES, b.rms_px, m, n)
    assert_std_describes_the_scatter(std, True)
    _, _, truth, poses = true_case(True)
    th, _, _ = lsq.refit(
        True, BOARD.corners_mm, [d.corners_px for d in dets], truth, *pose_vectors(poses)
    )
    for fit in (a, b):
        fitted = np.array([fit.fx, fit.fy, fit.cx, fit.cy, *fit.dist])
        assert np.abs((th - fitted) / std).max() < 1e-3  # measured 2.5e-7


def test_torch_solver_degenerate_sets():
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate_torch(synthetic(K_TRUE, np.zeros(5), n=2), BOARD.corners_mm, SIZE)


def test_torch_solver_refuses_omnidir():
    with pytest.raises(CalibrationError, match="OpenCV's only"):
        calibrate_torch(
            synthetic(K_TRUE, np.zeros(5)), BOARD.corners_mm, SIZE, camera_model="omnidir"
        )
