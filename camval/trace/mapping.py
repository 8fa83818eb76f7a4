"""The prescription-derived camera: where each pixel looks, and how bright it is.

From the real chief rays (aimed at the real stop centre): the radial map between
the field angle at which the paraxial entrance pupil (the origin of a central
camera) sees a scene point and the point's image height on the sensor, inverted for
pixels. This is what a calibrated camera is compared with.

The map depends on where the scene points lie, because the entrance pupil moves
with field (the lens is not quite central): by default the points lie on the
focused object plane (or at infinity); ``object_distance_mm`` puts them at one
distance from the entrance pupil instead, which is where boards that face the lens
lie. The difference between two distances is the non-centrality a central model
cannot follow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camval.optics.paraxial import ParaxialData
from camval.sensor.spec import SensorModel
from camval.trace.analysis import FieldError, distortion_curve
from camval.trace.chief import chief_rays_toward
from camval.trace.system import OpticalSystem
from camval.trace.tracer import ALIVE, LensGeometry, trace_rays

__all__ = ["LensTruth", "NonCentrality", "lens_truth", "needs_angle_model", "non_centrality"]


@dataclass(frozen=True)
class LensTruth:
    """The radial mapping of the real lens on a sensor.

    Attributes
    ----------
    field_rad : ndarray of shape (F,)
        Field angles from the axis to the widest the sensor (or the lens) reaches.
    height_px : ndarray of shape (F,)
        Real chief-ray image height, px (monotonic).
    f_eq_px : float
        Pinhole-equivalent focal length, px.
    principal_point_px : tuple of float
    covers_sensor : bool
        False when the lens's chief rays do not reach the sensor's corners.
    entrance_pupil_shift_mm : float
        How far the entrance pupil moves between the axis and the widest field.
    """

    field_rad: np.ndarray
    height_px: np.ndarray
    f_eq_px: float
    principal_point_px: tuple[float, float]
    covers_sensor: bool
    entrance_pupil_shift_mm: float

    def field_of_radius(self, radius_px: np.ndarray) -> np.ndarray:
        """Field angle (rad) of pixels at ``radius_px`` from the principal point (NaN beyond)."""
        r = np.asarray(radius_px, dtype=float)
        out = np.interp(r, self.height_px, self.field_rad)
        return np.where(r <= self.height_px[-1], out, np.nan)

    def pixels_of_points(self, points_cam_mm: np.ndarray) -> np.ndarray:
        """Return the pixels (..., 2) of camera-frame points (..., 3) under this central mapping.

        Each point's field angle, seen from the entrance pupil (the frame's
        origin), imaged at this mapping's height along its azimuth about the
        principal point; NaN beyond the mapping's field.
        """
        p = np.asarray(points_cam_mm, dtype=float)
        rho = np.hypot(p[..., 0], p[..., 1])
        theta = np.arctan2(rho, p[..., 2])
        h = np.interp(theta, self.field_rad, self.height_px)
        h = np.where(theta <= self.field_rad[-1], h, np.nan)
        c = np.where(rho > 0, p[..., 0] / np.where(rho > 0, rho, 1.0), 0.0)
        s = np.where(rho > 0, p[..., 1] / np.where(rho > 0, rho, 1.0), 0.0)
        cu, cv = self.principal_point_px
        return np.stack([cu + h * c, cv + h * s], axis=-1)

    def rays_of_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Return unit camera-frame directions (..., 3) that the real lens images at pixels (..., 2)."""
        cu, cv = self.principal_point_px
        du, dv = uv[..., 0] - cu, uv[..., 1] - cv
        r = np.hypot(du, dv)
        theta = self.field_of_radius(r)
        c = np.where(r > 0, du / np.where(r > 0, r, 1.0), 0.0)
        s = np.where(r > 0, dv / np.where(r > 0, r, 1.0), 0.0)
        st = np.sin(theta)
        return np.stack([st * c, st * s, np.cos(theta)], axis=-1)


