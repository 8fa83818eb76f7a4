"""Real chief rays: aimed at the real centre of the stop, not the paraxial pupil.

A chief ray passes through the centre of the aperture stop. camval finds it from
the stop side: rays leave the stop centre at angles φ and are traced out of the
front of the lens; the object-space field angle θ(φ) they come out at is
tabulated, inverted by interpolation and refined by secant steps until the field
error is below 1e-13 rad. This works where aiming from object space fails (the
entrance pupil of a fisheye moves far forward at wide fields) and gives the widest
field that any chief ray can reach.

Object points enter only through a direction and the inverse distance ``w = 1/L``
(0 at infinity), and object-space rays start 1 mm before the first surface, never
on the object plane: a focus at 1e10 mm (ray-optics' infinity) or 1e15 mm gives the
infinity answers plus their physical 1/L change, where coordinates of 1e10 mm cost
the sphere intersection its precision and absolute tolerances in mm cannot be met.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from camval.optics.paraxial import ParaxialData
from camval.trace.tracer import ALIVE, LensGeometry, TraceResult, trace_rays

__all__ = [
    "ChiefRays",
    "chief_rays_through_points",
    "chief_rays_toward",
    "inverse_object_distance_per_mm",
    "max_chief_field_rad",
    "object_space_origin",
    "trace_chief_rays",
]

_LEAD_MM = 1.0  # object-space rays start this far before the first surface
# chief rays through scene points: secant steps stop below this angular miss (rad),
# and a ray whose miss stays above _FOUND_RAD (rad) is not found
_CONVERGED_RAD = 1e-14
_FOUND_RAD = 1e-11


@dataclass(frozen=True)
class ChiefRays:
    """Chief rays of a set of fields, traced to the image plane.

    Attributes
    ----------
    field_rad : ndarray of shape (F,)
        Requested field angles (object at infinity: the ray's angle to the axis;
        finite focus: the angle at which the paraxial entrance pupil sees the
        object point).
    origin, direction : ndarray of shape (F, 3)
        Object-space chief rays in the lens frame; the origin lies on the ray 1 mm
        before it meets the first surface (at every focus: the object point itself
        may be 1e15 mm away).
    image : TraceResult
        The rays at the image plane; ``origin[:, 1]`` is the image height.
    found : ndarray of bool, shape (F,)
        The field has a chief ray that reaches the image plane.
    """

    field_rad: np.ndarray
    origin: np.ndarray
    direction: np.ndarray
    image: TraceResult
    found: np.ndarray

    @property
    def image_height_mm(self) -> np.ndarray:
        """Real chief-ray image height (NaN where no chief ray exists), shape (F,)."""
        return np.where(self.found, self.image.origin[:, 1], np.nan)

    @property
    def entrance_pupil_z_mm(self) -> np.ndarray:
        """Where each object-space chief ray crosses the axis (lens frame z), shape (F,).

        Its spread over field is the non-centrality of the lens.
        """
        o, d = self.origin, self.direction
        with np.errstate(divide="ignore", invalid="ignore"):
            z = o[:, 2] - o[:, 1] * d[:, 2] / d[:, 1]
        return np.where(self.found & (d[:, 1] != 0), z, np.nan)


def _from_stop(geometry: LensGeometry, par: ParaxialData, phi: np.ndarray, lam: float):
    """Trace rays from the stop centre at angles φ out of the front of the lens."""
    s = geometry.stop_index
    z_s = geometry.vertex_z_mm[s]
    o = np.stack([np.zeros_like(phi), np.zeros_like(phi), np.full_like(phi, z_s)], axis=-1)
    # toward the scene: direction with -z; φ > 0 rises toward +y going backward
    d = np.stack([np.zeros_like(phi), -np.sin(phi), -np.cos(phi)], axis=-1)
    if s == 0:
        return o, -d, np.ones(phi.shape, bool)
    r = trace_rays(
        geometry, o, d, wavelength_nm=lam, toward="scene", first_surface=s - 1, last_surface=0
    )
    # the object-space ray, reversed to run toward the lens
    return r.origin, -r.direction, r.alive


def inverse_object_distance_per_mm(par: ParaxialData) -> float:
    """Inverse distance ``1 / L`` (1/mm) from the paraxial entrance pupil to the object plane.

    0 at an infinity focus. Far objects enter every chief-ray formula through this
    number and a direction, never through their huge coordinates, so a focus at
    1e15 mm gives the infinity answers (plus the physical 1/L terms), not rounding.
    """
    if math.isinf(par.focus_mm):
        return 0.0
    return 1.0 / (par.entrance_pupil_z_mm - par.object_z_mm)


def _field_of(par: ParaxialData, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Field angle of object-space rays (point o, direction d toward the lens).

    The angle at which the paraxial entrance pupil (at ``z_ep``) sees the point
    where the ray meets the object plane, at distance ``L`` in front of it. With
    ``w = 1 / L`` the tangent of that angle is
    ``(d_y / d_z) (1 - (z_ep - o_z) w) - o_y w``, written here as ``atan2`` of that
    times ``d_z`` against ``d_z``: at ``w = 0`` (infinity) it is the ray's own angle
    ``atan2(d_y, d_z)``, fields beyond 90° included, and for a far object it departs
    from it continuously, by the ray's offset over the distance. A plane at a
    finite distance has no point at or beyond 90° (NaN there).
    """
    w = inverse_object_distance_per_mm(par)
    num = d[:, 1] * (1.0 - (par.entrance_pupil_z_mm - o[:, 2]) * w) - o[:, 1] * d[:, 2] * w
    theta = np.arctan2(num, d[:, 2])
    if w == 0.0:
        return theta
    # a ray that does not come from in front of the lens meets no object plane
    return np.where(d[:, 2] > 0, theta, np.nan)


