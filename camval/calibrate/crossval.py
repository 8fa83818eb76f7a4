"""Cross-validation of a calibration: two halves of the views, two models, one difference.

Residuals and covariances say how well a model fits its own data and how noise
moves its parameters; they say nothing of whether the model family is right
(mrcal's argument). Splitting the views into two halves (seeded), calibrating
each and comparing the two models' projections over the image measures what the
calibration really pins down. Each grid pixel is unprojected to a ray by model
A, and projected by model B after the rotation between their camera frames that
best aligns them (a pose difference is not a model difference); the covariance
predicts that difference too, by propagating each half's intrinsic covariance
(:mod:`camval.calibrate.covariance`) through the same comparison.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from camval.calibrate.covariance import (
    covariance_root,
    intrinsic_covariance,
    intrinsic_vector,
    numerical_jacobian,
    spread_after_refit,
    with_intrinsics,
)
from camval.calibrate.opencv import (
    CalibrationError,
    CalibrationResult,
    CameraModel,
    project_points,
    usable_views,
)
from camval.calibrate.robust import calibrate_robust
from camval.detect.checkerboard import Detection

__all__ = ["CrossValidation", "cross_validate"]

GRID = (33, 25)
"""Grid points across and down the image where the two halves' models are compared."""


@dataclass(frozen=True)
class CrossValidation:
    """Two halves of the views calibrated apart and compared.

    Attributes
    ----------
    rms_px, max_px : float
        Projection difference of the two halves' models over the image grid.
    predicted_rms_px : float
        What the two halves' covariances predict for that RMS.
    covered_rms_px, covered_predicted_rms_px : float
        The same inside the region the boards covered (the convex hull of every
        detected corner): outside it a model extrapolates.
    views_a, views_b : list of str
        The images of each half.
    rotation_deg : float
        The rotation between the halves' camera frames taken out before comparing.
    """

    rms_px: float
    max_px: float
    predicted_rms_px: float
    covered_rms_px: float
    covered_predicted_rms_px: float
    views_a: list[str]
    views_b: list[str]
    rotation_deg: float

    def as_dict(self) -> dict[str, Any]:
        """JSON document (``cross_validation``)."""
        return {
            "rms_px": self.rms_px,
            "max_px": self.max_px,
            "predicted_rms_px": self.predicted_rms_px,
            "covered_rms_px": self.covered_rms_px,
            "covered_predicted_rms_px": self.covered_predicted_rms_px,
            "views_a": self.views_a,
            "views_b": self.views_b,
            "rotation_deg": self.rotation_deg,
        }


