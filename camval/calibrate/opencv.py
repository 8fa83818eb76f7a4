"""Camera calibration with OpenCV.

Pinhole with Brown-Conrady (5), rational (8) or thin-prism (12) distortion, and the
Kannala-Brandt fisheye model.

Input is a list of :class:`~camval.detect.checkerboard.Detection` and the board's
corner coordinates; boards that were not found are carried as per-view results.
Output is a frozen :class:`CalibrationResult` with the camera matrix, distortion in
OpenCV's order, reprojection RMS, per-parameter standard deviations (from the
Jacobian of every residual, :mod:`camval.calibrate.uncertainty`), per-view
residuals and outlier views.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from camval.calibrate.results import (
    _INTRINSIC_NAMES,
    _N_DIST,
    CAMERA_MODELS,
    OPENCV_MODELS,
    CalibrationError,
    CalibrationResult,
    CameraIntrinsics,
    CameraModel,
    InitialIntrinsics,
    ViewResult,
)
from camval.calibrate.uncertainty import parameter_covariance
from camval.detect.checkerboard import Detection

__all__ = [
    "CAMERA_MODELS",
    "CalibrationError",
    "CalibrationResult",
    "CameraIntrinsics",
    "InitialIntrinsics",
    "ViewResult",
    "calibrate_opencv",
    "corners_used",
    "project_points",
    "usable_views",
]


def project_points(
    camera_model: str,
    points: np.ndarray,
    rvec: np.ndarray,
    tvec: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    xi: float | None = None,
) -> np.ndarray:
    """Pixels (N, 2) of points (N, 3) under a pose, by a camera model family.

    ``camera_model`` is ``fisheye`` (Kannala-Brandt), ``omnidir`` (Mei, with ``xi``),
    any OpenCV Brown-Conrady model, or a model of
    :mod:`camval.calibrate.central_models` (NaN where it cannot image a point).
    """
    import cv2

    pts = np.ascontiguousarray(points, dtype=np.float64)
    r = np.asarray(rvec, dtype=np.float64).reshape(3)
    t = np.asarray(tvec, dtype=np.float64).reshape(3)
    dist = np.asarray(dist, dtype=np.float64)
    if camera_model not in OPENCV_MODELS:
        from camval.calibrate.central_models import project_central

        R, _ = cv2.Rodrigues(r)
        return project_central(camera_model, pts.reshape(-1, 3) @ R.T + t, K, dist)
    if camera_model == "fisheye":
        out, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), r, t, K, dist)
    elif camera_model == "omnidir":
        out, _ = cv2.omnidir.projectPoints(
            pts.reshape(1, -1, 3), r.reshape(1, 3), t.reshape(1, 3), K, xi, dist
        )
    else:
        out, _ = cv2.projectPoints(pts, r, t, K, dist)
    return out.reshape(-1, 2)


def _not_enough_views(used: int, detections: list[Detection]) -> CalibrationError:
    """Build the error for too few usable views, with what the images said."""
    lost = [d for d in detections if not (d.found and len(d.ids) >= 6)]
    said = "; ".join(f"{d.image or 'image'}: {d.reason or 'too few corners'}" for d in lost[:3])
    more = f" (and {len(lost) - 3} more)" if len(lost) > 3 else ""
    return CalibrationError(
        f"only {used} of {len(detections)} view(s) with a detected board; calibration needs at "
        f"least 3 (10 or more are advised)" + (f". {said}{more}" if said else "")
    )


def corners_used(detections: list[Detection], result: CalibrationResult) -> list[Detection | None]:
    """Return the detections as the calibration used them, one per view of ``result``.

    None for a view the calibration did not use; else the detection less the
    corners a robust calibration dropped (``ViewResult.dropped_corners``).
    """
    out: list[Detection | None] = []
    for d, v in zip(detections, result.views, strict=True):
        if v.rms_px is None:
            out.append(None)
        elif v.dropped_corners:
            keep = ~np.isin(d.ids, v.dropped_corners)
            out.append(replace(d, corners_px=d.corners_px[keep], ids=d.ids[keep]))
        else:
            out.append(d)
    return out


def _check_views(
    obj: list[np.ndarray],
    img: list[np.ndarray],
    image_size: tuple[int, int],
    detections: list[Detection] | None = None,
) -> None:
    import cv2

    if len(obj) < 3:
        raise _not_enough_views(len(obj), detections or [])
    # Zhang's method needs boards that are not all parallel to the image plane:
    # look at the perspective part of each board-to-image homography
    tilts = []
    diag = math.hypot(*image_size)
    for o, p in zip(obj, img, strict=True):
        h, _ = cv2.findHomography(o[:, :2], p)
        if h is None:
            continue
        h = h / h[2, 2]
        size = float(np.ptp(o[:, :2], axis=0).max())
        scale = float(np.sqrt(abs(np.linalg.det(h[:2, :2]))))
        tilts.append(max(abs(h[2, 0]), abs(h[2, 1])) * size * diag / max(scale * size, 1e-12))
    if tilts and max(tilts) < 0.02:
        raise CalibrationError(
            "every view shows the board fronto-parallel, so the focal length cannot be told apart "
            "from the board distance; add views with the board tilted by 15-45°"
        )


DEGENERATE_SPREAD_PX = 3.0
"""A view whose corners spread (RMS about their mean) less than this is collapsed."""

COLLINEAR_SPREAD_PX = 0.5
"""A view whose corners spread less than this across their main axis lies on a line."""


def usable_views(detections: list[Detection]) -> tuple[list[Detection], dict[int, str]]:
    """Split the detections into those a solver can use and the degenerate ones.

    Returns
    -------
    used : list of Detection
        Found, at least 6 corners, neither collapsed nor collinear.
    rejected : dict of int to str
        ``id(detection)`` of the degenerate ones, with the reason.
    """
    found = [d for d in detections if d.found and len(d.ids) >= 6]
    rejected = {id(d): why for d in found if (why := _degenerate_view(d.corners_px))}
    return [d for d in found if id(d) not in rejected], rejected


def _degenerate_view(corners_px: np.ndarray) -> str:
    """Why a view cannot constrain a calibration ("" if it can): collapsed or collinear corners."""
    pts = np.asarray(corners_px, dtype=np.float64)
    s = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False) / math.sqrt(len(pts))
    if s[0] < DEGENERATE_SPREAD_PX:
        return f"degenerate view dropped: its corners spread only {s[0]:.2f} px"
    if s[1] < COLLINEAR_SPREAD_PX:
        return f"degenerate view dropped: its corners lie on a line ({s[1]:.2f} px across it)"
    return ""


def calibrate_opencv(
    detections: list[Detection],
    corners_mm: np.ndarray,
    image_size: tuple[int, int],
    *,
    camera_model: CameraModel = "pinhole5",
    fix_aspect: bool = False,
    guess: InitialIntrinsics | None = None,
    held_zero: tuple[str, ...] = (),
) -> CalibrationResult:
    """Calibrate a camera from board detections with OpenCV.

    Parameters
    ----------
    detections : list of Detection
        One per image; those not found are reported, not used.
    corners_mm : ndarray of shape (N, 3)
        The board's corners in its frame (z = 0), mm, in the detections' order.
    image_size : (width, height)
    camera_model : {"pinhole5", "rational8", "thinprism12", "fisheye"}
    fix_aspect : bool
        Keep fx = fy (square pixels).
    guess : InitialIntrinsics, optional
        Start the solver from these intrinsics (OpenCV's intrinsic-guess flags)
        instead of its own initialisation.
    held_zero : tuple of str
        Distortion terms of the ``pinhole5`` model held at zero instead of solved
        (any of ``k1``, ``k2``, ``k3``, and ``p1`` with ``p2``): for a lens whose
        mapping needs fewer terms than the family has, so that the views are not
        spent on terms the lens does not have.

    Raises
    ------
    CalibrationError
        Fewer than three usable views, all views fronto-parallel, a solver
        failure, or terms to hold that the model cannot hold.
    """
    _check_opencv_model(camera_model)
    held = _Held(fix_aspect, _checked_held(camera_model, held_zero))
    used, rejected = usable_views(detections)
    obj = [np.ascontiguousarray(corners_mm[d.ids], dtype=np.float64) for d in used]
    img = [np.ascontiguousarray(d.corners_px, dtype=np.float64) for d in used]
    _check_views(obj, img, image_size, detections)
    rms, K, dist, rvecs, tvecs, xi, order = _solve_dropping_failures(
        used, obj, img, rejected, camera_model, image_size, held, guess
    )
    dropped: list[Detection] = []
    if order is not None:
        # the omnidirectional initialisation may drop views: carry them as unused
        dropped = [used[k] for k in range(len(used)) if k not in order]
        used = [used[k] for k in order]
        obj = [obj[k] for k in order]
        img = [img[k] for k in order]
    w, h = image_size
    rvecs = [np.asarray(r).ravel() for r in rvecs]
    tvecs = [np.asarray(t).ravel() for t in tvecs]
    view_rms = []
    for o, p, r, t in zip(obj, img, rvecs, tvecs, strict=True):
        proj = project_points(camera_model, o, r, t, K, dist, xi)
        view_rms.append(float(np.sqrt(np.mean(np.sum((proj - p) ** 2, axis=1)))))
    notes = tuple(f"{d.image}: {rejected[id(d)]}" for d in detections if id(d) in rejected)
    std = _intrinsic_std(camera_model, obj, img, K, dist, rvecs, tvecs, xi, held)
    return CalibrationResult(
        camera_model,
        (w, h),
        np.asarray(K, float),
        np.asarray(dist, float),
        float(rms),
        std,
        _view_results(detections, used, view_rms, rejected, dropped),
        rvecs,
        tvecs,
        xi=xi,
        notes=notes,
        held_zero=held.zero,
    )


def _check_opencv_model(camera_model: str) -> None:
    """Refuse a family OpenCV does not calibrate, saying which solver does."""
    if camera_model not in OPENCV_MODELS:
        known = camera_model in CAMERA_MODELS or camera_model.startswith("splined")
        raise CalibrationError(
            f"OpenCV does not calibrate the {camera_model} model; use the torch solver"
            if known
            else f"unknown camera model {camera_model!r}; use one of {', '.join(CAMERA_MODELS)}"
        )


class _Held(NamedTuple):
    """What a solve holds instead of solving: the aspect ratio, distortion terms at zero."""

    aspect: bool
    zero: tuple[str, ...]


# OpenCV's flag holding each Brown-Conrady term (p1 and p2 go together)
_HOLD_FLAGS = {"k1": "CALIB_FIX_K1", "k2": "CALIB_FIX_K2", "k3": "CALIB_FIX_K3"}


def _checked_held(camera_model: str, held_zero: tuple[str, ...]) -> tuple[str, ...]:
    """Return the terms to hold at zero in OpenCV's order, or raise a clear error."""
    names = set(held_zero)
    if not names:
        return ()
    if camera_model != "pinhole5":
        raise CalibrationError(
            f"holding distortion terms at zero is offered for pinhole5, not {camera_model}"
        )
    unknown = names - {"k1", "k2", "k3", "p1", "p2"}
    if unknown:
        raise CalibrationError(
            f"cannot hold {', '.join(sorted(unknown))} at zero: pinhole5 has k1 k2 p1 p2 k3"
        )
    if len(names & {"p1", "p2"}) == 1:
        raise CalibrationError("p1 and p2 are held at zero together (OpenCV's zero-tangent flag)")
    return tuple(n for n in ("k1", "k2", "p1", "p2", "k3") if n in names)


def _intrinsic_std(
    camera_model: str,
    obj: list[np.ndarray],
    img: list[np.ndarray],
    K: np.ndarray,
    dist: np.ndarray,
    rvecs: list[np.ndarray],
    tvecs: list[np.ndarray],
    xi: float | None,
    held: _Held,
) -> dict[str, float]:
    """σ of each intrinsic from the covariance of every parameter (intrinsics and poses).

    :func:`camval.calibrate.uncertainty.parameter_covariance`, for every family
    (OpenCV's own ``stdDeviations`` drop the weak directions of a rational or
    thin-prism fit, and it gives none for the fisheye and omnidirectional models).
    Empty when the views leave no residual degree of freedom.
    """
    try:
        cov = parameter_covariance(
            camera_model,
            obj,
            img,
            K,
            dist,
            rvecs,
            tvecs,
            xi,
            fix_aspect=held.aspect,
            held_zero=held.zero,
        )
    except CalibrationError:
        return {}
    return cov.std()


def _measured_view(image: str, rms_px: float, median_px: float) -> ViewResult:
    """Report a view the calibration used: an outlier above 3x the median RMS."""
    bad = rms_px > 3 * median_px and rms_px > 0.1
    return ViewResult(
        image, True, rms_px, "reprojection RMS over 3x the median" if bad else "", bad
    )


def _view_results(
    detections: list[Detection],
    used: list[Detection],
    view_rms: list[float],
    rejected: dict[int, str],
    dropped: list[Detection],
) -> list[ViewResult]:
    """One :class:`ViewResult` per detection, in order.

    Parameters
    ----------
    detections : list of Detection
        Every image's detection.
    used, view_rms : list of Detection, list of float
        The views the solver used, in the detections' order, and their reprojection
        RMS, px.
    rejected : dict of int to str
        ``id(detection)`` of the views dropped before or during the solve, with why.
    dropped : list of Detection
        Views the omnidirectional initialisation left out.
    """
    median = float(np.median(view_rms))
    by_name = iter(zip(used, view_rms, strict=True))
    views, nxt = [], next(by_name, None)
    for d in detections:
        if nxt is not None and d is nxt[0]:
            views.append(_measured_view(d.image, nxt[1], median))
            nxt = next(by_name, None)
        elif id(d) in rejected:
            views.append(ViewResult(d.image, True, None, rejected[id(d)], outlier=True))
        elif any(d is q for q in dropped):
            views.append(
                ViewResult(d.image, True, None, "not used by the omnidirectional initialisation")
            )
        else:
            views.append(ViewResult(d.image, False, None, d.reason or "too few corners"))
    return views


def _solve_dropping_failures(
    used: list[Detection],
    obj: list[np.ndarray],
    img: list[np.ndarray],
    rejected: dict[int, str],
    camera_model: str,
    image_size: tuple[int, int],
    held: _Held,
    guess: InitialIntrinsics | None,
) -> _Solution:
    """Solve; while OpenCV fails, drop the one view it fails on (:func:`_culprit`) and retry.

    A dropped view is removed from ``used``, ``obj`` and ``img`` in place and
    recorded in ``rejected`` with why.

    Raises
    ------
    CalibrationError
        The solver fails and no single view is to blame, or dropping one would
        leave fewer than three views.
    """
    while True:
        try:
            return _solve(camera_model, obj, img, image_size, held, guess)
        except _SolverFailure as exc:
            culprit = _culprit(exc, camera_model, obj, img, image_size, held, guess)
            if culprit is None or len(used) - 1 < 3:
                names = ", ".join(d.image or "?" for d in used[:6])
                names += f" and {len(used) - 6} more" if len(used) > 6 else ""
                raise CalibrationError(
                    f"OpenCV could not calibrate the {camera_model} model from {len(used)} views "
                    f"({names}), and no single view is to blame: use views where the board "
                    "fills more of the frame and is tilted 15-45°, or another camera model"
                ) from None
            rejected[id(used[culprit])] = (
                f"ill-conditioned view dropped: OpenCV's {camera_model} calibration fails "
                "with it and succeeds without it (its pose is not determined by its corners)"
            )
            del used[culprit], obj[culprit], img[culprit]


class _SolverFailure(Exception):
    """OpenCV's solver raised (its text is kept for finding the view, never shown)."""


def _culprit(
    exc: _SolverFailure,
    camera_model: str,
    obj: list[np.ndarray],
    img: list[np.ndarray],
    image_size: tuple[int, int],
    held: _Held,
    guess: InitialIntrinsics | None,
) -> int | None:
    """Find the one view without which the solver succeeds (OpenCV may name it), or None."""
    import re

    named = re.search(r"input array (\d+)", str(exc))
    candidates = [int(named.group(1))] if named else []
    candidates += [k for k in range(len(obj)) if k not in candidates]
    if len(obj) - 1 < 3:
        return None
    for k in candidates:
        if not 0 <= k < len(obj):
            continue
        try:
            _solve(
                camera_model,
                obj[:k] + obj[k + 1 :],
                img[:k] + img[k + 1 :],
                image_size,
                held,
                guess,
            )
        except _SolverFailure:
            continue
        return k
    return None


class _Solution(NamedTuple):
    """One OpenCV solve's answer (OpenCV's arrays as it returns them).

    ``xi`` is the omnidirectional model's, and ``order`` the indices of the views
    its solve kept, in order (None for the other models).
    """

    rms: float
    K: np.ndarray
    dist: np.ndarray
    rvecs: list[np.ndarray]
    tvecs: list[np.ndarray]
    xi: float | None
    order: list[int] | None


def _solve(
    camera_model: str,
    obj: list[np.ndarray],
    img: list[np.ndarray],
    image_size: tuple[int, int],
    held: _Held,
    guess: InitialIntrinsics | None = None,
) -> _Solution:
    """One OpenCV solve: rms, K, dist, rvecs, tvecs, xi, the omnidir view order."""
    import cv2

    w, h = image_size
    k0 = np.array([[max(w, h), 0, (w - 1) / 2], [0, max(w, h), (h - 1) / 2], [0, 0, 1.0]])
    d0 = np.zeros(_N_DIST[camera_model])
    if guess is not None:
        k0 = np.asarray(guess.K, np.float64).copy()
        d0 = guess.dist_for(camera_model)
    try:
        if camera_model == "omnidir":
            return _solve_omnidir(obj, img, image_size, guess, k0, d0)
        if camera_model == "fisheye":
            return _solve_fisheye(obj, img, image_size, guess, k0, d0)
        return _solve_pinhole(camera_model, obj, img, image_size, held, guess, k0, d0)
    except cv2.error as exc:
        raise _SolverFailure(str(exc.err or exc)) from None


def _solve_omnidir(
    obj: list[np.ndarray],
    img: list[np.ndarray],
    image_size: tuple[int, int],
    guess: InitialIntrinsics | None,
    k0: np.ndarray,
    d0: np.ndarray,
) -> _Solution:
    """``cv2.omnidir.calibrate`` (zero skew), from ``k0``, ``d0`` and ξ only with a guess.

    The poses come back sorted by view; ``order`` lists the views it kept.
    """
    import cv2

    w, h = image_size
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 300, 1e-10)
    rms, K, xi_arr, dist, rvecs, tvecs, idx = cv2.omnidir.calibrate(
        [o.reshape(1, -1, 3) for o in obj],
        [p.reshape(1, -1, 2) for p in img],
        (w, h),
        None if guess is None else k0,
        None if guess is None else np.array([[guess.xi or 0.0]]),
        None if guess is None else d0.reshape(1, -1),
        cv2.omnidir.CALIB_FIX_SKEW | (0 if guess is None else cv2.omnidir.CALIB_USE_GUESS),
        crit,
    )
    xi = float(np.asarray(xi_arr).ravel()[0])
    dist = np.asarray(dist).ravel()
    kept = sorted(
        zip(np.asarray(idx).ravel().tolist(), rvecs, tvecs, strict=True), key=lambda q: q[0]
    )
    order = [q[0] for q in kept]
    rvecs, tvecs = [q[1] for q in kept], [q[2] for q in kept]
    return _Solution(rms, K, dist, rvecs, tvecs, xi, order)


