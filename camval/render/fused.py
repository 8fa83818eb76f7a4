"""Fused render kernels (numba), rows in parallel.

Sample, generate the ray, trace it, look the target up and accumulate, all in one
compiled loop.

They compute exactly what the numpy path of :mod:`camval.render.renderer` computes
(same samples, same model formulas, the same tracer arithmetic) for the targets
that have a closed-form radiance here (checkerboard and flat field); a test holds
the two paths together. Other targets use the numpy path.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["fused_render_available", "geometric_kernel", "render_kernel"]

try:
    import numba

    from camval.trace.fused import surface_step_any, trace_block
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

if numba is not None:
    from pathlib import Path

    from camval.jitcache import drop_stale_kernels

    _TRACE = Path(__file__).resolve().parents[1] / "trace"
    # the kernels compile in the tracer: numba's cache would keep its old code
    _INLINED = ("fused.py", "fused_asphere.py", "tracer.py")
    drop_stale_kernels(__file__, [_TRACE / name for name in _INLINED])

PINHOLE, THICK, GEOMETRIC, MAPPED = 0, 1, 2, 3
FLAT, CHECKER = 0, 1
# status of a sample whose film point has no pupil box (any value but ALIVE = 0)
_NO_LIGHT = 1


def fused_render_available() -> bool:
    """Return True when numba is installed."""
    return numba is not None


def _film_sample(pattern, shifts, j, i, k, cu, cv, pitch):  # pragma: no cover - compiled
    """Return sample ``k`` of pixel (column i, row j): its film point (mm) and aperture pair.

    The pixel's 4-D sample (pattern point plus the pixel's shift, wrapped into
    [0, 1)): the first two place it in the pixel, the last two in the aperture.
    """
    s0 = (pattern[k, 0] + shifts[j, i, 0]) % 1.0
    s1 = (pattern[k, 1] + shifts[j, i, 1]) % 1.0
    s2 = (pattern[k, 2] + shifts[j, i, 2]) % 1.0
    s3 = (pattern[k, 3] + shifts[j, i, 3]) % 1.0
    return (cu - (i + s0 - 0.5)) * pitch, ((j + s1 - 0.5) - cv) * pitch, s2, s3


def _geometric_ray(fx, fy, s2, s3, mp, radii, bounds):  # pragma: no cover - compiled
    """Return the geometric model's ray from film point (fx, fy) toward its pupil bounds box.

    ``mp``: z_film, z_rear; ``radii``/``bounds``: the model's bounds table. Returns
    the ray's origin and direction and its weight ``area cos⁴ / Δz²`` before the
    trace (0 where the film point has no pupil box).
    """
    nrad = radii.shape[0]
    r = math.sqrt(fx * fx + fy * fy)
    q = np.searchsorted(radii, r) - 1
    q = min(max(q, 0), nrad - 2)
    x0a, x1a, y0a, y1a = bounds[q, 0], bounds[q, 1], bounds[q, 2], bounds[q, 3]
    x0b, x1b, y0b, y1b = bounds[q + 1, 0], bounds[q + 1, 1], bounds[q + 1, 2], bounds[q + 1, 3]
    if x1a <= x0a:
        x0a, x1a, y0a, y1a = x0b, x1b, y0b, y1b
    if x1b <= x0b:
        x0b, x1b, y0b, y1b = x0a, x1a, y0a, y1a
    x0, x1 = min(x0a, x0b), max(x1a, x1b)
    y0, y1 = min(y0a, y0b), max(y1a, y1b)
    area = (x1 - x0) * (y1 - y0)
    bx = x0 + s2 * (x1 - x0)
    by = y0 + s3 * (y1 - y0)
    if r > 0:
        c, s = fx / r, fy / r
    else:
        c, s = 1.0, 0.0
    px, py = c * bx - s * by, s * bx + c * by
    ddz = mp[1] - mp[0]
    tx, ty = px - fx, py - fy
    n = math.sqrt(tx * tx + ty * ty + ddz * ddz)
    dz = ddz / n
    pre = area * dz**4 / (ddz * ddz) if area > 0 else 0.0
    return fx, fy, mp[0], tx / n, ty / n, dz, pre


def _radiance(target, tp, rot, trans, z_ep, ox, oy, oz, dx, dy, dz):  # pragma: no cover
    """Radiance of the scene along a ray leaving the lens (lens frame), W/m²/sr."""
    # to the camera frame
    cox, coy, coz = ox, -oy, z_ep - oz
    cdx, cdy, cdz = dx, -dy, -dz
    if target == FLAT:
        lum = tp[0]
        if tp[1] > -2.0 and cdz >= tp[1]:
            lum = 0.0
        return lum
    # tp: white radiance, cols, rows, square, margin, refl black, white, background
    nxn, nyn, nzn = rot[0, 2], rot[1, 2], rot[2, 2]
    den = cdx * nxn + cdy * nyn + cdz * nzn
    lum = tp[0] * tp[7]
    if den != 0.0:
        sdist = ((trans[0] - cox) * nxn + (trans[1] - coy) * nyn + (trans[2] - coz) * nzn) / den
        if sdist > 0:
            qx = cox + sdist * cdx - trans[0]
            qy = coy + sdist * cdy - trans[1]
            qz = coz + sdist * cdz - trans[2]
            bxx = qx * rot[0, 0] + qy * rot[1, 0] + qz * rot[2, 0]
            byy = qx * rot[0, 1] + qy * rot[1, 1] + qz * rot[2, 1]
            sq = tp[3]
            ii = math.floor(bxx / sq)
            jj = math.floor(byy / sq)
            cols, rows, m = tp[1], tp[2], tp[4]
            if -sq - m <= bxx <= cols * sq + m and -sq - m <= byy <= rows * sq + m:
                inside = -1 <= ii <= cols - 1 and -1 <= jj <= rows - 1
                lum = tp[0] * tp[5] if inside and (ii + jj) % 2 == 0 else tp[0] * tp[6]
    return lum


def _pinhole_ray(fx, fy, mp):  # pragma: no cover - compiled
    """Return the pinhole model's ray from film point (fx, fy): ``(weight, origin, direction)``.

    ``mp``: z_centre, f_eq, N_w. The ray leaves the centre of projection.
    """
    n = math.sqrt(fx * fx + fy * fy + mp[1] * mp[1])
    dx, dy, dz = -fx / n, -fy / n, -mp[1] / n
    wgt = (math.pi / 4.0) * dz**4 / (mp[2] * mp[2])
    return wgt, 0.0, 0.0, mp[0], dx, dy, dz


def _thick_ray(fx, fy, s2, s3, mp):  # pragma: no cover - compiled
    """Return the thick-lens model's ray from (fx, fy): ``(weight, origin, direction)``.

    ``mp``: z_H, aperture radius, b, a (inf allowed), N_w. The aperture pair
    ``(s2, s3)`` maps to a point of the aperture disc (concentric map); the ray leaves
    it toward the conjugate of the film point.
    """
    a2 = 2.0 * s2 - 1.0
    b2 = 2.0 * s3 - 1.0
    if a2 == 0.0 and b2 == 0.0:
        rr, phi = 0.0, 0.0
    elif abs(a2) > abs(b2):
        rr, phi = a2, (math.pi / 4) * (b2 / a2)
    else:
        rr, phi = b2, (math.pi / 2) - (math.pi / 4) * (a2 / b2)
    ax = mp[1] * rr * math.cos(phi)
    ay = mp[1] * rr * math.sin(phi)
    b = mp[2]
    if math.isinf(mp[3]):
        tx, ty, tz = -fx, -fy, -b
    else:
        sc = mp[3] / b
        tx, ty, tz = -fx * sc - ax, -fy * sc - ay, -mp[3]
    n = math.sqrt(tx * tx + ty * ty + tz * tz)
    ct = b / math.sqrt(b * b + fx * fx + fy * fy)
    wgt = (math.pi / 4.0) * ct**4 / (mp[4] * mp[4])
    return wgt, ax, ay, mp[0], tx / n, ty / n, tz / n


def _mapped_ray(fx, fy, mp, radii, bounds):  # pragma: no cover - compiled
    """Return the mapped model's ray from (fx, fy): ``(weight, origin, direction)``.

    ``mp``: z_centre, radius step; ``radii``: the field angle table (-1 where
    unreached); ``bounds[:, 0]``: the weight table. Weight 0 (and a placeholder ray)
    where the film radius is past the table or a field angle it needs is unreached.
    """
    nrad = radii.shape[0]
    r = math.sqrt(fx * fx + fy * fy)
    pos = r / mp[1]
    q = min(max(math.floor(pos), 0), nrad - 2)
    fr = min(max(pos - q, 0.0), 1.0)
    t0, t1 = radii[q], radii[q + 1]
    if not (t0 >= 0 and t1 >= 0 and pos <= nrad - 1):
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0
    th = t0 * (1 - fr) + t1 * fr
    wgt = bounds[q, 0] * (1 - fr) + bounds[q + 1, 0] * fr
    if r > 0:
        c, s = fx / r, fy / r
    else:
        c, s = 1.0, 0.0
    st = math.sin(th)
    return wgt, 0.0, 0.0, mp[0], -c * st, -s * st, -math.cos(th)


def _fresnel_transmittance(eta, cosi, cost):  # pragma: no cover - compiled
    """Return the unpolarised Fresnel transmittance of a refraction.

    ``eta``: the ratio of the refractive indices (before / after); ``cosi``, ``cost``:
    the cosines of incidence and refraction (:func:`camval.trace.fused.surface_step`).
    """
    ci = abs(cosi)
    rs = (eta * ci - cost) / (eta * ci + cost)
    rp = (ci - eta * cost) / (ci + eta * cost)
    return 1.0 - 0.5 * (rs * rs + rp * rp)


def _kernel(  # pragma: no cover - compiled
    out,
    pattern,
    shifts,
    cu,
    cv,
    pitch,
    model,
    mp,
    radii,
    bounds,
    zs,
    cs,
    semis,
    etas,
    skip,
    target,
    tp,
    rot,
    trans,
    z_ep,
    fresnel,
    asph,
    kks,
    coefs,
):
    # asph, kks, coefs: per surface (in trace order) the asphere flag, conic and
    # coefficients A2 ... A20 (LensGeometry.asphere_arrays); spheres take the sphere step
    h, w = out.shape
    spp = pattern.shape[0]
    nsurf = zs.shape[0]
    for j in numba.prange(h):
        for i in range(w):
            acc = 0.0
            for k in range(spp):
                fx, fy, s2, s3 = _film_sample(pattern, shifts, j, i, k, cu, cv, pitch)
                wgt = 0.0
                ox = oy = oz = 0.0
                dx = dy = 0.0
                dz = -1.0
                if model == PINHOLE:
                    wgt, ox, oy, oz, dx, dy, dz = _pinhole_ray(fx, fy, mp)
                elif model == THICK:
                    wgt, ox, oy, oz, dx, dy, dz = _thick_ray(fx, fy, s2, s3, mp)
                elif model == MAPPED:
                    wgt, ox, oy, oz, dx, dy, dz = _mapped_ray(fx, fy, mp, radii, bounds)
                else:
                    x, y, z, dx, dy, dz, pre = _geometric_ray(fx, fy, s2, s3, mp, radii, bounds)
                    alive = pre > 0
                    trans_f = 1.0
                    for kk in range(nsurf):
                        st, x, y, z, dx, dy, dz, cosi, cost = surface_step_any(
                            x,
                            y,
                            z,
                            dx,
                            dy,
                            dz,
                            zs[kk],
                            cs[kk],
                            semis[kk],
                            etas[kk],
                            skip[kk],
                            asph[kk],
                            kks[kk],
                            coefs[kk],
                        )
                        if st != 0:
                            alive = False
                            break
                        if fresnel and not skip[kk]:
                            trans_f *= _fresnel_transmittance(etas[kk], cosi, cost)
                    if alive:
                        wgt = pre * trans_f
                        ox, oy, oz = x, y, z
                if wgt == 0.0:
                    continue
                lum = _radiance(target, tp, rot, trans, z_ep, ox, oy, oz, dx, dy, dz)
                acc += wgt * lum
            out[j, i] = acc / spp


def _geometric_rows(  # pragma: no cover - compiled
    out,
    pattern,
    shifts,
    cu,
    cv,
    pitch,
    mp,
    radii,
    bounds,
    zs,
    cs,
    semis,
    etas,
    skip,
    target,
    tp,
    rot,
    trans,
    z_ep,
    asph,
    kks,
    coefs,
):
    """Render the geometric model without Fresnel, each row's samples traced as one block.

    Per row (rows in parallel): every sample's ray from the film toward its pupil
    bounds box, as :func:`_kernel` makes it, into arrays; then the block tracer of
    :mod:`camval.trace.fused` (surfaces outside, the row's rays inside: vectorised);
    then the scene's radiance of the rays that leave the lens. The same numbers as
    :func:`_kernel`, bit for bit, a pixel's samples summed in the same order.
    """
    h, w = out.shape
    spp = pattern.shape[0]
    nsurf = zs.shape[0]
    order = np.arange(nsurf).astype(np.int8)
    for j in numba.prange(h):
        n = w * spp
        x, y, z = np.empty(n), np.empty(n), np.empty(n)
        dx, dy, dz = np.empty(n), np.empty(n), np.empty(n)
        pre = np.zeros(n)
        st = np.zeros(n, np.int8)
        died = np.full(n, -1, np.int8)
        for i in range(w):
            for k in range(spp):
                idx = i * spp + k
                fx, fy, s2, s3 = _film_sample(pattern, shifts, j, i, k, cu, cv, pitch)
                rx, ry, rz, rdx, rdy, rdz, pre[idx] = _geometric_ray(
                    fx, fy, s2, s3, mp, radii, bounds
                )
                x[idx], y[idx], z[idx] = rx, ry, rz
                dx[idx], dy[idx], dz[idx] = rdx, rdy, rdz
                # no pupil box: the sample carries no light (not traced)
                st[idx] = 0 if pre[idx] > 0 else _NO_LIGHT
        trace_block(
            x,
            y,
            z,
            dx,
            dy,
            dz,
            st,
            died,
            (zs, cs, semis, etas, skip, order, math.nan, asph, kks, coefs),
        )
        for i in range(w):
            acc = 0.0
            for k in range(spp):
                idx = i * spp + k
                wgt = pre[idx] if st[idx] == 0 else 0.0
                if wgt == 0.0:
                    continue
                lum = _radiance(
                    target, tp, rot, trans, z_ep, x[idx], y[idx], z[idx], dx[idx], dy[idx], dz[idx]
                )
                acc += wgt * lum
            out[j, i] = acc / spp


if numba is not None:
    _radiance = numba.njit(inline="always", error_model="numpy")(_radiance)
    _geometric_ray = numba.njit(inline="always", error_model="numpy")(_geometric_ray)
    _film_sample = numba.njit(inline="always", error_model="numpy")(_film_sample)
    _pinhole_ray = numba.njit(inline="always", error_model="numpy")(_pinhole_ray)
    _thick_ray = numba.njit(inline="always", error_model="numpy")(_thick_ray)
    _mapped_ray = numba.njit(inline="always", error_model="numpy")(_mapped_ray)
    _fresnel_transmittance = numba.njit(inline="always", error_model="numpy")(
        _fresnel_transmittance
    )
# numba's on-disk cache is keyed on this file's timestamp only: the tracer code these
# kernels compile in does not invalidate it, so drop_stale_kernels (top) does.
render_kernel = (
    None if numba is None else numba.njit(parallel=True, cache=True, error_model="numpy")(_kernel)
)
geometric_kernel = (
    None
    if numba is None
    else numba.njit(parallel=True, cache=True, error_model="numpy")(_geometric_rows)
)
