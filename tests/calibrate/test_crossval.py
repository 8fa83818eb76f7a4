"""Cross-validation's predicted difference against the halves' covariances, carried by hand."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy.optimize import least_squares

from camval.calibrate.crossval import cross_validate
from camval.calibrate.opencv import calibrate_opencv
from tests.calibrate import least_squares as lsq
from tests.calibrate.test_opencv import BOARD, K_TRUE, SIZE, synthetic

DIST = np.array([-0.1, 0.05, 0.0, 0.0, 0.0])


def _grid():
    u, v = np.meshgrid(np.linspace(0, SIZE[0] - 1, 33), np.linspace(0, SIZE[1] - 1, 25))
    return np.stack([u.ravel(), v.ravel()], axis=1)


def _k(theta):
    return np.array([[theta[0], 0, theta[2]], [0, theta[1], theta[3]], [0, 0, 1.0]])


def _difference(pix, ta, tb):
    """Model B's pixels of model A's rays, after the rotation that best aligns them (G, 2)."""
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    xy = cv2.undistortPoints(pix.reshape(-1, 1, 2), _k(ta), ta[4:], criteria=crit)
    rays = np.concatenate([xy.reshape(-1, 2), np.ones((len(pix), 1))], axis=1)

    def diff(rvec):
        p, _ = cv2.projectPoints(rays, rvec, np.zeros(3), _k(tb), tb[4:])
        return p.reshape(-1, 2) - pix

    rvec = least_squares(lambda r: diff(r).ravel(), np.zeros(3), xtol=1e-14, ftol=1e-14).x
    return diff(rvec)


def test_predicted_difference_is_the_halves_covariances_carried_through_it():
    # each half calibrated here (plain OpenCV: these views drop no corner), its
    # covariance from OpenCV's Jacobian (tests/calibrate/least_squares), moved one
    # sigma either way along each eigenvector, the comparison redone each time
    # (unproject by A, rotate, project by B, rotation refitted): the predicted RMS is
    # sqrt(mean over the grid of the summed squared half differences). Measured
    # agreement 2e-6 (a variance over 2 N coordinates instead of N points: 0.71)
    dets = synthetic(K_TRUE, DIST, n=12, noise=0.05, seed=11)
    cv = cross_validate(dets, BOARD.corners_mm, SIZE, seed=0)
    halves = []
    for names in (cv.views_a, cv.views_b):
        half = [d for d in dets if d.image in names]
        r = calibrate_opencv(half, BOARD.corners_mm, SIZE)
        assert r.notes == ()
        theta = np.array([r.fx, r.fy, r.cx, r.cy, *r.dist])
        px = [d.corners_px for d in half]
        cov, _ = lsq.covariance(False, BOARD.corners_mm, px, theta, r.rvecs, r.tvecs)
        halves.append((theta, cov))
    pix = _grid()
    (ta, _), (tb, _) = halves
    d0 = _difference(pix, ta, tb)
    assert np.all(np.isfinite(d0))
    # the measured difference is this comparison's (measured agreement 4e-14)
    assert cv.rms_px == pytest.approx(math.sqrt(np.mean(np.sum(d0**2, axis=1))), rel=1e-6)
    var = 0.0
    for k, (theta, cov) in enumerate(halves):
        vals, vecs = np.linalg.eigh(cov)
        for lam, v in zip(vals, vecs.T, strict=True):
            step = math.sqrt(max(lam, 0.0)) * v
            moved = [theta + step, theta - step]
            pairs = [(t, tb) for t in moved] if k == 0 else [(ta, t) for t in moved]
            half_diff = (_difference(pix, *pairs[0]) - _difference(pix, *pairs[1])) / 2
            var = var + np.mean(np.sum(half_diff**2, axis=1))
    assert cv.predicted_rms_px == pytest.approx(math.sqrt(var), rel=1e-4)
