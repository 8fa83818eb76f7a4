"""The intrinsics' covariance from the Jacobian of every residual (camval.calibrate.covariance)."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from camval.calibrate.covariance import intrinsic_covariance
from camval.calibrate.opencv import calibrate_opencv
from tests.calibrate import least_squares as lsq
from tests.calibrate.test_opencv import (
    BOARD,
    FISHEYE_DIST,
    FISHEYE_K,
    NOISE_PX,
    POOLED_WINDOW,
    SIZE,
    fisheye_poses,
    pinhole5_fit,
    scatter_case,
    synthetic,
)


@functools.cache
def fisheye_fit():
    dets = synthetic(FISHEYE_K, FISHEYE_DIST, fisheye=True, poses=fisheye_poses())
    return dets, calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model="fisheye")


def fit(fisheye):
    return fisheye_fit() if fisheye else pinhole5_fit()


def reference(fisheye, dets, r):
    """σ² (JᵀJ)⁻¹ at the fit from OpenCV's analytic Jacobian (tests/calibrate/least_squares)."""
    theta = np.array([r.fx, r.fy, r.cx, r.cy, *r.dist])
    px = [d.corners_px for d in dets]
    return lsq.covariance(fisheye, BOARD.corners_mm, px, theta, r.rvecs, r.tvecs)[0]


def normalised_difference(a, b):
    """Largest |a - b| over sqrt(b_ii b_jj): relative to the entries' natural scale."""
    sd = np.sqrt(np.diag(b))
    return float(np.abs((a - b) / np.outer(sd, sd)).max())


def test_covariance_is_sigma2_inverse_jtj_of_opencv_jacobian():
    # deterministic, the whole matrix: σ² (JᵀJ)⁻¹ with σ² = SSE / (m - n), J over the
    # intrinsics and every pose from OpenCV's derivatives (measured: 2.5e-10 pinhole5,
    # 9e-11 fisheye, relative to sqrt(C_ii C_jj))
    for fisheye in (False, True):
        dets, r = fit(fisheye)
        cov = intrinsic_covariance(r, dets, BOARD.corners_mm)
        ref = reference(fisheye, dets, r)
        assert cov.shape == ref.shape == ((8, 8) if fisheye else (9, 9))
        assert normalised_difference(cov, ref) < 1e-6, fisheye
        # and, for the pinhole, OpenCV's own std is its diagonal
        if not fisheye:
            std = np.array(list(r.std.values()))
            assert np.abs(np.sqrt(np.diag(cov)) / std - 1).max() < 1e-5


def test_corners_a_robust_fit_dropped_are_left_out():
    dets, r = pinhole5_fit()
    dropped = (0, 5, 17, 53)
    views = list(r.views)
    views[2] = dataclasses.replace(views[2], dropped_corners=dropped)
    r_dropped = dataclasses.replace(r, views=views)
    keep = ~np.isin(dets[2].ids, dropped)
    px = [d.corners_px for d in dets]
    px[2] = px[2][keep]
    objs = [BOARD.corners_mm] * len(dets)
    objs[2] = BOARD.corners_mm[dets[2].ids[keep]]
    theta = np.array([r.fx, r.fy, r.cx, r.cy, *r.dist])
    ref = lsq.covariance(False, objs, px, theta, r.rvecs, r.tvecs)[0]
    cov = intrinsic_covariance(r_dropped, dets, BOARD.corners_mm)
    assert normalised_difference(cov, ref) < 1e-6
    # and the four corners matter: with them the matrix differs (measured 0.021)
    assert normalised_difference(cov, reference(False, dets, r)) > 5e-3


def test_covariance_describes_the_scatter_over_noise_seeds():
    # the whole matrix against 100 least-squares fits under other noise draws of the
    # same views: the Mahalanobis distance eᵀ C⁻¹ e of each fit's error is chi² with
    # P degrees of freedom, so S P independent values (test_opencv.POOLED_WINDOW).
    # C is taken at the drawn noise, σ̂ of its one fit put aside (as at_true_noise).
    # Measured: pinhole5 1.0079, fisheye 1.0034 (x1.46: 0.834, 0.831; / 1.46: 1.218,
    # 1.213)
    for fisheye in (False, True):
        dets, r = fit(fisheye)
        _, errors, _, m, n = scatter_case(fisheye)
        cov = intrinsic_covariance(r, dets, BOARD.corners_mm)
        sigma_hat2 = r.rms_px**2 * (m / 2) / (m - n)
        cov = cov * NOISE_PX**2 / sigma_hat2
        d2 = np.einsum("si,ij,sj->s", errors, np.linalg.inv(cov), errors)
        pooled = float(np.sqrt(np.mean(d2) / len(cov)))
        assert POOLED_WINDOW[0] < pooled < POOLED_WINDOW[1], (fisheye, pooled)
