"""``camval validate`` and ``camval check-model``: the lens model against the camera model.

``validate`` renders a calibration set (checkerboard views and a flat field)
through a lens, calibrates it, fits the falloff and compares everything with the
prescription-derived values of DESIGN.md. ``check_model`` compares a camera model
someone claims for a lens with the same truth, without rendering.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from camval.calibrate.projection_uncertainty import uncertainty_data
from camval.calibrate.robust import calibrate_once
from camval.calibrate.vignetting import fit_vignetting
from camval.detect.checkerboard import detect_checkerboard
from camval.detect.images import map_in_threads
from camval.errors import CamvalError
from camval.fileio import json_safe
from camval.optics.library import load_lens
from camval.optics.prescription import Prescription
from camval.progress import progress_bar
from camval.report.thumbnails import thumbnail
from camval.scene.views import RenderSet, render_views
from camval.sensor.spec import SensorModel
from camval.targets.definitions import Checkerboard, load_target
from camval.trace.mapping import LensTruth, NonCentrality, lens_truth
from camval.trace.system import OpticalSystem, optical_system
from camval.validate.board_scene import DesignedScene, design_scene
from camval.validate.camera_choice import (
    AUTO_CAMERA_TOLERANCE_PX,
    CALIBRATED_FAMILIES,
    choose_camera_model,
)
from camval.validate.compare import CameraIntrinsics
from camval.validate.comparisons import (
    Comparison,
    LensValidation,
    covariance_or_none,
    falloff_comparison,
    model_comparisons,
    reprojection_comparison,
    residual_vectors,
)
from camval.validate.tolerances import (
    CHECK_MODEL_TOLERANCES,
    DEFAULT_TOLERANCES,
    load_tolerances,
)
from camval.validate.view_bias import non_central_bias
from camval.validate.view_design import ViewPlan

__all__ = [
    "AUTO_CAMERA_TOLERANCE_PX",
    "CALIBRATED_FAMILIES",
    "Comparison",
    "LensValidation",
    "check_model",
    "choose_camera_model",
    "compare_real",
    "validate",
]

# the names these had before the comparisons moved to camval.validate.comparisons
_model_comparisons = model_comparisons


def _lens_provenance(p: Prescription) -> dict[str, Any]:
    """Name, path and sha256 of the lens file."""
    return {
        "name": p.name,
        "path": None if p.path is None else str(p.path),
        "sha256": _sha256(p.path),
    }


def _sha256(path: Path | None) -> str | None:
    if path is None or not Path(path).is_file():
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def validate(
    lens: str | Path | Prescription,
    *,
    target: str = "auto",
    poses: int | None = None,
    model: str = "geometric",
    tolerance_px: float | None = None,
    tolerance_ri: float = 0.02,
    camera_model: str = "auto",
    solver: str = "opencv",
    spp: int = 16,
    size: tuple[int, int] = (1280, 960),
    pixel_um: float = 20.0,
    f_number: float | None = 8.0,
    focus_mm: float | None = None,
    tolerances: str | Path | None = None,
    seed: int = 0,
    progress: bool = False,
) -> LensValidation:
    """Render, calibrate and compare one lens (see the module doc and the README).

    ``model`` is a rung of :data:`camval.models.LADDER` or ``"auto"`` with
    ``tolerance_px`` (and ``tolerance_ri``): the cheapest rung predicted to image the
    boards within those tolerances of the full trace. ``poses`` views are chosen
    from :data:`camval.validate.board_scene.CANDIDATE_VIEWS` candidates by the uncertainty they predict
    (:func:`camval.validate.view_design.design_views`); by default as many as
    resolve every comparison that can be resolved.

    Returns
    -------
    LensValidation
        Every comparison with its tolerance and verdict, and the plot data.
    """
    if model == "auto" and tolerance_px is None:
        # checked before the views are designed: that takes seconds
        raise CamvalError("--model auto needs a tolerance: give tolerance_px (--tolerance-px T)")
    p = lens if isinstance(lens, Prescription) else load_lens(lens)
    sensor = SensorModel(width_px=size[0], height_px=size[1], pixel_pitch_um=pixel_um)
    tol = load_tolerances(tolerances, p.name)
    lens_at_f = optical_system(p, f_number=f_number, focus_mm=focus_mm)
    designed = design_scene(
        lens_at_f,
        target,
        sensor,
        tol,
        autofocus=focus_mm is None,
        seed=seed,
        camera_model=camera_model,
        solver=solver,
        views=poses,
    )
    scene, plan, chosen = designed.scene, designed.plan, designed.camera_model
    system = scene.system
    views = render_views(
        system,
        scene.board,
        sensor=sensor,
        model=model,
        tolerance_px=tolerance_px,
        tolerance_ri=tolerance_ri,
        # the comparisons are against the prescription's monochrome mapping
        auto_truth="geometric",
        poses=list(scene.poses),
        spp=spp,
        focus_mm=system.focus_mm,
        seed=seed,
        progress=progress,
    )
    truth = lens_truth(system, sensor, object_distance_mm=scene.nc.reference_distance_mm)
    dets = _detect_views(views, scene.board, progress)
    # one solve: renders have no outlier corners or views to drop
    cal = calibrate_once(
        dets,
        scene.board.corners_mm,
        size,
        camera_model=chosen,
        solver=solver,
        held_zero=designed.held_zero,
    )
    cam = CameraIntrinsics(chosen, cal.K, cal.dist, size, cal.xi)
    bias = non_central_bias(dets, views.views, scene.board, cal, truth, solver)
    cov = covariance_or_none(cal, dets, scene.board.corners_mm)
    comps, data = model_comparisons(cam, truth, sensor, tol, cal.std, cov, truth_sigma=bias)
    comps = [_with_views_needed(c, sum(v.found for v in cal.views), plan) for c in comps]
    comps.append(reprojection_comparison(cal, tol))
    comps.append(_non_centrality_comparison(scene.nc, truth, tol))
    rendered_model, spp = views.truth["model"], views.truth["spp"]
    flat, fall = _flat_field(system, sensor, rendered_model, spp, seed, progress)
    comp, data["falloff"] = falloff_comparison(system, truth, sensor, fall, tol, seed)
    comps.append(comp)
    data["residuals"] = residual_vectors(dets, cal, scene.board)
    data.update(uncertainty_data(cal, dets, scene.board.corners_mm))
    data["thumbnails"] = _render_thumbnails(views, flat, dets, f"{rendered_model}, {spp} spp")
    settings = {
        "lens": _lens_provenance(p),
        **_scene_settings(designed),
        "model": rendered_model,
        "model_choice": views.truth["model_choice"],
        **_camera_model_settings(chosen, designed.camera_model_reason, designed.fit_table),
        "solver": solver,
        "spp": spp,
        "image_size": list(size),
        "pixel_pitch_mm": sensor.pixel_pitch_mm,
        **_setting_figures(system),
        "board_distance_mm": _board_distances(scene.nc),
        "seed": seed,
        "tolerances": tol,
        "calibration": cal.as_dict(),
    }
    return LensValidation(p.name, all(c.passed for c in comps), comps, settings, data)


def _scene_settings(designed: DesignedScene) -> dict[str, Any]:
    """Return the board, why it (its squares, the pools that resolved less), its fill, the views."""
    scene = designed.scene
    reason = scene.reason
    if reason != "as asked":
        reason += f", spanning {scene.fill:.0%} of the frame"
    if designed.tried:
        reason += "; tried first: " + "; ".join(designed.tried)
    return {
        "target": scene.board.name,
        "target_reason": reason,
        "board_fill": scene.fill,
        "poses": len(scene.poses),
        "view_plan": None if designed.plan is None else designed.plan.as_dict(),
    }


def _flat_field(
    system: OpticalSystem, sensor: SensorModel, model: str, spp: int, seed: int, progress: bool
) -> tuple[RenderSet, Any]:
    """Render a flat field through the lens as the boards were (model, samples) and fit it.

    The same rung and samples per pixel as the boards (``--model auto`` may have
    raised them); returns the render and its :func:`fit_vignetting` result.
    """
    flat = render_views(
        system,
        load_target("flat_field"),
        sensor=sensor,
        model=model,
        spp=spp,
        focus_mm=system.focus_mm,
        seed=seed + 7,
        progress=progress,
    )
    return flat, fit_vignetting([flat.views[0].dn.astype(float) - sensor.black_level_dn])


def _camera_model_settings(chosen: str, why: str, fit_table: Any) -> dict[str, Any]:
    """Return the calibrated family, why it was chosen, and the fit table it was chosen by."""
    return {
        "camera_model": chosen,
        "camera_model_reason": why,
        "camera_models": None if fit_table is None else json_safe(fit_table.as_dict()),
    }


def _board_distances(nc: NonCentrality) -> dict[str, float]:
    """Return the boards' distances from the entrance pupil: the comparisons', nearest, farthest."""
    return {
        "reference": nc.reference_distance_mm,
        "nearest": nc.distance_range_mm[0],
        "farthest": nc.distance_range_mm[1],
    }


def _with_views_needed(c: Comparison, views: int, plan: ViewPlan | None) -> Comparison:
    """Add to an unresolved comparison how many views of this design would resolve it.

    A comparison whose σ exceeds a third of its tolerance could be resolved by more
    views of the same design (σ falls as 1/√views): ``views (3σ / tolerance)²``.
    Where that is more than four times as many, the design, not the count, is
    what must change (more tilt, nearer boards, a bigger board). Where the view
    design predicted the comparison unresolved, its advice is added.
    """
    if c.verdict != "inconclusive" or not c.noise_sigma or c.noise_sigma <= c.tolerance / 3:
        return c
    needed = math.ceil(views * (3 * c.noise_sigma / c.tolerance) ** 2)
    hint = f"about {needed} views of this design would resolve it (σ falls as 1/√views)"
    if needed > 4 * views:
        hint += "; more tilt, nearer or bigger boards would need fewer"
    predicted = None if plan is None else plan.unresolved(c.name)
    if predicted is not None:
        hint += f"; view design: {predicted.remedy()}"
    return replace(c, detail=f"{c.detail}; {hint}")


def _setting_figures(system: OpticalSystem) -> dict[str, Any]:
    """Return a run's f-number, focus (None at infinity) and ``f_eq`` for its settings."""
    par = system.paraxial
    return {
        "f_number": par.f_number,
        "focus_mm": None if math.isinf(par.focus_mm) else par.focus_mm,
        "f_eq_mm": par.f_eq_mm,
    }


