"""Fit camera-model families straight to a prescription's real chief-ray mapping.

No rendering and no calibration targets: pixels are sampled over the whole sensor
on a uniform grid (every sample stands for the same sensor area, so every sample
has the same weight), the real lens's ray for each pixel comes from the traced
chief-ray map (:func:`camval.trace.mapping.lens_truth`), and each model's
intrinsics are fitted by least squares on the reprojection of those rays with
OpenCV's ``projectPoints`` (through :func:`camval.calibrate.opencv.project_points`).

Choices, on purpose:

- ``fx = fy`` (square pixels) and the principal point is fixed at the sensor's
  principal point: the prescription is rotationally symmetric about the optical
  axis, which meets the sensor there, so a free principal point can only trade
  against the tangential terms and gains nothing. ``parameter_count`` counts the
  free parameters of this fit (the focal length, the distortion terms, ξ).
- No pose: the rays are given in the camera frame, and a rotation would let a
  model hide part of its error (as a calibration's extrinsics do).
- With several object distances, one model is fitted to the rays of all of them
  at once, so the lens's non-centrality (the entrance pupil moving with field)
  counts against every central model.
- Nested families are fitted in order, each started from the one it contains
  (``pinhole0`` < ``pinhole_k1`` < ``pinhole_k1k2`` < ``pinhole5`` < ``rational8``
  < ``thinprism12``), so more terms never fit worse.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from camval.calibrate.central_models import splined_model_name, start_terms
from camval.errors import CamvalError
from camval.models.camera_mapping import PINHOLE_FAMILIES, mapping_problems, project_rays
from camval.optics.prescription import Prescription
from camval.sensor.spec import SensorModel
from camval.trace.mapping import LensTruth
from camval.trace.system import OpticalSystem, system_of

__all__ = [
    "MODEL_FAMILIES",
    "CameraFitError",
    "CameraModelTable",
    "FittedCameraModel",
    "fit_camera_models",
    "mapping_problems",
]

#: name -> (OpenCV family, free distortion slots in OpenCV's order, length of dist)
MODEL_FAMILIES: dict[str, tuple[str, tuple[str, ...], int]] = {
    "pinhole0": ("pinhole5", (), 5),
    "pinhole_k1": ("pinhole5", ("k1",), 5),
    "pinhole_k1k2": ("pinhole5", ("k1", "k2"), 5),
    "pinhole5": ("pinhole5", ("k1", "k2", "p1", "p2", "k3"), 5),
    "rational8": ("rational8", ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"), 8),
    "thinprism12": (
        "thinprism12",
        ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"),
        12,
    ),
    "fisheye": ("fisheye", ("k1", "k2", "k3", "k4"), 4),
    "omnidir": ("omnidir", ("k1", "k2", "p1", "p2"), 4),
    "ds": ("ds", ("xi", "alpha"), 2),
    "eucm": ("eucm", ("alpha", "beta"), 2),
    "splined": ("splined", (), 0),
}
"""The splined model's family is named with its options at fit time
(:func:`splined_for_field`), its spline values all free and its focal length held
at the lens's (the spline holds any scale)."""
_OPENCV_ORDER = {
    5: ("k1", "k2", "p1", "p2", "k3"),
    8: ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
    12: ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"),
    4: ("k1", "k2", "k3", "k4"),
}
_OMNIDIR_ORDER = ("k1", "k2", "p1", "p2")
_CENTRAL_ORDER = {"ds": ("xi", "alpha"), "eucm": ("alpha", "beta")}
# the model each nested family starts from
_WARM_START = {
    "pinhole_k1": "pinhole0",
    "pinhole_k1k2": "pinhole_k1",
    "pinhole5": "pinhole_k1k2",
    "rational8": "pinhole5",
    "thinprism12": "rational8",
}
_PINHOLE = PINHOLE_FAMILIES
_BIG_PX = 1e4  # residual standing in for a ray a trial model cannot image


class CameraFitError(CamvalError, ValueError):
    """A camera-model fit that cannot be set up (bad distances, tolerance, lens reach)."""


