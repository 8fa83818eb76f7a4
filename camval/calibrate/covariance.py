"""The covariance of a calibration's intrinsics, from the Jacobian of every residual.

:func:`intrinsic_covariance` is the intrinsics' block of
:func:`camval.calibrate.uncertainty.parameter_covariance` for a
:class:`~camval.calibrate.results.CalibrationResult` and its detections: the
Jacobian of the reprojection residuals with respect to the intrinsics and every
view's pose (OpenCV's own analytic derivatives), ``Σ = σ² (JᵀJ)⁻¹`` with
``σ² = SSE / (m - n)``. The rest carries such a covariance through other
functions (first order) for the comparisons' spreads.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from camval.calibrate.opencv import CalibrationError, CalibrationResult, corners_used
from camval.calibrate.uncertainty import (
    ParameterCovariance,
    intrinsic_names_for,
    parameter_covariance,
)
from camval.detect.checkerboard import Detection

__all__ = [
    "CalibrationPoints",
    "calibration_covariance",
    "calibration_points",
    "covariance_root",
    "intrinsic_covariance",
    "intrinsic_names",
    "intrinsic_vector",
    "intrinsic_vector_of",
    "numerical_jacobian",
    "spread_after_refit",
    "with_intrinsics",
]


def intrinsic_names(result: CalibrationResult) -> list[str]:
    """Names of the intrinsics in the order of :func:`intrinsic_vector`."""
    return list(intrinsic_names_for(result.camera_model, len(result.dist)))[: 4 + len(result.dist)]


def intrinsic_vector(result: CalibrationResult) -> np.ndarray:
    """``(fx, fy, cx, cy, dist...)``, shape (4 + D,)."""
    return intrinsic_vector_of(result.K, result.dist)


def intrinsic_vector_of(K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """``(fx, fy, cx, cy, dist...)`` of a camera matrix (3, 3) and distortion (D,)."""
    return np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], np.ravel(dist)]).astype(float)


def with_intrinsics(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(K, dist)`` from an intrinsic vector."""
    K = np.array([[theta[0], 0.0, theta[2]], [0.0, theta[1], theta[3]], [0.0, 0.0, 1.0]])
    return K, np.asarray(theta[4:], dtype=np.float64)


def numerical_jacobian(
    fn: Callable[[np.ndarray], np.ndarray], x: np.ndarray, rel: float = 1e-6
) -> np.ndarray:
    """Central-difference Jacobian of ``fn`` (vector to an array of M values), shape (M, len(x)).

    Each step is ``rel`` times the parameter (at least ``rel * 1e-3``); values ``fn``
    cannot compute (NaN) give zero derivatives.
    """
    cols = []
    for i in range(len(x)):
        step = rel * max(abs(x[i]), 1e-3)
        up, down = x.copy(), x.copy()
        up[i] += step
        down[i] -= step
        cols.append(np.nan_to_num((fn(up) - fn(down)).ravel() / (2 * step)))
    return np.stack(cols, axis=1)


def covariance_root(cov: np.ndarray) -> np.ndarray:
    """``R`` with ``R Rᵀ = cov`` (symmetric eigen-root; negative rounding clipped), shape (P, P)."""
    vals, vecs = np.linalg.eigh(cov)
    return vecs * np.sqrt(np.clip(vals, 0.0, None))


def spread_after_refit(G: np.ndarray, J_refit: np.ndarray) -> np.ndarray:
    """Return the part of a first-order spread that a least-squares refit does not absorb.

    Parameters
    ----------
    G : ndarray of shape (M, P)
        Spread of M compared values (``G Gᵀ`` is their covariance).
    J_refit : ndarray of shape (M, K)
        Their derivative in the K parameters the comparison refits (a rotation).

    Returns
    -------
    ndarray of shape (M, P)
        ``G`` less its projection onto the columns of ``J_refit``.
    """
    return G - J_refit @ np.linalg.lstsq(J_refit, G, rcond=None)[0]


