"""Export a lens prescription as a lensfun profile (distortion, TCA, vignetting).

The profile is fitted to camval's real-ray truths, never to a render:

* **Distortion** (``ptlens``, and ``poly3`` reported alongside): the real chief-ray
  image height ``h(θ)`` (camval's tracer, reference wavelength) against the
  rectilinear height ``f_u tan θ`` of the same field ``θ`` (seen from the paraxial
  entrance pupil), both in lensfun's distortion unit (half the shorter side of the
  calibration sensor of crop ``C`` and aspect 3:2), from the axis to the sensor's
  corner. lensfun's ``r_u`` is that rectilinear radius; ``f_u`` (the focal length
  of lensfun's corrected, pinhole image) is not a free choice: ptlens and poly3
  fix ``r_d = r_u`` at ``r_u = 1``, so the fit (a linear least-squares fit of
  ``r_d = x (A x³ + B x² + C x + D)`` with ``x = f_eq tan θ / unit``, rescaled so
  that ``r_d(1) = 1``) gives ``f_u = f_eq / x*`` with ``x*`` the root of
  ``r_d(x*) = 1``. The centre magnification ``1 - a - b - c`` then equals
  ``f_eq / f_u``.
* **Vignetting** (``pa``): ``1 + k1 r² + k2 r⁴ + k3 r⁶`` fitted to the relative
  illumination by pupil integration (:func:`camval.trace.analysis.relative_illumination`)
  at each aperture and distance, ``r`` in half diagonals, on the real (distorted)
  image, where lensfun applies it.
* **TCA** (``poly3``): ``r_red = r_g (b r_g² + c r_g + v)`` (and blue) fitted to the
  real chief-ray heights at the C line (656.27 nm, red) and the F line
  (486.13 nm, blue) against the lens's reference wavelength (green; d line,
  587.56 nm, for the shipped lenses), the reference of the distortion fit too.

What lensfun 0.3.4 (the liblensfun that lensfunpy bundles) accepts, checked
against it: database ``version="1"`` (it rejects 2); ``distortion`` and ``tca``
entries per focal length only (no distance), so one distortion fit is written per
focal: by default (more than one distance) the joint fit, one set of ptlens terms of
the least largest error over every exported distance and the whole frame (each
distance with its own pinhole focal length: focus breathing is a scale, not
distortion), or the fit at one distance (the farthest); each distance's residual is
reported either way;
no ``real-focal`` attribute on ``<distortion>`` (0.3.4 rejects the whole file),
but a ``<real-focal-length focal= real-focal=/>`` element, which it accepts and
which does not change its distortion correction: written with the paraxial EFL;
a ``<mount>`` is required (default ``Generic``); vignetting distances in metres,
infinity written as 1000 as lensfun's database does.
"""

from __future__ import annotations

import contextlib
import math
import os
import secrets
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from camval.lensfun.profile import (
    FULL_FRAME_DIAGONAL_MM,
    DistortionTerms,
    LensfunError,
    distorted_radius,
)
from camval.optics.glass import LAMBDA_C_NM, LAMBDA_F_NM
from camval.optics.paraxial import paraxial_analysis
from camval.optics.prescription import Prescription
from camval.progress import progress_bar

__all__ = [
    "DISTORTION_FITS",
    "INFINITY_DISTANCE_M",
    "DistortionFit",
    "DistortionResidual",
    "LensfunExport",
    "TcaFit",
    "VignettingFit",
    "calibration_sensor_mm",
    "check_writable",
    "export_profile",
    "write_lensfun_xml",
]

INFINITY_DISTANCE_M = 1000.0
"""How lensfun's database writes a focus at infinity (metres)."""

DISTORTION_FITS = ("joint", "farthest")
"""The distortion fits :func:`export_profile` writes: one set of terms of the least
largest error over every exported distance, or the fit at one distance."""

