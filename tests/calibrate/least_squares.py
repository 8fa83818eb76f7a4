"""Least squares for the calibration tests, on OpenCV's projections alone (no camval).

The reference against which camval's reported standard deviations and covariances
are held: the Jacobian of every reprojection residual with respect to the
intrinsics and every view's pose, from OpenCV's analytic derivatives
(``cv2.projectPoints``, ``cv2.fisheye.projectPoints``), the covariance
``σ² (JᵀJ)⁻¹`` with ``σ² = SSE / (m - n)``, and a Gauss-Newton refit that finds the
least-squares optimum of a noisy view set from a nearby start (the truth), faster
than a full calibration (OpenCV's fisheye fit takes 0.2-0.6 s).

Parameter order: ``fx, fy, cx, cy, dist...`` (OpenCV's order; ``k1..k4`` for the
fisheye), then ``rvec, tvec`` of each view; poses are board to camera, mm. ``JᵀJ`` is assembled view by view
(small products: a 1620 x 99 product or SVD is 30-50x slower on a busy 2-core
machine, whose BLAS threads contend).
"""

from __future__ import annotations

import cv2
import numpy as np


def project(fisheye, corners_mm, K, dist, rvec, tvec):
    """Pixels (N, 2) and the Jacobian (2 N, P + 6) in the parameter order above."""
    nd = len(dist)
    r = np.asarray(rvec, float).reshape(3)
    t = np.asarray(tvec, float).reshape(3)
    if fisheye:
        p, jac = cv2.fisheye.projectPoints(corners_mm.reshape(-1, 1, 3), r, t, K, dist)
        # columns: f (2), c (2), k (4), rvec (3), tvec (3), skew (fixed)
        J = np.concatenate([jac[:, :8], jac[:, 8:14]], axis=1)
    else:
        p, jac = cv2.projectPoints(corners_mm, r, t, K, dist)
        # columns: rvec (3), tvec (3), f (2), c (2), dist (as many as given)
        J = np.concatenate([jac[:, 6:10], jac[:, 10 : 10 + nd], jac[:, :6]], axis=1)
    return p.reshape(-1, 2), J


def normal_equations(fisheye, corners_mm, views_px, intrinsics, rvecs, tvecs):
    """``JᵀJ`` (n, n), ``Jᵀr`` (n,), ``SSE`` and ``m`` of a whole view set (n = P + 6 V).

    ``corners_mm`` is the board's corners (N, 3), or a list of the corners each view
    shows.
    """
    K = np.array(
        [[intrinsics[0], 0, intrinsics[2]], [0, intrinsics[1], intrinsics[3]], [0, 0, 1.0]]
    )
    dist = np.asarray(intrinsics[4:], float)
    ni, nv = len(intrinsics), len(views_px)
    n = ni + 6 * nv
    JtJ, Jtr = np.zeros((n, n)), np.zeros(n)
    sse, m = 0.0, 0
    objs = corners_mm if isinstance(corners_mm, list) else [corners_mm] * nv
    for k, (obj, px, r, t) in enumerate(zip(objs, views_px, rvecs, tvecs, strict=True)):
        p, jac = project(fisheye, obj, K, dist, r, t)
        res = (p - px).ravel()
        cols = np.r_[0:ni, ni + 6 * k : ni + 6 * k + 6]
        JtJ[np.ix_(cols, cols)] += jac.T @ jac
        Jtr[cols] += jac.T @ res
        sse += float(res @ res)
        m += len(res)
    return JtJ, Jtr, sse, m


def _scaled_inverse(JtJ):
    """``(JᵀJ)⁻¹`` with the columns of J scaled to unit norm for the inverse."""
    scale = np.sqrt(np.diag(JtJ))
    return np.linalg.inv(JtJ / np.outer(scale, scale)) / np.outer(scale, scale)


def covariance(fisheye, corners_mm, views_px, intrinsics, rvecs, tvecs, sigma=None):
    """The intrinsics' block of ``σ² (JᵀJ)⁻¹``, shape (P, P), and ``σ²``.

    ``σ² = SSE / (m - n)`` at the given parameters unless ``sigma`` (px) is given.
    """
    JtJ, _, sse, m = normal_equations(fisheye, corners_mm, views_px, intrinsics, rvecs, tvecs)
    sigma2 = sse / (m - len(JtJ)) if sigma is None else sigma**2
    ni = len(intrinsics)
    return sigma2 * _scaled_inverse(JtJ)[:ni, :ni], sigma2


def refit(fisheye, corners_mm, views_px, intrinsics, rvecs, tvecs, iterations=4):
    """Gauss-Newton from a start near the optimum: (intrinsics (P,), rvecs, tvecs)."""
    ni = len(intrinsics)
    poses = np.concatenate([np.reshape(rvecs, (-1, 3)), np.reshape(tvecs, (-1, 3))], axis=1)
    x = np.concatenate([np.asarray(intrinsics, float), poses.ravel()])
    for _ in range(iterations):
        poses = x[ni:].reshape(-1, 6)
        JtJ, Jtr, _, _ = normal_equations(
            fisheye, corners_mm, views_px, x[:ni], poses[:, :3], poses[:, 3:]
        )
        x = x - _scaled_inverse(JtJ) @ Jtr
    poses = x[ni:].reshape(-1, 6)
    return x[:ni], poses[:, :3], poses[:, 3:]


def noisy_views(fisheye, corners_mm, K, dist, rvecs, tvecs, noise_px, seed):
    """Each view's projected corners plus Gaussian noise (N, 2), one generator per seed."""
    rng = np.random.default_rng(seed)
    out = []
    for r, t in zip(rvecs, tvecs, strict=True):
        p, _ = project(fisheye, corners_mm, K, dist, r, t)
        out.append(p + rng.normal(0.0, noise_px, p.shape))
    return out


def scatter(fisheye, corners_mm, K, dist, rvecs, tvecs, seeds, noise_px=0.1):
    """Least-squares fits of one view set under fresh noise, one per seed.

    Returns
    -------
    errors : ndarray of shape (S, P)
        Each fit's intrinsics less the truth.
    sse : ndarray of shape (S,)
        Each fit's sum of squared residuals at its optimum, px².
    m, n : int
        Residuals and fitted parameters (P + 6 V) of one fit.
    """
    truth = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], np.ravel(dist)])
    errors, sse = [], []
    for seed in seeds:
        px = noisy_views(fisheye, corners_mm, K, dist, rvecs, tvecs, noise_px, seed)
        th, rv, tv = refit(fisheye, corners_mm, px, truth, rvecs, tvecs)
        JtJ, _, s, m = normal_equations(fisheye, corners_mm, px, th, rv, tv)
        errors.append(th - truth)
        sse.append(s)
    return np.array(errors), np.array(sse), m, len(JtJ)


def whitened_z_rms(errors, std, cov):
    """RMS of the z-scores ``errors / std`` once decorrelated.

    ``errors`` (S, P) are fits' errors, ``std`` (P,) the standard deviations held to
    them, ``cov`` (P, P) a covariance whose correlation decorrelates them: with the
    right ``std`` (and correlation) the S P whitened values are independent N(0, 1),
    so the RMS is 1 within ``1 / sqrt(2 S P)``, while one fit's P plain z-scores are
    correlated (fx with fy at 0.99, k1 with k2 at 0.95) and count as far fewer.
    """
    sd = np.sqrt(np.diag(cov))
    L = np.linalg.cholesky(cov / np.outer(sd, sd))
    w = np.linalg.solve(L, (np.asarray(errors) / np.asarray(std)).T)
    return float(np.sqrt(np.mean(w**2)))
