"""``camval validate`` and ``camval check-model``: the lens model against the camera model.

``validate`` renders a calibration set (checkerboard views and a flat field)
through a lens, calibrates it, fits the falloff and compares everything with the
prescription-derived values of DESIGN.md. ``check_model`` compares a camera model
someone claims for a lens with the same truth, without rendering.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from camval.calibrate.projection_uncertainty import uncertainty_data
from camval.calibrate.robust import calibrate_once
from camval.calibrate.vignetting import fit_vignetting
from camval.detect.checkerboard import detect_checkerboard
from camval.detect.images import map_in_threads
from camval.errors import CamvalError
from camval.fileio import json_safe
from camval.models.camera_fit import fit_camera_models
from camval.optics.library import load_lens
from camval.optics.prescription import Prescription
from camval.progress import progress_bar
from camval.report.thumbnails import thumbnail
from camval.scene.views import (
    RenderSet,
    board_poses,
    default_distance_mm,
    focus_for_distance,
    render_views,
)
from camval.sensor.spec import SensorModel
from camval.targets.definitions import Checkerboard, load_target
from camval.targets.poses import Pose
from camval.trace.mapping import LensTruth, NonCentrality, lens_truth, non_centrality
from camval.trace.system import OpticalSystem, optical_system
from camval.validate.camera_choice import (
    AUTO_CAMERA_TOLERANCE_PX,
    CALIBRATED_FAMILIES,
    choose_camera_model,
    held_zero_terms,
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
from camval.validate.view_design import CORNER_NOISE_PX, DRAWN_VIEWS, ViewPlan, design_views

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


# boards for ``target="auto"``, smallest first: the first whose squares image at
# MIN_SQUARE_PX or more where a central model holds is used. Below about 40 px a
# square, the corner finders' error grows (measured: 0.19 px RMS at 20 px squares
# against under 0.05 px at 70 px).
AUTO_TARGETS = ("checkerboard_9x6_20mm", "checkerboard_9x6_60mm")
MIN_SQUARE_PX = 40.0
# candidate poses the view design chooses from
CANDIDATE_VIEWS = 120
# defocus blur radius the boards' depth spread may cause, px
MAX_BLUR_RADIUS_PX = 1.5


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
    from :data:`CANDIDATE_VIEWS` candidates by the uncertainty they predict
    (:func:`camval.validate.view_design.design_views`); by default as many as
    resolve every comparison that can be resolved.

    Returns
    -------
    LensValidation
        Every comparison with its tolerance and verdict, and the plot data.
    """
    p = lens if isinstance(lens, Prescription) else load_lens(lens)
    sensor = SensorModel(width_px=size[0], height_px=size[1], pixel_pitch_um=pixel_um)
    tol = load_tolerances(tolerances, p.name)
    lens_at_f = optical_system(p, f_number=f_number, focus_mm=focus_mm)
    scene = candidate_scene(lens_at_f, target, sensor, focus_mm is None, seed, tol)
    system = scene.system
    chosen, why, fit_table, held = calibrated_family(
        system, sensor, camera_model, solver, scene.nc.reference_distance_mm
    )
    scene, plan = designed_views(scene, sensor, tol, chosen, fit_table, held, poses)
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
        dets, scene.board.corners_mm, size, camera_model=chosen, solver=solver, held_zero=held
    )
    cam = CameraIntrinsics(chosen, cal.K, cal.dist, size, cal.xi)
    comps, data = model_comparisons(
        cam, truth, sensor, tol, cal.std, covariance_or_none(cal, dets, scene.board.corners_mm)
    )
    comps = [_with_views_needed(c, sum(v.found for v in cal.views), plan) for c in comps]
    comps.append(reprojection_comparison(cal, tol))
    comps.append(_non_centrality_comparison(scene.nc, truth, tol))
    # falloff: flat field through the same lens (and model, and the samples per pixel
    # --model auto may have raised), fitted, against the relative illumination
    rendered_model, spp = views.truth["model"], views.truth["spp"]
    flat = render_views(
        system,
        load_target("flat_field"),
        sensor=sensor,
        model=rendered_model,
        spp=spp,
        focus_mm=system.focus_mm,
        seed=seed + 7,
        progress=progress,
    )
    fall = fit_vignetting([flat.views[0].dn.astype(float) - sensor.black_level_dn])
    comp, data["falloff"] = falloff_comparison(system, truth, sensor, fall, tol, seed)
    comps.append(comp)
    data["residuals"] = residual_vectors(dets, cal, scene.board)
    data.update(uncertainty_data(cal, dets, scene.board.corners_mm))
    data["thumbnails"] = _render_thumbnails(views, flat, dets, f"{rendered_model}, {spp} spp")
    settings = {
        "lens": _lens_provenance(p),
        "target": scene.board.name,
        "target_reason": scene.reason,
        "poses": len(scene.poses),
        "view_plan": None if plan is None else plan.as_dict(),
        "model": rendered_model,
        "model_choice": views.truth["model_choice"],
        **_camera_model_settings(chosen, why, fit_table),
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


def calibrated_family(
    system: OpticalSystem, sensor: SensorModel, camera_model: str, solver: str, distance_mm: float
) -> tuple[str, str, Any, tuple[str, ...]]:
    """Return the family to calibrate, why, the fit table it was chosen by, and the terms held.

    ``camera_model="auto"``: :func:`choose_camera_model` at the boards' distance,
    with the terms its cheapest fit does not need held at zero
    (:func:`held_zero_terms`); a family asked for is calibrated whole.
    """
    if camera_model != "auto":
        return camera_model, "as asked", None, ()
    chosen, why, table = choose_camera_model(system, sensor, distance_mm)
    held = held_zero_terms(chosen, table, solver)
    if held:
        why += f"; {', '.join(held)} held at zero (the fit needs none of them)"
    return chosen, why, table, held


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


def designed_views(
    scene: _BoardScene,
    sensor: SensorModel,
    tol: dict[str, float],
    chosen: str,
    fit_table: Any,
    held: tuple[str, ...],
    count: int | None,
    corner_noise_px: float = CORNER_NOISE_PX,
) -> tuple[_BoardScene, ViewPlan | None]:
    """Choose the views to render from the scene's candidate poses (:func:`design_views`).

    ``count`` views, or as many as resolve every comparison that can be resolved.
    The camera the design predicts with is the fit of the calibrated family to the
    prescription (its cheapest fit where the family holds it); the
    omnidirectional model, which the design does not cover, takes the first
    ``count`` (or :data:`DRAWN_VIEWS`) candidates as they were drawn.
    """
    system = scene.system
    fit = None
    if chosen != "omnidir":
        if fit_table is None:
            fit_table = fit_camera_models(
                system, sensor, distances_mm=[scene.nc.reference_distance_mm]
            )
        name = fit_table.recommended
        fit = fit_table.model(name if name in CALIBRATED_FAMILIES.get(chosen, ()) else chosen)
    if fit is None or fit.K is None:
        plan = None
        poses = list(scene.poses[: count or DRAWN_VIEWS])
    else:
        size = (sensor.width_px, sensor.height_px)
        cam = CameraIntrinsics(chosen, fit.K, fit.dist, size, None)
        truth = lens_truth(system, sensor, object_distance_mm=scene.nc.reference_distance_mm)
        plan = design_views(
            cam,
            truth,
            sensor,
            scene.board,
            list(scene.poses),
            tol,
            held_zero=held,
            views=count,
            corner_noise_px=corner_noise_px,
        )
        poses = list(plan.poses)
    pts = np.concatenate([q.to_cam(scene.board.corners_mm) for q in poses])
    return replace(scene, poses=poses, nc=non_centrality(system, sensor, pts)), plan


def _setting_figures(system: OpticalSystem) -> dict[str, Any]:
    """Return a run's f-number, focus (None at infinity) and ``f_eq`` for its settings."""
    par = system.paraxial
    return {
        "f_number": par.f_number,
        "focus_mm": None if math.isinf(par.focus_mm) else par.focus_mm,
        "f_eq_mm": par.f_eq_mm,
    }


@dataclass(frozen=True)
class _BoardScene:
    """The board validate renders, where, and why.

    Attributes
    ----------
    board : Checkerboard
    system : OpticalSystem
        The lens focused for the boards.
    poses : list of Pose
    nc : NonCentrality
        Of the poses' corners.
    reason : str
        Why this board (``"as asked"`` for a named one).
    """

    board: Checkerboard
    system: OpticalSystem
    poses: list[Pose]
    nc: NonCentrality
    reason: str


def candidate_scene(
    system: OpticalSystem,
    target: str,
    sensor: SensorModel,
    autofocus: bool,
    seed: int,
    tol: dict[str, float],
) -> _BoardScene:
    """Return the board and the :data:`CANDIDATE_VIEWS` poses the view design chooses from.

    :func:`_choose_board` with the non-centrality held to 0.8 of its tolerance.
    """
    return _choose_board(
        system, target, sensor, CANDIDATE_VIEWS, autofocus, seed, 0.8 * tol["non_centrality_px"]
    )


def _choose_board(
    system: OpticalSystem,
    target: str,
    sensor: SensorModel,
    count: int,
    autofocus: bool,
    seed: int,
    budget_px: float,
) -> _BoardScene:
    """Choose the board and place its views where a central model holds.

    ``target="auto"``: the first of AUTO_TARGETS whose squares image at
    MIN_SQUARE_PX or more; where none does, the one with the largest squares (the
    first, the smaller and nearer board, where they tie to 1 %).
    """
    candidates = AUTO_TARGETS if target == "auto" else (target,)
    tried: list[tuple[float, _BoardScene]] = []
    for name in candidates:
        board = load_target(name)
        if not isinstance(board, Checkerboard):
            raise CamvalError(
                f"{board.name}: validate and plan place checkerboards; give a checkerboard target"
            )
        focused, pose_set, nc = _central_poses(
            system, board, sensor, count, autofocus, seed, budget_px
        )
        square_px = focused.paraxial.f_eq_mm / sensor.pixel_pitch_mm * board.square_size_mm
        square_px /= nc.reference_distance_mm
        tried.append((square_px, _BoardScene(board, focused, pose_set, nc, "as asked")))
        if square_px >= MIN_SQUARE_PX:
            break
    else:
        best = max(t[0] for t in tried)
        tried.append(next(t for t in tried if t[0] >= 0.99 * best))
    square_px, scene = tried[-1]
    if target != "auto":
        return scene
    nc = scene.nc
    reason = (
        f"squares {square_px:.0f} px at {nc.reference_distance_mm:.0f} mm, where a central "
        f"model holds to {nc.max_px:.2f} px (at least {MIN_SQUARE_PX:.0f} px wanted)"
    )
    return replace(scene, reason=reason)


def _central_poses(
    system: OpticalSystem,
    board: Checkerboard,
    sensor: SensorModel,
    count: int,
    autofocus: bool,
    seed: int,
    budget_px: float,
) -> tuple[OpticalSystem, list[Pose], NonCentrality]:
    """Poses far enough that a central model holds to ``budget_px``; the lens focused on them.

    Start where the board spans 55 % of the frame; while the non-centrality over the
    corners of all views exceeds the budget, move the boards out. The shift falls as
    1/D for a set scaled as a whole but as 1/D² for boards of fixed size (their depth
    spread shrinks relative to D), so each step moves out by the square root of the
    excess. A lens whose pupil barely moves keeps the first distance. With
    ``autofocus`` the lens focuses on each distance tried; else it keeps its focus.

    The boards' distances spread by up to ±15 %, less where that would blur them:
    the spread is held to a defocus blur of at most MAX_BLUR_RADIUS_PX (a long lens
    at 3.6 m would otherwise blur the nearest boards by 9 px).
    """
    from camval.models.approximate import pinhole_dof_model

    distance = default_distance_mm(board, system.paraxial.f_eq_mm, sensor)
    for _ in range(10):
        focused = system.at(focus_mm=focus_for_distance(system, distance)) if autofocus else system
        # blur radius (px) per unit relative depth offset, at the focused distance
        dof = pinhole_dof_model(focused.paraxial)
        blur_per_spread = (
            0.5 * float(dof.coc_diameter_mm(np.array([distance * 1.01]))[0]) / 0.01
        ) / sensor.pixel_pitch_mm
        spread = min(0.15, MAX_BLUR_RADIUS_PX / blur_per_spread) if blur_per_spread > 0 else 0.15
        pose_set = board_poses(
            focused,
            board,
            sensor,
            count=count,
            distance_mm=distance,
            seed=seed,
            distance_spread=spread,
        )
        pts = np.concatenate([q.to_cam(board.corners_mm) for q in pose_set])
        nc = non_centrality(focused, sensor, pts)
        if nc.max_px <= budget_px:
            break
        distance *= 1.05 * math.sqrt(nc.max_px / budget_px)
    return focused, pose_set, nc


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
    images: list[str | Path],
    *,
    target: str,
    pixel_um: float,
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
    images : list of paths
        Board captures (JPEG, PNG, TIFF, RAW).
    pixel_um : float
        The camera's pixel pitch.
    flatfield : list of paths, optional
        Flat-field captures for the falloff comparison.
    focus_mm, f_number : float, optional
        The lens setting of the captures.
    """
    from camval.calibrate.robust import calibrate_robust
    from camval.calibrate.vignetting import read_flat_field
    from camval.detect.images import detect_in_images

    p = lens if isinstance(lens, Prescription) else load_lens(lens)
    board = load_target(target)
    dets, size = detect_in_images(images, board)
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
    data["thumbnails"] = _capture_thumbnails(images, dets)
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
        "images": [{"path": str(i), "sha256": _sha256(Path(i))} for i in images],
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
