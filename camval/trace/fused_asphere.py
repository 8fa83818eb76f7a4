"""Where a ray meets a conic or even asphere: the fused tracer's Newton steps (numba).

Device functions of :mod:`camval.trace.fused`, compiled into its kernels (and,
through them, into the render kernels): the start on a conic, the plain Newton
steps on the implicit residual, the convergence check, the safeguarded iteration
for the rays the plain steps leave, and the hit's unit normal. One ray each and
branch-free where they run in the block's loops, so those loops vectorise. The
same steps, safeguards, tolerance and arithmetic as
:func:`camval.trace.tracer._asphere_hit` (float64, no fused multiply-add). The
refraction at the hit is the tracer kernel's own (:mod:`camval.trace.fused`).
"""

from __future__ import annotations

import math

import numpy as np

from camval.trace.tracer import (
    _AHEAD_MM,
    _SEARCH_FACTOR,
    NEWTON_MAX_ITER,
    NEWTON_PLAIN_STEPS,
    NEWTON_TOL_MM,
)

_EPS64 = float(np.finfo(np.float64).eps)
# The Newton constants come from camval.trace.tracer and are compiled into the cached
# kernels of camval.trace.fused; numba re-checks only that file, so its cache is
# dropped when this file or tracer.py is newer (camval.jitcache).

try:
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None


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


def _poly_any(s, coef):  # pragma: no cover - replaced by the overload below
    """Dispatch to the Horner form as long as ``coef`` (compiled code only)."""
    raise NotImplementedError


if numba is not None:
    from numba.core import types as _types
    from numba.extending import overload as _overload

    _jit = numba.njit(inline="always", error_model="numpy")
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
    _asphere_plain = _jit(_asphere_plain)
    _asphere_guarded = _jit(_asphere_guarded)
    _asphere_point = _jit(_asphere_point)

    @_overload(_poly_any, inline="always")
    def _poly_any_impl(s, coef):  # pragma: no cover - compiled
        n = coef.count if isinstance(coef, _types.UniTuple) else 10
        if n == 4:
            return lambda s, coef: _asphere_poly4(s, coef)
        if n == 6:
            return lambda s, coef: _asphere_poly6(s, coef)
        return lambda s, coef: _asphere_poly(s, coef)