_FIELDS = 64
_WIDE_OPEN_TOLERANCE = 0.01
"""An aperture this much faster than the traced wide-open f-number is exported at
wide open (a lens marked f/2.8 whose prescription traces at f/2.8003)."""
_HEIGHTS = 41
_PTLENS_POWERS = (4, 3, 2)
_POLY3_POWERS = (3,)
_GAUSS_NEWTON_STEPS = 12


def calibration_sensor_mm(crop_factor: float, aspect_ratio: float = 1.5) -> tuple[float, float]:
    """(width, height) of lensfun's calibration sensor of a crop factor, mm."""
    diag = FULL_FRAME_DIAGONAL_MM / crop_factor
    short = diag / math.hypot(1.0, aspect_ratio)
    return aspect_ratio * short, short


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


@dataclass(frozen=True)
class TcaFit:
    """lensfun's ``poly3`` lateral colour fitted to chief rays at three wavelengths.

    Attributes
    ----------
    distance_m : float
    red, blue : tuple of float
        ``(v, c, b)`` of each channel against green.
    red_nm, green_nm, blue_nm : float
    residual_mm : float
        Largest ``|h_model - h_real|`` of red and blue, mm on the sensor.
    corner_red_minus_blue_mm : float
        Traced lateral colour at the widest fitted field, mm.
    """

    distance_m: float
    red: tuple[float, float, float]
    blue: tuple[float, float, float]
    red_nm: float
    green_nm: float
    blue_nm: float
    residual_mm: float
    corner_red_minus_blue_mm: float


@dataclass(frozen=True)
class VignettingFit:
    """lensfun's ``pa`` vignetting fitted to the relative illumination at one setting.

    Attributes
    ----------
    f_number, distance_m : float
        As written (distance ``inf`` written as 1000).
    traced_f_number : float
        The setting traced: ``f_number``, or wide open where ``f_number`` is at most
        1 % faster than the traced wide-open f-number.
    k : tuple of float
        ``(k1, k2, k3)``; ``r`` in half diagonals of the calibration sensor.
    residual : float
        Largest ``|V(r) - RI(r)|`` from the axis to the corner (RI units).
    corner_ri : float
        Traced RI at the corner.
    """

    f_number: float
    distance_m: float
    traced_f_number: float
    k: tuple[float, float, float]
    residual: float
    corner_ri: float


