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

With ``reject_outliers`` the corner step is mrcal's iterative rejection by the
estimated noise instead (:func:`reject_outlier_corners`): σ per axis is the RMS of
the inliers' residuals; while any inlier is beyond ``trigger_sigma`` (5) σ on
either axis, every inlier beyond ``reject_sigma`` (4) σ is rejected and the set
re-solved, up to ``max_passes`` times. With ``board_deformation`` (torch solver)
the board's warp is solved with the rest
(:func:`camval.calibrate.torch_solver.calibrate_torch`) and the residuals are
those of the warped board.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from camval.calibrate.opencv import (
    CalibrationError,
    CalibrationResult,
    CameraModel,
    InitialIntrinsics,
    calibrate_opencv,
    corners_used,
    project_points,
)
from camval.calibrate.results import OutlierRejection, ViewResult
from camval.calibrate.torch_solver import warped_board_mm
from camval.detect.checkerboard import Detection
from camval.errors import CamvalError

__all__ = [
    "calibrate_once",
    "calibrate_robust",
    "corner_residuals_px",
    "reject_outlier_corners",
]

CORNER_SIGMA = 8.0
"""Corners with residuals beyond this many σ (per axis) are outliers (Gaussian noise
reaches it with probability e^-32; real residuals at a frame edge, where a model
fits worst, reach 5 σ: those are misfit, not outliers)."""

MAX_CORNER_FRACTION = 0.02
"""At most this fraction of all corners may be dropped as outliers."""

REJECT_SIGMA = 4.0
"""Iterative rejection: in a pass that finds outliers, inliers beyond this many σ
(either axis) are rejected (mrcal's ``k0``, ``markOutliers`` in mrcal.c)."""

TRIGGER_SIGMA = 5.0
"""Iterative rejection: a pass finds outliers when an inlier is beyond this many σ
(either axis) (mrcal's ``k1``); Gaussian noise reaches it with probability 6e-7 an
axis."""

MAX_PASSES = 10
"""Iterative rejection: at most this many rejecting passes (each one a re-solve)."""


