"""Board poses: explicit lists in files, or a seeded generator.

The generator follows good calibration practice: distances around the focus, tilts
up to 45°, views that reach the corners of the frame. Boards are placed by a
pinhole projection (parallel to the sensor, shifted across the frame), or, for wide
lenses, by field angle through the lens's real mapping (each board turned to face
the entrance pupil, then tilted), so that they reach the edge of a fisheye's image
circle where a pinhole projection would never put them.

A pose is ``T_cam_board`` (4 x 4): ``p_cam = R p_board + t`` with the camera frame
of OpenCV (x right, y down, z forward toward the scene, mm), its origin at the
lens's paraxial entrance pupil.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from camval.targets.definitions import Target, TargetFileError

__all__ = ["Pose", "generate_poses", "load_poses", "printed_outline_mm", "rotation_xyz_deg"]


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
    image_height_mm: Callable[[np.ndarray], np.ndarray] | None = None,
    max_field_rad: float | None = None,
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
    max_tilt_deg, distance_spread : float
    image_height_mm : callable, optional
        The lens's real mapping: field angles (rad, array) to image heights (mm).
        When given, boards are placed by field angle along the direction of each
        spot, face the entrance pupil before their tilt, and stay inside the frame
        and inside the image circle ``image_height_mm(max_field_rad)`` (2 % inset).
    max_field_rad : float, optional
        The widest field the lens images (required with ``image_height_mm``).
    """
    if count < 1:
        raise TargetFileError(f"pose count must be >= 1, got {count}")
    if image_height_mm is not None and max_field_rad is None:
        raise TargetFileError("field placement needs max_field_rad with image_height_mm")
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
        spot = spots[k % len(spots)]
        if image_height_mm is None:
            poses.append(_pinhole_placed(outline, centre, r, z, spot, f_eq_mm, (w, h)))
        else:
            poses.append(
                _field_placed(
                    outline, centre, r, z, spot, (w, h), image_height_mm, float(max_field_rad)
                )
            )
    return poses


def _pinhole_placed(
    outline: np.ndarray,
    centre: np.ndarray,
    r: np.ndarray,
    z: float,
    spot: tuple[int, int],
    f_eq_mm: float,
    size_mm: tuple[float, float],
) -> Pose:
    """Shift a board parallel to the sensor toward a spot, as far as the frame allows.

    The board's image (pinhole) with its centre on the axis, then shifted: its
    printed area stays in the frame (2 % inset), so its inner corners reach as close
    to the frame's corners as it allows.
    """
    w, h = size_mm
    pts = (outline - centre) @ r.T + np.array([0.0, 0.0, z])
    img = f_eq_mm * pts[:, :2] / pts[:, 2:3]
    lo, hi = img.min(axis=0), img.max(axis=0)
    sx, sy = spot
    room_x = 0.49 * w - (hi[0] if sx > 0 else -lo[0])
    room_y = 0.49 * h - (hi[1] if sy > 0 else -lo[1])
    ix = sx * max(0.0, room_x)
    iy = sy * max(0.0, room_y)
    c_cam = np.array([ix * z / f_eq_mm, iy * z / f_eq_mm, z])
    return _pose(r, c_cam - r @ centre)


def _field_placed(
    outline: np.ndarray,
    centre: np.ndarray,
    r: np.ndarray,
    distance_mm: float,
    spot: tuple[int, int],
    size_mm: tuple[float, float],
    image_height_mm: Callable[[np.ndarray], np.ndarray],
    max_field_rad: float,
) -> Pose:
    """Place a board by field angle toward a spot, facing the pupil, as far out as it fits.

    The board centre sits at ``distance_mm`` from the entrance pupil along the field
    direction; the field angle is the largest (bisection) at which the whole printed
    area images inside the frame and the image circle.
    """
    w, h = size_mm
    circle = 0.98 * float(image_height_mm(np.array([max_field_rad]))[0])
    edge = _outline_edges(outline) - centre
    sx, sy = spot
    azimuth = math.atan2(sy * h, sx * w)

    def pose_at(theta: float) -> Pose:
        v = np.array(
            [
                math.sin(theta) * math.cos(azimuth),
                math.sin(theta) * math.sin(azimuth),
                math.cos(theta),
            ]
        )
        face = _rotation_between(np.array([0.0, 0.0, 1.0]), v)
        rot = face @ r
        return _pose(rot, distance_mm * v - rot @ centre)

    def fits(theta: float) -> bool:
        pose = pose_at(theta)
        p = pose.to_cam(edge + centre)
        rho = np.hypot(p[:, 0], p[:, 1])
        field = np.arctan2(rho, p[:, 2])
        if np.any(field >= max_field_rad):
            return False
        radius = image_height_mm(field)
        scale = np.where(rho > 0, radius / np.where(rho > 0, rho, 1.0), 0.0)
        u, v = p[:, 0] * scale, p[:, 1] * scale
        return bool(
            np.all(np.abs(u) <= 0.49 * w)
            and np.all(np.abs(v) <= 0.49 * h)
            and np.all(radius <= circle)
        )

    if spot == (0, 0) or not fits(0.0):
        return pose_at(0.0)
    lo, hi = 0.0, max_field_rad
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    return pose_at(lo)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the smallest rotation (3, 3) that turns unit vector ``a`` into unit vector ``b``."""
    axis = np.cross(a, b)
    s, c = float(np.linalg.norm(axis)), float(np.dot(a, b))
    if s < 1e-15:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * (kx @ kx)


def _outline_edges(outline: np.ndarray, per_edge: int = 16) -> np.ndarray:
    """Points along the outline's four edges (a wide lens bends straight edges), shape (4 per_edge, 3)."""
    t = np.linspace(0.0, 1.0, per_edge, endpoint=False)[:, None]
    return np.concatenate(
        [outline[i] + t * (outline[(i + 1) % 4] - outline[i]) for i in range(4)], axis=0
    )


def printed_outline_mm(target: Target, per_edge: int = 16) -> np.ndarray:
    """Points along the outline of the board's outer squares, board frame, mm.

    The corner finders need the outer squares whole in the image.

    Returns
    -------
    ndarray of shape (4 per_edge, 3)
        The outline's four edges, sampled so that a distorting lens's bent edges
        are followed.
    """
    return _outline_edges(_outline(target, pad_squares=1.0), per_edge)


def _outline(target: Target, pad_squares: float = 1.25) -> np.ndarray:
    """Return the part of the board that must stay in the frame, shape (4, 3), board frame.

    The outer squares (or circles) with a quarter square of white around them (by
    default): the finders need the outer squares' edges, not the whole margin.
    """
    c = target.corners_mm
    pad = pad_squares * getattr(target, "square_size_mm", getattr(target, "spacing_mm", 0.0))
    x0, y0 = c[:, 0].min() - pad, c[:, 1].min() - pad
    x1, y1 = c[:, 0].max() + pad, c[:, 1].max() + pad
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