def _table(geometry: LensGeometry, par: ParaxialData, lam: float, count: int = 4097):
    phi = np.linspace(0.0, math.radians(89.9), count)
    o, d, ok = _from_stop(geometry, par, phi, lam)
    theta = np.where(ok, _field_of(par, o, d), np.nan)
    # keep the monotonic run that starts on the axis
    good = ok & np.isfinite(theta)
    rising = np.concatenate([[True], np.diff(np.where(good, theta, -1e9)) > 0])
    end = int(np.argmin(good & rising)) if not np.all(good & rising) else count
    return phi[:end], theta[:end]


def max_chief_field_rad(
    geometry: LensGeometry, par: ParaxialData, wavelength_nm: float | None = None
) -> float:
    """Widest field (rad) whose chief ray leaves the front of the lens through the stop centre.

    Rays from the stop centre must also reach the image plane; that is checked by
    :func:`trace_chief_rays` (``found``).
    """
    lam = par.wavelength_nm if wavelength_nm is None else wavelength_nm
    _, theta = _table(geometry, par, lam)
    return float(theta[-1]) if theta.size else 0.0


def trace_chief_rays(
    geometry: LensGeometry,
    par: ParaxialData,
    field_rad: np.ndarray,
    *,
    wavelength_nm: float | None = None,
) -> ChiefRays:
    """Find and trace the real chief rays of the fields ``field_rad``.

    Parameters
    ----------
    geometry : LensGeometry
    par : ParaxialData
        Focus and pupils; the image plane is ``par.image_plane_z_mm``.
    field_rad : ndarray of shape (F,)
        Field angles in radians, >= 0. Fields at and beyond π/2 work where the
        lens takes them (fisheyes); fields no chief ray reaches give ``found`` False.
    wavelength_nm : float, optional
        Default: the paraxial analysis's wavelength.

    Returns
    -------
    ChiefRays
    """
    lam = par.wavelength_nm if wavelength_nm is None else wavelength_nm
    theta = np.atleast_1d(np.asarray(field_rad, dtype=float))
    phi_tab, theta_tab = _table(geometry, par, lam)
    reachable = (theta >= 0) & (theta <= (theta_tab[-1] if theta_tab.size else -1.0))
    phi = np.interp(theta, theta_tab, phi_tab) if theta_tab.size > 1 else np.zeros_like(theta)
    # Refine by secant steps on φ
    step = 1e-7
    for _ in range(8):
        o, d, ok = _from_stop(geometry, par, phi, lam)
        err = _field_of(par, o, d) - theta
        o2, d2, _ = _from_stop(geometry, par, phi + step, lam)
        slope = (_field_of(par, o2, d2) - theta - err) / step
        upd = reachable & ok & (slope > 0)
        phi = np.where(upd, phi - err / np.where(slope > 0, slope, 1.0), phi)
        if np.all(~upd | (np.abs(err) < 1e-13)):
            break
    o, d, ok = _from_stop(geometry, par, phi, lam)
    # start just in front of where the ray meets the first surface (the exit point
    # of the stop-side trace), at every focus: an origin on a far object plane (or
    # far away at infinity) costs the sphere intersection its precision (at 1e10 mm
    # the rays miss the first surface)
    o = o - _LEAD_MM * d
    image = trace_rays(geometry, o, d, wavelength_nm=lam, to_z_mm=par.image_plane_z_mm)
    field_ok = np.abs(_field_of(par, o, d) - theta) < 1e-9
    found = reachable & ok & field_ok & (image.status == ALIVE)
    return ChiefRays(theta, o, d, image, found)


