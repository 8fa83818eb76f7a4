"""Sequential real-ray tracing through a lens prescription (Kolb 1995).

Rays are traced surface by surface in the lens frame (z toward the image, first
vertex at z = 0, mm). Each step intersects the sphere with a curvature-based form
that is exact for flat surfaces and free of cancellation for large radii (a conic or
even asphere: a conic's root refined by Newton on the implicit sag, safeguarded), clips by
the clear aperture (the stop at its current setting), and refracts by Snell's law
in vector form. A ray that misses a surface, falls outside an aperture or is
totally internally reflected is marked dead with the reason and surface; its
numbers stay finite (the last valid state), never NaN.

The kernel is written once against :class:`camval.backend.ArrayOps`, so it runs
on numpy (the float64 reference) and on torch (CPU or CUDA, float32 or float64).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from camval.backend import ArrayOps, get_ops, to_numpy
from camval.errors import CamvalError
from camval.optics.paraxial import ParaxialData
from camval.optics.prescription import Prescription

__all__ = [
    "ALIVE",
    "CLIPPED",
    "MISSED",
    "NEWTON_MAX_ITER",
    "NEWTON_PLAIN_STEPS",
    "NEWTON_TOL_MM",
    "N_ASPHERE_TERMS",
    "TIR",
    "LensGeometry",
    "TraceError",
    "TraceResult",
    "lens_geometry",
    "trace_rays",
]

ALIVE, MISSED, CLIPPED, TIR = 0, 1, 2, 3
_AHEAD_MM = 1e-9  # a root this far behind the ray still counts (rays start on surfaces)
N_ASPHERE_TERMS = 10  # A2, A4, ..., A20: the padded coefficient rows of LensGeometry
NEWTON_PLAIN_STEPS = 3  # plain Newton steps on an asphere (all rays, branch-free)
# (3: the fewest that leave under 1 % of the rays of real aspheric lenses to the safeguarded
# iteration; 4 no longer unrolls in the fused kernel, which then stops vectorising)
# The fused kernel is cached by numba with these constants compiled in: after changing one,
# touch camval/trace/fused.py (or clear its __pycache__) so that it recompiles.
NEWTON_MAX_ITER = 12  # safeguarded steps for rays not converged by then, before MISSED
NEWTON_TOL_MM = 1e-12  # |z(t) - sag(r(t))| at convergence, mm (float64)
_START_FIT = 0.94  # the start conic meets the sag this many semi-diameters out
_SEARCH_FACTOR = 2.0  # the iteration looks for a root within this many semi-diameters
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
    conic : tuple of float
        Conic constant of each surface (empty: all spheres).
    asphere_coefficients : tuple of tuple of float
        Per surface, the 10 coefficients of r², r⁴, ..., r²⁰ (A2 first, zero padded;
        A_2i in mm^(1-2i)); empty: all spheres.
    aspheric : tuple of bool
        Per surface, True where the surface is a conic or an asphere (those take the
        Newton path; the others the sphere formula, unchanged).
    """

    vertex_z_mm: tuple[float, ...]
    curvature_per_mm: tuple[float, ...]
    semi_diameter_mm: tuple[float, ...]
    stop_index: int
    prescription: Prescription
    conic: tuple[float, ...] = ()
    asphere_coefficients: tuple[tuple[float, ...], ...] = ()
    aspheric: tuple[bool, ...] = ()

    def is_aspheric(self, k: int) -> bool:
        """Return True when surface ``k`` (0-based) takes the asphere path."""
        return bool(self.aspheric) and self.aspheric[k]

    def asphere_arrays(self, order: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-surface asphere data as plain arrays, in the given surface order (for kernels).

        Returns
        -------
        aspheric : bool ndarray of shape (S,)
        conic : float64 ndarray of shape (S,)
        coefficients : float64 ndarray of shape (S, 10)
            A2, A4, ..., A20 (mm^(1-2i)); zero rows for spheres.
        """
        count = len(order)
        flags = np.zeros(count, bool)
        conic = np.zeros(count)
        coef = np.zeros((count, N_ASPHERE_TERMS))
        for j, k in enumerate(order):
            if self.is_aspheric(k):
                flags[j] = True
                conic[j] = self.conic[k]
                coef[j] = self.asphere_coefficients[k]
        return flags, conic, coef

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
    coefficients = []
    for s in p.surfaces:
        row = [float(s.asphere_r2), *(float(a) for a in s.asphere)]
        coefficients.append(tuple(row + [0.0] * (N_ASPHERE_TERMS - len(row))))
    return LensGeometry(
        vertex_z_mm=tuple(float(z) for z in p.vertex_z_mm),
        curvature_per_mm=tuple(s.curvature_per_mm for s in p.surfaces),
        semi_diameter_mm=tuple(semis),
        stop_index=p.stop_index,
        prescription=p,
        conic=tuple(float(s.conic) for s in p.surfaces),
        asphere_coefficients=tuple(coefficients),
        aspheric=tuple(s.is_aspheric for s in p.surfaces),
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
    n_media = _media_indices(ops, geometry, wavelength_nm, like=origin[..., 0])
    same = geometry.same_medium
    rays = _Rays.start(ops, origin, direction, fresnel)
    for k in _surface_order(len(geometry.vertex_z_mm), toward, first_surface, last_surface):
        n1, n2 = (n_media[k], n_media[k + 1]) if toward == "film" else (n_media[k + 1], n_media[k])
        zl, slope = _meet_surface(ops, geometry, k, rays)
        if same[k]:
            continue
        normal = _surface_normal(ops, geometry.curvature_per_mm[k], rays.x, rays.y, zl, slope)
        _refract(ops, rays, normal, n1, n2, k)
    if to_z_mm is not None:
        _carry_to_plane(ops, rays, to_z_mm)
    return rays.result(ops)


@dataclass(slots=True)
class _Rays:
    """The rays between two surfaces of a trace (updated in place, surface by surface).

    Attributes
    ----------
    x, y, z, dx, dy, dz : arrays of shape (...)
        Position (lens frame, mm) and unit direction.
    alive, status, died_at : arrays of shape (...)
        As in :class:`TraceResult` (``died_at`` is its ``surface``).
    transmittance : array of shape (...) or None
        The Fresnel product so far, when asked for.
    """

    x: Any
    y: Any
    z: Any
    dx: Any
    dy: Any
    dz: Any
    alive: Any
    status: Any
    died_at: Any
    transmittance: Any

    @classmethod
    def start(cls, ops: ArrayOps, origin: Any, direction: Any, fresnel: bool) -> _Rays:
        """Return live rays at ``origin`` going ``direction`` (arrays of shape (..., 3))."""
        x = origin[..., 0]
        alive = ops.full_like(x, True, dtype=bool if ops.name == "numpy" else ops.xp.bool)
        return cls(
            x,
            origin[..., 1],
            origin[..., 2],
            direction[..., 0],
            direction[..., 1],
            direction[..., 2],
            alive,
            ops.full_like(x, ALIVE, dtype=ops.int8()),
            ops.full_like(x, -1, dtype=ops.int8()),
            ops.full_like(x, 1.0) if fresnel else None,
        )

    def retire(self, ops: ArrayOps, newly: Any, ok: Any, reason: int, k: int) -> None:
        """Mark the rays ``newly`` dead of ``reason`` at surface ``k``; keep alive those ``ok``."""
        self.status = ops.where(newly, reason, self.status)
        self.died_at = ops.where(newly, k, self.died_at)
        self.alive = self.alive & ok

    def result(self, ops: ArrayOps) -> TraceResult:
        """Return the rays as a :class:`TraceResult`."""
        return TraceResult(
            origin=ops.stack_last([self.x, self.y, self.z]),
            direction=ops.stack_last([self.dx, self.dy, self.dz]),
            alive=self.alive,
            status=self.status,
            surface=self.died_at,
            transmittance=self.transmittance,
        )


def _media_indices(
    ops: ArrayOps, geometry: LensGeometry, wavelength_nm: float | Any, like: Any
) -> tuple[Any, ...]:
    """Index of each medium at the wavelength(s), checked: floats, or arrays ``like`` the rays.

    Raises
    ------
    TraceError
        For a wavelength that is not finite and > 0 nm.
    """
    lam = np.asarray(to_numpy(wavelength_nm), dtype=float)
    if not (np.all(lam > 0) and np.all(np.isfinite(lam))):
        raise TraceError(f"wavelengths must be finite and > 0 nm, got {lam.min()} .. {lam.max()}")
    n_media = geometry.indices(lam if lam.ndim else float(lam))
    if lam.ndim:
        n_media = tuple(ops.asarray(n, like=like) for n in n_media)
    return n_media


def _surface_order(
    count: int, toward: str, first_surface: int | None, last_surface: int | None
) -> range:
    """Return the 0-based surfaces a trace meets, in its order of travel (see :func:`trace_rays`)."""
    if toward == "film":
        first = 0 if first_surface is None else first_surface
        last = count - 1 if last_surface is None else last_surface
        return range(first, last + 1)
    first = count - 1 if first_surface is None else first_surface
    last = 0 if last_surface is None else last_surface
    return range(first, last - 1, -1)


def _meet_surface(
    ops: ArrayOps, geometry: LensGeometry, k: int, rays: _Rays
) -> tuple[Any, tuple[Any, Any] | None]:
    """Carry the rays to surface ``k``; mark those that miss it or fall outside its aperture.

    A sphere is intersected by :func:`_sphere_root`: the nearest root ahead of the ray
    on the vertex cap (``c z < 1``), the part of the sphere that is the lens surface. A
    conic or even asphere refines the root on a start conic by Newton
    (:func:`_asphere_hit`). Rays that miss keep their position (finite, never NaN).

    Returns
    -------
    zl : array
        z of the rays from the surface's vertex, mm.
    slope : (G, R) arrays or None
        An asphere's normal factors (see :func:`_asphere_hit`); None for a sphere.
    """
    zk = geometry.vertex_z_mm[k]
    c = geometry.curvature_per_mm[k]
    semi = geometry.semi_diameter_mm[k]
    x, y, dx, dy, dz = rays.x, rays.y, rays.dx, rays.dy, rays.dz
    pz = rays.z - zk
    slope = None
    if geometry.is_aspheric(k):
        kk, coef = geometry.conic[k], geometry.asphere_coefficients[k]
        x, y, zl, g_k, r_k, hit = _asphere_hit(
            ops, x, y, pz, dx, dy, dz, c, kk, coef, semi, rays.alive
        )
        slope = (g_k, r_k)
    else:
        t, hit = _sphere_root(ops, x, y, pz, dx, dy, dz, c)
        t = ops.where(hit, t, 0.0)
        x, y, zl = x + t * dx, y + t * dy, pz + t * dz
    rays.x, rays.y, rays.z = x, y, zl + zk
    rays.retire(ops, rays.alive & ~hit, hit, MISSED, k)

    # Clip by the clear aperture
    inside = x * x + y * y <= semi * semi
    rays.retire(ops, rays.alive & ~inside, inside, CLIPPED, k)
    return zl, slope


def _surface_normal(
    ops: ArrayOps, c: float, x: Any, y: Any, zl: Any, slope: tuple[Any, Any] | None
) -> tuple[Any, Any, Any]:
    """Return the unit normal at the rays' hits (``zl`` from the vertex), facing the object side.

    A sphere's is ``(c x, c y, c zl - 1)``; an asphere's ``(G x, G y, -R) / |.|``, the
    implicit surface's gradient (slope ``dz/dr = g r`` with ``g = G / R``).
    """
    if slope is None:
        return c * x, c * y, c * zl - 1.0
    g_k, r_k = slope
    inv = 1.0 / ops.xp.sqrt(g_k * g_k * (x * x + y * y) + r_k * r_k)
    return g_k * x * inv, g_k * y * inv, -r_k * inv


def _refract(
    ops: ArrayOps, rays: _Rays, normal: tuple[Any, Any, Any], n1: Any, n2: Any, k: int
) -> None:
    """Refract the live rays at surface ``k`` by Snell's law in vector form, from index n1 to n2.

    Rays totally internally reflected are marked TIR; the Fresnel transmittance, when
    traced, takes this interface's factor.
    """
    nx, ny, nz = normal
    dx, dy, dz = rays.dx, rays.dy, rays.dz
    cosi = -(nx * dx + ny * dy + nz * dz)
    eta = n1 / n2
    k2 = 1.0 - eta * eta * (1.0 - cosi * cosi)
    rays.retire(ops, rays.alive & (k2 < 0), k2 >= 0, TIR, k)
    alive = rays.alive
    cost = ops.sqrt0(k2)
    g = eta * cosi - ops.copysign(cost, cosi)
    if rays.transmittance is not None:
        factor = _fresnel_transmittance(ops, cosi, cost, n1, n2)
        rays.transmittance = ops.where(alive, rays.transmittance * factor, rays.transmittance)
    rays.dx = ops.where(alive, eta * dx + g * nx, dx)
    rays.dy = ops.where(alive, eta * dy + g * ny, dy)
    rays.dz = ops.where(alive, eta * dz + g * nz, dz)


def _fresnel_transmittance(ops: ArrayOps, cosi: Any, cost: Any, n1: Any, n2: Any) -> Any:
    """Unpolarised Fresnel transmittance ``1 - (R_s + R_p) / 2`` of an uncoated interface.

    ``cosi`` and ``cost`` are the cosines of the angles of incidence and refraction.
    """
    ci = ops.xp.abs(cosi)
    rs = (n1 * ci - n2 * cost) / (n1 * ci + n2 * cost)
    rp = (n2 * ci - n1 * cost) / (n2 * ci + n1 * cost)
    return 1.0 - 0.5 * (rs * rs + rp * rp)


def _carry_to_plane(ops: ArrayOps, rays: _Rays, to_z_mm: float) -> None:
    """Carry the live rays on along their directions to the plane ``z = to_z_mm``."""
    ok = rays.alive & (rays.dz != 0)
    t = ops.where(ok, (to_z_mm - rays.z) / ops.where(rays.dz != 0, rays.dz, 1.0), 0.0)
    rays.x, rays.y, rays.z = rays.x + t * rays.dx, rays.y + t * rays.dy, rays.z + t * rays.dz


def _sphere_root(ops, x, y, pz, dx, dy, dz, c):
    """Nearest root ahead on the vertex cap of the sphere of curvature ``c``: ``(t, hit)``.

    ``pz`` is the ray's z from the vertex. Intersects ``c|p|² - 2 p_z = 0`` with both
    roots in the stable form ``t1 = C / q``, ``t2 = q / c``, ``q = -B - sign(B)
    sqrt(B² - c C)``, ``B = c p·d - d_z``, ``C = c |p|² - 2 p_z``: exact for ``c = 0``
    and free of cancellation for huge radii; the cap is ``c z < 1``.
    """
    if c == 0.0:
        hit = dz != 0
        t = -pz / ops.where(hit, dz, 1.0)
        return t, hit & (t >= -_AHEAD_MM)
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
    return t, ok1 | ok2


def _asphere_terms(ops, s, c, kk, coef, s_max):
    """Sag, slope factor ``g`` (``dz/dr = g r``) and validity at ``s = r²`` (arrays).

    Where the conic's root is undefined (``(1 + k) c² s >= 1``) or ``s > s_max`` the
    values are those of ``s = 0`` (finite, so no NaN reaches a gradient) and
    ``valid`` is False. Horner form, so no power of ``s`` overflows by itself;
    trailing zero coefficients are skipped (they change no bit of the result).
    """
    arg = 1.0 - (1.0 + kk) * c * c * s
    valid = (arg > 0.0) & (s <= s_max)
    s = ops.where(valid, s, 0.0)
    root = ops.xp.sqrt(ops.where(valid, arg, 1.0))
    poly_s, dpoly = _asphere_poly(ops, s, coef)
    # one division for both 1 / root and 1 / (1 + root)
    inv = 1.0 / (root * (1.0 + root))
    sag = c * s * (inv * root) + poly_s
    g = c * (inv * (1.0 + root)) + 2.0 * dpoly
    return sag, g, valid


def _quadric_root(ops, x, y, pz, dx, dy, dz, c0, b0):
    """Nearest root ahead on the vertex branch of ``c0 r² + b0 z² - 2 z = 0``: ``(t, hit)``.

    The conic of vertex curvature ``c0`` and conic constant ``b0 / c0 - 1`` (a sphere
    for ``b0 = c0``, the vertex plane for ``c0 = b0 = 0``). The ray gives ``A t² + 2 B t
    + C = 0``; both roots in the stable form ``t1 = C / q``, ``t2 = q / A``, ``q = -B -
    sign(B) sqrt(B² - A C)``; the vertex branch is ``b0 z < 1``.
    """
    a = c0 * (dx * dx + dy * dy) + b0 * (dz * dz)
    b = c0 * (x * dx + y * dy) + b0 * (pz * dz) - dz
    cc = c0 * (x * x + y * y) + b0 * (pz * pz) - 2.0 * pz
    disc = b * b - a * cc
    q = -b - ops.copysign(ops.sqrt0(disc), b)
    real = disc >= 0
    t1 = cc / ops.where(q != 0, q, 1.0)
    t2 = q / ops.where(a != 0, a, 1.0)
    ok1 = real & (q != 0) & (t1 >= -_AHEAD_MM) & (b0 * (pz + t1 * dz) < 1.0)
    ok2 = real & (a != 0) & (t2 >= -_AHEAD_MM) & (b0 * (pz + t2 * dz) < 1.0)
    t = ops.where(ok1 & (~ok2 | (t1 <= t2)), t1, t2)
    return t, ok1 | ok2


def _asphere_poly(ops, s, coef):
    """Evaluate the polynomial part ``P(s) = A2 s + A4 s² + ...`` and ``dP/ds`` at ``s = r²``."""
    m = len(coef)
    while m > 1 and coef[m - 1] == 0.0:
        m -= 1
    poly = 0.0 * s + coef[m - 1]
    dpoly = 0.0 * s + m * coef[m - 1]
    for i in range(m - 2, -1, -1):
        poly = poly * s + coef[i]
        dpoly = dpoly * s + (i + 1) * coef[i]
    return poly * s, dpoly


def _asphere_implicit(ops, x1, y1, p1, u, dx, dy, dz, c, bk, coef, s_max):
    """Evaluate the sag's implicit residual at ``p1 + u d``, its derivative, the normal's factors.

    With ``zc = z - P(r²)`` the conic's part, ``H = c r² + bk zc² - 2 zc`` (``bk = c (1 +
    k)``) vanishes on the surface; on its vertex branch ``R = 1 - bk zc = sqrt(1 - (1 + k)
    c² r²) > 0`` and ``z - sag ≈ -H / (2 R)``. Returns ``(H, H' / 2, R, G, valid)`` with
    ``H'`` the derivative along the ray and ``(G x, G y, -R)`` the (unnormalised) normal
    (``dz/dr = (G / R) r``); no square root and no division. Beyond ``s_max`` the
    values are those of ``s = 0`` and ``valid`` is False.
    """
    px, py = x1 + u * dx, y1 + u * dy
    s = px * px + py * py
    valid = s <= s_max
    s = ops.where(valid, s, 0.0)
    rd = px * dx + py * dy
    pp, dp = _asphere_poly(ops, s, coef)
    zc = p1 + u * dz - pp
    r = 1.0 - bk * zc
    h = c * s + (bk * zc - 2.0) * zc
    hp = c * rd - (dz - 2.0 * dp * rd) * r
    return h, hp, r, c + 2.0 * dp * r, valid


def _asphere_start(c, kk, coef, semi):
    """Return the start conic ``(c0, b0)`` of :func:`_quadric_root` for a surface (floats).

    Vertex curvature ``c0 = c + 2 A2``; a pure conic keeps its own (``b0 = c (1 + k)``:
    the start is the root). With higher terms ``b0`` puts the conic through the sag at
    ``_START_FIT`` semi-diameters (a start closer to the root over the whole aperture),
    kept where that conic reaches past the semi-diameter (else the vertex conic's).
    The fused kernel compiles this same function.
    """
    c0 = c + 2.0 * coef[0]
    b0 = c0 * (1.0 + kk)
    high = False
    for i in range(1, len(coef)):
        high = high or coef[i] != 0.0
    if not high or c0 == 0.0:
        return c0, b0
    s = (_START_FIT * semi) ** 2
    arg = 1.0 - (1.0 + kk) * c * c * s
    if not arg > 0.0:
        return c0, b0
    poly = 0.0
    for i in range(len(coef) - 1, -1, -1):
        poly = poly * s + coef[i]
    zm = c * s / (1.0 + math.sqrt(arg)) + poly * s
    if zm * zm == 0.0:
        return c0, b0
    bf = (2.0 * zm - c0 * s) / (zm * zm)
    if not math.isfinite(bf):
        return c0, b0
    # the conic must reach 1.05 semi-diameters (where it closes the start is the plane):
    # else the nearest conic toward the fit that does
    reach = c0 * c0 * (1.05 * semi) ** 2
    if reach == 0.0:
        return c0, b0
    lim = 0.96 / reach  # b0 / c0 at most this
    if bf / c0 <= lim:
        return c0, bf
    if b0 / c0 < lim:
        return c0, lim * c0
    return c0, b0


def _asphere_hit(ops, x, y, pz, dx, dy, dz, c, kk, coef, semi, alive):
    """Where rays meet a conic or even asphere: the root of ``F(t) = p_z + t d_z - sag(r(t))``.

    Starts at the root on the start conic of :func:`_asphere_start` (vertex curvature
    ``c + 2 A2``; the surface itself for a pure conic, so that the start is the root), or
    the vertex plane where that is missed, and re-bases the ray there. Then ``NEWTON_PLAIN_STEPS`` plain Newton steps on the implicit
    residual ``H`` of :func:`_asphere_implicit` (no square root, one division a step;
    each step at most one semi-diameter; an iterate beyond the search radius halves
    back toward the start). Converged where ``|H| <= NEWTON_TOL_MM R`` (``|F| <=
    NEWTON_TOL_MM / 2`` to first order, in float64; a few ulps of the aperture in
    float32) on the vertex branch ``R > 0``. Rays not converged by then start again
    with the safeguarded iteration on ``F`` (:func:`_asphere_guarded`). The fused kernel
    runs the same steps.

    Returns
    -------
    x, y, zl : arrays
        The hit (``zl`` from the vertex), or the inputs where there is none.
    G, R : arrays
        The normal is ``(G x, G y, -R)`` normalised (slope ``dz/dr = (G / R) r``); 0 and
        1 where there is no hit.
    hit : bool array
        False where no root was found (or it lies behind the ray): MISSED.
    """
    c0, b0 = _asphere_start(c, kk, coef, semi)
    t0, hit0 = _quadric_root(ops, x, y, pz, dx, dy, dz, c0, b0)
    flat = dz != 0
    t_plane = ops.where(flat, -pz / ops.where(flat, dz, 1.0), 0.0 * pz)
    t0 = ops.where(hit0, t0, t_plane)
    x1, y1, p1 = x + t0 * dx, y + t0 * dy, pz + t0 * dz
    eps = float(ops.xp.finfo(x.dtype).eps)
    tol = max(NEWTON_TOL_MM, 64.0 * eps * max(1.0, semi))
    s_max = (_SEARCH_FACTOR * semi) ** 2
    bk = c * (1.0 + kk)
    u = 0.0 * p1
    for _ in range(NEWTON_PLAIN_STEPS):
        h, hp, _r, _g, valid = _asphere_implicit(ops, x1, y1, p1, u, dx, dy, dz, c, bk, coef, s_max)
        step = ops.where(valid & (hp != 0), -0.5 * h / ops.where(hp != 0, hp, 1.0), 0.0 * h)
        u = ops.where(valid, u + ops.clip(step, -semi, semi), 0.5 * u)
    h, _hp, r, g, valid = _asphere_implicit(ops, x1, y1, p1, u, dx, dy, dz, c, bk, coef, s_max)
    conv = valid & (r > 0) & (ops.xp.abs(h) <= tol * r)
    done = conv | ~alive
    if not bool(ops.xp.all(done)):
        u2, g2, conv2 = _asphere_guarded(
            ops, x1, y1, p1, dx, dy, dz, c, kk, coef, semi, tol, s_max, done
        )
        u = ops.where(conv, u, u2)
        g = ops.where(conv, g, g2)
        r = ops.where(conv, r, 1.0 + 0.0 * r)
        conv = conv | conv2
    hit = conv & (t0 + u >= -_AHEAD_MM)
    x_new = ops.where(hit, x1 + u * dx, x)
    y_new = ops.where(hit, y1 + u * dy, y)
    zl = ops.where(hit, p1 + u * dz, pz)
    return x_new, y_new, zl, ops.where(hit, g, 0.0 * g), ops.where(hit, r, 1.0 + 0.0 * r), hit


def _asphere_guarded(ops, x1, y1, p1, dx, dy, dz, c, kk, coef, semi, tol, s_max, done):
    """Run the safeguarded Newton iteration from the start point (u = 0): ``(u, g, conv)``.

    A step is at most one semi-diameter; once iterates with ``F < 0`` and ``F > 0``
    are known, a step that leaves their bracket bisects it; an iterate where the sag
    is undefined (or beyond ``_SEARCH_FACTOR`` semi-diameters) steps half way back
    to the last valid one (or bisects the bracket). At most ``NEWTON_MAX_ITER``
    steps; ``done`` marks lanes whose result is not needed.
    """
    zero = 0.0 * p1
    u, u_ok, t_neg, t_pos = zero, zero, zero, zero
    has_neg = has_pos = conv = zero != zero
    g = zero
    for it in range(NEWTON_MAX_ITER + 1):
        px, py = x1 + u * dx, y1 + u * dy
        sag, g, valid = _asphere_terms(ops, px * px + py * py, c, kk, coef, s_max)
        f = p1 + u * dz - sag
        conv = conv | (valid & (ops.xp.abs(f) <= tol))
        if it == NEWTON_MAX_ITER or bool(ops.xp.all(conv | done)):
            break
        fp = dz - g * (px * dx + py * dy)
        has_neg = has_neg | (valid & (f < 0))
        has_pos = has_pos | (valid & (f > 0))
        t_neg = ops.where(valid & (f < 0), u, t_neg)
        t_pos = ops.where(valid & (f > 0), u, t_pos)
        step = ops.where(fp != 0, -f / ops.where(fp != 0, fp, 1.0), 0.0 * f)
        un = u + ops.clip(step, -semi, semi)
        both = has_neg & has_pos
        mid = 0.5 * (t_neg + t_pos)
        lo = ops.xp.minimum(t_neg, t_pos)
        hi = ops.xp.maximum(t_neg, t_pos)
        un = ops.where(both & ((un <= lo) | (un >= hi)), mid, un)
        un = ops.where(valid, un, ops.where(both, mid, 0.5 * (u + u_ok)))
        u_ok = ops.where(valid, u, u_ok)
        u = ops.where(conv, u, un)
    return u, g, conv
