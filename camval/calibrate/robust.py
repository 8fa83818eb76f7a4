"""Calibration that survives real image sets: outlier views and corners re-solved without.

A real set has a view with motion blur or a board that bent, and corners that a
reflection or a dust speck moved. One pass of the solver (OpenCV's or camval's)
takes them at face value. :func:`calibrate_robust` solves, drops

* corners whose residual is beyond ``corner_sigma`` times the residual spread
  (σ from the median residual length, which for Gaussian noise of σ per axis is
  σ √(2 ln 2)), as long as they are few (at most ``max_corner_fraction`` of the
  corners; more than that is a model that does not fit, not outliers, and
  nothing is dropped), first: one bad corner makes its whole view look bad;
* then views whose reprojection RMS is over three times the median of the views,

re-solves, and says which it dropped in the result's ``notes`` and views.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from camval.calibrate.opencv import (
    CalibrationResult,
    CameraModel,
    InitialIntrinsics,
    calibrate_opencv,
    corners_used,
    project_points,
)
from camval.detect.checkerboard import Detection
from camval.errors import CamvalError

__all__ = ["calibrate_once", "calibrate_robust", "corner_residuals_px"]

CORNER_SIGMA = 8.0
"""Corners with residuals beyond this many σ (per axis) are outliers (Gaussian noise
reaches it with probability e^-32; real residuals at a frame edge, where a model
fits worst, reach 5 σ: those are misfit, not outliers)."""

MAX_CORNER_FRACTION = 0.02
"""At most this fraction of all corners may be dropped as outliers."""


def calibrate_once(
    detections: list[Detection],
    corners_mm: np.ndarray,
    image_size: tuple[int, int],
    *,
    camera_model: CameraModel = "pinhole5",
    solver: str = "opencv",
    device: str = "cpu",
    guess: InitialIntrinsics | None = None,
) -> CalibrationResult:
    """One solve with OpenCV or camval's torch solver; views carry their detection figures.

    ``guess`` starts the solver from given intrinsics (see
    :class:`~camval.calibrate.opencv.InitialIntrinsics`).
    """
    if solver == "torch":
        from camval.calibrate.torch_solver import calibrate_torch

        result = calibrate_torch(
            detections,
            corners_mm,
            image_size,
            camera_model=camera_model,
            device=device,
            guess=guess,
        )
    elif solver == "opencv":
        result = calibrate_opencv(
            detections, corners_mm, image_size, camera_model=camera_model, guess=guess
        )
    else:
        raise CamvalError(f"unknown solver {solver!r}; use 'opencv' or 'torch'")
    views = [
        replace(
            v,
            square_px=d.square_px,
            sharpness_px=d.sharpness_px,
            accuracy_path=d.accuracy_path,
        )
        for v, d in zip(result.views, detections, strict=True)
    ]
    return replace(result, views=views)


def corner_residuals_px(
    result: CalibrationResult, detections: list[Detection], corners_mm: np.ndarray
) -> list[np.ndarray | None]:
    """Residual vectors (detected - projected) of the corners each view used, px.

    One entry per detection: an array of shape (N, 2) over the corners the
    calibration used (:func:`~camval.calibrate.opencv.corners_used`), or None for a
    view it did not use.
    """
    out: list[np.ndarray | None] = []
    poses = iter(zip(result.rvecs, result.tvecs, strict=True))
    for d in corners_used(detections, result):
        if d is None:
            out.append(None)
            continue
        r, t = next(poses)
        proj = project_points(
            result.camera_model, corners_mm[d.ids], r, t, result.K, result.dist, result.xi
        )
        out.append(d.corners_px - proj)
    return out


def calibrate_robust(
    detections: list[Detection],
    corners_mm: np.ndarray,
    image_size: tuple[int, int],
    *,
    camera_model: CameraModel = "pinhole5",
    solver: str = "opencv",
    device: str = "cpu",
    corner_sigma: float = CORNER_SIGMA,
    max_corner_fraction: float = MAX_CORNER_FRACTION,
    guess: InitialIntrinsics | None = None,
) -> CalibrationResult:
    """Calibrate, drop outlier views and corners, re-solve; say what was dropped.

    Parameters
    ----------
    detections, corners_mm, image_size, camera_model
        As in :func:`camval.calibrate.opencv.calibrate_opencv`.
    solver : {"opencv", "torch"}
    device : str
        Torch device for ``solver="torch"``.
    corner_sigma : float
        Outlier threshold in σ of the per-axis residual spread.
    max_corner_fraction : float
        Above this fraction of outlier corners nothing is dropped (a misfit).
    guess : InitialIntrinsics, optional
        Start every solve from these intrinsics.

    Returns
    -------
    CalibrationResult
        With ``views`` for every detection (dropped ones say why) and ``notes``.
    """

    def solve(dets: list[Detection]) -> CalibrationResult:
        return calibrate_once(
            dets,
            corners_mm,
            image_size,
            camera_model=camera_model,
            solver=solver,
            device=device,
            guess=guess,
        )

    dets = list(detections)
    result = solve(dets)
    notes: list[str] = list(result.notes)
    # corners far beyond the residual spread first: one bad corner makes its view look bad
    dets, dropped_corners, said = _drop_outlier_corners(
        result, dets, corners_mm, corner_sigma, max_corner_fraction
    )
    notes += said
    if dropped_corners:
        result = solve(dets)
    # then views far above the others
    dets, dropped_views, said = _drop_outlier_views(result, dets)
    notes += said
    if dropped_views:
        result = solve(dets)
    # the views dropped as outliers were found: say why they were not used
    views = [
        replace(v, found=True, reason=dropped_views[k], outlier=True) if k in dropped_views else v
        for k, v in enumerate(result.views)
    ]
    views = [
        replace(v, dropped_corners=tuple(dropped_corners.get(k, ()))) for k, v in enumerate(views)
    ]
    return replace(result, views=views, notes=tuple(dict.fromkeys(notes)))


def _drop_outlier_corners(
    result: CalibrationResult,
    detections: list[Detection],
    corners_mm: np.ndarray,
    corner_sigma: float,
    max_corner_fraction: float,
) -> tuple[list[Detection], dict[int, list[int]], list[str]]:
    """Drop the corners whose residual in ``result`` is beyond ``corner_sigma`` σ.

    σ is the per-axis residual spread, from the median residual length. When more
    than ``max_corner_fraction`` of the corners (and more than one) are beyond it,
    the residuals are heavy-tailed, a misfit: nothing is dropped and a note says so.

    Returns
    -------
    detections : list of Detection
        The detections less the dropped corners (a new list).
    dropped : dict of int to list of int
        Index of each view that lost corners, to the board indices it lost.
    notes : list of str
        One line each: what was dropped, or why nothing was.
    """
    dets = list(detections)
    notes: list[str] = []
    res = corner_residuals_px(result, dets, corners_mm)
    lengths = np.concatenate([np.hypot(*e.T) for e in res if e is not None])
    sigma = float(np.median(lengths)) / math.sqrt(2 * math.log(2))
    limit = corner_sigma * sigma
    dropped_corners: dict[int, list[int]] = {}
    beyond = int(np.sum(lengths > limit))
    if beyond > max(1.0, max_corner_fraction * len(lengths)):
        notes.append(
            f"{beyond} of {len(lengths)} corners lie beyond {corner_sigma:g} sigma "
            f"({limit:.3f} px): heavy-tailed residuals, a model that does not fit rather "
            "than outliers; none dropped"
        )
    elif beyond:
        for k, e in enumerate(res):
            if e is None:
                continue
            far = np.hypot(*e.T) > limit
            if not far.any():
                continue
            ids = dets[k].ids[far]
            dropped_corners[k] = [int(i) for i in ids]
            listed = ", ".join(
                f"{i} ({r:.2f} px)" for i, r in zip(ids, np.hypot(*e[far].T), strict=True)
            )
            notes.append(
                f"{dets[k].image}: corner(s) {listed} dropped, beyond {corner_sigma:g} sigma "
                f"({limit:.3f} px)"
            )
            dets[k] = replace(dets[k], corners_px=dets[k].corners_px[~far], ids=dets[k].ids[~far])
    return dets, dropped_corners, notes


def _drop_outlier_views(
    result: CalibrationResult, detections: list[Detection]
) -> tuple[list[Detection], dict[int, str], list[str]]:
    """Drop the views ``result`` flags as outliers, if at least three views remain.

    Returns
    -------
    detections : list of Detection
        The detections with the dropped views marked not found, with why (a new list).
    dropped : dict of int to str
        Index of each dropped view, to why.
    notes : list of str
        One line a dropped view.
    """
    dets = list(detections)
    notes: list[str] = []
    bad = [k for k, v in enumerate(result.views) if v.outlier and v.rms_px is not None]
    used = sum(v.rms_px is not None for v in result.views)
    dropped_views: dict[int, str] = {}
    if bad and used - len(bad) >= 3:
        median = float(np.median([v.rms_px for v in result.views if v.rms_px is not None]))
        for k in bad:
            why = (
                f"dropped: reprojection RMS {result.views[k].rms_px:.3f} px, "
                f"over 3x the median of the views ({median:.3f} px)"
            )
            dropped_views[k] = why
            notes.append(f"{dets[k].image}: {why}")
            dets[k] = replace(dets[k], found=False, reason=why)
    return dets, dropped_views, notes