def object_space_origin(
    par: ParaxialData, field_rad: float, aim: np.ndarray, *, lead_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """Object-space rays of one field through points ``aim`` (shape (R, 3)).

    The rays come from the object point that the paraxial entrance pupil sees at
    θ: at infinity focus they all have the field's direction ``(0, sin θ, cos θ)``;
    at a finite focus, the direction from the object point, at distance ``L`` in
    front of the pupil, to each aim point. That direction is formed from
    ``w = 1 / L`` as ``(a_x w, tan θ + a_y w, 1 + (a_z - z_ep) w)`` (normalised), which
    is the infinity direction at ``w = 0`` and never handles the object point's huge
    coordinates. Every ray starts ``lead_mm`` before its aim point (not on a far
    object plane: the sphere intersection would lose its precision).
    """
    w = inverse_object_distance_per_mm(par)
    aim = np.asarray(aim, dtype=float)
    if w == 0.0:
        d = np.broadcast_to(
            np.array([0.0, math.sin(field_rad), math.cos(field_rad)]), aim.shape
        ).copy()
        return aim - lead_mm * d, d
    d = np.stack(
        [
            aim[..., 0] * w,
            math.tan(field_rad) + aim[..., 1] * w,
            1.0 + (aim[..., 2] - par.entrance_pupil_z_mm) * w,
        ],
        axis=-1,
    )
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return aim - lead_mm * d, d


def chief_rays_toward(
    g: LensGeometry,
    par: ParaxialData,
    field_rad: np.ndarray,
    inverse_distance_per_mm: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Find the chief rays from scene points given by direction and inverse distance.

    A point lies at distance ``D = 1 / w`` from the paraxial entrance pupil (at
    ``z_ep`` on the axis), at field ``θ`` in the meridional plane:
    ``(0, D sin θ, z_ep - D cos θ)``. ``w = 0`` is a point at infinity. The chief
    ray (through the centre of the stop) that passes through the point is found by
    secant steps on the stop-side angle until its angular miss of the point, as
    seen from the ray's exit point ``o`` on the first surface, is below 1e-14 rad:
    the miss is ``(P - o) / D × d`` with ``(P - o) / D = (sin θ - o_y w,
    -cos θ + (z_ep - o_z) w)``, a relative criterion that means the same at 300 mm
    and at 1e15 mm (an absolute one, in mm, cannot be met by float64 beyond about
    1e8 mm).

    Parameters
    ----------
    g : LensGeometry
    par : ParaxialData
    field_rad : ndarray of shape (N,)
        Field angles θ seen from the paraxial entrance pupil, rad.
    inverse_distance_per_mm : ndarray of shape (N,)
        ``w = 1 / D``, 1/mm, >= 0.

    Returns
    -------
    origin : ndarray of shape (N, 3)
        A point on each chief ray, 1 mm before it meets the first surface.
    direction : ndarray of shape (N, 3)
        Its unit direction toward the lens: from the scene point through the ray's
        exit point on the first surface.
    found : ndarray of bool, shape (N,)
        The chief ray exists (it leaves the front of the lens and misses its point
        by under 1e-11 rad, i.e. 1e-11 of the point's distance).
    """
    lam = par.wavelength_nm
    theta = np.asarray(field_rad, dtype=float)
    w = np.broadcast_to(np.asarray(inverse_distance_per_mm, dtype=float), theta.shape)
    sin_t, cos_t = np.sin(theta), np.cos(theta)
    z_ep = par.entrance_pupil_z_mm

    def toward_point(o: np.ndarray) -> np.ndarray:
        # (P - o) / D, the (y, z) direction from o to the point, scaled by 1/D
        return np.stack([sin_t - o[:, 1] * w, -cos_t + (z_ep - o[:, 2]) * w], axis=-1)

    def miss(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        o, d, ok = _from_stop(g, par, phi, lam)
        u = toward_point(o)
        # sine of the angle between the ray reversed (-d) and the way to the point
        res = (u[:, 1] * d[:, 1] - u[:, 0] * d[:, 2]) / np.hypot(u[:, 0], u[:, 1])
        return np.where(ok, res, np.nan), o, d, ok

    # start where the stop-side table puts the ray of the point's direction (the ray
    # from the point toward the pupil descends: its angle is -θ), then secant steps
    phi = _secant_roots(lambda phi: miss(phi)[0], _stop_angles_toward(g, par, -theta, lam))
    f1, o, _d, ok = miss(phi)
    u = toward_point(o)
    direction = np.zeros_like(o)
    direction[:, 1:] = -u / np.hypot(u[:, 0], u[:, 1])[:, None]
    found = ok & (np.abs(f1) < _FOUND_RAD)
    return o - _LEAD_MM * direction, direction, found


def _stop_angles_toward(
    g: LensGeometry, par: ParaxialData, angle_rad: np.ndarray, lam: float
) -> np.ndarray:
    """Return the stop-side angles φ whose rays leave the front of the lens at ``angle_rad``.

    Interpolated in a table of rays from the stop centre (φ within ±89°); ``angle_rad``
    is the object-space ray's angle to the axis, ``atan2(d_y, d_z)`` toward the lens.
    The start of :func:`chief_rays_toward`'s secant steps.
    """
    phi_tab = np.linspace(-math.radians(89.0), math.radians(89.0), 2049)
    _o, d, ok = _from_stop(g, par, phi_tab, lam)
    th_tab = np.arctan2(d[:, 1], d[:, 2])
    good = ok & np.isfinite(th_tab)
    order = np.argsort(th_tab[good])
    return np.interp(angle_rad, th_tab[good][order], phi_tab[good][order])


def _secant_roots(
    f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, *, first_step: float = 1e-6
) -> np.ndarray:
    """Return roots of the elementwise function ``f`` by secant steps from ``x`` (at most 30).

    A lane stops once ``|f| < _CONVERGED_RAD`` (or ``f`` is NaN: a dead ray) and keeps
    its value from then on; the others step on. The second point of the first secant
    is ``x + first_step``.
    """
    f0 = f(x)
    x1 = x + first_step
    for _ in range(30):
        f1 = f(x1)
        done = ~(np.abs(f1) >= _CONVERGED_RAD)  # converged, or NaN (a dead ray)
        if np.all(done):
            break
        dx = x1 - x
        slope = (f1 - f0) / np.where(dx != 0, dx, 1.0)
        step_ok = ~done & (slope != 0) & np.isfinite(slope)
        nxt = np.where(step_ok, x1 - f1 / np.where(step_ok, slope, 1.0), x1)
        # a converged lane keeps its value (secant steps on rounding noise wander)
        x = np.where(done, x, x1)
        f0 = np.where(done, f0, f1)
        x1 = nxt
    return x1


def chief_rays_through_points(
    g: LensGeometry, par: ParaxialData, rho: np.ndarray, z: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Find the object-space chief rays through scene points in the meridional plane.

    The points are handed to :func:`chief_rays_toward` as the field and inverse
    distance at which the paraxial entrance pupil sees them.

    Parameters
    ----------
    g : LensGeometry
    par : ParaxialData
    rho, z : ndarray of shape (N,)
        Points ``(0, rho, z)`` in the lens frame, mm (``z`` in front of the lens).

    Returns
    -------
    origin, direction : ndarray of shape (N, 3)
        A point on each chief ray (1 mm before the first surface) and its
        direction toward the lens. Trace from ``origin``, not from the scene point:
        from a point 1e9 mm away the sphere intersection loses its precision.
    found : ndarray of bool, shape (N,)
        The chief ray through the point exists (its angular miss is below 1e-11
        rad: 1e-11 of the point's distance).
    """
    rho = np.asarray(rho, dtype=float)
    along = par.entrance_pupil_z_mm - np.asarray(z, dtype=float)
    theta = np.arctan2(rho, along)
    return chief_rays_toward(g, par, theta, 1.0 / np.hypot(rho, along))
