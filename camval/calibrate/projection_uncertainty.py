"""How far calibration noise moves the projection of a fixed point: a map over the image.

mrcal's definition (its "mean-frames" method, ``mrcal.projection_uncertainty``).
A pixel ``q`` is unprojected by the calibrated intrinsics to a camera-frame point
``p_cam`` at ``distance_mm`` along its ray (or, at infinity, to its direction). The
point is fixed in the world, not in the camera: each view ``i`` puts it at
``p_board_i = T_cam_board_i⁻¹ p_cam`` of its board. Perturb every parameter θ, the
intrinsics and every view's pose, and the camera sees the point at the mean of the
V perturbed poses' ``T'_cam_board_i p_board_i`` (at infinity the mean of the rotated
directions ``R'_i R_iᵀ v_cam``: rotation only) and projects it with the perturbed
intrinsics to ``q'``. To first order ``Σ_q = J Σ_θ Jᵀ`` (2 x 2 per pixel), with
``J = dq'/dθ`` and ``Σ_θ`` the calibration's covariance
(:func:`camval.calibrate.uncertainty.parameter_covariance`, noise level from the
residuals). The averaged frames stand for the world, so the camera's orientation
relative to them, not to any one board, is what the poses' noise moves: the
frame's free rotation handled as mrcal handles it.

Because every view maps its ``p_board_i`` back to the same ``p_cam``,
``J = [∂q/∂θ_int, (1/V) ∂q_1/∂(r_1, t_1), ..., (1/V) ∂q_V/∂(r_V, t_V)]``, where
``q_i`` is view ``i``'s projection of ``p_board_i``: OpenCV's own analytic
derivatives (:func:`camval.calibrate.uncertainty.view_jacobian`), the ``t``
columns zero at infinity.

The reported σ is mrcal's, the worst direction: ``sqrt(λ_max(Σ_q))``, px.
Pixels the model does not invert (outside a fisheye's image circle, where a
distortion polynomial folds over) are masked: NaN in the arrays, None in JSON.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from camval.calibrate.central_models import is_central_model, unproject_central
from camval.calibrate.covariance import calibration_covariance
from camval.calibrate.opencv import CalibrationError, CalibrationResult, project_points
from camval.calibrate.uncertainty import (
    intrinsic_names_for,
    view_jacobian,
)
from camval.detect.checkerboard import Detection

__all__ = [
    "CORNER_NAMES",
    "METHOD",
    "ProjectionUncertainty",
    "mean_frames_jacobian",
    "projection_uncertainty",
    "uncertainty_data",
    "uncertainty_or_none",
    "unproject",
]

METHOD = "mean-frames"
"""The name of the definition (mrcal's)."""

CORNER_NAMES = ("top_left", "top_right", "bottom_right", "bottom_left")
"""The image corners of :attr:`ProjectionUncertainty.corners_px`, in order."""

_ROUND_TRIP_PX = 1e-3


def unproject(
    camera_model: str,
    q_px: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    xi: float | None = None,
) -> np.ndarray:
    """Unproject pixels to unit rays under a camera model (NaN where it does not invert).

    Parameters
    ----------
    camera_model : str
        ``fisheye``, ``omnidir`` (with ``xi``) or an OpenCV Brown-Conrady family.
    q_px : ndarray of shape (N, 2)
        Pixels, pixel centres at integers.
    K : ndarray of shape (3, 3)
    dist : ndarray of shape (D,)
    xi : float, optional
        Mei's ξ (``omnidir``).

    Returns
    -------
    ndarray of shape (N, 3)
        Unit rays in the camera frame (x right, y down, z forward). A ray whose
        projection does not come back to its pixel within 1e-3 px is NaN.
    """
    import cv2

    q = np.ascontiguousarray(q_px, dtype=np.float64).reshape(-1, 2)
    dist = np.asarray(dist, dtype=np.float64).ravel()
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    with np.errstate(invalid="ignore", divide="ignore"):
        if is_central_model(camera_model):
            rays = unproject_central(camera_model, q, K, dist)
        elif camera_model == "fisheye":
            xy = cv2.fisheye.undistortPoints(q.reshape(-1, 1, 2), K, dist, criteria=crit)
            rays = np.concatenate([xy.reshape(-1, 2), np.ones((len(q), 1))], axis=1)
        elif camera_model == "omnidir":
            rays = _unproject_mei(q, K, dist, xi, crit)
        else:
            xy = cv2.undistortPoints(q.reshape(-1, 1, 2), K, dist, criteria=crit)
            rays = np.concatenate([xy.reshape(-1, 2), np.ones((len(q), 1))], axis=1)
        rays = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    ok = np.all(np.isfinite(rays), axis=1)
    back = np.full_like(q, np.nan)
    if ok.any():
        back[ok] = project_points(camera_model, rays[ok], np.zeros(3), np.zeros(3), K, dist, xi)
    with np.errstate(invalid="ignore"):
        ok &= np.linalg.norm(back - q, axis=1) <= _ROUND_TRIP_PX
    rays[~ok] = np.nan
    return rays


def _unproject_mei(
    q: np.ndarray, K: np.ndarray, dist: np.ndarray, xi: float | None, crit: tuple[int, int, float]
) -> np.ndarray:
    """Mei's model inverted: skew and distortion undone, then the point lifted to the sphere."""
    import cv2

    if xi is None:
        raise CalibrationError("the omnidirectional model needs its xi")
    # undo K (with its skew) to the distorted normalised plane, then the radtan terms
    yd = (q[:, 1] - K[1, 2]) / K[1, 1]
    xd = (q[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
    pts = np.stack([xd, yd], axis=1).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(pts, np.eye(3), dist[:4], criteria=crit).reshape(-1, 2)
    # lift (x, y) to the unit sphere: x = X / (Z + ξ), y = Y / (Z + ξ)
    r2 = np.sum(xy**2, axis=1)
    scale = (xi + np.sqrt(1.0 + (1.0 - xi * xi) * r2)) / (1.0 + r2)
    return np.stack([scale * xy[:, 0], scale * xy[:, 1], scale - xi], axis=1)


def mean_frames_jacobian(
    camera_model: str,
    q_px: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    rvecs: list[np.ndarray],
    tvecs: list[np.ndarray],
    xi: float | None = None,
    *,
    distance_mm: float | None = None,
) -> np.ndarray:
    """``dq'/dθ`` of the mean-frames projection of each pixel's point (module doc).

    Parameters
    ----------
    camera_model, K, dist, xi
        The calibrated intrinsics.
    q_px : ndarray of shape (N, 2)
        Pixels whose points are held fixed.
    rvecs, tvecs : lists of V ndarrays of shape (3,)
        Each view's pose, board to camera (rad, mm).
    distance_mm : float, optional
        Distance of the points from the camera along their rays, mm; None: at
        infinity (directions).

    Returns
    -------
    ndarray of shape (N, 2, P + 6 V)
        Derivatives of ``(u, v)`` in the intrinsics (in
        :func:`~camval.calibrate.uncertainty.intrinsic_names_for` order), then
        each view's ``rvec``, ``tvec``; NaN for a pixel the model does not invert.

    Raises
    ------
    CalibrationError
        No pose given.
    """
    import cv2

    rays = unproject(camera_model, q_px, K, dist, xi)
    ok = np.all(np.isfinite(rays), axis=1)
    nv = len(rvecs)
    if nv == 0:
        raise CalibrationError("the mean-frames projection needs at least one view's pose")
    J = np.full((len(rays), 2, len(intrinsic_names_for(camera_model, len(dist))) + 6 * nv), np.nan)
    if not ok.any():
        return J
    p_cam = rays[ok] if distance_mm is None else rays[ok] * distance_mm
    blocks = []
    for r, t in zip(rvecs, tvecs, strict=True):
        R = cv2.Rodrigues(np.asarray(r, dtype=np.float64).reshape(3))[0]
        t_mm = np.zeros(3) if distance_mm is None else np.asarray(t, dtype=np.float64).ravel()
        # the point in this view's board frame, mapped back through the same pose
        p_board = (p_cam - t_mm) @ R
        jv = view_jacobian(camera_model, p_board, K, dist, r, t_mm, xi)
        if not blocks:
            # the same point projects alike through every view: one intrinsic block
            blocks.append(jv.intrinsics)
        pose = jv.pose / nv
        if distance_mm is None:
            pose[:, 3:] = 0.0  # a direction does not move with the translation
        blocks.append(pose)
    J[ok] = np.concatenate(blocks, axis=1).reshape(-1, 2, J.shape[2])
    return J


def _sigmas(J: np.ndarray, covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Worst-direction σ ``sqrt(λ_max)`` and ``sqrt(trace / 2)`` of ``J Σ Jᵀ`` per point (N,)."""
    ok = np.all(np.isfinite(J), axis=(1, 2))
    worst = np.full(len(J), np.nan)
    rms = np.full(len(J), np.nan)
    if ok.any():
        Jk = J[ok]
        S = np.einsum("nap,pq,nbq->nab", Jk, covariance, Jk)
        a, b, c = S[:, 0, 0], S[:, 0, 1], S[:, 1, 1]
        lam = 0.5 * (a + c) + np.sqrt(0.25 * (a - c) ** 2 + b**2)
        worst[ok] = np.sqrt(np.clip(lam, 0.0, None))
        rms[ok] = np.sqrt(np.clip(0.5 * (a + c), 0.0, None))
    return worst, rms


def _or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class ProjectionUncertainty:
    """The projection uncertainty of a calibration over the image (module doc).

    Attributes
    ----------
    grid_u_px : ndarray of shape (C,)
        Grid columns, px (pixel centres at integers, ``0 .. width - 1``).
    grid_v_px : ndarray of shape (R,)
        Grid rows, px.
    sigma_px : ndarray of shape (R, C)
        Worst-direction 1σ ``sqrt(λ_max(Σ_q))`` at each grid pixel, px; NaN where
        the model does not invert.
    sigma_rms_px : ndarray of shape (R, C)
        ``sqrt(trace(Σ_q) / 2)``, the RMS of the two axes' σ, px; NaN likewise.
    centre_px : float or None
        σ at the exact image centre ``((w - 1) / 2, (h - 1) / 2)``, px.
    corners_px : dict of str to float or None
        σ at the four corner pixels, :data:`CORNER_NAMES` order.
    distance_mm : float or None
        Distance of the points along their rays, mm; None: at infinity.
    method : str
        ``"mean-frames"``.
    noise_px : float
        The corner noise σ per axis the covariance assumes, from the residuals.
    views : int
        The views (frames) averaged.
    """

    grid_u_px: np.ndarray
    grid_v_px: np.ndarray
    sigma_px: np.ndarray
    sigma_rms_px: np.ndarray
    centre_px: float | None
    corners_px: dict[str, float | None]
    distance_mm: float | None
    method: str
    noise_px: float
    views: int

    @property
    def max_px(self) -> float | None:
        """Largest σ over the grid, px (None if every pixel is masked)."""
        s = self.sigma_px[np.isfinite(self.sigma_px)]
        return float(s.max()) if s.size else None

    @property
    def median_px(self) -> float | None:
        """Median σ over the grid, px (None if every pixel is masked)."""
        s = self.sigma_px[np.isfinite(self.sigma_px)]
        return float(np.median(s)) if s.size else None

    def summary(self) -> str:
        """One line: ``projection σ: centre X px, corners A/B/C/D px (mrcal mean-frames, ...)``."""

        def num(x: float | None) -> str:
            return "n/a" if x is None else f"{x:.3f}"

        where = "at infinity" if self.distance_mm is None else f"at {self.distance_mm:g} mm"
        corners = "/".join(num(self.corners_px[k]) for k in CORNER_NAMES)
        return (
            f"projection σ: centre {num(self.centre_px)} px, corners {corners} px "
            f"(mrcal {self.method}, {where})"
        )

    def as_dict(self) -> dict[str, Any]:
        """JSON document: the ``uncertainty`` key (None where masked)."""
        return {
            "grid": {"u_px": self.grid_u_px.tolist(), "v_px": self.grid_v_px.tolist()},
            "sigma_px": [[_or_none(x) for x in row] for row in self.sigma_px.tolist()],
            "centre_px": self.centre_px,
            "corners_px": dict(self.corners_px),
            "distance_mm": self.distance_mm,
            "method": self.method,
            "max_px": self.max_px,
            "median_px": self.median_px,
            "noise_px": self.noise_px,
            "views": self.views,
        }


def projection_uncertainty(
    result: CalibrationResult,
    detections: list[Detection],
    corners_mm: np.ndarray,
    *,
    grid: tuple[int, int] = (17, 13),
    distance_mm: float | None = None,
    fix_aspect: bool = False,
) -> ProjectionUncertainty:
    """Map a calibration's projection uncertainty over the image (mrcal's mean-frames).

    Parameters
    ----------
    result : CalibrationResult
        Any family camval calibrates (``omnidir`` included).
    detections : list of Detection
        The detections it was made from, one per entry of ``result.views``
        (corners a robust calibration dropped are left out, as in the solve).
    corners_mm : ndarray of shape (N, 3)
        The board's corners in its frame, mm.
    grid : (columns, rows)
        Grid pixels across and down the image, corner pixel to corner pixel.
    distance_mm : float, optional
        Distance of the observed points from the camera along their rays, mm;
        None (the default): at infinity.
    fix_aspect : bool
        The solve held ``fx / fy`` (``calibrate_opencv(fix_aspect=True)``); the
        distortion terms it held at zero (``result.held_zero``) get no variance.

    Returns
    -------
    ProjectionUncertainty

    Raises
    ------
    CalibrationError
        A grid under 2 x 2, a distance not positive and finite, detections that
        do not match the result's views, or no more residuals than parameters.
    """
    cols, rows = grid
    if cols < 2 or rows < 2:
        raise CalibrationError(f"the grid must be at least 2 x 2 pixels, got {cols} x {rows}")
    if distance_mm is not None and not (math.isfinite(distance_mm) and distance_mm > 0):
        raise CalibrationError(
            f"distance_mm must be positive and finite (or None), got {distance_mm}"
        )
    cov = calibration_covariance(result, detections, corners_mm, fix_aspect=fix_aspect)
    w, h = result.image_size
    u = np.linspace(0.0, w - 1.0, cols)
    v = np.linspace(0.0, h - 1.0, rows)
    uu, vv = np.meshgrid(u, v)
    special = [((w - 1) / 2, (h - 1) / 2), (0, 0), (w - 1, 0), (w - 1, h - 1), (0, h - 1)]
    q = np.concatenate([np.stack([uu.ravel(), vv.ravel()], axis=1), np.array(special, float)])
    J = mean_frames_jacobian(
        result.camera_model,
        q,
        result.K,
        result.dist,
        result.rvecs,
        result.tvecs,
        result.xi,
        distance_mm=distance_mm,
    )
    # a solve that bowed the board has the warp's terms after the intrinsics: they
    # move no fixed point's projection, only through their correlations
    n_int = len(cov.intrinsic_names)
    J = np.insert(J, [n_int] * (len(cov.names) - n_int), 0.0, axis=2)
    worst, rms = _sigmas(J, cov.covariance)
    n = cols * rows
    return ProjectionUncertainty(
        grid_u_px=u,
        grid_v_px=v,
        sigma_px=worst[:n].reshape(rows, cols),
        sigma_rms_px=rms[:n].reshape(rows, cols),
        centre_px=_or_none(worst[n]),
        corners_px={k: _or_none(s) for k, s in zip(CORNER_NAMES, worst[n + 1 :], strict=True)},
        distance_mm=None if distance_mm is None else float(distance_mm),
        method=METHOD,
        noise_px=cov.sigma_px,
        views=len(result.rvecs),
    )


def uncertainty_or_none(
    result: CalibrationResult, detections: list[Detection], corners_mm: np.ndarray
) -> ProjectionUncertainty | None:
    """:func:`projection_uncertainty` at infinity, or None where it cannot be had.

    None where it raises a :class:`~camval.calibrate.results.CalibrationError`
    (no more residuals than parameters).
    """
    try:
        return projection_uncertainty(result, detections, corners_mm)
    except CalibrationError:
        return None


def uncertainty_data(
    result: CalibrationResult, detections: list[Detection], corners_mm: np.ndarray
) -> dict[str, Any]:
    """``{"uncertainty": ...}`` for a report's data, ``{}`` where there is none.

    See :func:`uncertainty_or_none`.
    """
    pu = uncertainty_or_none(result, detections, corners_mm)
    return {} if pu is None else {"uncertainty": pu.as_dict()}