@dataclass(frozen=True)
class FittedCameraModel:
    """One camera-model family fitted to the lens's real chief-ray mapping.

    Attributes
    ----------
    name : str
        Family (a key of :data:`MODEL_FAMILIES`).
    camera_model : str
        The OpenCV family it projects with (:func:`~camval.calibrate.opencv.project_points`).
    parameter_count : int
        Free parameters of the fit (focal length, distortion terms, ξ).
    K : ndarray of shape (3, 3) or None
        Camera matrix, px (None when the model is unusable).
    dist : ndarray of shape (D,) or None
        Distortion in OpenCV's order for ``camera_model``.
    xi : float or None
        Mei's ξ (``omnidir`` only).
    usable : bool
        False when the family cannot image the lens's field at all (a pinhole
        model and rays at or beyond 90°); such a model is not fitted.
    max_residual_px, rms_residual_px : float
        Largest and RMS (per point) reprojection error over the samples and
        distances, px (NaN when unusable).
    residual_at_corner_px : float
        Largest error at the samples farthest from the principal point: the sensor
        corners, or the rim of the image circle when the lens does not cover them.
    monotonic : bool or None
        The model's mapping increases with field and does not fold inside the image
        (None when unusable).
    problems : tuple of str
        What a user would trip over, one line each.
    fit_seconds : float
    """

    name: str
    camera_model: str
    parameter_count: int
    K: np.ndarray | None
    dist: np.ndarray | None
    xi: float | None
    usable: bool
    max_residual_px: float
    rms_residual_px: float
    residual_at_corner_px: float
    monotonic: bool | None
    problems: tuple[str, ...]
    fit_seconds: float

    @property
    def parameters(self) -> dict[str, float] | None:
        """Fitted intrinsics by name (``fx fy cx cy``, the free terms, ``xi``), px or unitless."""
        if self.K is None or self.dist is None:
            return None
        out = {
            "fx": float(self.K[0, 0]),
            "fy": float(self.K[1, 1]),
            "cx": float(self.K[0, 2]),
            "cy": float(self.K[1, 2]),
        }
        if self.name == "splined":
            return out  # the spline values are in dist, too many to name
        order = _order(self.name, len(self.dist))
        for key in MODEL_FAMILIES[self.name][1]:
            out[key] = float(self.dist[order.index(key)])
        if self.xi is not None:
            out["xi"] = float(self.xi)
        return out

    def as_dict(self) -> dict[str, Any]:
        """JSON entry of the ``models`` list."""
        return {
            "name": self.name,
            "camera_model": self.camera_model,
            "parameter_count": self.parameter_count,
            "parameters": self.parameters,
            "dist": None if self.dist is None else [float(v) for v in self.dist],
            "usable": self.usable,
            "max_residual_px": self.max_residual_px,
            "rms_residual_px": self.rms_residual_px,
            "residual_at_corner_px": self.residual_at_corner_px,
            "monotonic": self.monotonic,
            "problems": list(self.problems),
            "fit_seconds": self.fit_seconds,
        }


@dataclass(frozen=True)
class CameraModelTable:
    """Every camera-model family fitted to one lens on one sensor.

    Attributes
    ----------
    lens_name : str
    image_size : (width, height), px
    pixel_pitch_um : float
    distances_mm : tuple of float
        Object distances from the paraxial entrance pupil whose rays were fitted
        (empty: the focused object plane, or infinity).
    models : tuple of FittedCameraModel
    recommended : str or None
        The usable, monotonic model with the fewest parameters whose largest
        residual is within ``tolerance_px``.
    recommendation : str
        Why that model, or why none.
    tolerance_px : float
    non_centrality_px : float or None
        Largest spread of one field angle's true image height across the
        distances, px (None for one distance): a central model fitted to all
        distances has a largest residual of at least about half of it.
    max_field_deg : float
        Widest field among the samples.
    samples : int
        Grid pixels the lens images (per distance).
    covered_fraction : float
        Share of the grid the lens images (below 1 when the image circle is smaller
        than the sensor).
    seconds : float
        Wall time of the whole table (tracing and fits).
    """

    lens_name: str
    image_size: tuple[int, int]
    pixel_pitch_um: float
    distances_mm: tuple[float, ...]
    models: tuple[FittedCameraModel, ...]
    recommended: str | None
    recommendation: str
    tolerance_px: float
    non_centrality_px: float | None
    max_field_deg: float
    samples: int
    covered_fraction: float
    seconds: float

    def model(self, name: str) -> FittedCameraModel:
        """Return the fitted model of one family."""
        for m in self.models:
            if m.name == name:
                return m
        raise KeyError(name)

    def as_dict(self) -> dict[str, Any]:
        """JSON document (the ``camval lens camera-models --json`` keys)."""
        return {
            "lens": self.lens_name,
            "image_size": list(self.image_size),
            "pixel_pitch_um": self.pixel_pitch_um,
            "distances_mm": list(self.distances_mm),
            "models": [m.as_dict() for m in self.models],
            "recommended": self.recommended,
            "recommendation": self.recommendation,
            "tolerance_px": self.tolerance_px,
            "non_centrality_px": self.non_centrality_px,
            "max_field_deg": self.max_field_deg,
            "samples": self.samples,
            "covered_fraction": self.covered_fraction,
            "seconds": self.seconds,
        }


