"""Model only what the scene requires: pick the cheapest rung of the ladder that meets a tolerance.

Before rendering, each rung's error for this scene (lens, focus, f-number, the
scene points' distances, the sensor) is predicted by analysis:

* **position** (px): where the rung images the scene points against where the real
  lens does. The truth (``truth=``) is the polychromatic image, the PSF centroid of
  the full trace (:func:`camval.render.truth.image_points`) moved by the lateral
  colour (the photopic-weighted centroid over the spectral nodes against the
  reference wavelength's), or the monochrome trace itself (what validate compares
  with). This carries distortion, the pupil's movement at the points' own distances
  and lateral colour;
* **blur** (px): the radius of the defocus blur the rung leaves out. The real
  defocus blur of each point is its circle of confusion through the entrance pupil
  (``PinholeDofModel.coc_diameter_mm``); the pinhole and the mapped model have
  none, the rungs with an aperture (or post-process depth of field) model it;
* **relative illumination**: ``max |cos⁴ - RI|`` over the sensor for the rungs that
  weight by cos⁴; the mapped model and the traces carry the traced RI;
* **sampling noise and detected bias** (px), when the samples per pixel are given
  with the board views. A render is a Monte Carlo estimate, and its detected
  corners scatter about where the rung puts them; a corner's detected position also
  depends on the blur around it, which a centroid does not show (the fisheye's
  outer corners: 0.44 px between a sharp mapped render and the trace). A pilot
  (:class:`CornerPilot`) renders small windows about 24 of the scene's hardest corners
  six times with different seeds at the rung's samples per pixel, refines them with
  ``cornerSubPix`` as the detector does, and compares with the same windows of the
  truth's trace at 256 samples (at least four times the rung's). Noise: the largest per-corner RMS scatter σ times
  ``√(ln N)`` for the scene's N corners (the Rayleigh tail of a 2-D Gaussian);
  bias: the largest distance of a corner's mean from the reference's, which raises
  the position error where it is larger. Only rungs whose model error leaves room
  are piloted.

A rung meets the tolerance where position + noise and blur stay within
``tolerance_px`` and its RI error within ``tolerance_ri``. Where a rung misses at
the requested samples per pixel only by its noise, more samples are tried
(doubling, up to ``max_spp``); the choice is the cheapest (rung, samples) pair by
:func:`sample_cost` x samples, never fewer samples than asked. What the prediction
leaves out: the sensor's photon and read noise (a property of the exposure, the
same for every rung), and, without ``spp``, the sampling noise and the detected
bias (the model error alone).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from camval.errors import CamvalError
from camval.models.base import LensModel
from camval.models.geometric import GeometricModel
from camval.models.mapped import MappedModel
from camval.models.spectral import SpectralModel, spectral_model
from camval.optics.paraxial import ParaxialData
from camval.optics.prescription import Prescription
from camval.scene.pilot import CornerPilot
from camval.sensor.spec import SensorModel
from camval.targets.definitions import Checkerboard, Target
from camval.targets.poses import Pose
from camval.trace.system import OpticalSystem

__all__ = ["CornerPilot", "ModelChoice", "RungPrediction", "choose_model", "sample_cost"]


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
    spp : int or None
        Samples per pixel the noise was predicted for (None: no noise term).
    noise_px : float
        Largest corner shift expected from sampling at ``spp`` over the scene's
        corners; 0 without a noise term, NaN where it was not piloted (the rung
        misses the tolerance without it, or cannot be the cheapest).
    pilot_bias_px : float or None
        Largest distance of the rung's detected pilot corners (mean over the
        repeats) from the geometric reference's; ``position_px`` is at least this.
        None where not piloted.
    """

    model: str
    position_px: float
    blur_px: float
    ri_error: float
    spp: int | None = None
    noise_px: float = 0.0
    pilot_bias_px: float | None = None

    @property
    def error_px(self) -> float:
        """The larger of the position error plus the sampling noise, and the blur error."""
        noise = 0.0 if math.isnan(self.noise_px) else self.noise_px
        return max(self.position_px + noise, self.blur_px)

    def meets(self, tolerance_px: float, tolerance_ri: float) -> bool:
        """Whether the prediction is within both tolerances (an unpiloted noise never is)."""
        return (
            not math.isnan(self.noise_px)
            and self.error_px <= tolerance_px
            and self.ri_error <= tolerance_ri
        )

    def as_dict(self) -> dict[str, Any]:
        """JSON form.

        A non-finite number (a point the rung does not image, a noise not piloted)
        is null.
        """
        values = {
            "position_px": self.position_px,
            "blur_px": self.blur_px,
            "ri_error": self.ri_error,
            "noise_px": self.noise_px,
            "pilot_bias_px": self.pilot_bias_px,
            "error_px": self.error_px,
        }
        out: dict[str, Any] = {"model": self.model, "spp": self.spp}
        for key, v in values.items():
            out[key] = v if v is not None and math.isfinite(v) else None
        return out


