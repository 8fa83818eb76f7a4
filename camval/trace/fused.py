"""A fused CPU kernel of the tracer (numba), for speed; numpy stays the reference.

The kernel runs the same arithmetic as :func:`camval.trace.tracer.trace_rays`, in
one compiled pass per surface whose inner loop over rays is branch-free, so the
compiler vectorises it and no temporaries are written between operations. numba is an optional extra (``pip install 'camval[fast]'``); without it
:func:`fused_available` is False and callers use the numpy path. A test checks
that both paths agree to 1e-12 mm.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from camval.trace.tracer import _AHEAD_MM, ALIVE, CLIPPED, MISSED, TIR, LensGeometry, TraceResult

__all__ = ["fused_available", "surface_step", "trace_rays_fused"]

surface_step = None  # the compiled one-surface step, shared with the render kernel

try:
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None


def fused_available() -> bool:
    """Return True when numba is installed and the fused kernel can run."""
    return numba is not None


def _surface(x, y, z, dx, dy, dz, zk, c, semi, eta, skip):  # pragma: no cover - compiled
    """One surface: intersect, clip, refract; branch-free, so loops over it vectorise.

    Returns ``(status, x, y, z, dx, dy, dz, cos_i, cos_t)`` with the state after the
    surface (meaningful where status is ALIVE) and the cosines of incidence and
    refraction (for Fresnel). The same arithmetic as the numpy tracer.
    """
    # both roots in the stable form; the nearest ahead on the vertex cap
    pz = z - zk
    if c == 0.0:
        ok = dz != 0.0
        t = -pz / (dz if ok else 1.0)
        ok = ok and t >= -_AHEAD_MM
    else:
        b = c * (x * dx + y * dy + pz * dz) - dz
        cc = c * (x * x + y * y + pz * pz) - 2.0 * pz
        disc = b * b - c * cc
        q = -b - math.copysign(math.sqrt(max(disc, 0.0)), b)
        t1 = cc / (q if q != 0.0 else 1.0)
        t2 = q / c
        ok1 = disc >= 0.0 and q != 0.0 and t1 >= -_AHEAD_MM and c * (pz + t1 * dz) < 1.0
        ok2 = disc >= 0.0 and t2 >= -_AHEAD_MM and c * (pz + t2 * dz) < 1.0
        t = t1 if (ok1 and (not ok2 or t1 <= t2)) else t2
        ok = ok1 or ok2
    t = t if ok else 0.0
    x += t * dx
    y += t * dy
    zl = pz + t * dz
    inside = x * x + y * y <= semi * semi
    # Snell's law with the unit normal (c x, c y, c z - 1)
    nx, ny, nz = c * x, c * y, c * zl - 1.0
    cosi = -(nx * dx + ny * dy + nz * dz)
    k2 = 1.0 - eta * eta * (1.0 - cosi * cosi)
    cost = math.sqrt(max(k2, 0.0))
    g = eta * cosi - math.copysign(cost, cosi)
    if skip:
        k2, g, eta = 1.0, 0.0, 1.0
    status = (
        ALIVE
        if (ok and inside and k2 >= 0.0)
        else (MISSED if not ok else (CLIPPED if not inside else TIR))
    )
    return (
        status,
        x,
        y,
        zl + zk,
        eta * dx + g * nx,
        eta * dy + g * ny,
        eta * dz + g * nz,
        cosi,
        cost,
    )


_step = None if numba is None else numba.njit(inline="always", error_model="numpy")(_surface)
surface_step = _step


def _kernel(
    x, y, z, dx, dy, dz, st, died, zs, cs, semis, etas, skip, order, to_z
):  # pragma: no cover - compiled
    # Surfaces outside, rays inside, branch-free selects: the inner loop vectorises.
    n = x.shape[0]
    for k in range(zs.shape[0]):
        zk, c, semi, eta, sk = zs[k], cs[k], semis[k], etas[k], skip[k]
        for i in range(n):
            alive = st[i] == ALIVE
            new, xi, yi, zi, dxi, dyi, dzi, _, _ = _step(
                x[i], y[i], z[i], dx[i], dy[i], dz[i], zk, c, semi, eta, sk
            )
            live = alive and new == ALIVE
            x[i] = xi if alive else x[i]
            y[i] = yi if alive else y[i]
            z[i] = zi if alive else z[i]
            dx[i] = dxi if live else dx[i]
            dy[i] = dyi if live else dy[i]
            dz[i] = dzi if live else dz[i]
            st[i] = new if alive else st[i]
            died[i] = order[k] if (alive and new != ALIVE) else died[i]
    if not math.isnan(to_z):
        for i in range(n):
            ok = st[i] == ALIVE and dz[i] != 0.0
            t = (to_z - z[i]) / (dz[i] if dz[i] != 0.0 else 1.0) if ok else 0.0
            x[i] += t * dx[i]
            y[i] += t * dy[i]
            z[i] += t * dz[i]


_compiled = (
    None if numba is None else numba.njit(cache=True, fastmath=False, error_model="numpy")(_kernel)
)


def trace_rays_fused(
    geometry: LensGeometry,
    origin: np.ndarray,
    direction: np.ndarray,
    *,
    wavelength_nm: float,
    toward: Literal["film", "scene"] = "film",
    to_z_mm: float | None = None,
) -> TraceResult:
    """Trace rays through every surface with the fused kernel (numpy float64 in and out).

    Same parameters and result as :func:`camval.trace.tracer.trace_rays`; live
    rays agree bit for bit with the numpy path (dead rays keep the state of the
    last surface they reached).
    """
    if _compiled is None:
        raise ImportError("the fused tracer needs numba: pip install 'camval[fast]'")
    shape = origin.shape[:-1]
    o = np.ascontiguousarray(origin, dtype=np.float64).reshape(-1, 3)
    d = np.ascontiguousarray(direction, dtype=np.float64).reshape(-1, 3)
    n = geometry.indices(wavelength_nm)
    count = len(geometry.vertex_z_mm)
    order = list(range(count)) if toward == "film" else list(range(count - 1, -1, -1))
    zs = np.array([geometry.vertex_z_mm[k] for k in order])
    cs = np.array([geometry.curvature_per_mm[k] for k in order])
    semis = np.array([geometry.semi_diameter_mm[k] for k in order])
    if toward == "film":
        etas = np.array([n[k] / n[k + 1] for k in order])
    else:
        etas = np.array([n[k + 1] / n[k] for k in order])
    x, y, z = (np.ascontiguousarray(o[:, j]) for j in range(3))
    dx, dy, dz = (np.ascontiguousarray(d[:, j]) for j in range(3))
    status = np.zeros(len(o), np.int8)
    died = np.full(len(o), -1, np.int8)
    to_z = math.nan if to_z_mm is None else float(to_z_mm)
    skip = np.array([geometry.same_medium[k] for k in order])
    _compiled(
        x, y, z, dx, dy, dz, status, died, zs, cs, semis, etas, skip, np.array(order, np.int8), to_z
    )
    out_o, out_d = np.stack([x, y, z], -1), np.stack([dx, dy, dz], -1)
    return TraceResult(
        origin=out_o.reshape(*shape, 3),
        direction=out_d.reshape(*shape, 3),
        alive=(status == ALIVE).reshape(shape),
        status=status.reshape(shape),
        surface=died.reshape(shape),
    )
