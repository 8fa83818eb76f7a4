"""Board poses: explicit lists in files, or a seeded generator.

The generator follows good calibration practice: distances around the focus, tilts
up to 45°, views that reach the corners of the frame.

A pose is ``T_cam_board`` (4 x 4): ``p_cam = R p_board + t`` with the camera frame
of OpenCV (x right, y down, z forward toward the scene, mm), its origin at the
lens's paraxial entrance pupil.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from camval.targets.definitions import Target, TargetFileError

__all__ = ["Pose", "generate_poses", "load_poses", "rotation_xyz_deg"]


@dataclass(frozen=True)
class Pose:
    """A board pose.

    Attributes
    ----------
    T_cam_board : ndarray of shape (4, 4)
        Board frame to camera frame, mm.
    """

    T_cam_board: np.ndarray

    @property
    def R(self) -> np.ndarray:
        """Rotation (3, 3)."""
        return self.T_cam_board[:3, :3]

    @property
    def t_mm(self) -> np.ndarray:
        """Translation (3,), mm."""
        return self.T_cam_board[:3, 3]

    def to_cam(self, p_board: np.ndarray) -> np.ndarray:
        """Board points (..., 3) to camera points (..., 3)."""
        return p_board @ self.R.T + self.t_mm

    def as_dict(self) -> dict[str, list[list[float]]]:
        """JSON-ready form."""
        return {"T_cam_board": self.T_cam_board.tolist()}


def rotation_xyz_deg(rx: float, ry: float, rz: float) -> np.ndarray:
    """Rotation ``Rz @ Ry @ Rx`` from angles about the camera's x, y, z axes (degrees)."""
    a, b, c = (math.radians(v) for v in (rx, ry, rz))
    rx_m = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry_m = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz_m = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rz_m @ ry_m @ rx_m


def _pose(r: np.ndarray, t: np.ndarray) -> Pose:
    T = np.eye(4)
    T[:3, :3] = r
    T[:3, 3] = t
    return Pose(T)


def load_poses(path: str | Path) -> list[Pose]:
    """Read a poses file.

    ``[[view]]`` tables with ``rotation_deg = [rx, ry, rz]`` (``R = Rz Ry Rx``) and
    ``translation_mm = [x, y, z]`` (the board origin in the camera frame).
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise TargetFileError(f"{path}: cannot read poses ({exc})") from None
    views = doc.get("view")
    if not isinstance(views, list) or not views:
        raise TargetFileError(f"{path}: no [[view]] tables")
    poses = []
    for k, v in enumerate(views, start=1):
        try:
            r = rotation_xyz_deg(*[float(a) for a in v["rotation_deg"]])
            t = np.array([float(a) for a in v["translation_mm"]])
        except (KeyError, TypeError, ValueError):
            raise TargetFileError(
                f"{path}: view {k} needs rotation_deg = [rx, ry, rz] and translation_mm = [x, y, z]"
            ) from None
        if t.shape != (3,) or t[2] <= 0:
            raise TargetFileError(
                f"{path}: view {k}: the board must lie in front of the camera (z > 0)"
            )
        poses.append(_pose(r, t))
    return poses


def generate_poses(
    target: Target,
    *,
    count: int,
    distance_mm: float,
    f_eq_mm: float,
    sensor_size_mm: tuple[float, float],
    seed: int,
    max_tilt_deg: float = 45.0,
    distance_spread: float = 0.15,
) -> list[Pose]:
    """Seeded calibration poses.

    The board centre is placed at image positions that cycle through the centre,
    the four corners and the four edge midpoints of the frame (the printed board
    kept 2 % inside the frame), at distances within ``±distance_spread`` of ``distance_mm``
    (entrance pupil to board), tilted about x and y by up to ``max_tilt_deg`` and
    rolled by up to 15°. The first view is fronto-parallel at the centre.

    Parameters
    ----------
    target : Target
        A board (its corners define its centre and size).
    count : int
    distance_mm : float
        Nominal distance from the entrance pupil.
    f_eq_mm : float
        Pinhole-equivalent focal length (for placing the board in the frame).
    sensor_size_mm : (width, height)
    seed : int
    """
    if count < 1:
        raise TargetFileError(f"pose count must be >= 1, got {count}")
    rng = np.random.default_rng(seed)
    outline = _outline(target)
    centre = 0.5 * (outline.min(axis=0) + outline.max(axis=0))
    w, h = sensor_size_mm
    spots = [(0, 0), (-1, -1), (1, -1), (1, 1), (-1, 1), (0, -1), (1, 0), (0, 1), (-1, 0)]
    poses = []
    for k in range(count):
        z = distance_mm * (1.0 + distance_spread * (2 * rng.random() - 1)) if k else distance_mm
        if k == 0:
            r = np.eye(3)
        else:
            tilt = max_tilt_deg * (2 * rng.random(2) - 1)
            r = rotation_xyz_deg(tilt[0], tilt[1], 15.0 * (2 * rng.random() - 1))
        # the board's image (pinhole) with its centre on the axis, then shifted toward
        # the chosen spot as far as the frame allows (5 % inset)
        # the board's printed area must stay in the frame (2 % inset); its inner
        # corners then reach as close to the frame's corners as it allows
        pts = (outline - centre) @ r.T + np.array([0.0, 0.0, z])
        img = f_eq_mm * pts[:, :2] / pts[:, 2:3]
        lo, hi = img.min(axis=0), img.max(axis=0)
        sx, sy = spots[k % len(spots)]
        room_x = 0.49 * w - (hi[0] if sx > 0 else -lo[0])
        room_y = 0.49 * h - (hi[1] if sy > 0 else -lo[1])
        ix = sx * max(0.0, room_x)
        iy = sy * max(0.0, room_y)
        c_cam = np.array([ix * z / f_eq_mm, iy * z / f_eq_mm, z])
        poses.append(_pose(r, c_cam - r @ centre))
    return poses


def _outline(target: Target) -> np.ndarray:
    """Return the part of the board that must stay in the frame, shape (4, 3), board frame.

    The outer squares (or circles) with a quarter square of white around them: the
    finders need the outer squares' edges, not the whole margin.
    """
    c = target.corners_mm
    pad = 1.25 * getattr(target, "square_size_mm", getattr(target, "spacing_mm", 0.0))
    x0, y0 = c[:, 0].min() - pad, c[:, 1].min() - pad
    x1, y1 = c[:, 0].max() + pad, c[:, 1].max() + pad
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