class CalibrationPoints(NamedTuple):
    """The corners a calibration used, one array a pose, in its order.

    Attributes
    ----------
    corners_mm : list of ndarray of shape (N_v, 3)
        Board corners, mm; bowed by the solve's board warp where it has one.
    corners_px : list of ndarray of shape (N_v, 2)
        Their detected pixels.
    warp_basis : list of ndarray of shape (N_v, 2) or None
        The warp's shapes at those corners (:func:`~camval.calibrate.torch_solver.board_warp_basis`);
        None for a flat board.
    """

    corners_mm: list[np.ndarray]
    corners_px: list[np.ndarray]
    warp_basis: list[np.ndarray] | None


def calibration_points(
    result: CalibrationResult, detections: list[Detection], corners_mm: np.ndarray
) -> CalibrationPoints:
    """Return the board corners and detected pixels of every view a calibration used.

    Parameters
    ----------
    result : CalibrationResult
    detections : list of Detection
        The detections it was made from, one per entry of ``result.views``; the
        corners a robust calibration dropped (``ViewResult.dropped_corners``) are
        left out, as in the solve.
    corners_mm : ndarray of shape (N, 3)
        The flat board's corners.

    Raises
    ------
    CalibrationError
        The detections do not match the result's views.
    """
    from camval.calibrate.torch_solver import board_warp_basis, warped_board_mm

    if len(detections) != len(result.views):
        raise CalibrationError(
            f"{len(detections)} detections for a calibration of {len(result.views)} views"
        )
    used = [d for d in corners_used(detections, result) if d is not None]
    if len(used) != len(result.rvecs):
        raise CalibrationError(
            f"{len(used)} detections were used but the calibration has {len(result.rvecs)} poses"
        )
    board = warped_board_mm(corners_mm, result.board_warp_mm)
    basis = None
    if result.board_warp_mm is not None:
        basis = [board_warp_basis(corners_mm)[d.ids] for d in used]
    return CalibrationPoints(
        [np.ascontiguousarray(board[d.ids], dtype=np.float64) for d in used],
        [np.asarray(d.corners_px, dtype=np.float64) for d in used],
        basis,
    )


def calibration_covariance(
    result: CalibrationResult,
    detections: list[Detection],
    corners_mm: np.ndarray,
    *,
    fix_aspect: bool = False,
) -> ParameterCovariance:
    """Return the covariance of a calibration's intrinsics and poses (its solve's corners).

    :func:`~camval.calibrate.uncertainty.parameter_covariance` over the corners
    :func:`calibration_points` gives, with the terms the solve held at zero
    (``result.held_zero``); ``fix_aspect`` says it held ``fx / fy``. A solve that
    bowed the board (``result.board_warp_mm``) is taken at its bowed corners,
    with the warp's two terms among the parameters.
    """
    pts = calibration_points(result, detections, corners_mm)
    return parameter_covariance(
        result.camera_model,
        pts.corners_mm,
        pts.corners_px,
        result.K,
        result.dist,
        result.rvecs,
        result.tvecs,
        result.xi,
        fix_aspect=fix_aspect,
        held_zero=result.held_zero,
        warp_basis=pts.warp_basis,
    )


def intrinsic_covariance(
    result: CalibrationResult, detections: list[Detection], corners_mm: np.ndarray
) -> np.ndarray:
    """Covariance of the intrinsics, shape (4 + D, 4 + D), in :func:`intrinsic_names` order.

    Parameters
    ----------
    result : CalibrationResult
        A pinhole-family or fisheye calibration (not omnidir).
    detections : list of Detection
        The detections it was made from, one per entry of ``result.views``; the
        corners a robust calibration dropped (``ViewResult.dropped_corners``) are
        left out here too.
    corners_mm : ndarray of shape (N, 3)
    """
    if result.camera_model == "omnidir":
        raise CalibrationError("the covariance is computed for pinhole and fisheye models only")
    return calibration_covariance(result, detections, corners_mm).intrinsic_covariance