@dataclass(frozen=True)
class LensfunExport:
    """A fitted lensfun profile of a prescription, ready to write.

    Attributes
    ----------
    lens_name : str
        camval's name of the prescription.
    maker, model, mount : str
    crop_factor, aspect_ratio : float
        Of the calibration sensor.
    focals_mm : tuple of float
        Nominal focal lengths the entries are written at (one prime: same terms).
    efl_mm : float
        Paraxial EFL (written as lensfun's real focal length).
    f_number_wide_open : float
    distortion : tuple of DistortionFit
        Each exported distance's own fit, nearest first.
    written_distortion : DistortionFit
        The terms written (lensfun's distortion has no distance). A one-distance fit:
        that distance's own fit. The joint fit: its terms, with the pinhole focal
        length and the mapping of ``distance_m`` (the distance the TCA is fitted at)
        and the residuals over every distance.
    distortion_fit : str
        ``"joint"`` or ``"farthest"`` (one distance: the farthest or the one asked for).
    distortion_residuals : tuple of DistortionResidual
        Per distance (nearest first), the written terms against that distance's mapping.
    tca : TcaFit
    vignetting : tuple of VignettingFit
        One per (aperture, distance).
    pixel_pitch_mm : float or None
        Pixel pitch the residuals are also given in, mm.
    """

    lens_name: str
    maker: str
    model: str
    mount: str
    crop_factor: float
    aspect_ratio: float
    focals_mm: tuple[float, ...]
    efl_mm: float
    f_number_wide_open: float
    distortion: tuple[DistortionFit, ...]
    written_distortion: DistortionFit
    distortion_fit: str
    distortion_residuals: tuple[DistortionResidual, ...]
    tca: TcaFit
    vignetting: tuple[VignettingFit, ...]
    pixel_pitch_mm: float | None = None

    @property
    def sensor_mm(self) -> tuple[float, float]:
        """Calibration sensor (width, height), mm."""
        return calibration_sensor_mm(self.crop_factor, self.aspect_ratio)

    @property
    def distortion_unit_mm(self) -> float:
        """Lensfun's distortion and TCA unit: half the shorter side, mm."""
        return 0.5 * self.sensor_mm[1]

    @property
    def vignetting_unit_mm(self) -> float:
        """Lensfun's vignetting unit: half the diagonal, mm."""
        return 0.5 * math.hypot(*self.sensor_mm)

    @property
    def distortion_residual_mm(self) -> tuple[float, ...]:
        """Per distance (nearest first), the largest written-ptlens residual, mm."""
        return tuple(r.max_mm for r in self.distortion_residuals)

    @property
    def max_distortion_residual_mm(self) -> float:
        """Largest written-ptlens residual over every exported distance, mm."""
        return max(self.distortion_residual_mm)

    @property
    def max_vignetting_residual(self) -> float:
        """Largest pa residual over every exported aperture and distance (RI)."""
        return max(v.residual for v in self.vignetting)

    def to_xml(self) -> str:
        """Return the lensfun database (version 1) text of this profile."""
        root = ET.Element("lensdatabase", version="1")
        lens = ET.SubElement(root, "lens")
        for tag, text in (("maker", self.maker), ("model", self.model), ("mount", self.mount)):
            ET.SubElement(lens, tag).text = text
        ET.SubElement(lens, "cropfactor").text = _num(self.crop_factor)
        ET.SubElement(lens, "aspect-ratio").text = _aspect(self.aspect_ratio)
        if len(self.focals_mm) == 1:
            ET.SubElement(lens, "focal", value=_num(self.focals_mm[0]))
        else:
            ET.SubElement(
                lens, "focal", min=_num(min(self.focals_mm)), max=_num(max(self.focals_mm))
            )
        top = max([self.f_number_wide_open, *(v.f_number for v in self.vignetting)])
        ET.SubElement(lens, "aperture", min=_num(self.f_number_wide_open), max=_num(top))
        ET.SubElement(lens, "type").text = "rectilinear"
        cal = ET.SubElement(lens, "calibration")
        d = self.written_distortion
        fit = (
            "joint (minimax) fit over "
            + ", ".join(_dist_text(r.distance_m) for r in self.distortion_residuals)
            if self.distortion_fit == "joint"
            else f"fit at {_dist_text(d.distance_m)}"
        )
        per = "; ".join(
            f"{_dist_text(r.distance_m)}: max {r.max_mm * 1000:.2f} um, RMS "
            f"{r.rms_mm * 1000:.2f} um"
            + ("" if r.max_px is None else f" ({r.max_px:.3f} / {r.rms_px:.3f} px)")
            + f", pinhole focal {r.pinhole_focal_mm:.4f} mm"
            for r in self.distortion_residuals
        )
        text = (
            f" camval export of {self.lens_name}: EFL {self.efl_mm:.4f} mm; distortion "
            f"{fit} (f_eq {d.f_eq_mm:.4f} mm at {_dist_text(d.distance_m)}; poly3 k1 "
            f"{d.poly3_k1:.6g}); distortion residual per distance: {per}; max residual "
            f"{self.max_distortion_residual_mm * 1000:.2f} um over all distances; TCA C/F "
            f"lines against {self.tca.green_nm:g} nm at {_dist_text(self.tca.distance_m)}; "
            f"vignetting max residual {self.max_vignetting_residual:.4f} "
        )
        # an XML comment may hold no "--" (a lens file's name might)
        while "--" in text:
            text = text.replace("--", "- -")
        cal.append(ET.Comment(text))
        for f in self.focals_mm:
            ET.SubElement(cal, "real-focal-length", focal=_num(f), real_focal=_num(self.efl_mm))
            a, b, c = d.ptlens
            ET.SubElement(
                cal, "distortion", model="ptlens", focal=_num(f), a=_num(a), b=_num(b), c=_num(c)
            )
            (vr, cr, br), (vb, cb, bb) = self.tca.red, self.tca.blue
            ET.SubElement(
                cal,
                "tca",
                model="poly3",
                focal=_num(f),
                vr=_num(vr),
                vb=_num(vb),
                cr=_num(cr),
                cb=_num(cb),
                br=_num(br),
                bb=_num(bb),
            )
            for v in self.vignetting:
                k1, k2, k3 = v.k
                ET.SubElement(
                    cal,
                    "vignetting",
                    model="pa",
                    focal=_num(f),
                    aperture=_num(v.f_number),
                    distance=_num(_lensfun_distance(v.distance_m)),
                    k1=_num(k1),
                    k2=_num(k2),
                    k3=_num(k3),
                )
        ET.indent(root, space="    ")
        text = ET.tostring(root, encoding="unicode").replace("real_focal=", "real-focal=")
        return '<?xml version="1.0" encoding="UTF-8"?>\n' + text + "\n"


