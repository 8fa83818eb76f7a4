"""Model only what the scene requires: pick the cheapest rung of the ladder that meets a tolerance.

Before rendering, each rung's error for this scene (lens, focus, f-number, the
scene points' distances, the sensor) is predicted by cheap analysis:

* **position** (px): where the rung images the scene points against where the real
  lens does (the PSF centroid of the full trace, :func:`camval.render.truth.image_points`).
  This carries distortion, the pupil's movement at the points' own distances, and,
  for the monochrome trace, lateral colour (its centroid at the reference
  wavelength against the weighted centroid over the spectral nodes);
* **blur** (px): the radius of the defocus blur the rung leaves out. The real
  defocus blur of each point is its circle of confusion through the entrance pupil
  (``PinholeDofModel.coc_diameter_mm``); the pinhole and the mapped model have
  none, the rungs with an aperture (or post-process depth of field) model it;
* **relative illumination**: ``max |cos⁴ - RI|`` over the sensor for the rungs that
  weight by cos⁴; the mapped model and the traces carry the traced RI.

The chosen rung is the first of :data:`camval.models.LADDER` whose position and
blur errors stay within ``tolerance_px`` and whose RI error stays within
``tolerance_ri``. What the prediction leaves out: aberration blur at focus (no
approximate rung has it; the monochrome trace has all but its colour part).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from camval.errors import CamvalError
from camval.models.geometric import GeometricModel
from camval.optics.paraxial import ParaxialData
from camval.optics.prescription import Prescription
from camval.sensor.spec import SensorModel

__all__ = ["ModelChoice", "RungPrediction", "choose_model"]


@dataclass(frozen=True)
class RungPrediction:
    """Predicted error of one rung for a scene.

    Attributes
    ----------
    model : str
    position_px : float
        Largest image-position error over the scene points.
    blur_px : float
        Largest radius of blur the rung leaves out (or gets wrong).
    ri_error : float
        Largest ``|falloff - RI|`` over the sensor (1 = centre).
    """

    model: str
    position_px: float
    blur_px: float
    ri_error: float

    @property
    def error_px(self) -> float:
        """The larger of the position and blur errors."""
        return max(self.position_px, self.blur_px)

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "model": self.model,
            "position_px": self.position_px,
            "blur_px": self.blur_px,
            "ri_error": self.ri_error,
            "error_px": self.error_px,
        }


@dataclass(frozen=True)
class ModelChoice:
    """The rung chosen for a scene and the predictions it was chosen by.

    Attributes
    ----------
    model : str
    tolerance_px, tolerance_ri : float
    predictions : tuple of RungPrediction
        Every rung, cheapest first.
    reason : str
    """

    model: str
    tolerance_px: float
    tolerance_ri: float
    predictions: tuple[RungPrediction, ...]
    reason: str

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "model": self.model,
            "tolerance_px": self.tolerance_px,
            "tolerance_ri": self.tolerance_ri,
            "reason": self.reason,
            "predictions": [q.as_dict() for q in self.predictions],
        }


def choose_model(
    p: Prescription,
    par: ParaxialData,
    sensor: SensorModel,
    points_cam_mm: np.ndarray | None,
    *,
    tolerance_px: float,
    tolerance_ri: float = 0.02,
    max_points: int = 300,
    seed: int = 0,
) -> ModelChoice:
    """Predict each rung's error for the scene and choose the cheapest within tolerance.

    Parameters
    ----------
    p : Prescription
    par : ParaxialData
        Focus and f-number of the render.
    sensor : SensorModel
    points_cam_mm : ndarray of shape (N, 3) or None
        Scene points in the camera frame (board corners of every view); None for a
        flat field (then points on the focused plane over the whole sensor).
    tolerance_px : float
        Largest position or blur error allowed, px.
    tolerance_ri : float
        Largest relative-illumination error allowed.
    max_points : int
        Scene points analysed (a seeded subset).
    seed : int
    """
    from camval.models import LADDER, make_model
    from camval.models.approximate import pinhole_dof_model
    from camval.render.frames import lens_from_cam
    from camval.render.truth import image_points
    from camval.trace.analysis import relative_illumination

    if not tolerance_px > 0 or not tolerance_ri > 0:
        raise CamvalError(
            f"tolerances must be > 0 (got {tolerance_px} px and {tolerance_ri} RI); "
            "give --tolerance-px T"
        )
    pitch = sensor.pixel_pitch_mm
    radius_mm = sensor.half_diagonal_mm * 1.001
    pts = _scene_points(p, par, sensor, points_cam_mm, max_points, seed)
    lens_pts = lens_from_cam(pts, par.entrance_pupil_z_mm)
    geometric = make_model(
        "geometric", p, focus_mm=par.focus_mm, f_number=par.f_number, max_film_radius_mm=radius_mm
    )
    _, real, found = image_points(geometric, lens_pts)
    if not found.any():
        raise CamvalError(f"{p.name}: no scene point images through the lens at this setting")
    real, lens_pts = real[found], lens_pts[found]
    # real defocus blur radius of each point, px
    dof = pinhole_dof_model(par)
    blur_real = 0.5 * dof.coc_diameter_mm(par.entrance_pupil_z_mm - lens_pts[:, 2]) / pitch
    ri = relative_illumination(
        p,
        heights=15,
        max_height_mm=sensor.half_diagonal_mm,
        f_number=par.f_number,
        focus_mm=par.focus_mm,
        samples=64,
        seed=seed,
    )
    ri_cos4 = float(np.max(np.abs(ri.cos4 - ri.relative_illumination)))
    predictions = []
    for rung in LADDER:
        if rung in ("geometric", "spectral"):
            continue
        m = make_model(
            rung, p, focus_mm=par.focus_mm, f_number=par.f_number, max_film_radius_mm=radius_mm
        )
        xy, _, ok = image_points(m, lens_pts)
        d = np.hypot(*(xy - real).T) / pitch
        pos = float(np.max(np.where(ok, d, np.inf)))
        blur = float(np.max(blur_real)) if rung in ("pinhole", "mapped") else 0.0
        ri_err = 0.0 if rung == "mapped" else ri_cos4
        predictions.append(RungPrediction(rung, pos, blur, ri_err))
    predictions.append(
        RungPrediction(
            "geometric", _lateral_colour_px(p, par, geometric, lens_pts, radius_mm, pitch), 0.0, 0.0
        )
    )
    predictions.append(RungPrediction("spectral", 0.0, 0.0, 0.0))
    chosen = next(
        q for q in predictions if q.error_px <= tolerance_px and q.ri_error <= tolerance_ri
    )
    cheaper = predictions[: predictions.index(chosen)]
    why = (
        f"{chosen.model}: predicted {chosen.error_px:.3g} px (position {chosen.position_px:.3g}, "
        f"blur {chosen.blur_px:.3g}) and RI {chosen.ri_error:.3g} within {tolerance_px:g} px and {tolerance_ri:g}"
    )
    if cheaper:
        q = cheaper[-1]
        why += f"; {q.model} would err by {q.error_px:.3g} px and RI {q.ri_error:.3g}"
    return ModelChoice(chosen.model, tolerance_px, tolerance_ri, tuple(predictions), why)


def _scene_points(
    p: Prescription,
    par: ParaxialData,
    sensor: SensorModel,
    points_cam_mm: np.ndarray | None,
    max_points: int,
    seed: int,
) -> np.ndarray:
    """Return the scene points to analyse, camera frame, shape (M, 3)."""
    if points_cam_mm is not None:
        pts = np.asarray(points_cam_mm, dtype=float).reshape(-1, 3)
        if len(pts) > max_points:
            pts = pts[np.random.default_rng(seed).choice(len(pts), max_points, replace=False)]
        return pts
    from camval.trace.mapping import lens_truth

    # a flat field: directions over the sensor, at the focused distance
    truth = lens_truth(p, par, sensor)
    u = np.linspace(0, sensor.width_px - 1, 17)
    v = np.linspace(0, sensor.height_px - 1, 13)
    uv = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    rays = truth.rays_of_pixels(uv)
    rays = rays[np.isfinite(rays).all(axis=1)]
    distance = 1e6 if math.isinf(par.focus_mm) else par.entrance_pupil_z_mm - par.object_z_mm
    return rays * distance / rays[:, 2:3]


def _lateral_colour_px(
    p: Prescription,
    par: ParaxialData,
    geometric: GeometricModel,
    lens_pts: np.ndarray,
    radius_mm: float,
    pitch: float,
) -> float:
    """Largest shift between the reference-wavelength centroid and the spectral mean, px."""
    from camval.models.spectral import spectral_model
    from camval.render.truth import image_points

    sm = spectral_model(p, par, max_film_radius_mm=radius_mm, reference=geometric)
    _, ref, ok = image_points(sm.reference, lens_pts, pupil_grid=15)
    mean = np.zeros_like(ref)
    for m, w in zip(sm.members, sm.weights, strict=True):
        _, c, ok_k = image_points(m, lens_pts, pupil_grid=15)
        ok = ok & ok_k
        mean += w * np.nan_to_num(c)
    d = np.hypot(*(mean - ref).T) / pitch
    return float(np.max(d[ok])) if ok.any() else math.inf