@dataclass(frozen=True)
class ModelChoice:
    """The rung chosen for a scene and the predictions it was chosen by.

    Attributes
    ----------
    model : str
    tolerance_px, tolerance_ri : float
    predictions : tuple of RungPrediction
        Every rung, cheapest first; each at the fewest samples per pixel (from the
        requested ones up) at which it meets the tolerance, else at the last tried.
    reason : str
    spp : int or None
        Samples per pixel to render the chosen rung with (None: none were given).
    requested_spp : int or None
    """

    model: str
    tolerance_px: float
    tolerance_ri: float
    predictions: tuple[RungPrediction, ...]
    reason: str
    spp: int | None = None
    requested_spp: int | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "model": self.model,
            "spp": self.spp,
            "requested_spp": self.requested_spp,
            "tolerance_px": self.tolerance_px,
            "tolerance_ri": self.tolerance_ri,
            "reason": self.reason,
            "predictions": [q.as_dict() for q in self.predictions],
        }


def choose_model(
    system: OpticalSystem,
    sensor: SensorModel,
    points_cam_mm: np.ndarray | None,
    *,
    tolerance_px: float,
    tolerance_ri: float = 0.02,
    target: Target | None = None,
    poses: list[Pose] | None = None,
    spp: int | None = None,
    max_spp: int = 1024,
    max_points: int = 300,
    seed: int = 0,
    truth: Literal["spectral", "geometric"] = "spectral",
) -> ModelChoice:
    """Predict each rung's error for the scene and choose the cheapest within tolerance.

    Parameters
    ----------
    system : OpticalSystem
        The lens at the focus and f-number of the render.
    sensor : SensorModel
    points_cam_mm : ndarray of shape (N, 3) or None
        Scene points in the camera frame (board corners of every view); None for a
        flat field (then points on the focused plane over the whole sensor).
    tolerance_px : float
        Largest position or blur error allowed, px.
    tolerance_ri : float
        Largest relative-illumination error allowed.
    target, poses : Checkerboard and list of Pose, optional
        The board views (their corners are ``points_cam_mm``); with ``spp`` they
        let the sampling noise be piloted.
    spp : int, optional
        Samples per pixel asked for. With a board and its poses, each rung's
        prediction includes its sampling noise and detected bias (piloted by
        :class:`CornerPilot`), and a rung that misses only by its noise is tried
        with more samples (doubling, up to ``max_spp``), the (rung, samples) pairs
        cheapest first. Without it (or for a flat field) the prediction is the
        model error only.
    max_spp : int
    max_points : int
        Scene points analysed (a seeded subset).
    seed : int
    truth : {"spectral", "geometric"}
        What the rungs are held to: the polychromatic image (a real camera's), or
        the monochrome trace at the reference wavelength (where the render is
        compared with the prescription's monochrome mapping, as validate does;
        the spectral rung then errs by the lateral colour).

    Raises
    ------
    CamvalError
        Non-positive tolerances, no scene point imaging through the lens, or no
        rung meeting the tolerance at up to ``max_spp`` samples.
    """
    if not tolerance_px > 0 or not tolerance_ri > 0:
        raise CamvalError(
            f"tolerances must be > 0 (got {tolerance_px} px and {tolerance_ri} RI); "
            "give --tolerance-px T"
        )
    if spp is not None and not 1 <= spp <= max_spp:
        raise CamvalError(f"samples per pixel must be 1 to {max_spp}, got {spp}")
    if truth not in ("spectral", "geometric"):
        raise CamvalError(f"truth must be 'spectral' or 'geometric', got {truth!r}")
    scene = _predict_rungs(system, sensor, points_cam_mm, max_points, seed, truth)
    pilot = None
    if spp is not None and isinstance(target, Checkerboard) and poses and points_cam_mm is not None:
        pilot = _pilot(scene, system, target, poses, sensor, points_cam_mm, seed)
    if pilot is None:
        predictions = [replace(q, spp=spp) for q in scene.errors]
        chosen = next((q for q in predictions if q.meets(tolerance_px, tolerance_ri)), None)
    else:
        chosen, predictions = _piloted_choice(
            scene, pilot, system.prescription, spp, max_spp, tolerance_px, tolerance_ri
        )
    if chosen is None:
        raise _no_rung_meets(system.name, predictions, tolerance_px, tolerance_ri, max_spp)
    why = _reason(chosen, predictions, pilot is not None, spp, tolerance_px, tolerance_ri)
    return ModelChoice(
        chosen.model,
        tolerance_px,
        tolerance_ri,
        tuple(predictions),
        why,
        spp=chosen.spp,
        requested_spp=spp,
    )