def _detect_views(views: RenderSet, board: Checkerboard, progress: bool) -> list[Any]:
    """Find the board's corners in every rendered view (threads; a progress bar)."""
    bar = progress_bar(len(views.views), "finding corners", enabled=progress, unit="view")

    def detect(kv: tuple[int, Any]) -> Any:
        d = detect_checkerboard(kv[1].dn, board.inner_corners, name=f"view_{kv[0]:03d}")
        bar.update(1)
        return d

    dets = map_in_threads(detect, list(enumerate(views.views)))
    bar.close()
    return dets


def _non_centrality_comparison(
    nc: NonCentrality, truth: LensTruth, tol: dict[str, float]
) -> Comparison:
    """How far the boards' corners stray from the one central camera the comparisons use."""
    near, far = nc.distance_range_mm
    return Comparison(
        "non_centrality",
        nc.max_px,
        tol["non_centrality_px"],
        "px",
        nc.max_px <= tol["non_centrality_px"],
        f"largest image shift of a board corner between its own distance and the "
        f"{nc.reference_distance_mm:.0f} mm the comparisons use (RMS {nc.rms_px:.3f} px; "
        f"corners at {near:.0f} to {far:.0f} mm; the entrance pupil moves "
        f"{truth.entrance_pupil_shift_mm:.3f} mm over the field)",
    )