def _num(x: float) -> str:
    return format(float(x), ".9g")


def _aspect(ratio: float) -> str:
    return "3:2" if abs(ratio - 1.5) < 1e-12 else _num(ratio)


def _dist_text(distance_m: float) -> str:
    return "infinity" if math.isinf(distance_m) else f"{distance_m:g} m"


def _lensfun_distance(distance_m: float) -> float:
    return INFINITY_DISTANCE_M if math.isinf(distance_m) else distance_m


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


def _mapping(
    p: Prescription, focus_mm: float, corner_mm: float, wavelengths: Sequence[float]
) -> tuple[np.ndarray, list[np.ndarray], float, bool]:
    """Fields (rad) evenly spaced in image height to the corner, and heights (mm) per wavelength."""
    from camval.trace.analysis import reachable_field_rad
    from camval.trace.chief import trace_chief_rays
    from camval.trace.tracer import lens_geometry

    par = paraxial_analysis(p, focus_mm=focus_mm)
    g = lens_geometry(p, par)
    limit = min(reachable_field_rad(par, g), 1.5)
    coarse = np.linspace(0.0, limit * 0.9999, 801)
    h = trace_chief_rays(g, par, coarse).image_height_mm
    ok = np.isfinite(h) & np.concatenate([[True], np.diff(h) > 0])
    end = int(np.argmin(ok)) if not ok.all() else len(h)
    coarse, h = coarse[:end], h[:end]
    if end < 8:
        raise LensfunError(f"{p.name}: chief rays reach too little of the image to fit")
    covers = bool(h[-1] >= corner_mm)
    top = corner_mm if covers else float(h[-1])
    heights = np.linspace(0.0, top, _FIELDS)
    theta = np.interp(heights, h, coarse)
    out = []
    for lam in wavelengths:
        c = trace_chief_rays(g, par, theta, wavelength_nm=lam)
        if not np.all(c.found):
            raise LensfunError(
                f"{p.name}: a chief ray at {lam:g} nm misses the image plane within "
                f"{math.degrees(theta[-1]):.3g}°"
            )
        out.append(np.abs(c.image_height_mm))
    return theta, out, par.f_eq_mm, covers


def _fit_distortion(
    p: Prescription, distance_m: float, unit_mm: float, corner_mm: float
) -> DistortionFit:
    focus_mm = math.inf if math.isinf(distance_m) else 1000.0 * distance_m
    theta, (h,), f_eq, covers = _mapping(p, focus_mm, corner_mm, [p.reference_wavelength_nm])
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
    step a linear minimax (:func:`_minimax`, a linear programme) of the linearised errors, halved while it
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
                step = _minimax(jac, -e)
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


