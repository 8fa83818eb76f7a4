"""The board a validation (or a capture plan) uses, where it stands, and its views.

The views' design (:mod:`camval.validate.view_design`) chooses poses from a pool
of candidates; what the pool can give is set before that: the board (how many
corners) and how much of the frame it spans (how much perspective its views
have). :func:`design_scene` tries the pools in order of what they ask of a lab,
smaller boards and farther stands first, and keeps the first whose design
resolves every comparison; where none does, the one that resolves the most.
Every pool keeps the boards where a central camera model holds (the
non-centrality budget) and their squares large enough for the corner finder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from camval.calibrate.opencv import project_points
from camval.errors import CamvalError
from camval.models.camera_fit import fit_camera_models
from camval.scene.views import board_poses, default_distance_mm, focus_for_distance
from camval.sensor.spec import SensorModel
from camval.targets.definitions import Checkerboard, load_target
from camval.targets.poses import Pose, printed_outline_mm
from camval.trace.mapping import NonCentrality, lens_truth, non_centrality
from camval.trace.system import OpticalSystem
from camval.validate.camera_choice import (
    CALIBRATED_FAMILIES,
    VALIDATE_FITS,
    choose_camera_model,
    held_zero_terms,
)
from camval.validate.compare import CameraIntrinsics
from camval.validate.view_bias import predicted_non_central_bias
from camval.validate.view_design import CORNER_NOISE_PX, DRAWN_VIEWS, ViewPlan, design_views

__all__ = [
    "AUTO_TARGETS",
    "AUTO_TIERS",
    "BOARD_FILLS",
    "CANDIDATE_VIEWS",
    "MIN_SQUARE_PX",
    "BoardScene",
    "DesignedScene",
    "calibrated_family",
    "design_scene",
]

AUTO_TIERS = (
    ("checkerboard_9x6_20mm", "checkerboard_9x6_60mm"),
    ("checkerboard_21x14_20mm",),
)
"""Boards ``target="auto"`` tries, fewest corners first (54, then 294). Within a
tier the first whose squares image at :data:`MIN_SQUARE_PX` or more where a central
model holds is used."""

AUTO_TARGETS = tuple(name for tier in AUTO_TIERS for name in tier)
"""Every shipped board ``target="auto"`` may choose."""

BOARD_FILLS = (0.55, 0.8)
"""Fractions of the frame a board spans at its nominal distance, tried in order:
a nearer board's views have more perspective, which fixes the focal length and
the principal point (a 50 mm lens's principal-point σ halves from 0.55 to 0.8).
Farther boards were tried too and left out: where the lens's pupil moves, its
non-centrality's bias of the focal length barely falls with distance (the
fisheye's: 0.18 % at 0.86 m, 0.15 % at 1.2 m and 1.7 m), while the noise σ grows."""

MIN_SQUARE_PX = 40.0
"""Smallest square a board's views should image, px: below about 40 px a square the
corner finders' error grows (measured: 0.19 px RMS at 20 px squares against under
0.05 px at 70 px)."""

CANDIDATE_VIEWS = 120
"""Candidate poses the view design chooses from."""

MAX_BLUR_RADIUS_PX = 1.5
"""Defocus blur radius the boards' depth spread may cause, px."""


@dataclass(frozen=True)
class BoardScene:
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
    square_px : float
        A square's side in the image at the reference distance, px.
    fill : float
        Fraction of the frame width (or height) the board spans at its nominal
        distance, before the non-centrality budget moves it out.
    """

    board: Checkerboard
    system: OpticalSystem
    poses: list[Pose]
    nc: NonCentrality
    reason: str
    square_px: float
    fill: float = BOARD_FILLS[0]


@dataclass(frozen=True)
class DesignedScene:
    """A board scene with its views designed, and the camera family they calibrate.

    Attributes
    ----------
    scene : BoardScene
        Its poses are the chosen views.
    plan : ViewPlan or None
        The design (None for the omnidirectional model, whose views are drawn).
    camera_model, camera_model_reason : str
        The family calibrated and why.
    fit_table : CameraModelTable or None
        The fits the family was chosen by.
    held_zero : tuple of str
        Terms the calibration holds at zero.
    tried : tuple of str
        Each pool tried before this one and why it was not kept.
    """

    scene: BoardScene
    plan: ViewPlan | None
    camera_model: str
    camera_model_reason: str
    fit_table: Any
    held_zero: tuple[str, ...]
    tried: tuple[str, ...] = ()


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


def design_scene(
    system: OpticalSystem,
    target: str,
    sensor: SensorModel,
    tol: dict[str, float],
    *,
    autofocus: bool,
    seed: int,
    camera_model: str = "auto",
    solver: str = "opencv",
    views: int | None = None,
    corner_noise_px: float = CORNER_NOISE_PX,
) -> DesignedScene:
    """Choose the board, its distance and its views so that the comparisons resolve.

    The pools are tried in order: for each board tier (``target="auto"``:
    :data:`AUTO_TIERS`; a named target alone) each of :data:`BOARD_FILLS`; a
    later tier's pool whose squares image below :data:`MIN_SQUARE_PX` is passed
    over. The
    first pool whose design resolves every comparison is kept; where none does,
    the one resolving the most (then with the fewest views, then the smallest
    worst σ / (tolerance / 3)). The omnidirectional model, which the design does
    not cover, keeps the first pool with drawn views.

    Parameters
    ----------
    system : OpticalSystem
        The lens at its setting.
    target : str
        ``"auto"`` or a checkerboard target's name or path.
    sensor : SensorModel
    tol : dict
        The validation's tolerances.
    autofocus : bool
        Focus the lens on the boards (else it keeps its focus).
    seed : int
        Seed of the candidate poses.
    camera_model, solver : str
        The family to calibrate (``"auto"``: the cheapest that holds the lens) and
        the solver that will fit it.
    views : int, optional
        Take exactly this many views; by default as many as resolve.
    corner_noise_px : float
        Corner noise per axis the design assumes, px.
    """
    tiers = AUTO_TIERS if target == "auto" else ((target,),)
    budget_px = 0.8 * tol["non_centrality_px"]
    best: tuple[tuple[float, ...], DesignedScene] | None = None
    tried: list[str] = []
    for k, tier in enumerate(tiers):
        for fill in BOARD_FILLS:
            scene = _choose_board(
                system, tier, sensor, CANDIDATE_VIEWS, autofocus, seed, budget_px, fill
            )
            if k and scene.square_px < MIN_SQUARE_PX:
                # a denser board is an upgrade only where the corner finder holds
                tried.append(f"{_pool(scene)}: squares {scene.square_px:.0f} px")
                continue
            if target != "auto":
                scene = replace(scene, reason="as asked")
            chosen, why, table, held = calibrated_family(
                scene.system, sensor, camera_model, solver, scene.nc.reference_distance_mm
            )
            scene, plan = designed_views(
                scene, sensor, tol, chosen, table, held, views, corner_noise_px
            )
            found = DesignedScene(scene, plan, chosen, why, table, held, tuple(tried))
            if plan is None or plan.resolved:
                return found
            ratios = [p.ratio for p in plan.predicted]
            key = (-sum(r <= 1.0 for r in ratios), len(plan.poses), max(ratios))
            if best is None or key < best[0]:
                best = (key, found)
            unresolved = sum(r > 1.0 for r in ratios)
            tried.append(f"{_pool(scene)}: {unresolved} of {len(ratios)} comparisons unresolved")
    assert best is not None
    return replace(best[1], tried=tuple(tried))


def _pool(scene: BoardScene) -> str:
    return f"{scene.board.name} spanning {scene.fill:.0%} of the frame"


def designed_views(
    scene: BoardScene,
    sensor: SensorModel,
    tol: dict[str, float],
    chosen: str,
    fit_table: Any,
    held: tuple[str, ...],
    count: int | None,
    corner_noise_px: float = CORNER_NOISE_PX,
) -> tuple[BoardScene, ViewPlan | None]:
    """Choose the views to render from the scene's candidate poses (:func:`design_views`).

    ``count`` views, or as many as resolve every comparison that can be resolved.
    The camera the design predicts with is the fit of the calibrated family to the
    prescription (its cheapest fit where the family holds it); the
    omnidirectional model, which the design does not cover, takes the first
    ``count`` (or :data:`DRAWN_VIEWS`) candidates as they were drawn. Candidates
    whose board that camera images partly outside the frame (the placement is a
    pinhole's; the lens distorts) are left out.
    """
    system = scene.system
    fit = None
    if chosen != "omnidir":
        if fit_table is None:
            fit_table = fit_camera_models(
                system, sensor, distances_mm=[scene.nc.reference_distance_mm], models=VALIDATE_FITS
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
            _imaged_whole(cam, scene.board, scene.poses),
            tol,
            held_zero=held,
            views=count,
            corner_noise_px=corner_noise_px,
        )
        poses = list(plan.poses)
        bias = predicted_non_central_bias(system, sensor, scene.board, poses, chosen, held, truth)
        plan = plan.with_bias(bias)
    pts = np.concatenate([q.to_cam(scene.board.corners_mm) for q in poses])
    return replace(scene, poses=poses, nc=non_centrality(system, sensor, pts)), plan


def _imaged_whole(
    cam: CameraIntrinsics, board: Checkerboard, poses: list[Pose], inset_px: float = 2.0
) -> list[Pose]:
    """Return the poses whose printed squares ``cam`` images inside the frame, ``inset_px`` in."""
    import cv2

    edge = printed_outline_mm(board)
    w, h = cam.image_size
    kept = []
    for q in poses:
        rvec = cv2.Rodrigues(np.ascontiguousarray(q.R, dtype=np.float64))[0]
        px = project_points(cam.camera_model, edge, rvec, q.t_mm, cam.K, cam.dist, cam.xi)
        inside = (px >= inset_px) & (px <= np.array([w - 1, h - 1]) - inset_px)
        if np.all(inside):
            kept.append(q)
    if not kept:
        raise CamvalError(
            f"{board.name}: no candidate view images the whole board inside the frame; "
            "give a smaller board"
        )
    return kept


def _choose_board(
    system: OpticalSystem,
    names: tuple[str, ...],
    sensor: SensorModel,
    count: int,
    autofocus: bool,
    seed: int,
    budget_px: float,
    fill: float = BOARD_FILLS[0],
) -> BoardScene:
    """Choose one of ``names`` and place its views where a central model holds.

    The first whose squares image at MIN_SQUARE_PX or more; where none does, the
    one with the largest squares (the first, the smaller and nearer board, where
    they tie to 1 %).
    """
    tried: list[tuple[float, BoardScene]] = []
    for name in names:
        board = load_target(name)
        if not isinstance(board, Checkerboard):
            raise CamvalError(
                f"{board.name}: validate and plan place checkerboards; give a checkerboard target"
            )
        focused, pose_set, nc = _central_poses(
            system, board, sensor, count, autofocus, seed, budget_px, fill
        )
        square_px = focused.paraxial.f_eq_mm / sensor.pixel_pitch_mm * board.square_size_mm
        square_px /= nc.reference_distance_mm
        tried.append((square_px, BoardScene(board, focused, pose_set, nc, "", square_px, fill)))
        if square_px >= MIN_SQUARE_PX:
            break
    else:
        best = max(t[0] for t in tried)
        tried.append(next(t for t in tried if t[0] >= 0.99 * best))
    square_px, scene = tried[-1]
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
    fill: float,
) -> tuple[OpticalSystem, list[Pose], NonCentrality]:
    """Poses far enough that a central model holds to ``budget_px``; the lens focused on them.

    Start where the board spans ``fill`` of the frame; while the non-centrality over
    the corners of all views exceeds the budget, move the boards out. The shift
    falls as 1/D for a set scaled as a whole but as 1/D² for boards of fixed size
    (their depth spread shrinks relative to D), so each step moves out by the
    square root of the excess. A lens whose pupil barely moves keeps the first
    distance. With ``autofocus`` the lens focuses on each distance tried; else it
    keeps its focus.

    The boards' distances spread by up to ±15 %, less where that would blur them:
    the spread is held to a defocus blur of at most MAX_BLUR_RADIUS_PX (a long lens
    at 3.6 m would otherwise blur the nearest boards by 9 px).
    """
    from camval.models.approximate import pinhole_dof_model

    distance = default_distance_mm(board, system.paraxial.f_eq_mm, sensor, fill)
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