def calibrate_once(
    detections: list[Detection],
    corners_mm: np.ndarray,
    image_size: tuple[int, int],
    *,
    camera_model: CameraModel = "pinhole5",
    solver: str = "opencv",
    device: str = "cpu",
    guess: InitialIntrinsics | None = None,
    held_zero: tuple[str, ...] = (),
    board_deformation: bool = False,
) -> CalibrationResult:
    """One solve with OpenCV or camval's torch solver; views carry their detection figures.

    ``board_deformation`` solves the board's warp too (the torch solver only; see
    :func:`~camval.calibrate.torch_solver.calibrate_torch`).

    ``guess`` starts the solver from given intrinsics (see
    :class:`~camval.calibrate.opencv.InitialIntrinsics`); ``held_zero`` holds
    distortion terms at zero (OpenCV's solver only, see
    :func:`~camval.calibrate.opencv.calibrate_opencv`).
    """
    if held_zero and solver != "opencv":
        raise CamvalError("holding distortion terms at zero needs the opencv solver")
    if board_deformation and solver != "torch":
        raise CalibrationError(
            "board deformation is solved by camval's torch solver only (solver='torch'); "
            "OpenCV's calibrateCamera holds the board flat"
        )
    if solver == "torch":
        from camval.calibrate.torch_solver import calibrate_torch

        result = calibrate_torch(
            detections,
            corners_mm,
            image_size,
            camera_model=camera_model,
            device=device,
            guess=guess,
            board_deformation=board_deformation,
        )
    elif solver == "opencv":
        result = calibrate_opencv(
            detections,
            corners_mm,
            image_size,
            camera_model=camera_model,
            guess=guess,
            held_zero=held_zero,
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
    view it did not use. A result with a board warp projects the warped board.
    """
    out: list[np.ndarray | None] = []
    corners_mm = warped_board_mm(corners_mm, result.board_warp_mm)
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
    board_deformation: bool = False,
    reject_outliers: bool = False,
    held_zero: tuple[str, ...] = (),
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
    board_deformation : bool
        Solve the board's warp with the rest (``solver="torch"`` only).
    reject_outliers : bool
        Reject corners iteratively by the estimated noise instead of the one
        ``corner_sigma`` cut (:func:`reject_outlier_corners`; ``outlier_rejection``).
    held_zero : tuple of str
        Distortion terms every solve holds at zero (:func:`calibrate_once`).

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
            board_deformation=board_deformation,
            held_zero=held_zero,
        )

    dets = list(detections)
    result = solve(dets)
    notes: list[str] = list(result.notes)
    # corners far beyond the residual spread first: one bad corner makes its view look bad
    if reject_outliers:
        result, dets, dropped_corners, rejection, said = reject_outlier_corners(
            result, dets, corners_mm, solve
        )
    else:
        rejection = None
        dets, dropped_corners, said = _drop_outlier_corners(
            result, dets, corners_mm, corner_sigma, max_corner_fraction
        )
        result = solve(dets) if dropped_corners else result
    notes += said
    # then views far above the others
    dets, dropped_views, said = _drop_outlier_views(result, dets)
    notes += said
    if dropped_views:
        result = solve(dets)
    views = _views_marked(result.views, dropped_views, dropped_corners)
    notes_once = tuple(dict.fromkeys(notes))
    return replace(result, views=views, notes=notes_once, outlier_rejection=rejection)


def _views_marked(
    views: list[ViewResult], dropped_views: dict[int, str], dropped_corners: dict[int, list[int]]
) -> list[ViewResult]:
    """Say why each dropped view was not used (it was found) and which corners each lost."""
    views = [
        replace(v, found=True, reason=dropped_views[k], outlier=True) if k in dropped_views else v
        for k, v in enumerate(views)
    ]
    return [
        replace(v, dropped_corners=tuple(dropped_corners.get(k, ()))) for k, v in enumerate(views)
    ]


def reject_outlier_corners(
    result: CalibrationResult,
    detections: list[Detection],
    corners_mm: np.ndarray,
    solve: Callable[[list[Detection]], CalibrationResult],
    *,
    reject_sigma: float = REJECT_SIGMA,
    trigger_sigma: float = TRIGGER_SIGMA,
    max_passes: int = MAX_PASSES,
) -> tuple[CalibrationResult, list[Detection], dict[int, list[int]], OutlierRejection, list[str]]:
    """Reject corners by the noise the residuals show, re-solving until nothing changes.

    mrcal's scheme (``markOutliers`` in mrcal.c): σ per axis is the RMS of the
    inliers' residual components (zero mean assumed, as after a least-squares
    fit); a pass that finds an inlier beyond ``trigger_sigma`` σ on x or y rejects
    every inlier beyond ``reject_sigma`` σ on x or y (the margin spares most
    re-solves) and the set is solved again without them. Unlike mrcal, each pass
    also re-admits the rejected corners that the latest solve puts within
    ``reject_sigma`` σ: a pass taken while an outlier still bends the fit rejects
    good corners with it (4 of 635 on a planted set), and the next solve, without
    that outlier, gives them back. A pass that changes nothing ends it.

    Parameters
    ----------
    result : CalibrationResult
        The solve of ``detections``.
    detections : list of Detection
        What ``result`` solved (one per view).
    corners_mm : ndarray of shape (N, 3)
        Every board corner (board frame, mm).
    solve : callable
        Detections to a new solve (the same solver and options).
    reject_sigma, trigger_sigma : float
        The thresholds, in σ.
    max_passes : int
        At most this many passes that change the inliers (each one a re-solve).

    Returns
    -------
    result : CalibrationResult
        The last solve.
    detections : list of Detection
        Less the rejected corners (a new list).
    dropped : dict of int to list of int
        Index of each view that lost corners, to the board indices it lost.
    rejection : OutlierRejection
        σ at the end, the count rejected, the passes.
    notes : list of str
        One line a view that lost corners, and one summary line.
    """
    full = list(detections)
    out = [np.zeros(len(d.ids), bool) for d in full]  # rejected, per corner of each view
    total = sum(len(d.ids) for d in corners_used(full, result) if d is not None)
    passes, converged = 0, False
    while True:
        # every corner's residual, the rejected ones' too, under the latest solve
        res = corner_residuals_px(result, full, corners_mm)
        sigma, new_out = _rejection_pass(res, out, reject_sigma, trigger_sigma)
        if all(np.array_equal(a, b) for a, b in zip(out, new_out, strict=True)):
            converged = True
            break
        if passes == max_passes:
            break
        passes += 1
        out = new_out
        result = solve(_kept(full, out))
    dropped = {k: [int(i) for i in full[k].ids[o]] for k, o in enumerate(out) if o.any()}
    n = sum(len(v) for v in dropped.values())
    rejection = OutlierRejection(sigma, reject_sigma, trigger_sigma, n, total, passes, converged)
    notes = [
        f"{full[k].image}: corner(s) {', '.join(map(str, ids))} rejected as outliers"
        for k, ids in sorted(dropped.items())
    ]
    notes.append(
        f"outlier rejection: {n} of {total} corners beyond {reject_sigma:g} sigma, "
        f"sigma {sigma:.3f} px per axis, {passes} pass(es)"
        + ("" if converged else f", stopped at the limit of {max_passes}")
    )
    return result, _kept(full, out), dropped, rejection, notes


def _rejection_pass(
    res: list[np.ndarray | None],
    out: list[np.ndarray],
    reject_sigma: float,
    trigger_sigma: float,
) -> tuple[float, list[np.ndarray]]:
    """One pass of :func:`reject_outlier_corners`: σ of the inliers and the new rejected sets.

    Parameters
    ----------
    res : list of (ndarray of shape (N_k, 2) or None)
        Every corner's residual in each view, px (None: a view the solve did not use).
    out : list of ndarray of bool, shape (N_k,)
        The corners rejected so far.

    Returns
    -------
    sigma : float
        RMS of the inliers' residual components, px.
    out : list of ndarray of bool
        Rejected after this pass: those still beyond ``reject_sigma`` σ, and, when an
        inlier is beyond ``trigger_sigma`` σ, every inlier beyond ``reject_sigma`` σ.
    """
    inliers = [e[~o] for e, o in zip(res, out, strict=True) if e is not None]
    sigma = float(np.sqrt(np.mean(np.concatenate(inliers) ** 2)))
    trigger = any(np.any(np.abs(e) > trigger_sigma * sigma) for e in inliers)
    new_out = []
    for e, o in zip(res, out, strict=True):
        if e is None:
            new_out.append(o)
            continue
        beyond = np.any(np.abs(e) > reject_sigma * sigma, axis=1)
        new_out.append(beyond if trigger else o & beyond)
    return sigma, new_out


def _kept(detections: list[Detection], out: list[np.ndarray]) -> list[Detection]:
    """Return the detections less their rejected corners (``out``, per view)."""
    return [
        replace(d, corners_px=d.corners_px[~o], ids=d.ids[~o]) if o.any() else d
        for d, o in zip(detections, out, strict=True)
    ]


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
