"""Central camera models that OpenCV lacks: double sphere, EUCM and mrcal's splined model.

Each model images camera-frame points ``(x, y, z)`` (x right, y down, z forward) to
pixels with the pixel centres at integers, as OpenCV's do. Their parameters sit in
a :class:`~camval.calibrate.results.CameraIntrinsics` as ``K`` (``fx, fy, cx, cy``)
and ``dist`` (the model's own terms, in Kalibr's order):

``ds``
    Double sphere (Usenko, Demmel and Cremers, "The Double Sphere Camera Model",
    3DV 2018, eqs. 40-47): ``dist = (xi, alpha)``. With ``d1 = |p|`` and ``d2 =
    |(x, y, xi d1 + z)|`` a point images at ``f x / (alpha d2 + (1 - alpha)(xi d1 +
    z)) + c``. ``alpha = 0`` is Mei's unified model with the same ``xi``.
``eucm``
    Extended unified model (Khomutenko, Garcia and Martinet, "An Enhanced Unified
    Camera Model", RA-L 2016): ``dist = (alpha, beta)``. With ``d = sqrt(beta (x² +
    y²) + z²)`` a point images at ``f x / (alpha d + (1 - alpha) z) + c``. ``beta =
    1`` is Mei's model with ``xi = alpha / (1 - alpha)`` and ``f / (1 - alpha)``.
``splined_order=O_Nx=X_Ny=Y_fov_x_deg=F``
    mrcal's ``LENSMODEL_SPLINED_STEREOGRAPHIC`` (:mod:`camval.calibrate.splined`):
    ``dist`` holds its ``2 Nx Ny`` spline values.

Projection comes in numpy (:func:`project_central`) and torch
(:func:`project_central_torch`, differentiable, for the solver and the
Jacobians); unprojection (:func:`unproject_central`) is in closed form for ``ds``
and ``eucm`` (the papers' inverses) and by Newton iteration for the splined model.
Points a model cannot image (outside its valid region) project to NaN.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from camval.calibrate.results import CalibrationError

if TYPE_CHECKING:
    import torch

    from camval.calibrate.splined import SplineConfig

__all__ = [
    "CENTRAL_FAMILIES",
    "axis_focal_px",
    "central_names",
    "is_central_model",
    "n_central_terms",
    "project_central",
    "project_central_torch",
    "splined_grid_for",
    "splined_model_name",
    "start_terms",
    "unproject_central",
]

CENTRAL_FAMILIES = ("ds", "eucm", "splined")
"""The central families of this module; ``splined`` names its options in the model name."""

_TERM_NAMES = {"ds": ("xi", "alpha"), "eucm": ("alpha", "beta")}


def _family(camera_model: str) -> str:
    """``ds``, ``eucm`` or ``splined`` for a model name of this module."""
    if camera_model in ("ds", "eucm"):
        return camera_model
    if camera_model.startswith("splined"):
        return "splined"
    raise CalibrationError(f"{camera_model!r} is not a model of camval.calibrate.central_models")


def is_central_model(camera_model: str) -> bool:
    """Whether ``camera_model`` is one of this module's (not OpenCV's)."""
    return camera_model in ("ds", "eucm") or camera_model.startswith("splined_")


def _spline(camera_model: str) -> SplineConfig:
    from camval.calibrate.splined import parse_lensmodel

    return parse_lensmodel("LENSMODEL_SPLINED_STEREOGRAPHIC_" + camera_model[len("splined_") :])


def n_central_terms(camera_model: str) -> int:
    """Return the number of ``dist`` terms of a model of this module."""
    if _family(camera_model) == "splined":
        return _spline(camera_model).n_values
    return 2


def central_names(camera_model: str) -> tuple[str, ...]:
    """Names of the model's intrinsics in ``(fx, fy, cx, cy, dist...)`` order."""
    if _family(camera_model) == "splined":
        cfg = _spline(camera_model)
        values = tuple(
            f"spline_{axis}[{j},{i}]" for j in range(cfg.ny) for i in range(cfg.nx) for axis in "xy"
        )
        return ("fx", "fy", "cx", "cy", *values)
    return ("fx", "fy", "cx", "cy", *_TERM_NAMES[camera_model])


def start_terms(camera_model: str) -> np.ndarray:
    """Return the ``dist`` a calibration starts from: the stereographic mapping.

    ``ds`` and ``eucm`` start at ``alpha = 0.5`` with ``xi = 0`` and ``beta = 1``,
    ``f x / ((|p| + z) / 2)``, that is ``2 f tan(θ/2)``; the splined model with
    every spline value zero, its own stereographic ``2 f tan(θ/2)``.
    """
    family = _family(camera_model)
    if family == "ds":
        return np.array([0.0, 0.5])
    if family == "eucm":
        return np.array([0.5, 1.0])
    return np.zeros(n_central_terms(camera_model))


