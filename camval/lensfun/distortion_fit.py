"""lensfun's distortion models fitted to the real chief-ray mapping (``ptlens``, ``poly3``).

The real chief-ray image height ``h(θ)`` (camval's tracer, reference wavelength,
:func:`~camval.lensfun.chief_mapping.chief_ray_mapping`) against the rectilinear
height ``f_u tan θ`` of the same field ``θ`` (seen from the paraxial entrance pupil),
both in lensfun's distortion unit (half the shorter side of the calibration sensor of
crop ``C`` and aspect 3:2), from the axis to the sensor's corner. lensfun's ``r_u``
is that rectilinear radius; ``f_u`` (the focal length of lensfun's corrected,
pinhole image) is not a free choice: ptlens and poly3 fix ``r_d = r_u`` at
``r_u = 1``, so the fit (a linear least-squares fit of
``r_d = x (A x³ + B x² + C x + D)`` with ``x = f_eq tan θ / unit``, rescaled so that
``r_d(1) = 1``) gives ``f_u = f_eq / x*`` with ``x*`` the root of ``r_d(x*) = 1``.
The centre magnification ``1 - a - b - c`` then equals ``f_eq / f_u``.

lensfun 0.3.4 keeps one distortion per focal length (no distance): the joint fit is
one set of ptlens terms of the least largest error over every exported distance and
the whole frame, each distance with its own pinhole focal length (focus breathing is
a scale, not distortion).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from camval.lensfun.chief_mapping import chief_ray_mapping
from camval.lensfun.minimax import minimax_coefficients
from camval.lensfun.profile import DistortionTerms, LensfunError, distorted_radius
from camval.optics.prescription import Prescription

__all__ = ["DistortionFit", "DistortionFits", "DistortionResidual", "fit_distortions"]

_PTLENS_POWERS = (4, 3, 2)
_POLY3_POWERS = (3,)
_GAUSS_NEWTON_STEPS = 12


@dataclass(frozen=True)
class DistortionFit:
    """lensfun's distortion models fitted to the real chief-ray mapping at one focus.

    Attributes
    ----------
    distance_m : float
        Focus distance from the image plane, m (``inf`` allowed).
    ptlens : tuple of float
        ``(a, b, c)``.
    ptlens_focal_mm : float
        ``f_u``: focal length of lensfun's corrected (pinhole) image for these terms, mm.
    ptlens_residual_mm, ptlens_rms_mm : float
        Largest and RMS ``|h_model - h_real|`` over the fitted fields, mm on the sensor.
    poly3_k1 : float
    poly3_focal_mm, poly3_residual_mm : float
        The same for ``poly3``.
    f_eq_mm : float
        Paraxial pinhole-equivalent focal length at this focus (``f_eq tan θ``), mm.
    max_field_deg : float
        Widest fitted field.
    max_height_mm : float
        Its real image height (the calibration sensor's half diagonal when covered).
    covers_sensor : bool
        False when the chief rays do not reach the sensor's corner.
    field_deg, height_mm : ndarray of shape (F,)
        The traced mapping the terms were fitted to.
    """

    distance_m: float
    ptlens: tuple[float, float, float]
    ptlens_focal_mm: float
    ptlens_residual_mm: float
    ptlens_rms_mm: float
    poly3_k1: float
    poly3_focal_mm: float
    poly3_residual_mm: float
    f_eq_mm: float
    max_field_deg: float
    max_height_mm: float
    covers_sensor: bool
    field_deg: np.ndarray = field(repr=False, compare=False)
    height_mm: np.ndarray = field(repr=False, compare=False)


@dataclass(frozen=True)
class DistortionResidual:
    """The written ptlens terms against the real chief-ray mapping at one exported distance.

    Attributes
    ----------
    distance_m : float
        Focus distance from the image plane, m (``inf`` allowed).
    pinhole_focal_mm : float
        ``f_u`` of lensfun's corrected image at this distance: the one of the least
        largest residual (focus breathing is a scale, not distortion), or, at the
        distance of a one-distance fit, the fit's own.
    max_mm, rms_mm : float
        Largest and RMS ``|h_model - h_real|`` from the axis to the sensor's corner, mm.
    max_px, rms_px : float or None
        The same in pixels, where the pixel pitch is known.
    """

    distance_m: float
    pinhole_focal_mm: float
    max_mm: float
    rms_mm: float
    max_px: float | None = None
    rms_px: float | None = None


def _scaled_fit(x: np.ndarray, y: np.ndarray, powers: Sequence[int]) -> tuple[np.ndarray, float]:
    """Fit ``y = Σ q_k x^p_k`` (least squares), then rescale so that ``y(1) = 1``.

    Returns the rescaled coefficients ``q_k x*^p_k`` and ``x*`` (where the fitted
    curve reaches 1).
    """
    m = np.stack([x**p for p in powers], axis=-1)
    q, *_ = np.linalg.lstsq(m, y, rcond=None)

    def f(t: float) -> float:
        return float(sum(qk * t**p for qk, p in zip(q, powers, strict=True))) - 1.0

    def df(t: float) -> float:
        return float(sum(qk * p * t ** (p - 1) for qk, p in zip(q, powers, strict=True)))

    t = 1.0 / q[list(powers).index(1)]
    for _ in range(50):
        step = f(t) / df(t)
        t -= step
        if abs(step) < 1e-15:
            break
    if not (t > 0 and math.isfinite(t) and abs(f(t)) < 1e-9):
        raise LensfunError("the distortion fit has no radius where r_d = 1; the lens is too wild")
    return np.array([qk * t**p for qk, p in zip(q, powers, strict=True)]), t


def _ptlens(terms: Sequence[float], r: np.ndarray) -> np.ndarray:
    """Evaluate lensfun's ptlens (the one formula of the export and the comparison)."""
    return distorted_radius(DistortionTerms("ptlens", tuple(terms), 0.0), r)


def _fit_distortion(
    p: Prescription, distance_m: float, unit_mm: float, corner_mm: float
) -> DistortionFit:
    focus_mm = math.inf if math.isinf(distance_m) else 1000.0 * distance_m
    theta, (h,), f_eq, covers = chief_ray_mapping(
        p, focus_mm, corner_mm, [p.reference_wavelength_nm]
    )
    x = f_eq * np.tan(theta) / unit_mm
    y = h / unit_mm
    (a4, b3, c2, _), t = _scaled_fit(x, y, (4, 3, 2, 1))
    pt = (float(a4), float(b3), float(c2))
    res = (_ptlens(pt, x / t) - y) * unit_mm
    (k3, _), t3 = _scaled_fit(x, y, (3, 1))
    r3 = x / t3
    res3 = (r3 * (1.0 - k3 + k3 * r3**2) - y) * unit_mm
    return DistortionFit(
        distance_m=float(distance_m),
        ptlens=pt,
        ptlens_focal_mm=float(f_eq / t),
        ptlens_residual_mm=float(np.abs(res).max()),
        ptlens_rms_mm=float(np.sqrt(np.mean(res**2))),
        poly3_k1=float(k3),
        poly3_focal_mm=float(f_eq / t3),
        poly3_residual_mm=float(np.abs(res3).max()),
        f_eq_mm=float(f_eq),
        max_field_deg=float(math.degrees(theta[-1])),
        max_height_mm=float(h[-1]),
        covers_sensor=covers,
        field_deg=np.degrees(theta),
        height_mm=h,
    )


def _unit_mapping(d: DistortionFit, unit_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """``x = f_eq tan θ / unit`` and ``y = h / unit`` of a fit's traced mapping."""
    return d.f_eq_mm * np.tan(np.radians(d.field_deg)) / unit_mm, d.height_mm / unit_mm


def _fit_joint(fits: Sequence[DistortionFit], reference: int, unit_mm: float) -> DistortionFit:
    """One ptlens (and poly3) of the least largest error over every distance's mapping.

    Least squares, then minimax (:func:`_fit_terms_and_scales`), from the
    reference distance's own fit; the result carries the reference distance's
    mapping and pinhole focal length, and the residuals over every distance.
    """
    xs, ys = zip(*(_unit_mapping(f, unit_mm) for f in fits), strict=True)
    scales = [f.ptlens_focal_mm / f.f_eq_mm for f in fits]
    q, s = _fit_terms_and_scales(xs, ys, _PTLENS_POWERS, fits[reference].ptlens, scales)
    pt = (float(q[0]), float(q[1]), float(q[2]))
    s = [_best_scale(pt, x, y, sk) for x, y, sk in zip(xs, ys, s, strict=True)]
    res = (
        np.concatenate([_ptlens(pt, sk * x) - y for x, y, sk in zip(xs, ys, s, strict=True)])
        * unit_mm
    )
    scales3 = [f.poly3_focal_mm / f.f_eq_mm for f in fits]
    (k3,), s3 = _fit_terms_and_scales(xs, ys, _POLY3_POWERS, [fits[reference].poly3_k1], scales3)
    res3 = (
        np.concatenate(
            [
                _radius(np.array([k3]), _POLY3_POWERS, sk * x) - y
                for x, y, sk in zip(xs, ys, s3, strict=True)
            ]
        )
        * unit_mm
    )
    ref = fits[reference]
    return replace(
        ref,
        ptlens=pt,
        ptlens_focal_mm=float(s[reference] * ref.f_eq_mm),
        ptlens_residual_mm=float(np.abs(res).max()),
        ptlens_rms_mm=float(np.sqrt(np.mean(res**2))),
        poly3_k1=float(k3),
        poly3_focal_mm=float(s3[reference] * ref.f_eq_mm),
        poly3_residual_mm=float(np.abs(res3).max()),
    )


def _residual(
    written: DistortionFit,
    d: DistortionFit,
    unit_mm: float,
    pixel_mm: float | None,
    *,
    own_scale: bool,
) -> DistortionResidual:
    """Measure the written terms on ``d``'s mapping, at ``written``'s focal or the best one."""
    x, y = _unit_mapping(d, unit_mm)
    if own_scale:
        s = written.ptlens_focal_mm / written.f_eq_mm
    else:
        s0 = written.ptlens_focal_mm / written.f_eq_mm
        s = _best_scale(written.ptlens, x, y, s0)
    res = (_ptlens(written.ptlens, s * x) - y) * unit_mm
    top, rms = float(np.abs(res).max()), float(np.sqrt(np.mean(res**2)))
    return DistortionResidual(
        distance_m=d.distance_m,
        pinhole_focal_mm=float(s * d.f_eq_mm),
        max_mm=top,
        rms_mm=rms,
        max_px=None if pixel_mm is None else top / pixel_mm,
        rms_px=None if pixel_mm is None else rms / pixel_mm,
    )


def _best_scale(terms: Sequence[float], x: np.ndarray, y: np.ndarray, s0: float) -> float:
    """Return the pinhole scale ``s`` of the least ``max |ptlens(s x) - y|``.

    The errors are nearly linear in ``s`` (within a few percent of ``s0``), so their
    largest magnitude is unimodal there (bounded scalar minimisation).
    """
    from scipy.optimize import minimize_scalar

    def worst(s: float) -> float:
        return float(np.abs(_ptlens(terms, s * x) - y).max())

    r = minimize_scalar(
        worst, bounds=(0.97 * s0, 1.03 * s0), method="bounded", options={"xatol": 1e-12 * s0}
    )
    return float(r.x)


def _radius(q: np.ndarray, powers: Sequence[int], r: np.ndarray) -> np.ndarray:
    """Evaluate ``r_d(r_u) = r_u + Σ q_j (r_u^p_j - r_u)`` (ptlens: 4, 3, 2; poly3: 3)."""
    return r + sum(qj * (r**p - r) for qj, p in zip(q, powers, strict=True))


def _radius_slope(q: np.ndarray, powers: Sequence[int], r: np.ndarray) -> np.ndarray:
    return 1.0 + sum(qj * (p * r ** (p - 1) - 1.0) for qj, p in zip(q, powers, strict=True))


def _fit_terms_and_scales(
    xs: Sequence[np.ndarray],
    ys: Sequence[np.ndarray],
    powers: Sequence[int],
    terms: Sequence[float],
    scales: Sequence[float],
) -> tuple[np.ndarray, np.ndarray]:
    """One set of lensfun terms and a pinhole scale per mapping, of the least largest error.

    Minimises ``max_k,i |r_d(s_k x_ki) - y_ki|`` over the terms ``q`` and the scales
    ``s_k`` (``f_u = s_k f_eq``: focus breathing is a scale, not distortion):
    Gauss-Newton steps, least squares first (from ``terms``, ``scales``), then each
    step a linear minimax (:func:`~camval.lensfun.minimax.minimax_coefficients`, a linear programme) of the linearised errors, halved while it
    does not lower the objective. The model is linear in ``q`` and nearly so in
    ``s_k`` (a few 1e-3 off 1), so a few steps converge.

    Returns
    -------
    q : ndarray of shape (len(powers),)
    s : ndarray of shape (len(xs),)
    """
    q = np.array(terms, dtype=float)
    s = np.array(scales, dtype=float)
    nq = len(q)
    y_all = np.concatenate(ys)

    def errors(q: np.ndarray, s: np.ndarray) -> np.ndarray:
        return np.concatenate([_radius(q, powers, sk * x) for sk, x in zip(s, xs, strict=True)])

    def jacobian(q: np.ndarray, s: np.ndarray) -> np.ndarray:
        blocks = []
        for k, (sk, x) in enumerate(zip(s, xs, strict=True)):
            r = sk * x
            b = np.zeros((len(x), nq + len(xs)))
            for j, p in enumerate(powers):
                b[:, j] = r**p - r
            b[:, nq + k] = _radius_slope(q, powers, r) * x
            blocks.append(b)
        return np.vstack(blocks)

    for minimax in (False, True):

        def objective(e: np.ndarray, minimax: bool = minimax) -> float:
            return float(np.abs(e).max()) if minimax else float(np.sum(e**2))

        e = errors(q, s) - y_all
        now = objective(e)
        for _ in range(_GAUSS_NEWTON_STEPS):
            jac = jacobian(q, s)
            if minimax:
                step = minimax_coefficients(jac, -e)
            else:
                step, *_ = np.linalg.lstsq(jac, -e, rcond=None)
            for _ in range(20):
                q_try, s_try = q + step[:nq], s + step[nq:]
                e_try = errors(q_try, s_try) - y_all
                if objective(e_try) <= now:
                    break
                step = 0.5 * step
            else:
                break
            gain = now - objective(e_try)
            q, s, e, now = q_try, s_try, e_try, objective(e_try)
            if gain <= 1e-12 * now:
                break
    return q, s


class DistortionFits(NamedTuple):
    """The distortion of an export: each distance's own fit and the terms written.

    Attributes
    ----------
    fits : tuple of DistortionFit
        Each distance's own fit, in the order of the distances.
    written : DistortionFit
        The terms written (see :attr:`camval.lensfun.export.LensfunExport.written_distortion`).
    residuals : tuple of DistortionResidual
        Per distance, the written terms against that distance's mapping.
    """

    fits: tuple[DistortionFit, ...]
    written: DistortionFit
    residuals: tuple[DistortionResidual, ...]


def fit_distortions(
    p: Prescription,
    distances_m: Sequence[float],
    reference: int,
    unit_mm: float,
    corner_mm: float,
    pixel_mm: float | None,
    *,
    joint: bool,
) -> DistortionFits:
    """Fit ptlens (and poly3) at every distance, and the one set of terms to write.

    Parameters
    ----------
    p : Prescription
    distances_m : sequence of float
        Focus distances from the image plane, m (``inf`` allowed).
    reference : int
        Index of the distance of a one-distance fit (the reference of the joint one).
    unit_mm : float
        lensfun's distortion unit (half the shorter side of the sensor), mm.
    corner_mm : float
        Half the sensor's diagonal: how far the mapping is fitted, mm.
    pixel_mm : float, optional
        Pixel pitch the residuals are also given in, mm.
    joint : bool
        Write the joint (minimax) fit over every distance, else the reference
        distance's own fit.

    Returns
    -------
    DistortionFits
    """
    fits = tuple(_fit_distortion(p, d, unit_mm, corner_mm) for d in distances_m)
    written = _fit_joint(fits, reference, unit_mm) if joint else fits[reference]
    residuals = tuple(
        _residual(written, f, unit_mm, pixel_mm, own_scale=not joint and i == reference)
        for i, f in enumerate(fits)
    )
    return DistortionFits(fits, written, residuals)