def _fit_tca(
    p: Prescription,
    distance_m: float,
    unit_mm: float,
    corner_mm: float,
    red_nm: float,
    blue_nm: float,
) -> TcaFit:
    focus_mm = math.inf if math.isinf(distance_m) else 1000.0 * distance_m
    green_nm = p.reference_wavelength_nm
    _, (hg, hr, hb), _, _ = _mapping(p, focus_mm, corner_mm, [green_nm, red_nm, blue_nm])
    keep = hg > 1e-6 * corner_mm
    rg = hg[keep] / unit_mm
    m = np.stack([np.ones_like(rg), rg, rg**2], axis=-1)
    fits = []
    worst = 0.0
    for hc in (hr, hb):
        q, *_ = np.linalg.lstsq(m, hc[keep] / hg[keep], rcond=None)
        fits.append((float(q[0]), float(q[1]), float(q[2])))
        worst = max(worst, float(np.abs(hg[keep] * (m @ q) - hc[keep]).max()))
    return TcaFit(
        distance_m=float(distance_m),
        red=fits[0],
        blue=fits[1],
        red_nm=float(red_nm),
        green_nm=float(green_nm),
        blue_nm=float(blue_nm),
        residual_mm=worst,
        corner_red_minus_blue_mm=float(hr[-1] - hb[-1]),
    )


def _fit_vignetting(
    p: Prescription,
    f_number: float,
    traced_f_number: float,
    distance_m: float,
    half_diag_mm: float,
    samples: int,
) -> VignettingFit:
    from camval.trace.analysis import relative_illumination

    focus_mm = math.inf if math.isinf(distance_m) else 1000.0 * distance_m
    ri = relative_illumination(
        p,
        heights=_HEIGHTS,
        max_height_mm=half_diag_mm,
        f_number=traced_f_number,
        focus_mm=focus_mm,
        samples=samples,
    )
    r2 = (ri.image_height_mm / half_diag_mm) ** 2
    m = np.stack([r2, r2**2, r2**3], axis=-1)
    target = ri.relative_illumination - 1.0
    k = _minimax(m, target)
    residual = float(np.abs(m @ k - target).max())
    return VignettingFit(
        f_number=float(f_number),
        distance_m=float(distance_m),
        traced_f_number=float(traced_f_number),
        k=(float(k[0]), float(k[1]), float(k[2])),
        residual=residual,
        corner_ri=float(ri.relative_illumination[-1]),
    )