def _unproject(model: str, pix: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Unproject pixels (N, 2) to unit rays (N, 3) (NaN where the model does not invert)."""
    import cv2

    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    pts = np.ascontiguousarray(pix, dtype=np.float64).reshape(-1, 1, 2)
    if model == "fisheye":
        xy = cv2.fisheye.undistortPoints(pts, K, dist, criteria=crit).reshape(-1, 2)
    else:
        xy = cv2.undistortPoints(pts, K, dist, criteria=crit).reshape(-1, 2)
    rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    # the inverse must come back to the pixel; elsewhere the model does not invert
    back = project_points(model, rays, np.zeros(3), np.zeros(3), K, dist)
    bad = ~np.all(np.isfinite(back), axis=1) | (np.linalg.norm(back - pix, axis=1) > 1e-3)
    rays[bad] = np.nan
    return rays


def _difference(
    model: str, pix: np.ndarray, theta_a: np.ndarray, theta_b: np.ndarray, rvec: np.ndarray
) -> np.ndarray:
    """Model B's projection of model A's rays, rotated, less the pixels (N, 2)."""
    Ka, da = with_intrinsics(theta_a)
    Kb, db = with_intrinsics(theta_b)
    rays = _unproject(model, pix, Ka, da)
    out = np.full_like(pix, np.nan)
    ok = np.all(np.isfinite(rays), axis=1)
    out[ok] = project_points(model, rays[ok], rvec, np.zeros(3), Kb, db) - pix[ok]
    return out


def _best_rotation(model: str, pix: np.ndarray, ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    from scipy.optimize import least_squares

    def residual(rvec: np.ndarray) -> np.ndarray:
        d = _difference(model, pix, ta, tb, rvec)
        return np.nan_to_num(d[np.all(np.isfinite(d), axis=1)].ravel())

    return least_squares(residual, np.zeros(3), method="lm", xtol=1e-14, ftol=1e-14).x


def cross_validate(
    detections: list[Detection],
    corners_mm: np.ndarray,
    image_size: tuple[int, int],
    *,
    camera_model: CameraModel = "pinhole5",
    solver: str = "opencv",
    device: str = "cpu",
    seed: int = 0,
) -> CrossValidation:
    """Calibrate two seeded halves of the views and compare their models over the image.

    Parameters
    ----------
    detections, corners_mm, image_size, camera_model, solver, device
        As in :func:`camval.calibrate.robust.calibrate_robust`.
    seed : int
        Seed of the split.

    Raises
    ------
    CalibrationError
        Fewer than six usable views (three a half), or the omnidirectional model.
    """
    if camera_model == "omnidir":
        raise CalibrationError("--cross-validate supports the pinhole models and fisheye")
    used, _ = usable_views(detections)
    if len(used) < 6:
        raise CalibrationError(
            f"cross-validation needs at least 6 views with the board (3 a half), got {len(used)}"
        )
    (fa, da, names_a), (fb, db, names_b) = _calibrate_halves(
        detections,
        used,
        corners_mm,
        image_size,
        camera_model=camera_model,
        solver=solver,
        device=device,
        seed=seed,
    )
    w, h = image_size
    u, v = np.meshgrid(np.linspace(0, w - 1, GRID[0]), np.linspace(0, h - 1, GRID[1]))
    pix = np.stack([u.ravel(), v.ravel()], axis=1)
    ta, tb = intrinsic_vector(fa), intrinsic_vector(fb)
    rvec = _best_rotation(camera_model, pix, ta, tb)
    diff = _difference(camera_model, pix, ta, tb, rvec)
    ok = np.all(np.isfinite(diff), axis=1)
    if ok.sum() < 0.5 * len(pix):
        raise CalibrationError(
            "the two halves' models do not invert over half of the image: the views "
            "do not reach far enough into the frame for this model"
        )
    length = np.hypot(*diff[ok].T)
    inside = _covered(pix[ok], used)
    if inside.sum() < 4:
        raise CalibrationError("the boards cover too little of the image to cross-validate")
    G, J_rot = _prediction(camera_model, pix[ok], ta, tb, rvec, fa, da, fb, db, corners_mm)
    predicted = _rms_less_rotation(G, J_rot)
    rows = np.repeat(inside, 2)  # x and y of each grid point
    covered = _rms_less_rotation(G[rows], J_rot[rows])
    return CrossValidation(
        rms_px=float(np.sqrt(np.mean(length**2))),
        max_px=float(length.max()),
        predicted_rms_px=predicted,
        covered_rms_px=float(np.sqrt(np.mean(length[inside] ** 2))),
        covered_predicted_rms_px=covered,
        views_a=names_a,
        views_b=names_b,
        rotation_deg=float(np.degrees(np.linalg.norm(rvec))),
    )


def _calibrate_halves(
    detections: list[Detection],
    used: list[Detection],
    corners_mm: np.ndarray,
    image_size: tuple[int, int],
    *,
    camera_model: CameraModel,
    solver: str,
    device: str,
    seed: int,
) -> list[tuple[CalibrationResult, list[Detection], list[str]]]:
    """Split the usable views into two seeded halves and calibrate each (robustly).

    Parameters
    ----------
    detections : list of Detection
        Every image's detection.
    used : list of Detection
        The usable ones (:func:`~camval.calibrate.opencv.usable_views`); half A is
        the first half of a seeded permutation of them, half B the rest.

    Returns
    -------
    list of (CalibrationResult, list of Detection, list of str)
        For half A then half B: the fit, the detections it was given (the other
        half's views marked not found) and the images it used.
    """
    order = np.random.default_rng(seed).permutation(len(used))
    half_a = {id(used[k]) for k in order[: len(used) // 2]}
    halves = []
    for in_half in (lambda d: id(d) in half_a, lambda d: id(d) not in half_a):
        dets = [
            d if in_half(d) or not d.found else replace(d, found=False, reason="other half")
            for d in detections
        ]
        fit = calibrate_robust(
            dets, corners_mm, image_size, camera_model=camera_model, solver=solver, device=device
        )
        names = [d.image for d, v in zip(dets, fit.views, strict=True) if v.rms_px is not None]
        halves.append((fit, dets, names))
    return halves


def _covered(pix: np.ndarray, used: list[Detection]) -> np.ndarray:
    """Which pixels (N, 2) lie in the convex hull of every corner of ``used`` (N,) bool."""
    import cv2

    hull = cv2.convexHull(np.concatenate([d.corners_px for d in used]).astype(np.float32))
    return np.array([cv2.pointPolygonTest(hull, (float(x), float(y)), False) >= 0 for x, y in pix])


def _prediction(
    model: str,
    pix: np.ndarray,
    ta: np.ndarray,
    tb: np.ndarray,
    rvec: np.ndarray,
    fa: CalibrationResult,
    da: list[Detection],
    fb: CalibrationResult,
    db: list[Detection],
    corners_mm: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """First-order spread of the difference, and its change with the frames' rotation.

    Returns ``G`` of shape (2 N, P), each half's intrinsic covariance carried
    through the comparison (``G Gᵀ`` is the difference's covariance), and
    ``J_rot`` of shape (2 N, 3), the difference's derivative in the rotation.
    """
    parts = []
    for theta, fit, dets, fn in (
        (ta, fa, da, lambda t: _difference(model, pix, t, tb, rvec)),
        (tb, fb, db, lambda t: _difference(model, pix, ta, t, rvec)),
    ):
        root = covariance_root(intrinsic_covariance(fit, dets, corners_mm))
        parts.append(numerical_jacobian(fn, theta) @ root)
    J_rot = numerical_jacobian(lambda r: _difference(model, pix, ta, tb, r), rvec)
    return np.concatenate(parts, axis=1), J_rot


def _rms_less_rotation(G: np.ndarray, J_rot: np.ndarray) -> float:
    """Predicted RMS over the points of ``G`` once the rotation the comparison refits is out."""
    Q_G = spread_after_refit(G, J_rot)
    return float(np.sqrt(np.sum(Q_G**2) / (len(G) // 2)))