def sample_pixels(image_size: tuple[int, int], columns: int = 41) -> np.ndarray:
    """Uniform grid of pixel centres over the whole sensor, corners included.

    Parameters
    ----------
    image_size : (width, height), px
    columns : int
        Grid columns; the rows follow the aspect ratio (square cells).

    Returns
    -------
    ndarray of shape (G, 2)
        Pixels (u, v), pixel centres at integers (OpenCV's convention).
    """
    w, h = image_size
    rows = max(3, round(columns * h / w))
    gu, gv = np.meshgrid(np.linspace(0.0, w - 1.0, columns), np.linspace(0.0, h - 1.0, rows))
    return np.stack([gu.ravel(), gv.ravel()], axis=-1)


@dataclass(frozen=True)
class _Samples:
    uv: np.ndarray  # (N, 2) pixels, repeated per distance
    rays: np.ndarray  # (N, 3)
    rim: np.ndarray  # (N,) bool: farthest covered samples from the principal point
    max_field_rad: float
    covered_fraction: float
    per_distance: int
    lines: tuple[tuple[float, float], ...]  # (azimuth, widest field in the image), rad


def fit_camera_models(
    lens: str | Path | Prescription | OpticalSystem,
    sensor: SensorModel,
    *,
    distances_mm: Sequence[float] | None = None,
    focus_mm: float | None = None,
    f_number: float | None = None,
    tolerance_px: float = 0.1,
    models: Sequence[str] | None = None,
    columns: int = 41,
) -> CameraModelTable:
    """Fit every camera-model family to a lens's real chief-ray mapping on a sensor.

    Parameters
    ----------
    lens : str, Path, Prescription or OpticalSystem
        Shipped lens name, lens file, a loaded prescription, or a lens at its
        setting (kept where ``focus_mm`` or ``f_number`` is None).
    sensor : SensorModel
        Size (px) and pixel pitch; the principal point is its centre.
    distances_mm : sequence of float, optional
        Object distances from the paraxial entrance pupil, mm (``inf`` allowed); one
        model is fitted to the rays of all of them. Default: the focused object
        plane (infinity for an infinity focus).
    focus_mm : float, optional
        Focus distance from the image plane, mm (default: the lens file's).
    f_number : float, optional
        f-number setting (default: the lens file's); moves the stop's real centre
        only through the chief-ray aim.
    tolerance_px : float
        Largest residual a recommended model may have, px.
    models : sequence of str, optional
        Families to fit (default: all of :data:`MODEL_FAMILIES`).
    columns : int
        Columns of the pixel grid (rows follow the aspect ratio).

    Returns
    -------
    CameraModelTable

    Raises
    ------
    CameraFitError
        A distance <= 0, a tolerance <= 0, an unknown family, or a lens that images
        too little of the sensor.
    """
    from camval.optics import load_lens
    from camval.trace.mapping import lens_truth

    start = time.perf_counter()
    names, dists = _fit_request(tolerance_px, models, distances_mm)
    if not isinstance(lens, (Prescription, OpticalSystem)):
        lens = load_lens(lens)
    system = system_of(lens, focus_mm=focus_mm, f_number=f_number)
    # 481 fields: the truth's linear interpolation stays below 0.002 px on a 50 mm lens
    truths = (
        [lens_truth(system, sensor, samples=481)]
        if not dists
        else [lens_truth(system, sensor, samples=481, object_distance_mm=d) for d in dists]
    )
    s = _samples(truths, sensor, columns, system.name)
    nc = _non_centrality_px(truths, s.max_field_rad) if len(truths) > 1 else None
    f0 = truths[0].f_eq_px
    fitted: dict[str, FittedCameraModel] = {}
    solutions: dict[str, np.ndarray] = {}
    for name in [n for n in MODEL_FAMILIES if n in names or _needed_for(n, names)]:
        fitted[name] = _fit_family(name, s, f0, sensor.principal_point_px, solutions)
    table_models = tuple(fitted[n] for n in MODEL_FAMILIES if n in names)
    rec, why = _recommend(table_models, tolerance_px, nc)
    return CameraModelTable(
        lens_name=system.name,
        image_size=(sensor.width_px, sensor.height_px),
        pixel_pitch_um=sensor.pixel_pitch_um,
        distances_mm=dists,
        models=table_models,
        recommended=rec,
        recommendation=why,
        tolerance_px=float(tolerance_px),
        non_centrality_px=nc,
        max_field_deg=math.degrees(s.max_field_rad),
        samples=s.per_distance,
        covered_fraction=s.covered_fraction,
        seconds=time.perf_counter() - start,
    )


