"""Real chief rays: aimed at the real centre of the stop, not the paraxial pupil.

A chief ray passes through the centre of the aperture stop. camval finds it from
the stop side: rays leave the stop centre at angles φ and are traced out of the
front of the lens; the object-space field angle θ(φ) they come out at is
tabulated, inverted by interpolation and refined by secant steps until the field
error is below 1e-13 rad. This works where aiming from object space fails (the
entrance pupil of a fisheye moves far forward at wide fields) and gives the widest
field that any chief ray can reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camval.optics.paraxial import ParaxialData
from camval.trace.tracer import ALIVE, LensGeometry, TraceResult, trace_rays

__all__ = [
    "ChiefRays",
    "chief_rays_through_points",
    "max_chief_field_rad",
    "object_space_origin",
    "trace_chief_rays",
]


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
        Object-space chief rays in the lens frame (origin on the object plane at a
        finite focus).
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


def _field_of(par: ParaxialData, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Field angle of object-space rays (point o, direction d toward the lens)."""
    if math.isinf(par.focus_mm):
        return np.arctan2(d[:, 1], d[:, 2])
    # height where the ray meets the object plane, seen from the paraxial entrance pupil
    t = (par.object_z_mm - o[:, 2]) / np.where(d[:, 2] != 0, d[:, 2], 1.0)
    y_obj = o[:, 1] + t * d[:, 1]
    return np.arctan2(-y_obj, par.entrance_pupil_z_mm - par.object_z_mm)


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
    if not math.isinf(par.focus_mm):
        # start the ray on the object plane
        t = (par.object_z_mm - o[:, 2]) / np.where(d[:, 2] != 0, d[:, 2], 1.0)
        o = o + t[:, None] * d
    else:
        # start just in front of where the ray meets the first surface (the exit point
        # of the stop-side trace): a far-away origin would cost precision near 90°
        o = o - 1.0 * d
    image = trace_rays(geometry, o, d, wavelength_nm=lam, to_z_mm=par.image_plane_z_mm)
    field_ok = np.abs(_field_of(par, o, d) - theta) < 1e-9
    found = reachable & ok & field_ok & (image.status == ALIVE)
    return ChiefRays(theta, o, d, image, found)


def object_space_origin(
    par: ParaxialData, field_rad: float, aim: np.ndarray, *, lead_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """Object-space rays of one field through points ``aim`` (shape (R, 3)).

    At infinity focus every ray has the field's direction ``(0, sin θ, cos θ)`` and
    starts ``lead_mm`` before its aim point; at a finite focus the rays start at the
    object point that the paraxial entrance pupil sees at θ.
    """
    if math.isinf(par.focus_mm):
        d = np.broadcast_to(
            np.array([0.0, math.sin(field_rad), math.cos(field_rad)]), aim.shape
        ).copy()
        return aim - lead_mm * d, d
    distance = par.entrance_pupil_z_mm - par.object_z_mm
    obj = np.array([0.0, -distance * math.tan(field_rad), par.object_z_mm])
    d = aim - obj
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.broadcast_to(obj, aim.shape).copy(), d


def chief_rays_through_points(
    g: LensGeometry, par: ParaxialData, rho: np.ndarray, z: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Find the object-space chief rays through scene points in the meridional plane.

    Parameters
    ----------
    g : LensGeometry
    par : ParaxialData
    rho, z : ndarray of shape (N,)
        Points ``(0, rho, z)`` in the lens frame, mm (``z`` in front of the lens).

    Returns
    -------
    origin, direction : ndarray of shape (N, 3)
        A point on each chief ray and its direction toward the lens.
    found : ndarray of bool, shape (N,)
        The chief ray through the point exists (secant converged to 1e-8 mm).
    """
    lam = par.wavelength_nm

    def height(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        o, d, ok = _from_stop(g, par, phi, lam)
        t = (z - o[:, 2]) / np.where(d[:, 2] != 0, d[:, 2], 1.0)
        return o[:, 1] + t * d[:, 1] - rho, o, d, ok

    # start from the paraxial slope through the entrance pupil and iterate (secant)
    # (the ray from (rho, z) toward the pupil descends: its slope is -rho / Δz)
    theta = np.arctan2(-rho, par.entrance_pupil_z_mm - z)
    phi_tab = np.linspace(-math.radians(89.0), math.radians(89.0), 2049)
    o, d, ok = _from_stop(g, par, phi_tab, lam)
    th_tab = np.arctan2(d[:, 1], d[:, 2])
    good = ok & np.isfinite(th_tab)
    order = np.argsort(th_tab[good])
    phi = np.interp(theta, th_tab[good][order], phi_tab[good][order])
    f0, *_ = height(phi)
    phi1 = phi + 1e-6
    for _ in range(30):
        f1, o, d, ok = height(phi1)
        slope = (f1 - f0) / np.where(phi1 != phi, phi1 - phi, 1.0)
        nxt = np.where(slope != 0, phi1 - f1 / np.where(slope != 0, slope, 1.0), phi1)
        phi, f0, phi1 = phi1, f1, nxt
        if np.all(np.abs(f1) < 1e-10):
            break
    f1, o, d, ok = height(phi1)
    return o, d, ok & (np.abs(f1) < 1e-8)