@dataclass(frozen=True)
class _ScenePrediction:
    """Each rung's model error for a scene, and what the pilot needs of it.

    Attributes
    ----------
    errors : list of RungPrediction
        Every rung of the ladder, cheapest first, model error only.
    models : dict of str to LensModel
        The rungs built for the prediction.
    chief, real : ndarray of shape (M, 2)
        Chief ray and traced PSF centroid of the scene points that image, film mm.
    picked : ndarray of shape (M,)
        Their indices among the scene points.
    polychromatic : bool
        Whether the rungs are held to the spectral image.
    """

    errors: list[RungPrediction]
    models: dict[str, LensModel]
    chief: np.ndarray
    real: np.ndarray
    picked: np.ndarray
    polychromatic: bool


def _predict_rungs(
    system: OpticalSystem,
    sensor: SensorModel,
    points_cam_mm: np.ndarray | None,
    max_points: int,
    seed: int,
    truth: Literal["spectral", "geometric"],
) -> _ScenePrediction:
    """Predict every rung's position, blur and RI error by analysis (no render)."""
    from camval.models import LADDER, make_model
    from camval.models.approximate import pinhole_dof_model
    from camval.render.frames import lens_from_cam
    from camval.render.truth import image_points

    par = system.paraxial
    pitch = sensor.pixel_pitch_mm
    radius_mm = sensor.half_diagonal_mm * 1.001
    pts, picked = _scene_points(system, sensor, points_cam_mm, max_points, seed)
    lens_pts = lens_from_cam(pts, par.entrance_pupil_z_mm)
    geometric = make_model("geometric", system, max_film_radius_mm=radius_mm)
    chief, real, found = image_points(geometric, lens_pts)
    if not found.any():
        raise CamvalError(f"{system.name}: no scene point images through the lens at this setting")
    chief, real, lens_pts, picked = chief[found], real[found], lens_pts[found], picked[found]
    # real defocus blur radius of each point, px
    dof = pinhole_dof_model(par)
    blur_real = 0.5 * dof.coc_diameter_mm(par.entrance_pupil_z_mm - lens_pts[:, 2]) / pitch
    # the relative illumination traced into the mapped model's table, against cos⁴
    # from the exit pupil (what the cos⁴ rungs weight by), over the sensor
    mapped = make_model("mapped", system, max_film_radius_mm=radius_mm)
    ri_cos4 = _cos4_error(mapped, par, sensor.half_diagonal_mm)
    # the polychromatic image is the traced centroid moved by the lateral colour
    # (spectral mean against the reference wavelength)
    colour_mm, spectral = _lateral_colour_mm(system, geometric, lens_pts, radius_mm)
    colour = float(np.max(np.hypot(*colour_mm.T))) / pitch
    polychromatic = truth == "spectral"
    target_mm = real + colour_mm if polychromatic else real
    models: dict[str, LensModel] = {"geometric": geometric, "spectral": spectral, "mapped": mapped}
    errors = []
    for rung in LADDER:
        if rung in ("geometric", "spectral"):
            continue
        if rung not in models:
            models[rung] = make_model(rung, system, max_film_radius_mm=radius_mm)
        xy, _, ok = image_points(models[rung], lens_pts)
        d = np.hypot(*(xy - target_mm).T) / pitch
        pos = float(np.max(np.where(ok, d, np.inf)))
        blur = float(np.max(blur_real)) if rung in ("pinhole", "mapped") else 0.0
        ri_err = 0.0 if rung == "mapped" else ri_cos4
        errors.append(RungPrediction(rung, pos, blur, ri_err))
    errors.append(RungPrediction("geometric", colour if polychromatic else 0.0, 0.0, 0.0))
    errors.append(RungPrediction("spectral", 0.0 if polychromatic else colour, 0.0, 0.0))
    return _ScenePrediction(errors, models, chief, real, picked, polychromatic)