def _fit_request(
    tolerance_px: float, models: Sequence[str] | None, distances_mm: Sequence[float] | None
) -> tuple[list[str], tuple[float, ...]]:
    """Check what :func:`fit_camera_models` was asked; return the families and the distances."""
    if not (tolerance_px > 0 and math.isfinite(tolerance_px)):
        raise CameraFitError(f"tolerance must be > 0 px, got {tolerance_px}")
    names = list(MODEL_FAMILIES) if models is None else list(models)
    unknown = [n for n in names if n not in MODEL_FAMILIES]
    if unknown:
        raise CameraFitError(
            f"unknown camera model {unknown[0]!r}; use one of {', '.join(MODEL_FAMILIES)}"
        )
    dists = () if distances_mm is None else tuple(float(d) for d in distances_mm)
    for d in dists:
        if not d > 0:
            raise CameraFitError(f"object distance must be > 0 mm (or inf), got {d:g}")
    return names, dists


def _fit_family(
    name: str,
    s: _Samples,
    f0_px: float,
    pp: tuple[float, float],
    solutions: dict[str, np.ndarray],
) -> FittedCameraModel:
    """Fit one family to the samples (warm-started from ``solutions``, which it joins)."""
    t0 = time.perf_counter()
    family, free, _ = MODEL_FAMILIES[name]
    if family in _PINHOLE and s.max_field_rad >= math.pi / 2 - 1e-9:
        why = (
            f"unusable: the field reaches {math.degrees(s.max_field_rad):.1f}° inside the "
            f"image; a pinhole model cannot image rays at or beyond 90°"
        )
        return _unusable(name, why, time.perf_counter() - t0)
    if family == "fisheye" and s.max_field_rad >= math.pi / 2 - 1e-9:
        why = (
            f"unusable: the field reaches {math.degrees(s.max_field_rad):.1f}°; OpenCV's "
            f"fisheye projectPoints divides by z and cannot image rays at or beyond 90°"
        )
        return _unusable(name, why, time.perf_counter() - t0)
    if name == "splined":
        K, dist, xi = _fit_splined(s, f0_px, pp)
        c = dist.config
        family = splined_model_name(c.order, c.nx, c.ny, c.fov_x_deg)
        dist = dist.values
    else:
        x0 = _initial(name, f0_px, solutions)
        x = _fit(name, x0, s, pp)
        solutions[name] = x
        K, dist, xi = _unpack(name, x, pp)
    err = np.linalg.norm(project_rays(family, s.rays, K, dist, xi) - s.uv, axis=-1)
    err = np.where(np.isfinite(err), err, np.inf)
    mono, probs = mapping_problems(family, K, dist, xi, s.max_field_rad, lines=s.lines, rays=s.rays)
    return FittedCameraModel(
        name=name,
        camera_model=family,
        parameter_count=len(dist) if name == "splined" else 1 + len(free) + (name == "omnidir"),
        K=K,
        dist=dist,
        xi=xi,
        usable=True,
        max_residual_px=float(err.max()),
        rms_residual_px=float(np.sqrt(np.mean(err**2))),
        residual_at_corner_px=float(err[s.rim].max()),
        monotonic=mono,
        problems=probs,
        fit_seconds=time.perf_counter() - t0,
    )


@dataclass(frozen=True)
class _SplineFit:
    config: Any  # camval.calibrate.splined.SplineConfig
    values: np.ndarray  # (2 nx ny,)