def _minimax(m: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Coefficients ``q`` of the least largest ``|m q - y|`` (a linear programme).

    Falls back to least squares where the programme fails.
    """
    from scipy.optimize import linprog

    n = m.shape[1]
    ones = np.ones((len(y), 1))
    a_ub = np.vstack([np.hstack([m, -ones]), np.hstack([-m, -ones])])
    b_ub = np.concatenate([y, -y])
    cost = np.zeros(n + 1)
    cost[-1] = 1.0
    r = linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=[(None, None)] * (n + 1), method="highs")
    if r.status == 0:
        return np.asarray(r.x[:n])
    q, *_ = np.linalg.lstsq(m, y, rcond=None)
    return q


def _check_list(
    name: str, values: Sequence[float], *, allow_inf: bool = False
) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if not out:
        raise LensfunError(f"{name}: give at least one value")
    for v in out:
        if not (v > 0 and (math.isfinite(v) or (allow_inf and v == math.inf))):
            raise LensfunError(
                f"{name}: {v:g} is not a positive {'distance' if allow_inf else 'number'}"
            )
    if len(set(out)) != len(out):
        raise LensfunError(f"{name}: a value is repeated")
    return out


def export_profile(
    lens: Prescription | str,
    crop_factor: float,
    apertures: Sequence[float],
    distances_m: Sequence[float],
    *,
    focals_mm: Sequence[float] | None = None,
    maker: str = "camval",
    model: str | None = None,
    mount: str = "Generic",
    red_nm: float = LAMBDA_C_NM,
    blue_nm: float = LAMBDA_F_NM,
    distortion_distance_m: float | None = None,
    distortion_fit: str | None = None,
    pixel_pitch_um: float | None = None,
    samples: int = 192,
    progress: bool = False,
) -> LensfunExport:
    """Fit a lensfun profile (ptlens, poly3 TCA, pa) to a prescription's real-ray truths.

    Parameters
    ----------
    lens : Prescription or str
        A prescription, or a shipped lens name or lens file (:func:`camval.optics.load_lens`).
    crop_factor : float
        Of the calibration sensor (aspect 3:2; 1 = 36 x 24 mm).
    apertures : sequence of float
        f-numbers of the vignetting entries (each no faster than wide open; up to
        1 % faster is taken as wide open, as a lens's marking rounds).
    distances_m : sequence of float
        Focus distances from the image plane, m (``inf`` allowed; written as 1000).
    focals_mm : sequence of float, optional
        Nominal focal lengths to write the entries at (default: the EFL to 0.1 mm).
    maker, model, mount : str
        lensfun's names (model default: ``"camval <lens name>"``).
    red_nm, blue_nm : float
        TCA wavelengths against the lens's reference (C and F lines by default).
    distortion_distance_m : float, optional
        Which exported distance's TCA fit is written (lensfun 0.3.4 keeps one per
        focal length), and the distance of a one-distance distortion fit (the
        reference of the joint one); default the farthest.
    distortion_fit : {"joint", "farthest"}, optional
        ``"joint"``: one set of ptlens terms of the least largest error (minimax) over
        every exported distance, axis to corner, each distance with its best pinhole
        focal length. ``"farthest"``: the fit at the farthest distance (or at
        ``distortion_distance_m``) only. Default: joint where more than one distance
        is exported and ``distortion_distance_m`` is not given.
    pixel_pitch_um : float, optional
        Pixel pitch, µm: the distortion residuals are also given in pixels.
    samples : int
        Pupil samples per axis of the relative-illumination integration.
    progress : bool
        Show a bar of the vignetting fits on stderr (on a terminal only).

    Raises
    ------
    LensfunError
        Bad lists or names, or a mapping the models cannot take.
    FocusError
        An aperture faster than wide open, or a distance closer than the lens focuses.
    """
    if isinstance(lens, str):
        from camval.optics import load_lens

        lens = load_lens(lens)
    if not (crop_factor > 0 and math.isfinite(crop_factor)):
        raise LensfunError(f"crop factor must be a positive number, got {crop_factor:g}")
    aps = _check_list("apertures", apertures)
    dists = tuple(sorted(_check_list("distances", distances_m, allow_inf=True)))
    par = paraxial_analysis(lens)
    foc = (
        (round(par.efl_mm, 1),)
        if focals_mm is None
        else tuple(sorted(_check_list("focals", focals_mm)))
    )
    for name, text in (("maker", maker), ("mount", mount), ("model", model or "x")):
        if not text.strip():
            raise LensfunError(f"{name}: give a non-empty name")
    w, h = calibration_sensor_mm(crop_factor)
    unit = 0.5 * h
    half_diag = 0.5 * math.hypot(w, h)
    wide = par.f_number_wide_open
    traced = {n: wide if wide * (1.0 - _WIDE_OPEN_TOLERANCE) <= n < wide else n for n in aps}
    # the checks that can fail on user input, before the long traces
    for d in dists:
        for n in aps:
            paraxial_analysis(lens, f_number=traced[n], focus_mm=1000.0 * d)
    if distortion_fit is None:
        mode = "joint" if len(dists) > 1 and distortion_distance_m is None else "farthest"
    elif distortion_fit in DISTORTION_FITS:
        mode = distortion_fit
    else:
        raise LensfunError(
            f"distortion fit {distortion_fit!r} is not one of {', '.join(DISTORTION_FITS)}"
        )
    if pixel_pitch_um is not None and not (pixel_pitch_um > 0 and math.isfinite(pixel_pitch_um)):
        raise LensfunError(f"pixel pitch must be a positive number of um, got {pixel_pitch_um:g}")
    pixel_mm = None if pixel_pitch_um is None else 1e-3 * float(pixel_pitch_um)
    if distortion_distance_m is None:
        chosen = dists[-1]
    elif float(distortion_distance_m) in dists:
        chosen = float(distortion_distance_m)
    else:
        raise LensfunError(
            f"distortion distance {distortion_distance_m:g} m is not one of the exported "
            f"distances ({', '.join(_dist_text(d) for d in dists)})"
        )
    fits = tuple(_fit_distortion(lens, d, unit, half_diag) for d in dists)
    ref = dists.index(chosen)
    written = fits[ref] if mode == "farthest" else _fit_joint(fits, ref, unit)
    residuals = tuple(
        _residual(written, f, unit, pixel_mm, own_scale=mode == "farthest" and i == ref)
        for i, f in enumerate(fits)
    )
    tca = _fit_tca(lens, chosen, unit, half_diag, red_nm, blue_nm)
    settings = [(n, d) for n in sorted(aps) for d in dists]
    with progress_bar(len(settings), "fitting vignetting", enabled=progress, unit="fit") as bar:
        vig = []
        for n, d in settings:
            vig.append(_fit_vignetting(lens, n, traced[n], d, half_diag, samples))
            bar.update(1)
    return LensfunExport(
        lens_name=lens.name,
        maker=maker,
        model=model or f"camval {lens.name}",
        mount=mount,
        crop_factor=float(crop_factor),
        aspect_ratio=1.5,
        focals_mm=foc,
        efl_mm=float(par.efl_mm),
        f_number_wide_open=float(par.f_number_wide_open),
        distortion=fits,
        written_distortion=written,
        distortion_fit=mode,
        distortion_residuals=residuals,
        tca=tca,
        vignetting=tuple(vig),
        pixel_pitch_mm=pixel_mm,
    )


def check_writable(path: str | Path) -> Path:
    """Raise LensfunError unless ``path`` can be written (its folder exists and is writable)."""
    out = Path(path)
    if out.is_dir():
        raise LensfunError(f"{out}: is a folder; give a file name such as profile.xml")
    parent = out.parent
    if parent.exists() and not parent.is_dir():
        raise LensfunError(f"{out}: {parent} is a file, not a folder")
    if not parent.is_dir():
        raise LensfunError(f"{out}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise LensfunError(f"{out}: the folder {parent} is not writable")
    return out


def write_lensfun_xml(export: LensfunExport, path: str | Path, *, validate: bool = True) -> Path:
    """Write the profile to ``path`` atomically (temporary file, then rename).

    Parameters
    ----------
    export : LensfunExport
    path : path
    validate : bool
        Load the temporary file with lensfunpy (when installed) before the rename;
        a file lensfun rejects is never left at ``path``.

    Raises
    ------
    LensfunError
        An unwritable path, or a file lensfun rejects (nothing is left behind).
    """
    out = check_writable(path)
    text = export.to_xml()
    # a name of its own in the same folder (so that the rename is atomic), created
    # with the user's umask (mkstemp would leave the profile at mode 0600)
    tmp = out.parent / f".{out.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp.xml"
    try:
        with open(tmp, "x", encoding="utf-8") as f:
            f.write(text)
        if validate:
            _validate(tmp, export)
        os.replace(tmp, out)
    except OSError as exc:
        _remove(tmp)
        raise LensfunError(f"{out}: cannot write ({exc.strerror})") from None
    except BaseException:
        _remove(tmp)
        raise
    return out


def _remove(tmp: Path) -> None:
    """Delete the temporary file if there is one (a name too long to create is no file)."""
    with contextlib.suppress(OSError):
        tmp.unlink(missing_ok=True)


def _validate(tmp: Path, export: LensfunExport) -> None:
    try:
        import lensfunpy
    except ImportError:
        return
    try:
        db = lensfunpy.Database(paths=[str(tmp)], load_common=False, load_bundled=False)
    except Exception as exc:  # lensfunpy raises its own XMLFormatError
        raise LensfunError(f"lensfun rejects the exported profile ({exc!r})") from None
    if not any(ln.model == export.model for ln in db.lenses):
        raise LensfunError(f"lensfun reads no lens {export.model!r} from the exported profile")