def _pilot(
    scene: _ScenePrediction,
    system: OpticalSystem,
    target: Checkerboard,
    poses: list[Pose],
    sensor: SensorModel,
    points_cam_mm: np.ndarray,
    seed: int,
) -> CornerPilot:
    """Make the sampling-noise pilot of the board views, held to the truth's trace."""
    if len(points_cam_mm) != len(poses) * len(target.corners_mm):
        raise CamvalError(
            f"{len(points_cam_mm)} scene points are not the {len(target.corners_mm)} corners "
            f"of {target.name} in each of the {len(poses)} poses"
        )
    # the PSF asymmetry where traced
    asymmetry = np.full(len(points_cam_mm), np.nan)
    asymmetry[scene.picked] = np.hypot(*(scene.real - scene.chief).T) / sensor.pixel_pitch_mm
    models = scene.models
    return CornerPilot(
        system.paraxial,
        target,
        poses,
        sensor,
        models["spectral"] if scene.polychromatic else models["geometric"],
        mapped=models["mapped"],
        asymmetry_px=asymmetry,
        seed=seed,
    )


def _piloted_choice(
    scene: _ScenePrediction,
    pilot: CornerPilot,
    p: Prescription,
    spp: int,
    max_spp: int,
    tolerance_px: float,
    tolerance_ri: float,
) -> tuple[RungPrediction | None, list[RungPrediction]]:
    """Pilot (rung, samples) pairs cheapest first; the first that meets the tolerance wins.

    Only pairs whose model error leaves room for noise are piloted (ties: the
    cheaper rung). Returns the winner (None if none meets) and every rung's latest
    prediction, cheapest rung first.
    """
    from camval.models import LADDER

    errors = scene.errors
    latest = {q.model: replace(q, spp=spp, noise_px=math.nan) for q in errors}
    base = {q.model: q for q in errors}
    steps = [spp * 2**k for k in range(int(math.log2(max_spp / spp)) + 1)]
    queue = sorted(
        (n * sample_cost(q.model, p), LADDER.index(q.model), q.model, n)
        for q in errors
        if q.error_px < tolerance_px and q.ri_error <= tolerance_ri
        for n in steps
    )
    chosen = None
    hopeless: set[str] = set()
    for _, _, rung, n in queue:
        if rung in hopeless:
            continue
        bias, beyond_noise, noise = pilot.measure(scene.models[rung], n)
        q = replace(
            base[rung],
            position_px=max(base[rung].position_px, bias),
            pilot_bias_px=bias,
            spp=n,
            noise_px=noise,
        )
        latest[rung] = q
        if q.meets(tolerance_px, tolerance_ri):
            chosen = q
            break
        if max(base[rung].position_px, beyond_noise) >= tolerance_px:
            # the model error, or a detected bias that is not noise, alone misses:
            # more samples will not help
            hopeless.add(rung)
    return chosen, [latest[q.model] for q in errors]


def _no_rung_meets(
    name: str,
    predictions: list[RungPrediction],
    tolerance_px: float,
    tolerance_ri: float,
    max_spp: int,
) -> CamvalError:
    """Build the error naming the closest rung piloted (else of all): what it would take."""
    tried = [q for q in predictions if not math.isnan(q.noise_px)] or predictions
    closest = min(tried, key=lambda q: q.error_px)
    detail = f"position {closest.position_px:.3g} px"
    if closest.pilot_bias_px is not None:
        detail += (
            f" (detected bias {closest.pilot_bias_px:.3g}), sampling noise "
            f"{closest.noise_px:.3g} px at {closest.spp} spp"
        )
    return CamvalError(
        f"{name}: no rung meets {tolerance_px:g} px and RI {tolerance_ri:g} with up to "
        f"{max_spp} samples per pixel; the closest, {closest.model}, errs by "
        f"{closest.error_px:.3g} px ({detail}); give a larger --tolerance-px, or image the "
        "board's squares larger than the corner refinement's 15 px window"
    )