def needs_angle_model(truth: LensTruth, sensor: SensorModel) -> tuple[bool, str]:
    """Say whether the lens needs an angle-based camera model on this sensor, and why.

    A lens whose field at the sensor's corner passes 60°, or whose real image height
    there departs from ``f_eq tan θ`` by more than 15 %, needs an angle-based model
    (and boards placed by field angle); others a pinhole model with Brown-Conrady
    distortion.
    """
    corner = sensor.half_diagonal_mm / sensor.pixel_pitch_mm
    h = min(corner, float(truth.height_px[-1]))
    theta = float(truth.field_of_radius(h))
    rect = truth.f_eq_px * math.tan(theta) if theta < math.pi / 2 else math.inf
    dist = abs(h - rect) / rect if math.isfinite(rect) and rect > 0 else math.inf
    why = f"field {math.degrees(theta):.1f}° and {100 * dist:.1f} % distortion at the sensor corner"
    return bool(math.degrees(theta) > 60 or dist > 0.15), why


def lens_truth(
    system: OpticalSystem,
    sensor: SensorModel,
    samples: int = 121,
    *,
    object_distance_mm: float | None = None,
) -> LensTruth:
    """Trace the chief-ray mapping out to the sensor's corner (or the lens's limit).

    Parameters
    ----------
    system : OpticalSystem
        The lens at its focus (image plane) and f-number.
    sensor : SensorModel
    samples : int
        Field angles from the axis to the widest.
    object_distance_mm : float, optional
        Scene points at this distance from the paraxial entrance pupil (mm, ``inf``
        allowed: any distance is handled as field and inverse distance); default:
        on the focused object plane (at infinity for an infinity focus).
    """
    p, par, g = system.prescription, system.paraxial, system.geometry
    pitch = sensor.pixel_pitch_mm
    corner_mm = sensor.half_diagonal_mm
    limit = system.reachable_field_rad
    # the field at the sensor corner, from the paraxial estimate refined by the trace
    theta_corner = min(
        limit, math.atan(corner_mm / par.f_eq_mm) * 1.5 if par.f_eq_mm > 0 else limit
    )
    fields = np.linspace(0.0, math.degrees(theta_corner) * 0.999, samples)
    if object_distance_mm is None:
        c = distortion_curve(system, field_deg=fields)
        h_mm, ep = c.image_height_mm, c.entrance_pupil_z_mm
    else:
        h_mm, ep = _mapping_at_distance(g, par, np.radians(fields), object_distance_mm)
    h = np.abs(h_mm) / pitch
    # keep the monotonic part (a field without a chief ray ends it)
    keep = np.concatenate([[True], np.diff(h) > 0]) & np.isfinite(h)
    end = int(np.argmin(keep)) if not keep.all() else len(h)
    h, th = h[:end], np.radians(fields[:end])
    if len(h) < 8:
        raise FieldError(
            f"{p.name}: chief rays reach the image plane only to {math.degrees(th[-1]):.3g}° at "
            f"this focus and f-number; no mapping to compare a camera with"
        )
    covers = h[-1] * pitch >= corner_mm
    ep = ep[:end]
    return LensTruth(
        th,
        h,
        par.f_eq_mm / pitch,
        sensor.principal_point_px,
        bool(covers),
        float(np.nanmax(ep) - np.nanmin(ep)),
    )


