"""A fused CPU kernel of the tracer (numba), for speed; numpy stays the reference.

The kernel runs the same arithmetic as :func:`camval.trace.tracer.trace_rays`. Rays
go in blocks of ``_BLOCK_RAYS`` (in parallel on numba's threads); each block runs
through every surface as a few short branch-free loops over the block's rays (a
sphere: the intersection, then the refraction; an asphere: its start, each Newton
step, the check, the normal (:mod:`camval.trace.fused_asphere`), the refraction), so
the compiler vectorises them (4 float64 lanes, AVX2 width: LLVM's choice on this
CPU), the core keeps many rays in flight instead of waiting on one ray's chain of
operations, and the block's state and its scratch rows stay in cache. No fused
multiply-add (fastmath off): live rays agree with the numpy path bit for bit. numba
is an optional extra (``pip install 'camval[fast]'``); without it
:func:`fused_available` is False and callers use the numpy path.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from camval.trace.fused_asphere import (
    _asphere_begin,
    _asphere_check,
    _asphere_guarded,
    _asphere_limits,
    _asphere_newton,
    _asphere_plain,
    _asphere_point,
)
from camval.trace.tracer import (
    _AHEAD_MM,
    ALIVE,
    CLIPPED,
    MISSED,
    NEWTON_PLAIN_STEPS,
    TIR,
    LensGeometry,
    TraceResult,
    _asphere_start,
)

__all__ = [
    "fused_available",
    "surface_step",
    "surface_step_any",
    "trace_block",
    "trace_rays_fused",
]

surface_step = None  # the compiled one-surface step (spheres), shared with the render kernel
surface_step_any = None  # the same for any surface (sphere, conic or even asphere)
# The Newton constants and the start conic (_asphere_start) come from camval.trace.tracer,
# the asphere's Newton steps from camval.trace.fused_asphere; they are compiled into the
# cached kernel, and numba re-checks only this file, so its cache is dropped when one of
# those files is newer (camval.jitcache, below).

try:
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

if numba is not None:
    from pathlib import Path

    from camval.jitcache import drop_stale_kernels

    # the kernels compile in tracer.py's Newton constants and start conic, and the
    # asphere's Newton steps of fused_asphere.py
    drop_stale_kernels(
        __file__, [Path(__file__).with_name(name) for name in ("tracer.py", "fused_asphere.py")]
    )


def fused_available() -> bool:
    """Return True when numba is installed and the fused kernel can run."""
    return numba is not None


def _sphere_hit(x, y, z, dx, dy, dz, zk, c):  # pragma: no cover - compiled
    """Where a ray meets a sphere (or plane), branch-free: ``(ok, x, y, zl)``.

    Both roots in the stable form, the nearest ahead on the vertex cap (``zl`` from the
    vertex; the ray's own point where ``ok`` is False). The numpy tracer's arithmetic.
    """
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
    return ok, x + t * dx, y + t * dy, pz + t * dz


def _refract(ok, x, y, zl, nx, ny, nz, dx, dy, dz, zk, semi, eta, skip):  # pragma: no cover
    """Clip at ``semi`` and refract at a hit ``(x, y, zl)`` with unit normal ``(nx, ny, nz)``.

    Returns what :func:`_surface` returns. ``ok``: the ray met the surface.
    """
    inside = x * x + y * y <= semi * semi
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


def _sphere_refract(ok, x, y, zl, dx, dy, dz, zk, c, semi, eta, skip):  # pragma: no cover
    """Clip and refract at a sphere's hit ``(x, y, zl)``: what :func:`_surface` returns."""
    # Snell's law with the unit normal (c x, c y, c z - 1)
    return _refract(ok, x, y, zl, c * x, c * y, c * zl - 1.0, dx, dy, dz, zk, semi, eta, skip)


def _surface(x, y, z, dx, dy, dz, zk, c, semi, eta, skip):  # pragma: no cover - compiled
    """One surface: intersect, clip, refract; branch-free, so loops over it vectorise.

    Returns ``(status, x, y, z, dx, dy, dz, cos_i, cos_t)`` with the state after the
    surface (meaningful where status is ALIVE) and the cosines of incidence and
    refraction (for Fresnel). The same arithmetic as the numpy tracer.
    """
    ok, x, y, zl = _sphere_hit(x, y, z, dx, dy, dz, zk, c)
    return _sphere_refract(ok, x, y, zl, dx, dy, dz, zk, c, semi, eta, skip)


def _asphere_finish(
    x, y, z, dx, dy, dz, zk, semi, eta, skip, t0, x1, y1, p1, u, g, r, conv
):  # pragma: no cover - compiled
    """Clip and refract at the hit found by the Newton steps; what :func:`_surface` returns."""
    ok, xn, yn, zl, nx, ny, nz = _asphere_point(
        x, y, z, dx, dy, dz, zk, t0, x1, y1, p1, u, g, r, conv
    )
    return _refract(ok, xn, yn, zl, nx, ny, nz, dx, dy, dz, zk, semi, eta, skip)


def _surface_asphere(
    x, y, z, dx, dy, dz, zk, c, kk, coef, semi, eta, skip
):  # pragma: no cover - compiled
    """One conic or even-asphere surface, one ray: the tracer's Newton steps, clip, refract.

    Same steps, safeguards and tolerance as :func:`camval.trace.tracer._asphere_hit`
    (float64), with the sag's exact normal. Returns what :func:`_surface` returns.
    """
    c0, b0 = _start(c, kk, coef, semi)
    t0, x1, y1, p1, u, g, r, conv = _asphere_plain(
        x, y, z, dx, dy, dz, zk, c, kk, coef, semi, c0, b0
    )
    if not conv:
        u, g, conv = _asphere_guarded(x1, y1, p1, dx, dy, dz, c, kk, coef, semi)
        r = 1.0
    return _asphere_finish(x, y, z, dx, dy, dz, zk, semi, eta, skip, t0, x1, y1, p1, u, g, r, conv)


_jit = None if numba is None else numba.njit(inline="always", error_model="numpy")
if numba is not None:
    _sphere_hit = _jit(_sphere_hit)
    _refract = _jit(_refract)
    _sphere_refract = _jit(_sphere_refract)
_step = None if numba is None else _jit(_surface)
surface_step = _step
if numba is not None:
    _start = _jit(_asphere_start)
    _asphere_finish = _jit(_asphere_finish)
    _step_asphere = _jit(_surface_asphere)
else:  # pragma: no cover - exercised where numba is absent
    _step_asphere = None


def _surface_any(
    x, y, z, dx, dy, dz, zk, c, semi, eta, skip, asph, kk, coef
):  # pragma: no cover - compiled
    """One surface of any kind: the sphere step, or the asphere step where ``asph``."""
    if asph:
        return _step_asphere(x, y, z, dx, dy, dz, zk, c, kk, coef, semi, eta, skip)
    return _step(x, y, z, dx, dy, dz, zk, c, semi, eta, skip)


surface_step_any = None if numba is None else _jit(_surface_any)


def _asphere_steps(state, surface, coef):  # pragma: no cover - compiled
    """Start every ray and run its plain Newton steps and check (in :func:`_asphere_pass`).

    ``state``, ``surface`` as there. Fills ``work`` rows 0-6 with ``(t0, x1, y1, p1,
    u, G, R)`` of :func:`_asphere_plain` and ``redo`` with whether the ray converged:
    one loop over the rays a step (each step of a ray depends on the one before).
    """
    x, y, z, dx, dy, dz, _st, _died, redo, _flags, work = state
    zk, c, kk, semi, _eta, _sk, c0, b0, _ordk = surface
    n = x.shape[0]
    t0a, x1a, y1a, p1a, ua = work[0], work[1], work[2], work[3], work[4]
    bk, s_max, tol = _asphere_limits(c, kk, semi)
    for i in range(n):
        t0a[i], x1a[i], y1a[i], p1a[i] = _asphere_begin(
            x[i], y[i], z[i], dx[i], dy[i], dz[i], zk, c0, b0
        )
        ua[i] = 0.0
    for _ in range(NEWTON_PLAIN_STEPS):
        for i in range(n):
            ua[i] = _asphere_newton(
                x1a[i], y1a[i], p1a[i], ua[i], dx[i], dy[i], dz[i], c, bk, coef, s_max, semi
            )
    ga, ra = work[5], work[6]
    for i in range(n):
        ga[i], ra[i], redo[i] = _asphere_check(
            x1a[i], y1a[i], p1a[i], ua[i], dx[i], dy[i], dz[i], c, bk, coef, s_max, tol
        )


def _asphere_hits(state, zk):  # pragma: no cover - compiled
    """Find every ray's hit and unit normal after the plain steps (in :func:`_asphere_pass`).

    From ``work`` rows 0-6 and ``redo`` (:func:`_asphere_steps`): ``flags`` (a hit)
    and rows 7-12, the hit ``(x, y, zl)`` and its normal (:func:`_asphere_point`;
    rows of their own: no aliasing). ``zk``: the surface's vertex.
    """
    x, y, z, dx, dy, dz, _st, _died, redo, flags, work = state
    t0a, x1a, y1a, p1a, ua, ga, ra = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    hx, hy, hz, nx, ny, nz = work[7], work[8], work[9], work[10], work[11], work[12]
    for i in range(x.shape[0]):
        flags[i], hx[i], hy[i], hz[i], nx[i], ny[i], nz[i] = _asphere_point(
            x[i],
            y[i],
            z[i],
            dx[i],
            dy[i],
            dz[i],
            zk,
            t0a[i],
            x1a[i],
            y1a[i],
            p1a[i],
            ua[i],
            ga[i],
            ra[i],
            redo[i],
        )


def _asphere_redo(state, surface, full):  # pragma: no cover - compiled
    """Trace again, one by one, the rays marked in ``redo`` (in :func:`_asphere_pass`).

    Those the plain steps left unconverged: each from its start with all 10
    coefficients ``full``, through the plain steps and the safeguarded iteration
    (:func:`_asphere_guarded`), then clipped and refracted, as
    :func:`_surface_asphere` traces a ray.
    """
    x, y, z, dx, dy, dz, st, died, redo, _flags, _work = state
    zk, c, kk, semi, eta, sk, c0, b0, ordk = surface
    for i in range(x.shape[0]):
        if not redo[i]:
            continue
        t0, x1, y1, p1, u, g, r, cv = _asphere_plain(
            x[i], y[i], z[i], dx[i], dy[i], dz[i], zk, c, kk, full, semi, c0, b0
        )
        u, g, cv = _asphere_guarded(x1, y1, p1, dx[i], dy[i], dz[i], c, kk, full, semi)
        r = 1.0
        new, xi, yi, zi, dxi, dyi, dzi, _, _ = _asphere_finish(
            x[i],
            y[i],
            z[i],
            dx[i],
            dy[i],
            dz[i],
            zk,
            semi,
            eta,
            sk,
            t0,
            x1,
            y1,
            p1,
            u,
            g,
            r,
            cv,
        )
        x[i], y[i], z[i] = xi, yi, zi
        if new == ALIVE:
            dx[i], dy[i], dz[i] = dxi, dyi, dzi
        else:
            st[i] = new
            died[i] = ordk


# Passes over the block's rays (loops), compiled each as a function of its own like
# _asphere_pass, not inlined: numba's inlining of whole loops into _asphere_pass (for
# each of its three coefficient tuples) made the tracer kernel's first compile 40 %
# slower. The per-ray device functions inside their loops stay inlined (the loops
# vectorise only so).
if numba is not None:
    _asphere_steps = numba.njit(error_model="numpy")(_asphere_steps)
    _asphere_hits = numba.njit(error_model="numpy")(_asphere_hits)
    _asphere_redo = numba.njit(error_model="numpy")(_asphere_redo)


def _asphere_pass(state, surface, coef, full):  # pragma: no cover - compiled
    """One conic or asphere surface for all rays (in :func:`_surfaces`).

    ``state``: the block's ``(x, y, z, dx, dy, dz, status, died, redo, flags, work)``;
    ``surface``: ``(z_k, c, k, semi, eta, skip, c0, b0, order)``.

    The plain Newton steps, clip and refract for every ray (branch-free, so it
    vectorises; ``coef`` cut after the surface's last term, for a shorter Horner form),
    then the safeguarded iteration for the few rays the plain steps left unconverged
    (``full``: all 10 coefficients). The plain steps run as one loop over the rays per
    step, the state kept in ``work`` (13, n): each step of a ray depends on the one
    before, so a loop that ran all steps of one ray at a time waited on that chain;
    short loops over independent rays keep the core's units busy. The same arithmetic
    as :func:`_surface_asphere`, ray for ray (the same bits).
    """
    x, y, z, dx, dy, dz, st, died, redo, flags, work = state
    zk, _c, _kk, semi, eta, sk, _c0, _b0, ordk = surface
    _asphere_steps(state, surface, coef)
    _asphere_hits(state, zk)
    hx, hy, hz, nx, ny, nz = work[7], work[8], work[9], work[10], work[11], work[12]
    for i in range(x.shape[0]):  # clip and refract the converged rays
        alive = st[i] == ALIVE
        cv = redo[i]
        new, xi, yi, zi, dxi, dyi, dzi, _, _ = _refract(
            flags[i],
            hx[i],
            hy[i],
            hz[i],
            nx[i],
            ny[i],
            nz[i],
            dx[i],
            dy[i],
            dz[i],
            zk,
            semi,
            eta,
            sk,
        )
        redo[i] = alive and not cv
        upd = alive and cv
        live = upd and new == ALIVE
        x[i] = xi if upd else x[i]
        y[i] = yi if upd else y[i]
        z[i] = zi if upd else z[i]
        dx[i] = dxi if live else dx[i]
        dy[i] = dyi if live else dy[i]
        dz[i] = dzi if live else dz[i]
        st[i] = new if upd else st[i]
        died[i] = ordk if (upd and new != ALIVE) else died[i]
    _asphere_redo(state, surface, full)


if numba is not None:
    _asphere_pass = numba.njit(error_model="numpy")(_asphere_pass)


def _sphere_pass(state, surface):  # pragma: no cover - compiled
    """One spherical (or plane) surface for all rays (in :func:`_surfaces`).

    ``state`` as in :func:`_asphere_pass`; ``surface``: ``(z_k, c, semi, eta, skip,
    order)``. Two loops, the intersection, then the refraction (the hit kept in
    ``work``): each ray's chain of dependent operations is long, short loops over
    independent rays keep more of them in flight (the same arithmetic, the same bits).
    """
    x, y, z, dx, dy, dz, st, died, _redo, flags, work = state
    zk, c, semi, eta, sk, ordk = surface
    n = x.shape[0]
    xa, ya, za = work[0], work[1], work[2]
    for i in range(n):
        flags[i], xa[i], ya[i], za[i] = _sphere_hit(x[i], y[i], z[i], dx[i], dy[i], dz[i], zk, c)
    for i in range(n):
        alive = st[i] == ALIVE
        new, xi, yi, zi, dxi, dyi, dzi, _, _ = _sphere_refract(
            flags[i], xa[i], ya[i], za[i], dx[i], dy[i], dz[i], zk, c, semi, eta, sk
        )
        live = alive and new == ALIVE
        x[i] = xi if alive else x[i]
        y[i] = yi if alive else y[i]
        z[i] = zi if alive else z[i]
        dx[i] = dxi if live else dx[i]
        dy[i] = dyi if live else dy[i]
        dz[i] = dzi if live else dz[i]
        st[i] = new if alive else st[i]
        died[i] = ordk if (alive and new != ALIVE) else died[i]


if numba is not None:
    _sphere_pass = _jit(_sphere_pass)


def _surfaces(
    x, y, z, dx, dy, dz, st, died, redo, flags, work, lens
):  # pragma: no cover - compiled
    # Surfaces outside, rays inside, branch-free selects: the inner loops vectorise.
    # A spherical surface takes two loops (_sphere_pass), an aspheric one its own
    # (Newton) loops (_asphere_pass). redo, flags (n,) and work (_scratch_rows, >= n;
    # rows are read up to n): scratch from the caller, nothing allocated per block.
    # lens: (zs, cs, semis, etas, skip, order, to_z, asph, kks, coefs), in tracing order.
    zs, cs, semis, etas, skip, order, to_z, asph, kks, coefs = lens
    n = x.shape[0]
    state = (x, y, z, dx, dy, dz, st, died, redo, flags, work)
    for k in range(zs.shape[0]):
        zk, c, semi, eta, sk = zs[k], cs[k], semis[k], etas[k], skip[k]
        if not asph[k]:
            _sphere_pass(state, (zk, c, semi, eta, sk, order[k]))
            continue
        # two passes (_asphere_pass): the plain Newton steps for every ray, then the
        # safeguarded iteration for the few rays they left unconverged
        kk = kks[k]
        full = (
            coefs[k, 0],
            coefs[k, 1],
            coefs[k, 2],
            coefs[k, 3],
            coefs[k, 4],
            coefs[k, 5],
            coefs[k, 6],
            coefs[k, 7],
            coefs[k, 8],
            coefs[k, 9],
        )
        c0, b0 = _start(c, kk, full, semi)
        surface = (zk, c, kk, semi, eta, sk, c0, b0, order[k])
        # the plain pass with the Horner form cut to the surface's last nonzero term
        # (a shorter tuple: the same bits, fewer operations)
        m = 10
        while m > 1 and coefs[k, m - 1] == 0.0:
            m -= 1
        if m <= 4:
            short4 = (coefs[k, 0], coefs[k, 1], coefs[k, 2], coefs[k, 3])
            _asphere_pass(state, surface, short4, full)
        elif m <= 6:
            short6 = (
                coefs[k, 0],
                coefs[k, 1],
                coefs[k, 2],
                coefs[k, 3],
                coefs[k, 4],
                coefs[k, 5],
            )
            _asphere_pass(state, surface, short6, full)
        else:
            _asphere_pass(state, surface, full, full)
    if not math.isnan(to_z):
        for i in range(n):
            ok = st[i] == ALIVE and dz[i] != 0.0
            t = (to_z - z[i]) / (dz[i] if dz[i] != 0.0 else 1.0) if ok else 0.0
            x[i] += t * dx[i]
            y[i] += t * dy[i]
            z[i] += t * dz[i]


# Rays are traced in blocks, each through every surface while its state stays in
# the core's cache (6 float64 and 2 int8 a ray, and the scratch of _surfaces, up to 13
# float64 and 2 bool: 640 KB for 4096 rays, within L2), instead of streaming all rays
# from memory once per surface. Each of numba's threads takes an equal run of blocks
# and allocates its buffers once; the blocks read and write the (N, 3) arrays
# themselves, so no serial copy into and out of separate coordinate arrays is left
# outside. Each ray's arithmetic is unchanged (the same bits).
_BLOCK_RAYS = 4096


def _scratch_rows(lens):  # pragma: no cover - compiled
    """Rows of scratch :func:`_surfaces` needs: 13 with an aspheric surface, else 3."""
    return 13 if lens[7].any() else 3


def _kernel(x, y, z, dx, dy, dz, st, died, lens):  # pragma: no cover - compiled
    """Trace rays (structure of arrays, in place) through every surface, serially.

    In blocks of ``_BLOCK_RAYS`` (:func:`_surfaces`), the scratch allocated once.
    """
    n = x.shape[0]
    m = min(n, _BLOCK_RAYS)
    work = np.empty((_scratch_rows(lens), m))
    redo, flags = np.zeros(m, np.bool_), np.zeros(m, np.bool_)
    for lo in range(0, n, _BLOCK_RAYS):
        hi = min(n, lo + _BLOCK_RAYS)
        _surf(
            x[lo:hi],
            y[lo:hi],
            z[lo:hi],
            dx[lo:hi],
            dy[lo:hi],
            dz[lo:hi],
            st[lo:hi],
            died[lo:hi],
            redo[: hi - lo],
            flags[: hi - lo],
            work,
            lens,
        )


def _kernel_blocks(o, d, out_o, out_d, st, died, lens, runs):  # pragma: no cover - compiled
    # runs: how many equal runs of blocks (one a thread)
    n = o.shape[0]
    blocks = (n + _BLOCK_RAYS - 1) // _BLOCK_RAYS
    for r in numba.prange(runs):
        buf = np.empty((6, _BLOCK_RAYS))
        redo, flags, work = (
            np.zeros(_BLOCK_RAYS, np.bool_),
            np.zeros(_BLOCK_RAYS, np.bool_),
            np.empty((_scratch_rows(lens), _BLOCK_RAYS)),
        )
        for b in range(r * blocks // runs, (r + 1) * blocks // runs):
            lo = b * _BLOCK_RAYS
            hi = min(n, lo + _BLOCK_RAYS)
            m = hi - lo
            x, y, z = buf[0, :m], buf[1, :m], buf[2, :m]
            dx, dy, dz = buf[3, :m], buf[4, :m], buf[5, :m]
            for i in range(m):
                x[i], y[i], z[i] = o[lo + i, 0], o[lo + i, 1], o[lo + i, 2]
                dx[i], dy[i], dz[i] = d[lo + i, 0], d[lo + i, 1], d[lo + i, 2]
            _surf(
                x,
                y,
                z,
                dx,
                dy,
                dz,
                st[lo:hi],
                died[lo:hi],
                redo[:m],
                flags[:m],
                work,
                lens,
            )
            for i in range(m):
                out_o[lo + i, 0], out_o[lo + i, 1], out_o[lo + i, 2] = x[i], y[i], z[i]
                out_d[lo + i, 0], out_d[lo + i, 1], out_d[lo + i, 2] = dx[i], dy[i], dz[i]


_scratch_rows = None if numba is None else _jit(_scratch_rows)
_surf = None if numba is None else numba.njit(fastmath=False, error_model="numpy")(_surfaces)
_block = None if numba is None else numba.njit(fastmath=False, error_model="numpy")(_kernel)
# one block of rays through every surface, serially: the render kernel's tracer
trace_block = _block
_compiled = (
    None
    if numba is None
    else numba.njit(parallel=True, cache=True, fastmath=False, error_model="numpy")(_kernel_blocks)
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
    status = np.zeros(len(o), np.int8)
    died = np.full(len(o), -1, np.int8)
    to_z = math.nan if to_z_mm is None else float(to_z_mm)
    skip = np.array([geometry.same_medium[k] for k in order])
    asph, conic, coefs = geometry.asphere_arrays(order)
    out_o, out_d = np.empty_like(o), np.empty_like(d)
    _compiled(
        o,
        d,
        out_o,
        out_d,
        status,
        died,
        (zs, cs, semis, etas, skip, np.array(order, np.int8), to_z, asph, conic, coefs),
        max(1, min(numba.get_num_threads(), -(-len(o) // _BLOCK_RAYS))),
    )
    return TraceResult(
        origin=out_o.reshape(*shape, 3),
        direction=out_d.reshape(*shape, 3),
        alive=(status == ALIVE).reshape(shape),
        status=status.reshape(shape),
        surface=died.reshape(shape),
    )