def _fit_splined(
    s: _Samples, f0_px: float, pp: tuple[float, float], nx: int = 16
) -> tuple[np.ndarray, _SplineFit, None]:
    """Fit mrcal's splined model to the samples: a linear least-squares solve.

    The focal length is held at the lens's paraxial one (``fx = fy = f0``, the
    stereographic ``2 tan(θ/2)`` has unit slope on the axis) and the principal point
    at the sensor's; the pixels are then linear in the spline values, solved at
    once (the least-norm solution: knots no sample reaches stay at zero). The
    knots span the samples: ``fov_x_deg`` from the widest horizontal stereographic
    coordinate (5 % margin, :func:`camval.calibrate.splined.fov_x_for`), and as
    many rows of knots as the widest vertical one needs at that spacing.
    """
    from camval.calibrate.splined import SplineConfig, fov_x_for, project_splined

    r = s.rays / np.linalg.norm(s.rays, axis=1, keepdims=True)
    u = 2.0 * r[:, :2] / (1.0 + r[:, 2:3])
    half_x = 2.0 * math.atan(float(np.abs(u[:, 0]).max()) / 2.0)
    base = SplineConfig(order=3, nx=nx, ny=nx, fov_x_deg=fov_x_for(half_x))
    margin = 2
    ny = max(4, math.ceil(2.0 * base.segments_per_u * float(np.abs(u[:, 1]).max()) * 1.05))
    config = SplineConfig(order=3, nx=nx, ny=ny + 1 + margin, fov_x_deg=base.fov_x_deg)
    K = np.array([[f0_px, 0.0, pp[0]], [0.0, f0_px, pp[1]], [0.0, 0.0, 1.0]])
    head = np.array([f0_px, f0_px, pp[0], pp[1]])
    zero = project_splined(s.rays, np.concatenate([head, np.zeros(config.n_values)]), config)
    columns = np.empty((2 * len(s.rays), config.n_values))
    for k in range(config.n_values):
        unit = np.zeros(config.n_values)
        unit[k] = 1.0
        q = project_splined(s.rays, np.concatenate([head, unit]), config)
        columns[:, k] = (q - zero).ravel()
    values, *_ = np.linalg.lstsq(columns, (s.uv - zero).ravel(), rcond=None)
    return K, _SplineFit(config, values), None


def _needed_for(name: str, wanted: list[str]) -> bool:
    """Whether a family must be fitted to warm-start one that was asked for."""
    return any(_chain_contains(w, name) for w in wanted)


def _chain_contains(name: str, ancestor: str) -> bool:
    while name in _WARM_START:
        name = _WARM_START[name]
        if name == ancestor:
            return True
    return False


def _samples(
    truths: list[LensTruth], sensor: SensorModel, columns: int, lens_name: str
) -> _Samples:
    """Grid pixels and their true rays at every distance (pixels beyond the lens's reach dropped)."""
    grid = sample_pixels((sensor.width_px, sensor.height_px), columns)
    cu, cv = sensor.principal_point_px
    radius = np.hypot(grid[:, 0] - cu, grid[:, 1] - cv)
    uvs, rays, rims = [], [], []
    covered = []
    for t in truths:
        r = t.rays_of_pixels(grid)
        ok = np.all(np.isfinite(r), axis=-1)
        covered.append(ok.mean())
        if ok.sum() < 16:
            raise CameraFitError(
                f"{lens_name}: the lens images only {int(ok.sum())} of {len(grid)} grid pixels "
                f"of this sensor; use a smaller sensor or a larger pixel pitch"
            )
        rim = ok & (radius >= radius[ok].max() - 1e-6)
        uvs.append(grid[ok])
        rays.append(r[ok])
        rims.append(rim[ok])
    ray = np.concatenate(rays)
    field = float(np.arccos(np.clip(ray[:, 2], -1.0, 1.0)).max())
    # radial lines along +x, +y and the diagonal, each to the image's edge (or the lens's reach)
    w, h = sensor.width_px, sensor.height_px
    lines = []
    for phi, edge_px in [(0.0, cu), (math.pi / 2, cv), (math.atan2(h, w), math.hypot(cu, cv))]:
        reach = [float(t.field_of_radius(min(edge_px, float(t.height_px[-1])))) for t in truths]
        lines.append((phi, max(reach)))
    return _Samples(
        np.concatenate(uvs),
        ray,
        np.concatenate(rims),
        field,
        float(min(covered)),
        int(min(len(u) for u in uvs)),
        tuple(lines),
    )


def _non_centrality_px(truths: list[LensTruth], max_field_rad: float) -> float:
    """Largest spread across distances of the true image height of one field, px."""
    top = min(max_field_rad, *(float(t.field_rad[-1]) for t in truths))
    th = np.linspace(0.0, top, 400)
    h = np.array([np.interp(th, t.field_rad, t.height_px) for t in truths])
    return float((h.max(axis=0) - h.min(axis=0)).max())


