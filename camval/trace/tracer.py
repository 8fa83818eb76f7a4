"""Sequential real-ray tracing through a lens prescription (Kolb 1995).

Rays are traced surface by surface in the lens frame (z toward the image, first
vertex at z = 0, mm). Each step intersects the sphere with a curvature-based form
that is exact for flat surfaces and free of cancellation for large radii, clips by
the clear aperture (the stop at its current setting), and refracts by Snell's law
in vector form. A ray that misses a surface, falls outside an aperture or is
totally internally reflected is marked dead with the reason and surface; its
numbers stay finite (the last valid state), never NaN.

The kernel is written once against :class:`camval.backend.ArrayOps`, so it runs
on numpy (the float64 reference) and on torch (CPU or CUDA, float32 or float64).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from camval.backend import get_ops, to_numpy
from camval.errors import CamvalError
from camval.optics.paraxial import ParaxialData
from camval.optics.prescription import Prescription

__all__ = [
    "ALIVE",
    "CLIPPED",
    "MISSED",
    "TIR",
    "LensGeometry",
    "TraceError",
    "TraceResult",
    "lens_geometry",
    "trace_rays",
]

ALIVE, MISSED, CLIPPED, TIR = 0, 1, 2, 3
_AHEAD_MM = 1e-9  # a root this far behind the ray still counts (rays start on surfaces)
STATUS_NAMES = {
    ALIVE: "alive",
    MISSED: "missed",
    CLIPPED: "clipped",
    TIR: "total internal reflection",
}


class TraceError(CamvalError, ValueError):
    """Bad tracer input: shapes, directions, a wavelength the glass cannot take."""


@dataclass(frozen=True)
class LensGeometry:
    """The numbers the tracer needs, at one stop setting.

    Attributes
    ----------
    vertex_z_mm : tuple of float
        Vertex of each surface, lens frame.
    curvature_per_mm : tuple of float
        ``1 / radius`` (0 for flat).
    semi_diameter_mm : tuple of float
        Clear aperture radius; the stop's at the current f-number setting.
    stop_index : int
    prescription : Prescription
        The lens (for the indices at any wavelength).
    """

    vertex_z_mm: tuple[float, ...]
    curvature_per_mm: tuple[float, ...]
    semi_diameter_mm: tuple[float, ...]
    stop_index: int
    prescription: Prescription

    def indices(self, wavelength_nm: float | np.ndarray) -> tuple[Any, ...]:
        """Index of each medium (object space first), N + 1 values.

        Floats for a scalar wavelength; arrays of the wavelengths' shape for an
        array (one wavelength per ray, for spectral tracing).
        """
        media = self.prescription.media()
        if np.ndim(wavelength_nm) == 0:
            return tuple(float(m.index(float(wavelength_nm))) for m in media)
        lam = np.asarray(wavelength_nm, dtype=float)
        return tuple(np.asarray(m.index(lam), dtype=float) for m in media)

    @property
    def same_medium(self) -> tuple[bool, ...]:
        """True for surfaces with the same medium on both sides (a stop in air)."""
        media = self.prescription.media()
        return tuple(media[k] == media[k + 1] for k in range(len(media) - 1))


def lens_geometry(prescription: Prescription, paraxial: ParaxialData | None = None) -> LensGeometry:
    """Tracer geometry of a lens, with the stop narrowed to ``paraxial``'s setting."""
    p = prescription
    semis = [s.semi_diameter_mm for s in p.surfaces]
    if paraxial is not None:
        semis[p.stop_index] = paraxial.stop_semi_diameter_mm
    return LensGeometry(
        vertex_z_mm=tuple(float(z) for z in p.vertex_z_mm),
        curvature_per_mm=tuple(s.curvature_per_mm for s in p.surfaces),
        semi_diameter_mm=tuple(semis),
        stop_index=p.stop_index,
        prescription=p,
    )


