"""Where scene points image, by each lens model: the truth a calibration is held to.

For the geometric model, two positions per point: the real chief ray (through the
centre of the stop) and the centroid of the point-spread function (rays from the
point over the whole entrance pupil, weighted by the Lambertian emission toward
each and the solid angle it subtends). The approximate models image points exactly
as their ray generators do.
"""

from __future__ import annotations

import numpy as np

from camval.models.approximate import PinholeModel, ThickLensModel
from camval.models.geometric import GeometricModel
from camval.models.mapped import MappedModel
from camval.models.spectral import SpectralModel
from camval.optics.paraxial import ParaxialData
from camval.optics.prescription import surface_sag_mm
from camval.trace.chief import chief_rays_through_points
from camval.trace.tracer import LensGeometry, trace_rays

__all__ = ["image_points"]


def _meridional(points_lens: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return the points in their meridional planes: ``(rho, z, cos, sin)`` of the azimuth.

    ``rho`` is the distance from the axis; the azimuth is measured from +y toward +x
    (a point on the axis takes 0).
    """
    rho = np.hypot(points_lens[:, 0], points_lens[:, 1])
    c = np.where(rho > 0, points_lens[:, 1] / np.where(rho > 0, rho, 1.0), 1.0)
    s = np.where(rho > 0, points_lens[:, 0] / np.where(rho > 0, rho, 1.0), 0.0)
    return rho, points_lens[:, 2], c, s


def _unrotate(y_merid: np.ndarray, x_merid: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Meridional-plane film coordinates back to the point's azimuth (lens frame)."""
    return np.stack([x_merid * c + y_merid * s, -x_merid * s + y_merid * c], axis=-1)


def _front_plane_z_mm(g: LensGeometry) -> float:
    """Return z of a plane 1 mm before every point of the first surface's clear aperture (lens frame)."""
    first = g.prescription.surfaces[0]
    sag = float(np.min(surface_sag_mm(first, np.linspace(0.0, g.semi_diameter_mm[0], 65))))
    return g.vertex_z_mm[0] + min(sag, 0.0) - 1.0


def image_points(
    model: PinholeModel | ThickLensModel | MappedModel | GeometricModel | SpectralModel,
    points_lens: np.ndarray,
    *,
    normals_lens: np.ndarray | None = None,
    pupil_grid: int = 41,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Film positions of scene points.

    Parameters
    ----------
    model : lens model
    points_lens : ndarray of shape (N, 3)
        Scene points, lens frame, mm.
    normals_lens : ndarray of shape (N, 3), optional
        Surface normals at the points (Lambertian emission), lens frame.
    pupil_grid : int
        Samples per axis over the entrance pupil for the PSF centroid.

    Returns
    -------
    chief_mm : ndarray of shape (N, 2)
        Film point of the chief ray (NaN where none reaches the film).
    centroid_mm : ndarray of shape (N, 2)
        PSF centroid (equal to the chief point for the approximate models).
    found : ndarray of bool, shape (N,)
    """
    pts = np.asarray(points_lens, dtype=float)
    if isinstance(model, SpectralModel):
        # where points image at the reference wavelength
        model = model.reference
    if isinstance(model, MappedModel):
        xy, found = _mapped_image_points(model, pts)
        return xy, xy, found
    if isinstance(model, PinholeModel):
        v = pts - np.array([0.0, 0.0, model.centre_z_mm])
        # the film point whose ray (-x, -y, -f_eq) points at the scene point
        xy = model.f_eq_mm * v[:, :2] / v[:, 2:3]
        return xy, xy, v[:, 2] < 0
    if isinstance(model, ThickLensModel):
        a = model.front_principal_z_mm - pts[:, 2]
        xy = -pts[:, :2] * (model.image_distance_mm / a)[:, None]
        return xy, xy, a > 0
    g, par = model.geometry, model.paraxial
    rho, z, c, s = _meridional(pts)
    # every ray is launched beside the lens (``z_launch``), never at its scene point:
    # from a point 1e12 mm away a sphere intersection loses its precision
    o, d_chief, ok = chief_rays_through_points(g, par, rho, z)
    start = np.stack([np.zeros_like(rho), rho, z], axis=-1)
    img = trace_rays(g, o, d_chief, wavelength_nm=par.wavelength_nm, to_z_mm=par.image_plane_z_mm)
    found = ok & img.alive
    chief = _unrotate(img.origin[:, 1], img.origin[:, 0], c, s)
    # PSF centroid: rays from each point to a grid over the entrance-pupil plane
    target, dirs, r2 = _pupil_fan(par, start, o, d_chief, pupil_grid)
    weight = np.abs(dirs[..., 2]) / r2
    if normals_lens is not None:
        weight = weight * _lambert_factor(dirs, normals_lens, c, s)
    cy, cx, total = _weighted_image(g, par, target, dirs, weight, z)
    centroid = _unrotate(cy, cx, c, s)
    found = found & (total > 0)
    nan = np.full_like(chief, np.nan)
    return np.where(found[:, None], chief, nan), np.where(found[:, None], centroid, nan), found


def _mapped_image_points(model: MappedModel, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return film points of scene points by a mapped model's field-to-radius table, and found.

    ``xy`` of shape (N, 2) is NaN where the point is not in front of the lens or lies
    beyond the table's widest field.
    """
    v = pts - np.array([0.0, 0.0, model.centre_z_mm])
    rho = np.hypot(v[:, 0], v[:, 1])
    theta = np.arctan2(rho, -v[:, 2])
    ok = np.isfinite(model.field_rad)
    radii = model.radius_step_mm * np.arange(len(model.field_rad))
    r = np.interp(theta, model.field_rad[ok], radii[ok])
    scale = np.where(rho > 0, r / np.where(rho > 0, rho, 1.0), 0.0)
    xy = -v[:, :2] * scale[:, None]
    found = (v[:, 2] < 0) & (theta <= model.field_rad[ok][-1])
    nan = np.full_like(xy, np.nan)
    return np.where(found[:, None], xy, nan), found


def _pupil_fan(
    par: ParaxialData, start: np.ndarray, o: np.ndarray, d_chief: np.ndarray, pupil_grid: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Aim rays from each point at a square grid on the entrance-pupil plane, about its chief ray.

    The grid, ``pupil_grid`` samples a side over 1.5 entrance-pupil diameters, is
    centred where the chief ray (``o``, ``d_chief``) crosses the pupil plane.

    Returns
    -------
    target : ndarray of shape (N, G, 3)
        The grid points, lens frame, mm.
    dirs : ndarray of shape (N, G, 3)
        Unit directions from the points ``start`` (N, 3) to them.
    r2 : ndarray of shape (N, G)
        Squared distances from the points to them, mm².
    """
    z_ep = par.entrance_pupil_z_mm
    cross = o + d_chief * ((z_ep - o[:, 2]) / d_chief[:, 2])[:, None]
    half = 0.75 * par.entrance_pupil.diameter_mm
    u = np.linspace(-half, half, pupil_grid)
    gx, gy = np.meshgrid(u, u, indexing="xy")
    aim = np.stack([gx.ravel(), gy.ravel()], axis=-1)  # (G, 2)
    target = np.concatenate(
        [
            aim[None, :, :] + np.stack([cross[:, 0], cross[:, 1]], -1)[:, None, :],
            np.full((len(start), len(aim), 1), z_ep),
        ],
        axis=-1,
    )
    dirs = target - start[:, None, :]
    r2 = np.sum(dirs * dirs, axis=-1)
    dirs /= np.sqrt(r2)[..., None]
    return target, dirs, r2


def _lambert_factor(
    dirs: np.ndarray, normals_lens: np.ndarray, c: np.ndarray, s: np.ndarray
) -> np.ndarray:
    """Return ``|cos|`` of the angle of each ray to its point's surface normal (Lambertian).

    The normals (N, 3), lens frame, are turned into the points' meridional planes
    (azimuth cosine ``c``, sine ``s``) where the rays ``dirs`` (N, G, 3) lie.
    """
    n = np.asarray(normals_lens, dtype=float)
    n_m = np.stack([n[:, 0] * c - n[:, 1] * s, n[:, 0] * s + n[:, 1] * c, n[:, 2]], axis=-1)
    return np.abs(np.sum(dirs * n_m[:, None, :], axis=-1))


def _weighted_image(
    g: LensGeometry,
    par: ParaxialData,
    target: np.ndarray,
    dirs: np.ndarray,
    weight: np.ndarray,
    z: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Trace each point's pupil fan to the image plane; return the weighted mean of the hits.

    Each ray starts from its pupil target back on a plane 1 mm before the whole first
    surface (or at its scene point, where that is nearer: ``z``, shape (N,)).

    Returns
    -------
    cy, cx : ndarray of shape (N,)
        The centroid in the meridional plane (y radial), mm.
    total : ndarray of shape (N,)
        The weight of the rays that reach the image plane (0: no centroid).
    """
    z_ep = par.entrance_pupil_z_mm
    z_launch = np.maximum(z, _front_plane_z_mm(g))[:, None]
    o_all = target + dirs * ((z_launch - z_ep) / dirs[..., 2])[..., None]
    r = trace_rays(g, o_all, dirs, wavelength_nm=par.wavelength_nm, to_z_mm=par.image_plane_z_mm)
    w = np.where(r.alive, weight, 0.0)
    total = w.sum(axis=1)
    cy = np.sum(w * r.origin[..., 1], axis=1) / np.where(total > 0, total, 1.0)
    cx = np.sum(w * r.origin[..., 0], axis=1) / np.where(total > 0, total, 1.0)
    return cy, cx, total