def _solve_fisheye(
    obj: list[np.ndarray],
    img: list[np.ndarray],
    image_size: tuple[int, int],
    guess: InitialIntrinsics | None,
    k0: np.ndarray,
    d0: np.ndarray,
) -> _Solution:
    """``cv2.fisheye.calibrate`` (zero skew, condition check) from ``k0`` and ``d0``.

    OpenCV starts from them only with a guess.
    """
    import cv2

    w, h = image_size
    flags = (
        cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC
        | cv2.fisheye.CALIB_FIX_SKEW
        | cv2.fisheye.CALIB_CHECK_COND
        | (0 if guess is None else cv2.fisheye.CALIB_USE_INTRINSIC_GUESS)
    )
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, dist, rvecs, tvecs = cv2.fisheye.calibrate(
        [o.reshape(-1, 1, 3) for o in obj],
        [p.reshape(-1, 1, 2) for p in img],
        (w, h),
        k0.copy(),
        d0.copy(),
        flags=flags,
        criteria=crit,
    )
    dist = np.asarray(dist).ravel()
    return _Solution(rms, K, dist, rvecs, tvecs, None, None)


def _solve_pinhole(
    camera_model: str,
    obj: list[np.ndarray],
    img: list[np.ndarray],
    image_size: tuple[int, int],
    held: _Held,
    guess: InitialIntrinsics | None,
    k0: np.ndarray,
    d0: np.ndarray,
) -> _Solution:
    """``cv2.calibrateCameraExtended`` for a Brown-Conrady model.

    Starts from ``k0`` and ``d0`` only with a guess. OpenCV's ``stdDeviations``
    are not kept: they drop a rational or thin-prism fit's weak directions
    (:func:`_intrinsic_std` gives the intrinsics' σ).
    """
    import cv2

    w, h = image_size
    flags = 0
    if camera_model in ("rational8", "thinprism12"):
        flags |= cv2.CALIB_RATIONAL_MODEL
    if camera_model == "thinprism12":
        flags |= cv2.CALIB_THIN_PRISM_MODEL
    if held.aspect:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    for name in held.zero:
        # held at zero, also where a guess starts the solve
        d0[_INTRINSIC_NAMES.index(name) - 4] = 0.0
        flags |= getattr(cv2, _HOLD_FLAGS.get(name, "CALIB_ZERO_TANGENT_DIST"))
    if guess is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, dist, rvecs, tvecs, *_ = cv2.calibrateCameraExtended(
        [o.astype(np.float64) for o in obj],
        [p.astype(np.float64) for p in img],
        (w, h),
        None if guess is None else k0.copy(),
        None if guess is None else d0.copy(),
        flags=flags,
        criteria=crit,
    )
    dist = np.asarray(dist).ravel()[: _N_DIST[camera_model]]
    return _Solution(rms, K, dist, rvecs, tvecs, None, None)
