"""Where a camera model sends rays, and whether that mapping is sound inside the image.

:func:`project_rays` images camera-frame rays through an OpenCV camera model (NaN
where it cannot); :func:`mapping_problems` checks that a model's mapping grows with
field, keeps its orientation and, for a rational model, has no pole inside the
image.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from camval.calibrate.central_models import is_central_model
from camval.calibrate.opencv import project_points

__all__ = ["PINHOLE_FAMILIES", "mapping_problems", "project_rays"]

PINHOLE_FAMILIES = ("pinhole5", "rational8", "thinprism12")
"""The OpenCV families that image through a pinhole (they divide by z)."""
_PINHOLE = PINHOLE_FAMILIES


def mapping_problems(
    camera_model: str,
    K: np.ndarray,
    dist: np.ndarray,
    xi: float | None,
    max_field_rad: float,
    *,
    lines: Sequence[tuple[float, float]] | None = None,
    rays: np.ndarray | None = None,
    samples: int = 801,
) -> tuple[bool, tuple[str, ...]]:
    """Check that a model's mapping is monotonic and does not fold inside the image.

    Parameters
    ----------
    camera_model : str
        OpenCV family (``pinhole5``, ``rational8``, ``thinprism12``, ``fisheye``,
        ``omnidir``).
    K : ndarray of shape (3, 3)
    dist : ndarray of shape (D,)
    xi : float or None
    max_field_rad : float
        Widest field the image holds (at its corners), rad.
    lines : sequence of (azimuth_rad, field_rad), optional
        Radial lines checked for a growing radius: azimuth from +x toward +y, and
        the widest field of the image along it. Default: +x, +y and 45°, each out to
        ``max_field_rad``.
    rays : ndarray of shape (N, 3), optional
        Rays the image holds, where the 2-D map must keep its orientation (positive
        Jacobian). Default: a grid over the disc of ``max_field_rad``.
    samples : int
        Field angles per line.

    Returns
    -------
    monotonic : bool
        The image radius grows strictly with field along every line, the 2-D map
        keeps its orientation and, for a rational model, the denominator has no
        root inside the image.
    problems : tuple of str
    """
    dist = np.asarray(dist, dtype=float)
    if camera_model in _PINHOLE and max_field_rad >= math.pi / 2:
        return False, ("a pinhole model cannot image rays at or beyond 90°",)
    problems: list[str] = []
    if camera_model in _PINHOLE and len(dist) >= 8:
        problems += _rational_poles(dist, max_field_rad)
    if lines is None:
        lines = [(phi, max_field_rad) for phi in (0.0, math.pi / 2, math.pi / 4)]
    problems += _radial_turns(camera_model, K, dist, xi, lines, samples)
    problems += _folds(camera_model, K, dist, xi, max_field_rad, rays)
    return (not problems), tuple(problems)


def _rational_poles(dist: np.ndarray, max_field_rad: float) -> list[str]:
    """Roots of the rational model's denominator inside the image, one problem each.

    The denominator is ``1 + k4 r² + k5 r⁴ + k6 r⁶`` in ``s = r_u²``, checked out to
    the corner's field.
    """
    k4, k5, k6 = dist[5:8]
    s_max = math.tan(max_field_rad) ** 2
    roots = np.roots([k6, k5, k4, 1.0]) if np.any([k4, k5, k6]) else np.array([])
    real = [float(r.real) for r in roots if abs(r.imag) < 1e-12 and 0.0 <= r.real <= s_max]
    return [
        f"rational denominator 1 + k4 r² + k5 r⁴ + k6 r⁶ vanishes at r_u = {math.sqrt(s):.4g} "
        f"(field {math.degrees(math.atan(math.sqrt(s))):.2f}°) inside the image: a pole"
        for s in sorted(real)
    ]


def _radial_turns(
    camera_model: str,
    K: np.ndarray,
    dist: np.ndarray,
    xi: float | None,
    lines: Sequence[tuple[float, float]],
    samples: int,
) -> list[str]:
    """Where the image radius stops growing with field along each radial line, one problem each."""
    cx, cy = float(K[0, 2]), float(K[1, 2])
    turns: dict[str, list[str]] = {}  # where the radius stops growing -> azimuths
    for phi, top in lines:
        theta = np.linspace(0.0, top, samples)[1:]
        line = np.stack(
            [np.sin(theta) * math.cos(phi), np.sin(theta) * math.sin(phi), np.cos(theta)], axis=-1
        )
        uv = project_rays(camera_model, line, K, dist, xi)
        r = np.hypot(uv[:, 0] - cx, uv[:, 1] - cy)
        bad = ~np.isfinite(r) | (np.diff(np.concatenate([[0.0], r])) <= 0)
        if bad.any():
            i = int(np.argmax(bad))
            at = f"field {math.degrees(theta[i]):.2f}° (r = {r[i]:.1f} px)"
            turns.setdefault(at, []).append(f"{math.degrees(phi):.0f}°")
    return [
        f"radial map not monotonic (along {', '.join(azimuths)}): dr/dθ <= 0 at {at}, "
        f"inside the image"
        for at, azimuths in turns.items()
    ]


def _folds(
    camera_model: str,
    K: np.ndarray,
    dist: np.ndarray,
    xi: float | None,
    max_field_rad: float,
    rays: np.ndarray | None,
) -> list[str]:
    """Whether the 2-D map keeps its orientation (Jacobian against equidistant coordinates > 0)."""
    if rays is None:
        g = np.linspace(-max_field_rad, max_field_rad, 41)
        a, b = np.meshgrid(g, g)
        keep = np.hypot(a, b) <= max_field_rad
        a, b = a[keep], b[keep]
    else:
        rr = np.asarray(rays, dtype=float).reshape(-1, 3)
        th = np.arccos(np.clip(rr[:, 2] / np.linalg.norm(rr, axis=-1), -1.0, 1.0))
        az = np.arctan2(rr[:, 1], rr[:, 0])
        a, b = th * np.cos(az), th * np.sin(az)
    eps = 1e-6
    d_u = _project_equidistant(camera_model, a + eps, b, K, dist, xi) - _project_equidistant(
        camera_model, a - eps, b, K, dist, xi
    )
    d_v = _project_equidistant(camera_model, a, b + eps, K, dist, xi) - _project_equidistant(
        camera_model, a, b - eps, K, dist, xi
    )
    det = d_u[:, 0] * d_v[:, 1] - d_u[:, 1] * d_v[:, 0]
    folded = ~(det > 0)
    if not folded.any():
        return []
    return [
        f"the 2-D map folds (Jacobian <= 0) at {int(folded.sum())} of {len(det)} samples "
        f"inside the image: not invertible"
    ]


def _project_equidistant(
    camera_model: str,
    a: np.ndarray,
    b: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    xi: float | None,
) -> np.ndarray:
    """Pixels (N, 2) of rays given by equidistant coordinates θ (cos φ, sin φ), rad."""
    theta = np.hypot(a, b)
    c = np.where(theta > 0, a / np.where(theta > 0, theta, 1.0), 1.0)
    s = np.where(theta > 0, b / np.where(theta > 0, theta, 1.0), 0.0)
    st = np.sin(theta)
    rays = np.stack([st * c, st * s, np.cos(theta)], axis=-1)
    return project_rays(camera_model, rays, K, dist, xi)


def project_rays(
    camera_model: str, rays: np.ndarray, K: np.ndarray, dist: np.ndarray, xi: float | None
) -> np.ndarray:
    """Pixels (N, 2) of camera-frame rays (N, 3); NaN where the model cannot image one."""
    pts = np.ascontiguousarray(rays, dtype=np.float64)
    behind = pts[:, 2] <= 1e-9
    if camera_model == "omnidir" or is_central_model(camera_model):
        behind = np.zeros(len(pts), bool)  # these image past 90° (NaN where they cannot)
    pts = np.where(behind[:, None], np.array([0.0, 0.0, 1.0]), pts)
    out = project_points(camera_model, pts, np.zeros(3), np.zeros(3), K, dist, xi)
    out[behind] = np.nan
    return out