def project_central(
    camera_model: str, points: np.ndarray, K: np.ndarray, dist: np.ndarray
) -> np.ndarray:
    """Pixels of camera-frame points under a model of this module.

    Parameters
    ----------
    camera_model : str
        ``ds``, ``eucm`` or a ``splined_...`` name.
    points : ndarray of shape (N, 3)
        Camera frame, any unit.
    K : ndarray of shape (3, 3)
        ``fx``, ``fy``, ``cx``, ``cy`` (px); no skew.
    dist : ndarray of shape (D,)
        The model's terms.

    Returns
    -------
    ndarray of shape (N, 2)
        Pixels; NaN where the model cannot image the point.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(dist, dtype=np.float64).ravel()
    if _family(camera_model) == "splined":
        from camval.calibrate.splined import project_splined

        intr = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], d])
        return project_splined(p, intr, _spline(camera_model))
    m, valid = _unified_plane(camera_model, p, d, np)
    with np.errstate(invalid="ignore"):
        uv = np.stack([K[0, 0] * m[0] + K[0, 2], K[1, 1] * m[1] + K[1, 2]], axis=-1)
    uv[~valid] = np.nan
    return uv


def project_central_torch(
    camera_model: str, points: torch.Tensor, intrinsics: torch.Tensor
) -> torch.Tensor:
    """:func:`project_central` on torch, differentiable in points and intrinsics.

    Parameters
    ----------
    points : tensor of shape (N, 3)
    intrinsics : tensor of shape (4 + D,)
        ``fx, fy, cx, cy`` then the model's terms.

    Returns
    -------
    tensor of shape (N, 2)
        Pixels; points outside the valid region are not masked (the solver's
        residuals stay finite for points in front of the camera).
    """
    import torch

    if _family(camera_model) == "splined":
        from camval.calibrate.splined import project_splined_torch

        return project_splined_torch(points, intrinsics, _spline(camera_model))
    m, _ = _unified_plane(camera_model, points, intrinsics[4:], torch)
    return torch.stack(
        [intrinsics[0] * m[0] + intrinsics[2], intrinsics[1] * m[1] + intrinsics[3]], dim=-1
    )


def _unified_plane(camera_model: str, p, d, xp):
    """Normalised coordinates ``(mx, my)`` of points and, in numpy, whether each is valid.

    ``xp`` is ``numpy`` or ``torch``; the formulas are the papers' (module doc).
    The valid region is the papers': ``z > -w d`` with ``w = min(alpha / (1 -
    alpha), (1 - alpha) / alpha)`` (and ``xi`` for the double sphere), where the
    mapping is one to one and its denominator positive. Under torch the validity
    is not computed (``None``): the solver keeps no branch on the parameters.
    """
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    if camera_model == "ds":
        xi, alpha = d[0], d[1]
        d1 = xp.sqrt(x * x + y * y + z * z)
        zs = xi * d1 + z
        den = alpha * xp.sqrt(x * x + y * y + zs * zs) + (1 - alpha) * zs
    else:
        alpha, beta = d[0], d[1]
        d1 = xp.sqrt(beta * (x * x + y * y) + z * z)
        den = alpha * d1 + (1 - alpha) * z
    if xp is not np:
        return (x / den, y / den), None
    with np.errstate(invalid="ignore", divide="ignore"):
        w = min(alpha / (1 - alpha), (1 - alpha) / alpha) if 0 < alpha < 1 else 0.0
        if camera_model == "ds":
            w = (w + xi) / np.sqrt(2 * w * xi + xi * xi + 1)
        valid = (z > -w * d1) & (den > 0)
        return (x / den, y / den), valid


def unproject_central(
    camera_model: str, pixels: np.ndarray, K: np.ndarray, dist: np.ndarray
) -> np.ndarray:
    """Unproject pixels to unit camera-frame rays under a model of this module.

    Parameters
    ----------
    pixels : ndarray of shape (N, 2)

    Returns
    -------
    ndarray of shape (N, 3)
        Unit rays; NaN for a pixel no ray images to.
    """
    q = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(dist, dtype=np.float64).ravel()
    if _family(camera_model) == "splined":
        from camval.calibrate.splined import unproject_splined

        intr = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], d])
        return unproject_splined(q, intr, _spline(camera_model))
    mx = (q[:, 0] - K[0, 2]) / K[0, 0]
    my = (q[:, 1] - K[1, 2]) / K[1, 1]
    r2 = mx * mx + my * my
    with np.errstate(invalid="ignore", divide="ignore"):
        if camera_model == "ds":
            xi, alpha = d
            mz = (1 - alpha * alpha * r2) / (alpha * np.sqrt(1 - (2 * alpha - 1) * r2) + 1 - alpha)
            scale = (mz * xi + np.sqrt(mz * mz + (1 - xi * xi) * r2)) / (mz * mz + r2)
            rays = np.stack([scale * mx, scale * my, scale * mz - xi], axis=-1)
        else:
            alpha, beta = d
            root = np.sqrt(1 - (2 * alpha - 1) * beta * r2)
            mz = (1 - beta * alpha * alpha * r2) / (alpha * root + 1 - alpha)
            rays = np.stack([mx, my, mz], axis=-1)
        rays = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    rays[~np.all(np.isfinite(rays), axis=1)] = np.nan
    return rays


def splined_model_name(order: int, nx: int, ny: int, fov_x_deg: float) -> str:
    """Name a splined model with mrcal's options: ``splined_order=3_Nx=16_Ny=12_fov_x_deg=100``.

    The field is rounded to a whole degree, as mrcal's model names hold integers.
    Raises CalibrationError for options mrcal would not take.
    """
    from camval.calibrate.splined import SplineConfig

    config = SplineConfig(order=order, nx=nx, ny=ny, fov_x_deg=float(round(fov_x_deg)))
    return "splined_" + config.lensmodel()[len("LENSMODEL_SPLINED_STEREOGRAPHIC_") :]


def splined_grid_for(
    detections: list,
    corners_mm: np.ndarray,
    image_size: tuple[int, int],
    order: int = 3,
    nx: int = 16,
) -> tuple[float, int]:
    """Choose a splined model's field across and its rows of knots for these views.

    The views are first fitted with EUCM (camval's torch solver) and their corners
    taken to the stereographic plane. ``fov_x_deg`` is twice the widest horizontal
    angle (``atan2(|x|, z)``) at which a corner is seen, times 1.1 (at most 350°);
    the rows are as many as the knots' spacing needs to reach the farthest corner
    vertically, again with 10 % to spare, so that no corner is imaged by an
    extrapolated edge patch (a 10 x 8 grid on a 4:3 fisheye left its top and bottom
    rows to extrapolation: 24 px off the traced truth there).

    Returns
    -------
    fov_x_deg : float
        Degrees.
    ny : int
        Rows of knots.
    """
    from camval.calibrate.opencv import corners_used
    from camval.calibrate.splined import SplineConfig
    from camval.calibrate.torch_solver import calibrate_torch

    fit = calibrate_torch(detections, corners_mm, image_size, camera_model="eucm")
    used = [d for d in corners_used(detections, fit) if d is not None]
    rays = unproject_central("eucm", np.concatenate([d.corners_px for d in used]), fit.K, fit.dist)
    rays = rays[np.all(np.isfinite(rays), axis=1)]
    if len(rays) == 0:
        raise CalibrationError("the views' EUCM fit sees no corner: give --spline-fov-x-deg")
    half = float(np.degrees(np.max(np.arctan2(np.abs(rays[:, 0]), rays[:, 2]))))
    fov = float(round(min(2.0 * half * 1.1, 350.0)))
    u_y = float(np.max(np.abs(2.0 * rays[:, 1] / (1.0 + rays[:, 2]))))
    spacing = SplineConfig(order=order, nx=nx, ny=order + 1, fov_x_deg=fov).segments_per_u
    margin = 2 if order == 3 else 1
    ny = max(order + 1, math.ceil(2.0 * u_y * 1.1 * spacing) + 1 + margin)
    return fov, ny


def axis_focal_px(
    camera_model: str, K: np.ndarray, dist: np.ndarray, step_rad: float = 1e-5
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Return the focal lengths on the optical axis and the pixel the axis images at.

    The focal length a prescription's ``f_eq`` is held against is the mapping's
    slope at the axis, px per unit of ``tan θ``: ``fx / (1 + xi)`` for the double
    sphere, ``fx`` for EUCM, and ``fx (1 + ∂Δu/∂u)`` there for the splined model
    (whose spline can hold a scale and a shift). Taken by central differences of
    the projection over ``±step_rad``.

    Returns
    -------
    (fx_axis, fy_axis) : (float, float)
        px.
    (u, v) : (float, float)
        Where the ray (0, 0, 1) images, px (the principal point, or the splined
        model's ``c + f Δu(0)``).
    """
    t = np.tan(step_rad)
    rays = np.array([[0.0, 0.0, 1.0], [t, 0, 1], [-t, 0, 1], [0, t, 1], [0, -t, 1]])
    q = project_central(camera_model, rays, K, dist)
    fx = float((q[1, 0] - q[2, 0]) / (2 * t))
    fy = float((q[3, 1] - q[4, 1]) / (2 * t))
    return (fx, fy), (float(q[0, 0]), float(q[0, 1]))