def _mapping_at_distance(
    g: LensGeometry, par: ParaxialData, theta: np.ndarray, distance_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """Image height (mm, NaN where none) and axis crossing of chief rays from points at one distance.

    The points are given by field and inverse distance (``distance_mm`` may be
    ``inf``); the rays start 1 mm before the first surface, never at the scene
    points (a start 1e8 mm away costs the sphere intersection 0.05 px on the
    fisheye).
    """
    if not distance_mm > 0:
        raise ValueError(f"object distance must be > 0 mm, got {distance_mm}")
    o, d, ok = chief_rays_toward(g, par, theta, np.full(theta.shape, 1.0 / distance_mm))
    img = trace_rays(g, o, d, wavelength_nm=par.wavelength_nm, to_z_mm=par.image_plane_z_mm)
    found = ok & (img.status == ALIVE)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = o[:, 2] - o[:, 1] * d[:, 2] / d[:, 1]
    cross = np.where(theta == 0, par.entrance_pupil_z_mm, cross)
    return np.where(found, img.origin[:, 1], np.nan), np.where(found, cross, np.nan)


@dataclass(frozen=True)
class NonCentrality:
    """How far scene points at their own distances stray from one central camera.

    Attributes
    ----------
    max_px, rms_px : float
        Largest and RMS image shift between each point's real image (the chief-ray
        map at the point's own distance) and its image by the map at
        ``reference_distance_mm``: what no central model can follow.
    reference_distance_mm : float
        The median distance of the points from the paraxial entrance pupil.
    distance_range_mm : tuple of float
        Nearest and farthest point.
    """

    max_px: float
    rms_px: float
    reference_distance_mm: float
    distance_range_mm: tuple[float, float]


def non_centrality(
    system: OpticalSystem,
    sensor: SensorModel,
    points_cam_mm: np.ndarray,
    *,
    distances: int = 5,
) -> NonCentrality:
    """Bound the error of a central model over scene points (board corners of all views).

    The chief-ray map is traced at ``distances`` object distances spanning the
    points' range (evenly in 1/D, over which the map varies almost linearly) and
    interpolated at each point's distance and field.

    Parameters
    ----------
    system : OpticalSystem
    sensor : SensorModel
    points_cam_mm : ndarray of shape (N, 3)
        Scene points in the camera frame (origin at the paraxial entrance pupil), mm.
    distances : int
        Object distances traced (>= 2).
    """
    pts = np.asarray(points_cam_mm, dtype=float).reshape(-1, 3)
    heights = _own_distance_heights(system, sensor, pts, distances)
    shift = np.abs(heights.own - heights.reference)[heights.keep]
    ref, near, far = heights.reference_mm, heights.near_mm, heights.far_mm
    if shift.size == 0:
        return NonCentrality(0.0, 0.0, ref, (near, far))
    return NonCentrality(float(shift.max()), float(np.sqrt(np.mean(shift**2))), ref, (near, far))


@dataclass(frozen=True)
class _OwnHeights:
    """Image heights of scene points at their own distance and at the reference one, px."""

    own: np.ndarray  # (N,), NaN beyond the field every traced map reaches
    reference: np.ndarray  # (N,)
    keep: np.ndarray  # (N,) bool: inside that field
    reference_mm: float
    near_mm: float
    far_mm: float
    reference_map: LensTruth


def _own_distance_heights(
    system: OpticalSystem, sensor: SensorModel, pts: np.ndarray, distances: int
) -> _OwnHeights:
    """Trace the chief-ray map at ``distances`` distances over the points' range; interpolate."""
    dist = np.linalg.norm(pts, axis=-1)
    field = np.arctan2(np.hypot(pts[:, 0], pts[:, 1]), pts[:, 2])
    ref = float(np.median(dist))
    near, far = float(dist.min()), float(dist.max())
    inv = np.linspace(1 / near, 1 / far, max(2, distances)) if far > near else np.array([1 / ref])
    maps = [lens_truth(system, sensor, object_distance_mm=1 / i) for i in inv]
    ref_map = lens_truth(system, sensor, object_distance_mm=ref)
    top = min(float(m.field_rad[-1]) for m in [*maps, ref_map])
    keep = field <= top
    own = np.full(len(pts), np.nan)
    # image height of every point at every traced distance, then linear in 1/D
    h = np.array([np.interp(field[keep], m.field_rad, m.height_px) for m in maps])
    if len(inv) > 1:
        order = np.argsort(inv)
        own[keep] = [np.interp(1 / d, inv[order], h[order, j]) for j, d in enumerate(dist[keep])]
    else:
        own[keep] = h[0]
    reference = np.interp(field, ref_map.field_rad, ref_map.height_px)
    return _OwnHeights(own, reference, keep, ref, near, far, ref_map)


def own_distance_pixels(
    system: OpticalSystem,
    sensor: SensorModel,
    points_cam_mm: np.ndarray,
    *,
    distances: int = 5,
) -> np.ndarray:
    """Pixels (N, 2) where the lens images scene points through chief rays from their own distance.

    As :func:`non_centrality` interpolates them (the chief-ray map at ``distances``
    distances over the points' range, linear in 1/D), each along its azimuth about
    the principal point; NaN beyond the field. The same points through one central
    mapping are ``lens_truth(..., object_distance_mm=D).pixels_of_points``.
    """
    pts = np.asarray(points_cam_mm, dtype=float).reshape(-1, 3)
    heights = _own_distance_heights(system, sensor, pts, distances)
    rho = np.hypot(pts[:, 0], pts[:, 1])
    safe = np.where(rho > 0, rho, 1.0)
    c = np.where(rho > 0, pts[:, 0] / safe, 0.0)
    s = np.where(rho > 0, pts[:, 1] / safe, 0.0)
    cu, cv = heights.reference_map.principal_point_px
    return np.stack([cu + heights.own * c, cv + heights.own * s], axis=-1)
