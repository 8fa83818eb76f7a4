"""camval's kornia/torch calibrator against OpenCV on the same detections."""

from __future__ import annotations

import functools

import kornia  # noqa: F401  (required by the test install: missing, it must fail, not skip)
import numpy as np
import pytest
import torch  # noqa: F401

from camval.calibrate.opencv import CalibrationError, calibrate_opencv
from camval.calibrate.torch_solver import calibrate_torch, zhang_initialisation
from tests.calibrate.test_opencv import (
    BOARD,
    FISHEYE_DIST,
    FISHEYE_K,
    K_TRUE,
    N_SEEDS,
    SIZE,
    fisheye_poses,
    in_window,
    opencv_fisheye_std,
    synthetic,
    z_rms,
)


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


def test_fisheye_std_describes_the_scatter_over_seeds():
    # camval's fisheye std against the scatter of the fit over noise seeds (OpenCV's fits,
    # the same optimum to 1e-8, for speed). The poses are fixed, so the std changes between
    # seeds only by the estimated sigma (~2 %): one fit's std serves every seed. Seeds
    # 0-19 give z RMS fx 0.93, fy 0.93, cx 1.19, cy 0.88, pooled 0.99 (the window and
    # its chi-distribution reason: test_opencv.Z_WINDOW).
    _, _, b = fisheye_case()
    poses = fisheye_poses()
    true = {"fx": 500.0, "fy": 500.0, "cx": 639.5, "cy": 479.5}
    fits = [
        calibrate_opencv(
            synthetic(FISHEYE_K, FISHEYE_DIST, fisheye=True, poses=poses, seed=s),
            BOARD.corners_mm,
            SIZE,
            camera_model="fisheye",
        )
        for s in range(N_SEEDS)
    ]
    z = {n: np.array([(getattr(f, n) - v) / b.std[n] for f in fits]) for n, v in true.items()}
    rms = {n: z_rms(v) for n, v in z.items()}
    assert all(in_window(v) for v in rms.values()), rms
    assert in_window(z_rms(list(z.values()))), rms


def test_torch_solver_degenerate_sets():
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate_torch(synthetic(K_TRUE, np.zeros(5), n=2), BOARD.corners_mm, SIZE)


def test_torch_solver_refuses_omnidir():
    with pytest.raises(CalibrationError, match="OpenCV's only"):
        calibrate_torch(
            synthetic(K_TRUE, np.zeros(5)), BOARD.corners_mm, SIZE, camera_model="omnidir"
        )
