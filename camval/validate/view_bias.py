"""What the views alone do to the calibrated focal length and principal point.

A central camera model is the lens seen from one point; a real lens's entrance
pupil moves over the field, so boards at several distances image slightly
differently from any one central mapping (the non-centrality comparison bounds
the shift of each corner). Those shifts are systematic, and a calibration turns
them into a bias of its intrinsics that its noise σ does not hold: on the
double-Gauss's designed views (boards at 0.76-1.19 m, corners shifted 0.009 px
RMS) a calibration of the corners exactly where the chief rays image them comes
out 0.77 px (0.03 %) off in fx.

:func:`non_central_bias` measures it on the rendered views themselves: the same
family, held terms and solver, calibrated once on the corners' exact chief-ray
pixels and once on where the one central mapping the comparisons use (the lens's
at the boards' median distance) puts them. What differs between the two is the
lens's non-centrality alone (a camera model that cannot follow the lens misfits
both alike), the truth's own uncertainty for these views.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from camval.calibrate.results import CalibrationResult
from camval.calibrate.robust import calibrate_once
from camval.detect.checkerboard import Detection
from camval.sensor.spec import SensorModel
from camval.targets.definitions import Checkerboard
from camval.targets.poses import Pose
from camval.trace.mapping import LensTruth, own_distance_pixels
from camval.trace.system import OpticalSystem

__all__ = ["non_central_bias", "predicted_non_central_bias"]


def non_central_bias(
    detections: list[Any],
    rendered: list[Any],
    board: Checkerboard,
    calibration: CalibrationResult,
    truth: LensTruth,
    solver: str,
) -> dict[str, float]:
    """Return what the boards' spread in distance alone moves the calibrated comparisons by.

    Parameters
    ----------
    detections : list of Detection
        The calibration's, one per rendered view.
    rendered : list of RenderedView
        The views, with their poses and the corners' chief-ray pixels.
    board : Checkerboard
    calibration : CalibrationResult
        The calibration of the detected corners (its family and held terms are used).
    truth : LensTruth
        The central mapping the comparisons hold the calibration to.
    solver : str

    Returns
    -------
    dict
        ``focal_length_fx`` and ``focal_length_fy`` (% of ``f_eq``) and
        ``principal_point`` (px): the difference between the calibrations of the
        exact chief-ray corners and of the central mapping's. Empty for the
        omnidirectional model (its focal length is not compared alone) and where
        a view lacks its truth.
    """
    if calibration.camera_model == "omnidir":
        return {}
    chief, central = [], []
    for d, v in zip(detections, rendered, strict=True):
        if not d.found:
            chief.append(d)
            central.append(d)
            continue
        if v.pose is None or v.corners_chief_px is None:
            return {}
        mapped = truth.pixels_of_points(v.pose.to_cam(board.corners_mm[d.ids]))
        own = v.corners_chief_px[d.ids]
        if not (np.isfinite(mapped).all() and np.isfinite(own).all()):
            return {}
        chief.append(replace(d, corners_px=own))
        central.append(replace(d, corners_px=mapped))
    family = (calibration.camera_model, tuple(calibration.held_zero))
    return _bias_between(chief, central, board, family, calibration.image_size, truth, solver)


def predicted_non_central_bias(
    system: OpticalSystem,
    sensor: SensorModel,
    board: Checkerboard,
    poses: list[Pose],
    camera_model: str,
    held_zero: tuple[str, ...],
    truth: LensTruth,
) -> dict[str, float]:
    """Return :func:`non_central_bias` of board poses before anything is rendered.

    The corners' chief-ray pixels at their own distance come from the chief-ray
    map traced over the poses' distances
    (:func:`camval.trace.mapping.own_distance_pixels`); both sets are
    calibrated by OpenCV as ``camera_model`` with ``held_zero`` held.
    """
    if camera_model == "omnidir":
        return {}
    pts = [q.to_cam(board.corners_mm) for q in poses]
    own = own_distance_pixels(system, sensor, np.concatenate(pts))
    own_views = np.split(own, np.cumsum([len(p) for p in pts])[:-1])
    ids = np.arange(len(board.corners_mm))
    size = (sensor.width_px, sensor.height_px)
    chief, central = [], []
    for k, (p, o) in enumerate(zip(pts, own_views, strict=True)):
        c = truth.pixels_of_points(p)
        if not (np.isfinite(o).all() and np.isfinite(c).all()):
            return {}
        chief.append(Detection(f"v{k}", True, o, ids, "", size))
        central.append(Detection(f"v{k}", True, c, ids, "", size))
    return _bias_between(chief, central, board, (camera_model, held_zero), size, truth, "opencv")


def _bias_between(
    chief: list[Any],
    central: list[Any],
    board: Checkerboard,
    family: tuple[str, tuple[str, ...]],
    image_size: tuple[int, int],
    truth: LensTruth,
    solver: str,
) -> dict[str, float]:
    """Calibrate both corner sets alike; return how far their focal lengths and centres differ."""
    camera_model, held_zero = family
    a, b = (
        calibrate_once(
            views,
            board.corners_mm,
            tuple(image_size),
            camera_model=camera_model,
            solver=solver,
            held_zero=held_zero,
        )
        for views in (chief, central)
    )
    f = truth.f_eq_px
    return {
        "focal_length_fx": float(100 * abs(a.K[0, 0] - b.K[0, 0]) / f),
        "focal_length_fy": float(100 * abs(a.K[1, 1] - b.K[1, 1]) / f),
        "principal_point": float(math.hypot(a.K[0, 2] - b.K[0, 2], a.K[1, 2] - b.K[1, 2])),
    }
