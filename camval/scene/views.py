"""Render a calibration set: board views (and flat fields) with their truth file.

The API behind ``camval render``: choose the lens model, place the board, render
each view, expose it on the sensor, and record the truth that calibration is
compared with (``truth.json``).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from camval.fileio import write_json
from camval.models import ModelName, make_model
from camval.optics.paraxial import ParaxialData
from camval.optics.prescription import Prescription
from camval.progress import progress_bar
from camval.render.frames import lens_from_cam, pixel_from_film
from camval.render.io import FORMATS, write_image
from camval.render.renderer import RenderError, film_irradiance
from camval.render.truth import image_points
from camval.sensor.exposure import ExposureSettings, expose
from camval.sensor.spec import SensorModel
from camval.targets.definitions import FlatField, Target
from camval.targets.poses import Pose, generate_poses
from camval.trace.mapping import lens_truth, needs_angle_model
from camval.trace.system import OpticalSystem, system_of

__all__ = [
    "RenderSet",
    "RenderedView",
    "board_poses",
    "default_distance_mm",
    "focus_for_distance",
    "render_views",
]


@dataclass(frozen=True)
class RenderedView:
    """One rendered image.

    Attributes
    ----------
    dn : ndarray of uint16, shape (H, W)
    irradiance_W_m2 : ndarray of float64, shape (H, W)
        Film irradiance before transmittance, flare and noise.
    pose : Pose or None
    corners_px, corners_chief_px : ndarray of shape (N, 2) or None
        True image positions of the board's corners: PSF centroid and chief ray.
    """

    dn: np.ndarray
    irradiance_W_m2: np.ndarray
    pose: Pose | None
    corners_px: np.ndarray | None
    corners_chief_px: np.ndarray | None


@dataclass(frozen=True)
class RenderSet:
    """A rendered calibration set.

    Attributes
    ----------
    views : list of RenderedView
    truth : dict
        The ``truth.json`` document.
    paraxial : ParaxialData
    """

    views: list[RenderedView]
    truth: dict[str, Any]
    paraxial: ParaxialData = field(repr=False)


def default_distance_mm(
    target: Target, f_eq_mm: float, sensor: SensorModel, fill: float = 0.55
) -> float:
    """Entrance pupil to board distance at which the board spans ``fill`` of the frame width."""
    c = target.corners_mm
    pad = 2 * getattr(target, "square_size_mm", getattr(target, "spacing_mm", 0.0))
    width = np.ptp(c[:, 0]) + pad
    height = np.ptp(c[:, 1]) + pad
    w, h = sensor.size_mm
    return f_eq_mm * max(width / (fill * w), height / (fill * h))


def focus_for_distance(
    lens: Prescription | OpticalSystem, distance_mm: float, *, f_number: float | None = None
) -> float:
    """Return the focus (object to image plane, mm) that images a board at ``distance_mm`` sharp.

    ``distance_mm`` is measured from the paraxial entrance pupil, as poses are. A
    system keeps its f-number where ``f_number`` is None.
    """
    system = system_of(lens, f_number=f_number)
    guess = distance_mm
    for _ in range(3):
        par = system.at(focus_mm=guess).paraxial
        guess = distance_mm + par.image_plane_z_mm - par.entrance_pupil_z_mm
    return guess


def board_poses(
    system: OpticalSystem,
    target: Target,
    sensor: SensorModel,
    *,
    count: int,
    distance_mm: float,
    seed: int,
    distance_spread: float = 0.15,
) -> list[Pose]:
    """Generate calibration poses for this lens and sensor (seeded).

    A lens that needs an angle-based model gets boards placed by field angle through
    its real chief-ray mapping (facing the pupil, out to its image circle); others by
    a pinhole projection.
    """
    from camval.trace.analysis import FieldError

    try:
        truth = lens_truth(system, sensor)
        wide, _ = needs_angle_model(truth, sensor)
    except FieldError:
        # no chief-ray mapping to place boards by (a lens that barely images the
        # sensor at this setting): the pinhole placement
        wide = False
    mapping = None
    if wide:
        pitch = sensor.pixel_pitch_mm

        def mapping(theta: np.ndarray) -> np.ndarray:
            return np.interp(theta, truth.field_rad, truth.height_px * pitch)

    return generate_poses(
        target,
        count=count,
        distance_mm=distance_mm,
        f_eq_mm=system.paraxial.f_eq_mm,
        sensor_size_mm=sensor.size_mm,
        seed=seed,
        distance_spread=distance_spread,
        image_height_mm=mapping,
        max_field_rad=float(truth.field_rad[-1]) if wide else None,
    )


def render_views(
    lens: Prescription | OpticalSystem,
    target: Target,
    *,
    sensor: SensorModel | None = None,
    model: ModelName | Literal["auto"] = "geometric",
    poses: list[Pose] | None = None,
    n_poses: int = 12,
    distance_mm: float | None = None,
    distance_spread: float = 0.15,
    tolerance_px: float | None = None,
    tolerance_ri: float = 0.02,
    auto_truth: Literal["spectral", "geometric"] = "spectral",
    spp: int = 16,
    f_number: float | None = None,
    focus_mm: float | None = None,
    seed: int = 0,
    exposure: ExposureSettings | None = None,
    noise: bool = True,
    out_dir: str | Path | None = None,
    formats: tuple[str, ...] = ("png",),
    progress: bool = False,
) -> RenderSet:
    """Render board views (or a flat field) through a lens and write them with their truth.

    Parameters
    ----------
    lens : Prescription or OpticalSystem
        A system keeps its setting where ``f_number`` or ``focus_mm`` is None
        (a system focused at infinity is focused on the boards, as a lens file is).
    target : Target
    sensor : SensorModel, optional
        Default: 1280 x 960 pixels of 20 µm.
    poses : list of Pose, optional
        Explicit poses; else ``n_poses`` are generated (seeded): by a pinhole
        projection, or by field angle through the real mapping for a lens that needs
        an angle-based model on this sensor (see
        :func:`camval.trace.mapping.needs_angle_model`).
    distance_mm : float, optional
        Nominal board distance from the entrance pupil for generated poses; default:
        the board spans 55 % of the frame width.
    distance_spread : float
        Generated distances lie within ``±distance_spread`` of the nominal one.
    model : str
        A rung of :data:`camval.models.LADDER`, or ``"auto"``: the cheapest rung (and
        samples per pixel, ``spp`` or more) whose predicted error for this scene,
        sampling noise included, stays within ``tolerance_px`` and ``tolerance_ri``
        (:func:`camval.scene.auto.choose_model`; the choice and its reasons go into
        the truth document as ``model_choice``, the samples used as ``spp``).
    tolerance_px, tolerance_ri : float
        Tolerances of ``model="auto"`` (px; relative illumination).
    auto_truth : {"spectral", "geometric"}
        What ``model="auto"`` holds the rungs to: the polychromatic image, or the
        monochrome trace (validate, whose truth is the monochrome mapping).
    spp : int
        Samples per pixel (pixel area and aperture).
    f_number, focus_mm : float, optional
        Default: the lens file's f-number (else wide open) and a focus on the
        nominal board distance.
    seed : int
        Seeds the poses, the samples and the noise.
    exposure : ExposureSettings, optional
        Default: automatic exposure time (brightest 1 % of the first view at 70 %
        of full well), 0.95 per glass-air surface, no flare.
    noise : bool
        Photon shot noise and read noise.
    out_dir : path, optional
        Where to write the images and ``truth.json`` (written last).
    formats : tuple of {"png", "tiff", "npy", "dng"}
    progress : bool
        Progress on stderr.
    """
    sensor = sensor or SensorModel()
    exposure = exposure or ExposureSettings()
    for fmt in formats:
        if fmt not in FORMATS:
            raise RenderError(f"unknown image format {fmt!r}; use {', '.join(FORMATS)}")
    board = not isinstance(target, FlatField)
    system, distance = _focused_on_scene(
        system_of(lens, f_number=f_number, focus_mm=focus_mm),
        target,
        sensor,
        distance_mm,
        focus_given=focus_mm is not None,
    )
    if board and poses is None:
        poses = board_poses(
            system, target, sensor, count=n_poses, distance_mm=distance, seed=seed,
            distance_spread=distance_spread,
        )  # fmt: skip
    choice = None
    if model == "auto":
        choice = _auto_model(
            system, target, sensor, poses, tolerance_px, tolerance_ri, spp, seed, auto_truth
        )
        model, spp = choice.model, choice.spp  # the chooser may raise spp, never lowers it
        if progress:
            _say(f"model auto: {choice.reason}")
    # Fresnel through the traces: each ray carries its own transmittance
    per_ray_fresnel = exposure.transmittance == "fresnel" and model in ("geometric", "spectral")
    lens_model = make_model(
        model,
        system,
        max_film_radius_mm=sensor.half_diagonal_mm * 1.001,
        fresnel=per_ray_fresnel,
    )
    out = None if out_dir is None else Path(out_dir)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    frames = _ViewRenderer(
        system, model, lens_model, target, sensor, exposure, per_ray_fresnel, spp, seed, noise, out
    )
    views, truth_views = frames.render_all(list(poses) if board else [None], formats, progress)
    truth = _truth_document(system, target, sensor, frames, model, choice, spp, truth_views)
    if out is not None:
        write_json(out / "truth.json", truth)
    return RenderSet(views, truth, system.paraxial)


def _say(line: str) -> None:
    """Write a line to stderr between progress bars."""
    from tqdm import tqdm

    tqdm.write(line, file=sys.stderr)


def _focused_on_scene(
    system: OpticalSystem,
    target: Target,
    sensor: SensorModel,
    distance_mm: float | None,
    *,
    focus_given: bool,
) -> tuple[OpticalSystem, float]:
    """Focus the system for the scene; return it and the boards' nominal distance (mm).

    A board target without a focus given, on a lens focused at infinity, gets the
    focus that images the nominal board distance sharp. A flat field's distance is
    ``inf``.
    """
    if isinstance(target, FlatField):
        return system, math.inf
    distance = (
        default_distance_mm(target, system.paraxial.f_eq_mm, sensor)
        if distance_mm is None
        else distance_mm
    )
    if not focus_given and math.isinf(system.focus_mm):
        # focus on the nominal board distance (unless the lens file or the caller sets one)
        system = system.at(focus_mm=focus_for_distance(system, distance))
    return system, distance


def _auto_model(
    system: OpticalSystem,
    target: Target,
    sensor: SensorModel,
    poses: list[Pose] | None,
    tolerance_px: float | None,
    tolerance_ri: float,
    spp: int,
    seed: int,
    auto_truth: Literal["spectral", "geometric"],
) -> Any:
    """``model="auto"``: the rung and samples per pixel for this scene (a ``ModelChoice``)."""
    from camval.scene.auto import choose_model

    if tolerance_px is None:
        raise RenderError("--model auto needs a tolerance: give tolerance_px (--tolerance-px T)")
    board = not isinstance(target, FlatField)
    points = np.concatenate([q.to_cam(target.corners_mm) for q in poses]) if board else None
    return choose_model(
        system,
        sensor,
        points,
        tolerance_px=tolerance_px,
        tolerance_ri=tolerance_ri,
        target=target if board else None,
        poses=poses if board else None,
        spp=spp,
        seed=seed,
        truth=auto_truth,
    )


class _ViewRenderer:
    """Renders, exposes and writes the views of one set with one exposure.

    The exposure time, if automatic, is fixed on the first view (one exposure for
    the whole set); the noise stream is one for the set (seeded).
    """

    def __init__(
        self,
        system: OpticalSystem,
        model: str,
        lens_model: Any,
        target: Target,
        sensor: SensorModel,
        exposure: ExposureSettings,
        per_ray_fresnel: bool,
        spp: int,
        seed: int,
        noise: bool,
        out: Path | None,
    ) -> None:
        p, par = system.prescription, system.paraxial
        self.par, self.lens_model, self.target, self.sensor = par, lens_model, target, sensor
        self.model_name = model
        self.exposure, self.spp, self.seed, self.out = exposure, spp, seed, out
        self.tau = 1.0 if per_ray_fresnel else exposure.tau(p, par.wavelength_nm)
        self.stop_fraction = par.stop_semi_diameter_mm / p.surfaces[p.stop_index].semi_diameter_mm
        self.rng = np.random.default_rng(seed + 1) if noise else None

    def render_all(
        self, poses: list[Pose | None], formats: tuple[str, ...], progress: bool
    ) -> tuple[list[RenderedView], list[dict[str, Any]]]:
        """Render every view (a flat field for a pose None); the views and their truth entries."""
        label = f"rendering {self.target.name} ({self.model_name})"
        bar = progress_bar(len(poses), label, enabled=progress, unit="view")
        views, entries = [], []
        for k, pose in enumerate(poses):
            view, entry = self.render(k, pose, formats, progress)
            views.append(view)
            entries.append(entry)
            bar.update(1)
        bar.close()
        return views, entries

    def render(
        self, k: int, pose: Pose | None, formats: tuple[str, ...], progress: bool
    ) -> tuple[RenderedView, dict[str, Any]]:
        """Render view ``k`` (a flat field for ``pose`` None); the view and its truth entry."""
        par, sensor = self.par, self.sensor
        e = film_irradiance(
            self.lens_model,
            par,
            self.target,
            pose,
            sensor,
            spp=self.spp,
            seed=self.seed * 1000 + k,
            progress=progress,
        )
        if k == 0:
            self.exposure = self.exposure.resolve_auto(
                e, sensor, tau=self.tau, wavelength_nm=par.wavelength_nm
            )
        dn, _ = expose(
            e,
            sensor,
            self.exposure,
            tau=self.tau,
            wavelength_nm=par.wavelength_nm,
            stop_fraction=self.stop_fraction,
            rng=self.rng,
        )
        corners = chief = None
        entry: dict[str, Any] = {}
        if pose is not None:
            corners, chief, entry = self._corners(pose)
        name = f"view_{k:03d}" if pose is not None else "flat_000"
        files = {}
        if self.out is not None:
            for fmt in formats:
                f = self.out / f"{name}.{fmt}"
                write_image(f, dn, fmt, sensor, irradiance=e)
                files[fmt] = f.name
        entry = {"image": files.get(formats[0], f"{name}.{formats[0]}"), "files": files, **entry}
        return RenderedView(dn, e, pose, corners, chief), entry

    def _corners(self, pose: Pose) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        """Image the board corners (PSF centroid and chief ray, px); return them and their entry."""
        p_cam = pose.to_cam(self.target.corners_mm)
        normal = np.broadcast_to(np.array([0.0, 0.0, 1.0]) @ pose.R.T, p_cam.shape)
        pts = lens_from_cam(p_cam, self.par.entrance_pupil_z_mm)
        n_lens = np.stack([normal[:, 0], -normal[:, 1], -normal[:, 2]], axis=-1)
        chief_mm, cen_mm, found = image_points(self.lens_model, pts, normals_lens=n_lens)
        corners = pixel_from_film(cen_mm, self.sensor)
        chief = pixel_from_film(chief_mm, self.sensor)
        entry = {
            "T_cam_board": pose.T_cam_board.tolist(),
            "corners_cam_mm": p_cam.tolist(),
            "corners_px": _rows(corners),
            "corners_chief_px": _rows(chief),
            "corners_found": found.tolist(),
        }
        return corners, chief, entry


def _truth_document(
    system: OpticalSystem,
    target: Target,
    sensor: SensorModel,
    frames: _ViewRenderer,
    model: str,
    choice: Any,
    spp: int,
    truth_views: list[dict[str, Any]],
) -> dict[str, Any]:
    """Build the set's ``truth.json`` (schema ``camval.truth/1``)."""
    from camval import __version__

    lens, par, exposure = system.prescription, system.paraxial, frames.exposure
    return {
        "schema": "camval.truth/1",
        "camval_version": __version__,
        "lens": {"name": lens.name, "path": None if lens.path is None else str(lens.path)},
        "model": model,
        "model_choice": None if choice is None else choice.as_dict(),
        "focus_mm": None if math.isinf(par.focus_mm) else par.focus_mm,
        "f_number": par.f_number,
        "f_eq_mm": par.f_eq_mm,
        "entrance_pupil_z_mm": par.entrance_pupil_z_mm,
        "wavelength_nm": par.wavelength_nm,
        "seed": frames.seed,
        "spp": spp,
        "noise": frames.rng is not None,
        "image_size": [sensor.width_px, sensor.height_px],
        "pixel_pitch_mm": sensor.pixel_pitch_mm,
        "principal_point_px": list(sensor.principal_point_px),
        "sensor": {k: v for k, v in sensor.__dict__.items()},
        "exposure": {
            "exposure_time_s": exposure.exposure_time_s,
            "transmittance": frames.tau,
            "flare_fraction": exposure.flare_fraction,
        },
        "target": _target_doc(target),
        "views": truth_views,
    }


def _rows(a: np.ndarray) -> list[list[float | None]]:
    return [[None if not np.isfinite(v) else float(v) for v in row] for row in a]


def _target_doc(t: Target) -> dict[str, Any]:
    doc: dict[str, Any] = {"kind": t.kind, "name": t.name}
    for key in (
        "inner_corners",
        "square_size_mm",
        "squares",
        "marker_size_mm",
        "dictionary",
        "grid",
        "spacing_mm",
        "diameter_mm",
        "asymmetric",
        "radiance_W_m2_sr",
        "black_patch_deg",
    ):
        if hasattr(t, key):
            v = getattr(t, key)
            doc[key] = list(v) if isinstance(v, tuple) else v
    return doc