def _render_thumbnails(
    views: RenderSet, flat: RenderSet, dets: list[Any], rendered_as: str
) -> list[Any]:
    """Make the report's pictures: the first view found, plain and with its corners; the flat."""
    shown = next((k for k, d in enumerate(dets) if d.found), 0)
    found = dets[shown].found
    return [
        thumbnail(views.views[shown].dn, f"view_{shown:03d} as rendered ({rendered_as})"),
        thumbnail(
            views.views[shown].dn,
            f"view_{shown:03d}: the {len(dets[shown].ids) if found else 0} corners detected",
            corners_px=dets[shown].corners_px if found else None,
        ),
        thumbnail(flat.views[0].dn, "the flat field"),
    ]


def check_model(
    lens: str | Path | Prescription,
    claimed: str | Path,
    *,
    pixel_um: float | None = None,
    focus_mm: float | None = None,
    f_number: float | None = None,
    tolerances: str | Path | None = None,
) -> LensValidation:
    """Compare a claimed camera model (OpenCV YAML or camval JSON) with the lens's truth."""
    from camval.validate.claimed import read_claimed_model

    p = lens if isinstance(lens, Prescription) else load_lens(lens)
    cam, pitch_mm = read_claimed_model(claimed)
    if pitch_mm is None:
        if pixel_um is None:
            raise CamvalError(f"{claimed}: the file gives no pixel pitch; pass --pixel-um")
        pitch_mm = pixel_um / 1000.0
    w, h = cam.image_size
    sensor = SensorModel(width_px=w, height_px=h, pixel_pitch_um=pitch_mm * 1000.0)
    system = optical_system(p, focus_mm=focus_mm, f_number=f_number)
    par = system.paraxial
    truth = lens_truth(system, sensor)
    tol = load_tolerances(tolerances, p.name, CHECK_MODEL_TOLERANCES)
    comps, data = model_comparisons(cam, truth, sensor, tol, None)
    settings = {
        "lens": _lens_provenance(p),
        "claimed": {"path": str(claimed), "sha256": _sha256(Path(claimed))},
        "camera_model": cam.camera_model,
        "image_size": [w, h],
        "pixel_pitch_mm": pitch_mm,
        "focus_mm": None if math.isinf(par.focus_mm) else par.focus_mm,
        "f_eq_mm": par.f_eq_mm,
        "tolerances": {k: tol[k] for k in tol if k in DEFAULT_TOLERANCES},
    }
    return LensValidation(p.name, all(c.passed for c in comps), comps, settings, data)