def _reason(
    chosen: RungPrediction,
    predictions: list[RungPrediction],
    piloted: bool,
    spp: int | None,
    tolerance_px: float,
    tolerance_ri: float,
) -> str:
    """Why ``chosen``: its prediction, its samples, and what the next cheaper rung misses by."""
    cheaper = predictions[: [q.model for q in predictions].index(chosen.model)]
    why = (
        f"{chosen.model}: predicted {chosen.error_px:.3g} px (position {chosen.position_px:.3g}, "
        f"blur {chosen.blur_px:.3g}"
        + ("" if not piloted else f", sampling noise {chosen.noise_px:.3g} at {chosen.spp} spp")
        + f") and RI {chosen.ri_error:.3g} within {tolerance_px:g} px and {tolerance_ri:g}"
    )
    if piloted and chosen.spp != spp:
        why += f"; {chosen.spp} spp, not {spp}: the cheapest rung and samples that meet it"
    if cheaper:
        c = cheaper[-1]
        why += f"; {c.model} would err by {c.error_px:.3g} px and RI {c.ri_error:.3g}"
    return why


def sample_cost(rung: str, p: Prescription) -> float:
    """Relative cost of one sample of a rung: the surfaces it traces, at least 1.

    A proxy for render time that does not depend on the machine: the rungs that
    trace no real surfaces (pinhole, thin, thick, mapped) count 1; the geometric
    and spectral traces count the prescription's surfaces. Measured on the fused
    path (BENCHMARKS.md), the geometric trace of the double-Gauss's 11 surfaces costs
    13x a pinhole sample.
    """
    return float(len(p.surfaces)) if rung in ("geometric", "spectral") else 1.0


def _scene_points(
    system: OpticalSystem,
    sensor: SensorModel,
    points_cam_mm: np.ndarray | None,
    max_points: int,
    seed: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Return the scene points to analyse (camera frame, shape (M, 3)) and their indices."""
    if points_cam_mm is not None:
        pts = np.asarray(points_cam_mm, dtype=float).reshape(-1, 3)
        picked = np.arange(len(pts))
        if len(pts) > max_points:
            picked = np.sort(
                np.random.default_rng(seed).choice(len(pts), max_points, replace=False)
            )
        return pts[picked], picked
    from camval.trace.mapping import lens_truth

    # a flat field: directions over the sensor, at the focused distance
    par = system.paraxial
    truth = lens_truth(system, sensor)
    u = np.linspace(0, sensor.width_px - 1, 17)
    v = np.linspace(0, sensor.height_px - 1, 13)
    uv = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    rays = truth.rays_of_pixels(uv)
    rays = rays[np.isfinite(rays).all(axis=1)]
    distance = 1e6 if math.isinf(par.focus_mm) else par.entrance_pupil_z_mm - par.object_z_mm
    return rays * distance / rays[:, 2:3], np.arange(len(rays))


def _cos4_error(mapped: MappedModel, par: ParaxialData, max_radius_mm: float) -> float:
    """Largest ``|cos⁴θ' - RI|`` out to a film radius (θ' from the exit-pupil centre).

    RI from the mapped model's traced irradiance table (0 beyond the image circle).
    """
    radii = mapped.radius_step_mm * np.arange(len(mapped.weight_sr))
    keep = radii <= max_radius_mm + 1e-9
    ri = np.asarray(mapped.weight_sr, float)[keep] / float(mapped.weight_sr[0])
    depth = par.image_plane_z_mm - par.exit_pupil_z_mm
    cos4 = (depth / np.hypot(radii[keep], depth)) ** 4
    return float(np.max(np.abs(cos4 - ri)))


def _lateral_colour_mm(
    system: OpticalSystem,
    geometric: GeometricModel,
    lens_pts: np.ndarray,
    radius_mm: float,
) -> tuple[np.ndarray, SpectralModel]:
    """Shift of the spectral mean centroid from the reference wavelength's, film mm, (N, 2).

    Zero where a wavelength node does not image the point (at the rim of the field;
    its colour is not counted there). Returns the spectral model too (it is a rung of
    its own).
    """
    from camval.render.truth import image_points

    sm = spectral_model(system, max_film_radius_mm=radius_mm, reference=geometric)
    _, ref, ok = image_points(sm.reference, lens_pts, pupil_grid=15)
    mean = np.zeros_like(ref)
    for m, w in zip(sm.members, sm.weights, strict=True):
        _, c, ok_k = image_points(m, lens_pts, pupil_grid=15)
        ok = ok & ok_k
        mean += w * np.nan_to_num(c)
    return np.where(ok[:, None], mean - ref, 0.0), sm
