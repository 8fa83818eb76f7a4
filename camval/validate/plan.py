"""``camval plan``: the board views to shoot, and the uncertainty they predict.

The same view design as validate's (:func:`camval.validate.view_design.design_views`)
for a real capture: the lens at its setting, the board, the sensor, and the
views that resolve every comparison that can be resolved, each described as a
photographer sets it up (distance, tilt, where in the frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from camval.errors import CamvalError
from camval.optics.library import load_lens
from camval.optics.prescription import Prescription
from camval.sensor.spec import SensorModel
from camval.targets.poses import Pose
from camval.trace.system import optical_system
from camval.validate.board_scene import design_scene
from camval.validate.tolerances import load_tolerances
from camval.validate.view_design import CORNER_NOISE_PX, ViewPlan

__all__ = ["CapturePlan", "PlannedView", "plan_views"]


@dataclass(frozen=True)
class PlannedView:
    """One board view as it is set up.

    Attributes
    ----------
    distance_mm : float
        Board centre from the lens's entrance pupil.
    tilt_deg : float
        Angle between the board's normal and the line of sight to its centre.
    tilt_toward_deg : float
        Direction the board's top edge leans away, in the image (0 = right, 90 = down).
    roll_deg : float
        Rotation of the board's rows from the image rows.
    centre_px : tuple of float
        Where the board's centre images (pinhole at the lens's focal length).
    """

    distance_mm: float
    tilt_deg: float
    tilt_toward_deg: float
    roll_deg: float
    centre_px: tuple[float, float]

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "distance_mm": self.distance_mm,
            "tilt_deg": self.tilt_deg,
            "tilt_toward_deg": self.tilt_toward_deg,
            "roll_deg": self.roll_deg,
            "centre_px": list(self.centre_px),
        }


@dataclass(frozen=True)
class CapturePlan:
    """The views to shoot for a lens, a board and a sensor, and what they predict."""

    lens: str
    target: str
    camera_model: str
    held_zero: tuple[str, ...]
    focus_mm: float | None
    views: tuple[PlannedView, ...]
    design: ViewPlan

    def as_dict(self) -> dict[str, Any]:
        """JSON form (``camval plan --json``)."""
        return {
            **self.design.as_dict(),
            "lens": self.lens,
            "target": self.target,
            "camera_model": self.camera_model,
            "held_zero": list(self.held_zero),
            "focus_mm": self.focus_mm,
            "views": [v.as_dict() for v in self.views],
        }


def _planned(pose: Pose, centre_mm: np.ndarray, f_px: float, size: tuple[int, int]) -> PlannedView:
    """Describe a pose as distance, tilt, roll and where the board's centre images."""
    c = pose.to_cam(centre_mm[None, :])[0]
    sight = c / np.linalg.norm(c)
    normal = pose.R[:, 2]
    tilt = math.degrees(math.acos(min(1.0, abs(float(normal @ sight)))))
    lean = normal - (normal @ sight) * sight
    toward = math.degrees(math.atan2(lean[1], lean[0])) if np.linalg.norm(lean) > 1e-9 else 0.0
    roll = math.degrees(math.atan2(pose.R[1, 0], pose.R[0, 0]))
    u = f_px * c[0] / c[2] + (size[0] - 1) / 2
    v = f_px * c[1] / c[2] + (size[1] - 1) / 2
    return PlannedView(float(np.linalg.norm(c)), tilt, toward, roll, (float(u), float(v)))


def plan_views(
    lens: str | Path | Prescription,
    *,
    target: str = "auto",
    views: int | None = None,
    size: tuple[int, int] = (1280, 960),
    pixel_um: float = 20.0,
    f_number: float | None = None,
    focus_mm: float | None = None,
    tolerances: str | Path | None = None,
    corner_noise_px: float = CORNER_NOISE_PX,
    seed: int = 0,
) -> CapturePlan:
    """Plan the board views of a real capture of ``lens`` with ``target``.

    Parameters
    ----------
    lens : str, Path or Prescription
    target : str
        A checkerboard target, or ``auto`` (as validate chooses).
    views : int, optional
        How many; by default as many as resolve every comparison that can be.
    size, pixel_um : sensor in px and its pixel pitch, µm
    f_number, focus_mm : the lens setting (the file's defaults; focus on the boards
        when ``focus_mm`` is None)
    tolerances : path, optional
        A tolerances file (the comparisons' defaults otherwise).
    corner_noise_px : float
        The corner noise per axis the detector is expected to leave, px.
    seed : int
        Seed of the candidate poses.
    """
    p = lens if isinstance(lens, Prescription) else load_lens(lens)
    sensor = SensorModel(width_px=size[0], height_px=size[1], pixel_pitch_um=pixel_um)
    tol = load_tolerances(tolerances, p.name)
    system = optical_system(p, f_number=f_number, focus_mm=focus_mm)
    designed = design_scene(
        system,
        target,
        sensor,
        tol,
        autofocus=focus_mm is None,
        seed=seed,
        views=views,
        corner_noise_px=corner_noise_px,
    )
    scene, design, chosen, held = (
        designed.scene,
        designed.plan,
        designed.camera_model,
        designed.held_zero,
    )
    if design is None:
        raise CamvalError(f"{p.name}: no camera-model fit of this lens to design views with")
    centre = scene.board.corners_mm.mean(axis=0)
    f_px = scene.system.paraxial.f_eq_mm / sensor.pixel_pitch_mm
    focus = scene.system.focus_mm
    return CapturePlan(
        p.name,
        scene.board.name,
        chosen,
        held,
        None if focus is None or math.isinf(focus) else float(focus),
        tuple(_planned(q, centre, f_px, size) for q in design.poses),
        design,
    )