@dataclass(frozen=True)
class TraceResult:
    """Rays after the trace.

    Attributes
    ----------
    origin : array of shape (..., 3)
        Point on the last surface traced (or on the target plane), mm, lens frame.
    direction : array of shape (..., 3)
        Unit direction after the last refraction.
    alive : bool array of shape (...)
    status : int8 array of shape (...)
        ALIVE, MISSED, CLIPPED or TIR.
    surface : int8 array of shape (...)
        0-based surface where a dead ray died (-1 for live rays).
    transmittance : array of shape (...) or None
        Product of the unpolarised Fresnel transmittances ``1 - (R_s + R_p) / 2`` at
        every refraction (uncoated surfaces), when asked for; else None.
    """

    origin: Any
    direction: Any
    alive: Any
    status: Any
    surface: Any
    transmittance: Any = None


def trace_rays(
    geometry: LensGeometry,
    origin: Any,
    direction: Any,
    *,
    wavelength_nm: float | Any,
    toward: Literal["film", "scene"] = "film",
    to_z_mm: float | None = None,
    first_surface: int | None = None,
    last_surface: int | None = None,
    fresnel: bool = False,
    backend: str | None = None,
) -> TraceResult:
    """Trace rays through every surface of the lens.

    Parameters
    ----------
    geometry : LensGeometry
        From :func:`lens_geometry`.
    origin : array of shape (..., 3)
        Ray origins in the lens frame, mm: in object space for ``toward="film"``,
        in image space (e.g. on the film) for ``toward="scene"``.
    direction : array of shape (..., 3)
        Unit directions, same shape.
    wavelength_nm : float or array of shape (...)
        Vacuum wavelength, one for all rays or one per ray; the glasses' indices
        follow it (dispersion).
    toward : {"film", "scene"}
        ``"film"`` traces object side to image side (surface 1 first);
        ``"scene"`` traces from the film out of the front (last surface first).
    to_z_mm : float, optional
        After the last surface, carry live rays on to the plane z = to_z_mm.
    first_surface, last_surface : int, optional
        0-based surfaces to start and end with, in the order of travel (default:
        all). E.g. ``toward="scene", first_surface=stop - 1, last_surface=0``
        traces rays that start at the stop out of the front of the lens.
    fresnel : bool
        Also return the Fresnel transmittance of each ray (angle-dependent,
        unpolarised, uncoated surfaces).
    backend : {"numpy", "torch"}, optional
        Default: inferred from the arrays.

    Returns
    -------
    TraceResult
        Same batch shape, dtype and device as the inputs.
    """
    ops = get_ops(origin, direction, backend=backend)
    if tuple(origin.shape) != tuple(direction.shape) or origin.shape[-1] != 3:
        raise TraceError(
            f"origin {tuple(origin.shape)} and direction {tuple(direction.shape)} must both be (..., 3)"
        )
    lam = np.asarray(to_numpy(wavelength_nm), dtype=float)
    if not (np.all(lam > 0) and np.all(np.isfinite(lam))):
        raise TraceError(f"wavelengths must be finite and > 0 nm, got {lam.min()} .. {lam.max()}")
    n_media = geometry.indices(lam if lam.ndim else float(lam))
    if lam.ndim:
        n_media = tuple(ops.asarray(n, like=origin[..., 0]) for n in n_media)
    same = geometry.same_medium
    count = len(geometry.vertex_z_mm)
    if toward == "film":
        first = 0 if first_surface is None else first_surface
        last = count - 1 if last_surface is None else last_surface
        order = range(first, last + 1)
    else:
        first = count - 1 if first_surface is None else first_surface
        last = 0 if last_surface is None else last_surface
        order = range(first, last - 1, -1)

    x, y, z = origin[..., 0], origin[..., 1], origin[..., 2]
    dx, dy, dz = direction[..., 0], direction[..., 1], direction[..., 2]
    alive = ops.full_like(x, True, dtype=bool if ops.name == "numpy" else ops.xp.bool)
    status = ops.full_like(x, ALIVE, dtype=ops.int8())
    died_at = ops.full_like(x, -1, dtype=ops.int8())
    transmittance = ops.full_like(x, 1.0) if fresnel else None

    for k in order:
        zk = geometry.vertex_z_mm[k]
        c = geometry.curvature_per_mm[k]
        semi = geometry.semi_diameter_mm[k]
        n1, n2 = (n_media[k], n_media[k + 1]) if toward == "film" else (n_media[k + 1], n_media[k])

        # Intersect the sphere c|p|^2 - 2 p_z = 0 (p from the vertex). Both roots in
        # the stable form t1 = C / q, t2 = q / c with q = -B - sign(B) sqrt(B^2 - c C),
        # B = c p.d - d_z, C = c |p|^2 - 2 p_z: exact for c = 0 and free of cancellation
        # for huge radii. Keep the nearest root ahead of the ray on the vertex cap
        # (c z < 1), the part of the sphere that is the lens surface.
        pz = z - zk
        if c == 0.0:
            hit = dz != 0
            t = -pz / ops.where(hit, dz, 1.0)
            hit = hit & (t >= -_AHEAD_MM)
        else:
            b = c * (x * dx + y * dy + pz * dz) - dz
            cc = c * (x * x + y * y + pz * pz) - 2.0 * pz
            disc = b * b - c * cc
            q = -b - ops.copysign(ops.sqrt0(disc), b)
            real = disc >= 0
            t1 = cc / ops.where(q != 0, q, 1.0)
            t2 = q / c
            ok1 = real & (q != 0) & (t1 >= -_AHEAD_MM) & (c * (pz + t1 * dz) < 1.0)
            ok2 = real & (t2 >= -_AHEAD_MM) & (c * (pz + t2 * dz) < 1.0)
            t = ops.where(ok1 & (~ok2 | (t1 <= t2)), t1, t2)
            hit = ok1 | ok2
        t = ops.where(hit, t, 0.0)
        x, y, zl = x + t * dx, y + t * dy, pz + t * dz
        z = zl + zk
        newly = alive & ~hit
        status = ops.where(newly, MISSED, status)
        died_at = ops.where(newly, k, died_at)
        alive = alive & hit

        # Clip by the clear aperture
        inside = x * x + y * y <= semi * semi
        newly = alive & ~inside
        status = ops.where(newly, CLIPPED, status)
        died_at = ops.where(newly, k, died_at)
        alive = alive & inside
        if same[k]:
            continue

        # Refract by Snell's law; the unit normal of the sphere is (c x, c y, c (z - zk) - 1)
        nx, ny, nz = c * x, c * y, c * zl - 1.0
        cosi = -(nx * dx + ny * dy + nz * dz)
        eta = n1 / n2
        k2 = 1.0 - eta * eta * (1.0 - cosi * cosi)
        newly = alive & (k2 < 0)
        status = ops.where(newly, TIR, status)
        died_at = ops.where(newly, k, died_at)
        alive = alive & (k2 >= 0)
        cost = ops.sqrt0(k2)
        g = eta * cosi - ops.copysign(cost, cosi)
        if fresnel:
            # unpolarised Fresnel transmittance at this interface
            ci = ops.xp.abs(cosi)
            rs = (n1 * ci - n2 * cost) / (n1 * ci + n2 * cost)
            rp = (n2 * ci - n1 * cost) / (n2 * ci + n1 * cost)
            transmittance = ops.where(
                alive, transmittance * (1.0 - 0.5 * (rs * rs + rp * rp)), transmittance
            )
        dx = ops.where(alive, eta * dx + g * nx, dx)
        dy = ops.where(alive, eta * dy + g * ny, dy)
        dz = ops.where(alive, eta * dz + g * nz, dz)

    if to_z_mm is not None:
        ok = alive & (dz != 0)
        t = ops.where(ok, (to_z_mm - z) / ops.where(dz != 0, dz, 1.0), 0.0)
        x, y, z = x + t * dx, y + t * dy, z + t * dz
    return TraceResult(
        origin=ops.stack_last([x, y, z]),
        direction=ops.stack_last([dx, dy, dz]),
        alive=alive,
        status=status,
        surface=died_at,
        transmittance=transmittance,
    )