def _initial(name: str, f0_px: float, solutions: dict[str, np.ndarray]) -> np.ndarray:
    """Start vector: the nested family's solution padded with zeros, or a physical guess."""
    free = MODEL_FAMILIES[name][1]
    parent = _WARM_START.get(name)
    if parent is not None and parent in solutions:
        prev = solutions[parent]
        prev_free = MODEL_FAMILIES[parent][1]
        x = np.zeros(1 + len(free))
        x[0] = prev[0]
        for i, key in enumerate(free):
            if key in prev_free:
                x[1 + i] = prev[1 + prev_free.index(key)]
        return x
    if name == "omnidir":
        # ξ = 1 images θ at f tan(θ/2): twice the paraxial focal length near the axis
        return np.array([2.0 * f0_px, 0.0, 0.0, 0.0, 0.0, 1.0])
    if name in _CENTRAL_ORDER:
        # the stereographic 2 f tan(θ/2), of focal f near the axis
        return np.concatenate([[f0_px], start_terms(name)])
    return np.concatenate([[f0_px], np.zeros(len(free))])


def _order(name: str, n: int) -> tuple[str, ...]:
    """Names of a family's ``dist`` slots in order."""
    if name in _CENTRAL_ORDER:
        return _CENTRAL_ORDER[name]
    return _OMNIDIR_ORDER if name == "omnidir" else _OPENCV_ORDER[n]


def _unpack(
    name: str, x: np.ndarray, pp: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, float | None]:
    """K, dist (OpenCV order) and ξ of a parameter vector (f, free terms [, ξ])."""
    family, free, n = MODEL_FAMILIES[name]
    K = np.array([[x[0], 0.0, pp[0]], [0.0, x[0], pp[1]], [0.0, 0.0, 1.0]])
    order = _order(name, n)
    dist = np.zeros(n)
    for i, key in enumerate(free):
        dist[order.index(key)] = x[1 + i]
    xi = float(x[1 + len(free)]) if family == "omnidir" else None
    return K, dist, xi


def _fit(name: str, x0: np.ndarray, s: _Samples, pp: tuple[float, float]) -> np.ndarray:
    """Least-squares intrinsics on the reprojection of the sampled rays."""
    from scipy.optimize import least_squares

    family = MODEL_FAMILIES[name][0]

    def resid(x: np.ndarray) -> np.ndarray:
        K, dist, xi = _unpack(name, x, pp)
        d = project_rays(family, s.rays, K, dist, xi) - s.uv
        return np.where(np.isfinite(d), d, _BIG_PX).ravel()

    fun: Callable[[np.ndarray], np.ndarray] = resid
    # Mei's focal length and ξ trade against each other: that fit needs more steps
    steps = 400 if family == "omnidir" else 100
    sol = least_squares(fun, x0, x_scale="jac", ftol=1e-12, xtol=1e-12, gtol=1e-12, max_nfev=steps)
    # a nested family started from its parent's optimum never ends worse than it
    return sol.x if sol.cost <= 0.5 * float(np.sum(resid(x0) ** 2)) else x0


def _unusable(name: str, why: str, seconds: float) -> FittedCameraModel:
    family, free, _ = MODEL_FAMILIES[name]
    nan = math.nan
    return FittedCameraModel(
        name, family, 1 + len(free), None, None, None, False, nan, nan, nan, None, (why,), seconds
    )


def _recommend(
    models: tuple[FittedCameraModel, ...], tolerance_px: float, nc: float | None
) -> tuple[str | None, str]:
    """Pick the cheapest usable, monotonic model within the tolerance, or say why none."""
    ok = [m for m in models if m.usable and m.monotonic and m.max_residual_px <= tolerance_px]
    if ok:
        best = min(ok, key=lambda m: m.parameter_count)  # first listed wins a tie
        return best.name, (
            f"{best.name}: the fewest parameters ({best.parameter_count}) with a largest "
            f"residual of {best.max_residual_px:.3g} px <= {tolerance_px:g} px"
        )
    fitted = [m for m in models if m.usable and math.isfinite(m.max_residual_px)]
    why = f"no usable, monotonic model has a largest residual <= {tolerance_px:g} px"
    if fitted:
        closest = min(fitted, key=lambda m: m.max_residual_px)
        why += f" (closest: {closest.name}, {closest.max_residual_px:.3g} px)"
    if nc is not None and nc / 2 > tolerance_px:
        why += (
            f"; the lens's non-centrality over these distances ({nc:.3g} px) is more than "
            f"any central model can follow"
        )
    return None, why
