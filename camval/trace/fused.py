"""A fused CPU kernel of the tracer (numba), for speed; numpy stays the reference.

The kernel runs the same arithmetic as :func:`camval.trace.tracer.trace_rays`. Rays
go in blocks of ``_BLOCK_RAYS`` (in parallel on numba's threads); each block runs
through every surface as a few short branch-free loops over the block's rays (a
sphere: the intersection, then the refraction; an asphere: its start, each Newton
step, the check, the normal, the refraction), so the compiler vectorises them (4
float64 lanes, AVX2 width: LLVM's choice on this CPU), the core keeps many rays in
flight instead of waiting on one ray's chain of operations, and the block's state
and its scratch rows stay in cache. No fused multiply-add (fastmath off):
live rays agree with the numpy path bit for bit. numba is an optional extra (``pip
install 'camval[fast]'``); without it :func:`fused_available` is False and callers
use the numpy path.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from camval.trace.tracer import (
    _AHEAD_MM,
    _SEARCH_FACTOR,
    ALIVE,
    CLIPPED,
    MISSED,
    NEWTON_MAX_ITER,
    NEWTON_PLAIN_STEPS,
    NEWTON_TOL_MM,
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
_EPS64 = float(np.finfo(np.float64).eps)
# The Newton constants and the start conic (_asphere_start) come from camval.trace.tracer
# and are compiled into the cached kernel; numba re-checks only this file, so its cache
# is dropped when tracer.py is newer (camval.jitcache, below).

try:
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

if numba is not None:
    from pathlib import Path

    from camval.jitcache import drop_stale_kernels

    # the kernels compile in tracer.py's Newton constants and start conic
    drop_stale_kernels(__file__, [Path(__file__).with_name("tracer.py")])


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


def _asphere_terms(s, c, kk, coef, s_max):  # pragma: no cover - compiled
    """Sag, slope factor g (dz/dr = g r) and validity at s = r² (as in the tracer).

    All 10 coefficients in Horner form (:func:`_asphere_poly`, written out so that the
    ray loop around it vectorises; zero terms change no bit of the result).
    """
    arg = 1.0 - (1.0 + kk) * c * c * s
    valid = arg > 0.0 and s <= s_max
    s = s if valid else 0.0
    root = math.sqrt(arg if valid else 1.0)
    # coef: a tuple of the 10 coefficients A2 ... A20 (Horner written out there)
    poly_s, dpoly = _asphere_poly(s, coef)
    inv = 1.0 / (root * (1.0 + root))  # one division for 1 / root and 1 / (1 + root)
    return c * s * (inv * root) + poly_s, c * (inv * (1.0 + root)) + 2.0 * dpoly, valid


def _asphere_poly(s, coef):  # pragma: no cover - compiled
    """``P(s) = A2 s + A4 s² + ...`` and ``dP/ds`` (Horner, all 10 terms written out)."""
    poly = (
        (
            (
                (
                    ((((coef[9] * s + coef[8]) * s + coef[7]) * s + coef[6]) * s + coef[5]) * s
                    + coef[4]
                )
                * s
                + coef[3]
            )
            * s
            + coef[2]
        )
        * s
        + coef[1]
    ) * s + coef[0]
    dpoly = (
        (
            (
                (
                    (
                        (
                            ((10.0 * coef[9] * s + 9.0 * coef[8]) * s + 8.0 * coef[7]) * s
                            + 7.0 * coef[6]
                        )
                        * s
                        + 6.0 * coef[5]
                    )
                    * s
                    + 5.0 * coef[4]
                )
                * s
                + 4.0 * coef[3]
            )
            * s
            + 3.0 * coef[2]
        )
        * s
        + 2.0 * coef[1]
    ) * s + coef[0]
    return poly * s, dpoly


def _asphere_poly4(s, coef):  # pragma: no cover - compiled
    """:func:`_asphere_poly` for A2 ... A8 (a 4-tuple): the same bits where the rest are 0."""
    poly = ((coef[3] * s + coef[2]) * s + coef[1]) * s + coef[0]
    dpoly = ((4.0 * coef[3] * s + 3.0 * coef[2]) * s + 2.0 * coef[1]) * s + coef[0]
    return poly * s, dpoly


def _asphere_poly6(s, coef):  # pragma: no cover - compiled
    """:func:`_asphere_poly` for A2 ... A12 (a 6-tuple): the same bits where the rest are 0."""
    poly = ((((coef[5] * s + coef[4]) * s + coef[3]) * s + coef[2]) * s + coef[1]) * s + coef[0]
    dpoly = (
        (((6.0 * coef[5] * s + 5.0 * coef[4]) * s + 4.0 * coef[3]) * s + 3.0 * coef[2]) * s
        + 2.0 * coef[1]
    ) * s + coef[0]
    return poly * s, dpoly


def _quadric_t(x, y, pz, dx, dy, dz, c0, b0):  # pragma: no cover - compiled
    """Nearest root ahead on the vertex branch of ``c0 r² + b0 z² = 2 z`` (the tracer's form)."""
    a = c0 * (dx * dx + dy * dy) + b0 * (dz * dz)
    b = c0 * (x * dx + y * dy) + b0 * (pz * dz) - dz
    cc = c0 * (x * x + y * y) + b0 * (pz * pz) - 2.0 * pz
    disc = b * b - a * cc
    q = -b - math.copysign(math.sqrt(max(disc, 0.0)), b)
    t1 = cc / (q if q != 0.0 else 1.0)
    t2 = q / (a if a != 0.0 else 1.0)
    ok1 = disc >= 0.0 and q != 0.0 and t1 >= -_AHEAD_MM and b0 * (pz + t1 * dz) < 1.0
    ok2 = disc >= 0.0 and a != 0.0 and t2 >= -_AHEAD_MM and b0 * (pz + t2 * dz) < 1.0
    t = t1 if (ok1 and (not ok2 or t1 <= t2)) else t2
    return t, ok1 or ok2


def _asphere_implicit(x1, y1, p1, u, dx, dy, dz, c, bk, coef, s_max):  # pragma: no cover
    """Evaluate the tracer's implicit residual at ``p1 + u d``: ``(H, H' / 2, R, G, valid)``.

    No square root and no division (:func:`camval.trace.tracer._asphere_implicit`).
    """
    px, py = x1 + u * dx, y1 + u * dy
    s = px * px + py * py
    valid = s <= s_max
    s = s if valid else 0.0
    rd = px * dx + py * dy
    pp, dp = _poly_any(s, coef)  # Horner as long as coef
    zc = p1 + u * dz - pp
    r = 1.0 - bk * zc
    h = c * s + (bk * zc - 2.0) * zc
    hp = c * rd - (dz - 2.0 * dp * rd) * r
    return h, hp, r, c + 2.0 * dp * r, valid


def _asphere_begin(x, y, z, dx, dy, dz, zk, c0, b0):  # pragma: no cover - compiled
    """Start of the Newton iteration: ``(t0, x1, y1, p1)``, the ray re-based on the start conic.

    ``(c0, b0)``: the start conic (:func:`camval.trace.tracer._asphere_start`); the
    vertex plane where the ray misses it. ``p1`` is measured from the vertex.
    """
    pz = z - zk
    t0, hit0 = _quadric_t(x, y, pz, dx, dy, dz, c0, b0)
    t_plane = -pz / (dz if dz != 0.0 else 1.0) if dz != 0.0 else 0.0
    t0 = t0 if hit0 else t_plane
    return t0, x + t0 * dx, y + t0 * dy, pz + t0 * dz


def _asphere_newton(x1, y1, p1, u, dx, dy, dz, c, bk, coef, s_max, semi):  # pragma: no cover
    """One plain Newton step on the implicit residual (branch-free): the new offset ``u``."""
    h, hp, _r, _g, valid = _asphere_implicit(x1, y1, p1, u, dx, dy, dz, c, bk, coef, s_max)
    step = (-0.5 * h) / (hp if hp != 0.0 else 1.0) if (valid and hp != 0.0) else 0.0
    return u + min(max(step, -semi), semi) if valid else 0.5 * u


def _asphere_check(x1, y1, p1, u, dx, dy, dz, c, bk, coef, s_max, tol):  # pragma: no cover
    """Return the normal's factors at ``u`` and whether it has converged: ``(G, R, conv)``."""
    h, _hp, r, g, valid = _asphere_implicit(x1, y1, p1, u, dx, dy, dz, c, bk, coef, s_max)
    return g, r, valid and r > 0.0 and abs(h) <= tol * r


def _asphere_limits(c, kk, semi):  # pragma: no cover - compiled
    """``(bk, s_max, tol)`` of a surface: ``c (1 + k)``, the search radius² and the tolerance."""
    tol = max(NEWTON_TOL_MM, 64.0 * _EPS64 * max(1.0, semi))
    return c * (1.0 + kk), (_SEARCH_FACTOR * semi) ** 2, tol


def _asphere_plain(
    x, y, z, dx, dy, dz, zk, c, kk, coef, semi, c0, b0
):  # pragma: no cover - compiled
    """Start point and the plain Newton steps (branch-free), as in the tracer.

    ``(c0, b0)``: the start conic (:func:`camval.trace.tracer._asphere_start`). Returns
    ``(t0, x1, y1, p1, u, G, R, conv)``: the start distance, the re-based ray (``p1``
    from the vertex), the Newton offset from it, the normal's factors there and
    whether it converged.
    """
    t0, x1, y1, p1 = _asphere_begin(x, y, z, dx, dy, dz, zk, c0, b0)
    bk, s_max, tol = _asphere_limits(c, kk, semi)
    u = 0.0
    for _ in range(NEWTON_PLAIN_STEPS):
        u = _asphere_newton(x1, y1, p1, u, dx, dy, dz, c, bk, coef, s_max, semi)
    g, r, conv = _asphere_check(x1, y1, p1, u, dx, dy, dz, c, bk, coef, s_max, tol)
    return t0, x1, y1, p1, u, g, r, conv


def _asphere_guarded(x1, y1, p1, dx, dy, dz, c, kk, coef, semi):  # pragma: no cover - compiled
    """Run the tracer's safeguarded Newton iteration from u = 0, one ray: ``(u, g, conv)``."""
    tol = max(NEWTON_TOL_MM, 64.0 * _EPS64 * max(1.0, semi))
    s_max = (_SEARCH_FACTOR * semi) ** 2
    u = u_ok = t_neg = t_pos = 0.0
    has_neg = has_pos = False
    for it in range(NEWTON_MAX_ITER + 1):
        px, py = x1 + u * dx, y1 + u * dy
        sag, g, valid = _asphere_terms(px * px + py * py, c, kk, coef, s_max)
        f = p1 + u * dz - sag
        if valid and abs(f) <= tol:
            return u, g, True
        if it == NEWTON_MAX_ITER:
            break
        fp = dz - g * (px * dx + py * dy)
        if valid and f < 0.0:
            has_neg, t_neg = True, u
        if valid and f > 0.0:
            has_pos, t_pos = True, u
        step = -f / fp if fp != 0.0 else 0.0
        un = u + min(max(step, -semi), semi)
        both = has_neg and has_pos
        mid = 0.5 * (t_neg + t_pos)
        if both and (un <= min(t_neg, t_pos) or un >= max(t_neg, t_pos)):
            un = mid
        if not valid:
            un = mid if both else 0.5 * (u + u_ok)
        else:
            u_ok = u
        u = un
    return u, 0.0, False


def _asphere_point(x, y, z, dx, dy, dz, zk, t0, x1, y1, p1, u, g, r, conv):  # pragma: no cover
    """Return the hit of the Newton steps and its unit normal: ``(ok, x, y, zl, nx, ny, nz)``.

    The normal is ``(g x, g y, -r)`` normalised (``r = 1`` after the safeguarded pass);
    where there is no hit, the ray's own point (``ok`` False).
    """
    ok = conv and t0 + u >= -_AHEAD_MM
    xn = x1 + u * dx if ok else x
    yn = y1 + u * dy if ok else y
    zl = p1 + u * dz if ok else z - zk
    g = g if ok else 0.0
    r = r if ok else 1.0
    inv = 1.0 / math.sqrt(g * g * (xn * xn + yn * yn) + r * r)
    return ok, xn, yn, zl, g * xn * inv, g * yn * inv, -r * inv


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
    _asphere_terms = _jit(_asphere_terms)
    _asphere_poly = _jit(_asphere_poly)
    _asphere_poly4 = _jit(_asphere_poly4)
    _asphere_poly6 = _jit(_asphere_poly6)
    _quadric_t = _jit(_quadric_t)
    _asphere_implicit = _jit(_asphere_implicit)
    _asphere_begin = _jit(_asphere_begin)
    _asphere_newton = _jit(_asphere_newton)
    _asphere_check = _jit(_asphere_check)
    _asphere_limits = _jit(_asphere_limits)
    _start = _jit(_asphere_start)
    _asphere_plain = _jit(_asphere_plain)
    _asphere_guarded = _jit(_asphere_guarded)
    _asphere_point = _jit(_asphere_point)
    _asphere_finish = _jit(_asphere_finish)
    _step_asphere = _jit(_surface_asphere)
else:  # pragma: no cover - exercised where numba is absent
    _step_asphere = None


def _poly_any(s, coef):  # pragma: no cover - replaced by the overload below
    """Dispatch to the Horner form as long as ``coef`` (compiled code only)."""
    raise NotImplementedError


if numba is not None:
    from numba.core import types as _types
    from numba.extending import overload as _overload

    @_overload(_poly_any, inline="always")
    def _poly_any_impl(s, coef):  # pragma: no cover - compiled
        n = coef.count if isinstance(coef, _types.UniTuple) else 10
        if n == 4:
            return lambda s, coef: _asphere_poly4(s, coef)
        if n == 6:
            return lambda s, coef: _asphere_poly6(s, coef)
        return lambda s, coef: _asphere_poly(s, coef)


def _surface_any(
    x, y, z, dx, dy, dz, zk, c, semi, eta, skip, asph, kk, coef
):  # pragma: no cover - compiled
    """One surface of any kind: the sphere step, or the asphere step where ``asph``."""
    if asph:
        return _step_asphere(x, y, z, dx, dy, dz, zk, c, kk, coef, semi, eta, skip)
    return _step(x, y, z, dx, dy, dz, zk, c, semi, eta, skip)


surface_step_any = None if numba is None else _jit(_surface_any)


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
    zk, c, kk, semi, eta, sk, c0, b0, ordk = surface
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
    hx, hy, hz, nx, ny, nz = work[7], work[8], work[9], work[10], work[11], work[12]
    for i in range(n):
        ga[i], ra[i], redo[i] = _asphere_check(
            x1a[i], y1a[i], p1a[i], ua[i], dx[i], dy[i], dz[i], c, bk, coef, s_max, tol
        )
    for i in range(n):  # the hit and its normal (rows of their own: no aliasing)
        (
            flags[i],
            hx[i],
            hy[i],
            hz[i],
            nx[i],
            ny[i],
            nz[i],
        ) = _asphere_point(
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
    for i in range(n):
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
    for i in range(n):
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


if numba is not None:
    _asphere_pass = numba.njit(error_model="numpy")(_asphere_pass)


def _surfaces(
    x, y, z, dx, dy, dz, st, died, redo, flags, work, lens
):  # pragma: no cover - compiled
    # Surfaces outside, rays inside, branch-free selects: the inner loops vectorise.
    # An aspheric surface takes its own (Newton) loops. redo, flags (n,) and work
    # (_scratch_rows, >= n; rows are read up to n): scratch from the caller, nothing
    # allocated per block.
    # lens: (zs, cs, semis, etas, skip, order, to_z, asph, kks, coefs), in tracing order.
    zs, cs, semis, etas, skip, order, to_z, asph, kks, coefs = lens
    n = x.shape[0]
    for k in range(zs.shape[0]):
        zk, c, semi, eta, sk = zs[k], cs[k], semis[k], etas[k], skip[k]
        if asph[k]:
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
            state = (x, y, z, dx, dy, dz, st, died, redo, flags, work)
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
            continue
        # two loops (the intersection, then the refraction; the hit kept in work): each
        # ray's chain of dependent operations is long, short loops over independent
        # rays keep more of them in flight (the same arithmetic, the same bits)
        xa, ya, za = work[0], work[1], work[2]
        for i in range(n):
            flags[i], xa[i], ya[i], za[i] = _sphere_hit(
                x[i], y[i], z[i], dx[i], dy[i], dz[i], zk, c
            )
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
            died[i] = order[k] if (alive and new != ALIVE) else died[i]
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