def compare_real(
    lens: str | Path | Prescription,
    images: list[str | Path] | None = None,
    *,
    target: str,
    pixel_um: float,
    corners: str | Path | None = None,
    size: tuple[int, int] | None = None,
    flatfield: list[str | Path] | None = None,
    camera_model: str = "auto",
    solver: str = "opencv",
    focus_mm: float | None = None,
    f_number: float | None = None,
    tolerances: str | Path | None = None,
) -> LensValidation:
    """Calibrate real captures and hold them against the lens model (same comparisons).

    Parameters
    ----------
    images : list of paths, optional
        Board captures (JPEG, PNG, TIFF, RAW); or give ``corners``.
    pixel_um : float
        The camera's pixel pitch.
    corners : path, optional
        Corners found elsewhere instead of images: a mrgingham / mrcal
        ``corners.vnl`` (with ``size``) or camval's detections JSON
        (:func:`camval.detect.corner_files.read_corners`).
    size : (width, height), optional
        The images' size, px, for a ``corners.vnl``.
    flatfield : list of paths, optional
        Flat-field captures for the falloff comparison.
    focus_mm, f_number : float, optional
        The lens setting of the captures.
    """
    from camval.calibrate.robust import calibrate_robust
    from camval.calibrate.vignetting import read_flat_field
    from camval.detect.corner_files import read_corners
    from camval.detect.images import detect_in_images

    if (corners is None) == (not images):
        raise CamvalError("give board images or a corners file (--corners FILE), one of them")
    p = lens if isinstance(lens, Prescription) else load_lens(lens)
    board = load_target(target)
    if corners is not None:
        dets, size = read_corners(corners, board, size)
    else:
        dets, size = detect_in_images(list(images or ()), board)
    sensor = SensorModel(width_px=size[0], height_px=size[1], pixel_pitch_um=pixel_um)
    system = optical_system(p, focus_mm=focus_mm, f_number=f_number)
    par = system.paraxial
    truth = lens_truth(system, sensor)
    chosen, why, fit_table = (
        (camera_model, "as asked", None)
        if camera_model != "auto"
        else choose_camera_model(system, sensor)
    )
    cal = calibrate_robust(dets, board.corners_mm, size, camera_model=chosen, solver=solver)
    tol = load_tolerances(tolerances, p.name)
    comps, data = model_comparisons(
        CameraIntrinsics(chosen, cal.K, cal.dist, size, cal.xi),
        truth,
        sensor,
        tol,
        cal.std,
        covariance_or_none(cal, dets, board.corners_mm),
    )
    comps.append(reprojection_comparison(cal, tol))
    data["thumbnails"] = _capture_thumbnails(images, dets) if images else []
    if flatfield:
        flats = [read_flat_field(str(f)) for f in flatfield]
        fall = fit_vignetting(flats)
        comp, data["falloff"] = falloff_comparison(
            system, truth, sensor, fall, tol, 0, real_lens=True
        )
        comps.append(comp)
        data["thumbnails"].append(thumbnail(flats[0], f"{Path(flatfield[0]).name}: the flat field"))
    data["residuals"] = (
        residual_vectors(dets, cal, board) if isinstance(board, Checkerboard) else []
    )
    data.update(uncertainty_data(cal, dets, board.corners_mm))
    settings = {
        "lens": _lens_provenance(p),
        "images": [{"path": str(i), "sha256": _sha256(Path(i))} for i in images or ()],
        "corners": None
        if corners is None
        else {"path": str(corners), "sha256": _sha256(Path(corners))},
        "target": board.name,
        **_camera_model_settings(chosen, why, fit_table),
        "solver": solver,
        "image_size": list(size),
        "pixel_pitch_mm": sensor.pixel_pitch_mm,
        "focus_mm": None if math.isinf(par.focus_mm) else par.focus_mm,
        "f_eq_mm": par.f_eq_mm,
        "tolerances": tol,
        "calibration": cal.as_dict(),
    }
    return LensValidation(p.name, all(c.passed for c in comps), comps, settings, data)


def _capture_thumbnails(images: list[str | Path], dets: list[Any]) -> list[Any]:
    """Make the report's pictures of a capture: the first found, plain and with its corners."""
    from camval.detect.checkerboard import load_image

    shown = next((k for k, d in enumerate(dets) if d.found), 0)
    capture = load_image(images[shown])
    name, found = Path(images[shown]).name, dets[shown].found
    return [
        thumbnail(capture, f"{name} as captured"),
        thumbnail(
            capture,
            f"{name}: the {len(dets[shown].ids) if found else 0} corners detected",
            corners_px=dets[shown].corners_px if found else None,
        ),
    ]
