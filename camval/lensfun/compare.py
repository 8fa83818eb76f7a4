"""A lensfun profile held against the prescription (``camval check-model --lensfun``).

lensfun's users measured their lens on photographs; camval traces the design. Three
comparisons, each in lensfun's own terms (:mod:`camval.lensfun.profile`), over the
profile's calibration sensor (where it was measured):

* **distortion**: lensfun's model maps an ideal radius ``r_u`` (``f tan θ``, or the
  projection of a fisheye profile's type) to ``r_d``; the prescription's real chief
  ray at field θ lands at ``h(θ)``. lensfun fits leave the scale of ``r_u`` loosely
  fixed (its ``real-focal`` is rarely given), so ``r_u = s f_eq tan θ`` with the focal
  scale ``s`` fitted by least squares, reported, and the remaining difference
  ``L(s f_eq tan θ) - h(θ)`` is the shape difference, mm.
* **vignetting**: lensfun's ``pa`` falloff at each aperture and distance it has
  against the prescription's relative illumination (pupil integration). A real camera
  adds its sensor's angular response (microlenses, stack): the difference is
  reported as it is.
* **lateral colour**: lensfun's red and blue radii (against green) against the
  prescription's chief rays at the C (656.3 nm) and F (486.1 nm) lines against the d
  line (587.6 nm), on the d line's image plane. A camera's channels are broad bands,
  not these lines: an approximation, said in the report.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from camval.errors import CamvalError
from camval.lensfun.profile import (
    LensfunProfile,
    distorted_radius,
    find_profile,
    tca_radius,
    vignetting_gain,
)
from camval.optics.prescription import Prescription

__all__ = ["LENSFUN_TOLERANCES", "check_lensfun", "distortion_comparison"]

# name: (tolerance, unit, what it bounds). A patent example that is its production
# design should agree with a good lensfun profile to a few hundredths of a mm.
LENSFUN_TOLERANCES: dict[str, tuple[float, str, str]] = {
    "lensfun_distortion_max_mm": (
        0.05,
        "mm",
        "largest radial difference, lensfun's distortion vs the real chief ray, after the focal scale",
    ),
    "lensfun_distortion_rms_mm": (0.02, "mm", "RMS of that difference"),
    "lensfun_vignetting_max": (
        0.1,
        "",
        "largest |lensfun falloff - relative illumination| at one aperture and distance",
    ),
    "lensfun_tca_max_mm": (
        0.01,
        "mm",
        "largest difference of the red or blue radius against green, lensfun vs C/F lines",
    ),
}

LINE_C_NM, LINE_D_NM, LINE_F_NM = 656.2725, 587.5618, 486.1327

# ideal image height (mm) of field angle θ (rad) at focal length f (mm), per lensfun's
# lens types (lensfun.h: lfLensType)
_PROJECTIONS = {
    "rectilinear": lambda f, t: f * np.tan(t),
    "fisheye": lambda f, t: f * t,
    "fisheye_equisolid": lambda f, t: 2.0 * f * np.sin(0.5 * t),
    "fisheye_stereographic": lambda f, t: 2.0 * f * np.tan(0.5 * t),
    "fisheye_orthographic": lambda f, t: f * np.sin(t),
    "fisheye_thoby": lambda f, t: 1.47 * f * np.sin(0.713 * t),
}
_FIELDS = 121


def _fields(p: Prescription, par: Any, top_mm: float) -> tuple[np.ndarray, np.ndarray, str]:
    """Field angles (rad) whose real chief rays reach image heights 0..top_mm, and heights."""
    from camval.trace.analysis import reachable_field_rad
    from camval.trace.chief import trace_chief_rays
    from camval.trace.tracer import lens_geometry

    g = lens_geometry(p, par)
    limit = reachable_field_rad(par, g)
    theta = np.linspace(0.0, limit, 4 * _FIELDS)
    chief = trace_chief_rays(g, par, theta)
    ok = chief.found & np.isfinite(chief.image_height_mm)
    theta, h = theta[ok], chief.image_height_mm[ok]
    order = np.argsort(h)
    theta, h = theta[order], h[order]
    note = ""
    if h[-1] < top_mm:
        note = (
            f"the prescription's chief rays reach {h[-1]:.2f} mm, short of the calibration "
            f"sensor's {top_mm:.2f} mm half diagonal: compared out to {h[-1]:.2f} mm"
        )
        top_mm = float(h[-1])
    want = np.linspace(0.0, top_mm, _FIELDS)
    return np.interp(want, h, theta), want, note


def distortion_comparison(
    p: Prescription, profile: LensfunProfile, focal_mm: float, par: Any
) -> dict[str, Any]:
    """Compare lensfun's distortion with the real chief-ray mapping (see the module text).

    Returns
    -------
    dict
        ``model``, ``terms``, ``focal_scale``, ``max_difference_mm``,
        ``rms_difference_mm``, ``max_prescription_pct``, ``note`` and ``curve``
        (``image_height_mm``, ``prescription_pct``, ``lensfun_pct`` per point).
    """
    from scipy.optimize import minimize_scalar

    terms = profile.distortion(focal_mm)
    if terms is None:
        raise CamvalError(f"{profile.model}: lensfun has no distortion data at {focal_mm:g} mm")
    top = 0.5 * math.hypot(*profile.sensor_mm)
    theta, h, note = _fields(p, par, top)
    f = par.f_eq_mm
    unit = profile.distortion_unit_mm
    # lensfun's r_u is the ideal image of the profile's lens type (its distortion is
    # the departure from that projection)
    projection = _PROJECTIONS.get(profile.lens_type)
    if projection is None:
        raise CamvalError(
            f"{profile.model}: lensfun lens type {profile.lens_type!r} is not compared "
            f"(known: {', '.join(sorted(_PROJECTIONS))})"
        )
    rect = projection(f, theta)

    def lensfun_h(scale: float) -> np.ndarray:
        return distorted_radius(terms, scale * rect / unit) * unit

    fit = minimize_scalar(
        lambda s: float(np.sum((lensfun_h(s) - h) ** 2)),
        bounds=(0.8, 1.25),
        method="bounded",
        options={"xatol": 1e-12},
    )
    scale = float(fit.x)
    diff = lensfun_h(scale) - h
    # both as distortion against the same ideal height f_eq tan θ (lensfun's after its
    # focal scale), so that the curves differ by what the shape difference says; on
    # the axis, the limit (the next field's value)
    with np.errstate(invalid="ignore", divide="ignore"):
        pres_pct = 100.0 * (h - rect) / rect
        lf_pct = 100.0 * (lensfun_h(scale) - rect) / rect
    pres_pct[theta <= 0] = 0.0
    lf_pct[theta <= 0] = lf_pct[1] if len(lf_pct) > 1 else 0.0
    return {
        "model": terms.model,
        "terms": list(terms.terms),
        "focal_scale": scale,
        "max_difference_mm": float(np.max(np.abs(diff))),
        "rms_difference_mm": float(np.sqrt(np.mean(diff**2))),
        "max_prescription_pct": float(pres_pct[np.argmax(np.abs(pres_pct))]),
        "note": note,
        "curve": [
            {"image_height_mm": float(a), "prescription_pct": float(b), "lensfun_pct": float(c)}
            for a, b, c in zip(h, pres_pct, lf_pct, strict=True)
        ],
    }


def _vignetting(
    p: Prescription, profile: LensfunProfile, focal_mm: float, settings: list[tuple[float, float]]
) -> list[dict[str, Any]]:
    from camval.trace.analysis import aperture_sigma, relative_illumination

    top = profile.vignetting_unit_mm
    out = []
    for f_number, distance_m in settings:
        v = profile.vignetting(focal_mm, f_number, distance_m)
        if v is None:
            continue
        focus = math.inf if distance_m >= 1e3 else distance_m * 1000.0
        try:
            ri = relative_illumination(
                p, heights=21, max_height_mm=top, f_number=f_number, focus_mm=focus
            )
        except CamvalError as exc:
            # a setting the prescription cannot take (a macro's close focus by unit
            # focusing, ...): said, not compared
            out.append({"f_number": f_number, "distance_m": distance_m, "error": str(exc)})
            continue
        lf = vignetting_gain(v, ri.image_height_mm / top)
        diff = lf - ri.relative_illumination
        # the truth's own 1σ where the lens file's clear apertures are estimates
        truth_sigma = None
        if p.semi_diameter_rel_sigma > 0:
            sigma = aperture_sigma(
                p,
                heights=21,
                max_height_mm=top,
                f_number=f_number,
                focus_mm=focus,
                nominal=ri.relative_illumination,
            )
            truth_sigma = float(sigma[int(np.argmax(np.abs(diff)))])
        out.append(
            {
                "f_number": f_number,
                "distance_m": distance_m,
                "max_difference": float(np.max(np.abs(diff))),
                "truth_sigma": truth_sigma,
                "curve": [
                    {"image_height_mm": float(a), "prescription": float(b), "lensfun": float(c)}
                    for a, b, c in zip(
                        ri.image_height_mm, ri.relative_illumination, lf, strict=True
                    )
                ],
            }
        )
    return out


def _tca(p: Prescription, profile: LensfunProfile, focal_mm: float, par: Any) -> dict | None:
    from camval.trace.chief import trace_chief_rays
    from camval.trace.tracer import lens_geometry

    t = profile.tca(focal_mm)
    if t is None:
        return None
    top = 0.5 * math.hypot(*profile.sensor_mm)
    theta, h_d, _ = _fields(p, par, top)
    g = lens_geometry(p, par)
    unit = profile.distortion_unit_mm
    channel = {}
    for name, lam, lf in zip(
        ("red", "blue"), (LINE_C_NM, LINE_F_NM), tca_radius(t, h_d / unit), strict=True
    ):
        h = trace_chief_rays(g, par, theta, wavelength_nm=lam).image_height_mm
        diff = np.nan_to_num(lf * unit - h, nan=0.0)
        channel[name] = {
            "wavelength_nm": lam,
            "max_difference_mm": float(np.max(np.abs(diff))),
            "prescription_shift_mm": float(np.nanmax(np.abs(h - h_d))),
            "lensfun_shift_mm": float(np.max(np.abs(lf * unit - h_d))),
        }
    return {
        "model": t.model,
        "green_nm": LINE_D_NM,
        "red": channel["red"],
        "blue": channel["blue"],
        "note": "camera channels are bands, compared here with the C, d and F lines",
    }


def check_lensfun(
    lens: str | Path | Prescription,
    model: str,
    *,
    maker: str | None = None,
    crop_factor: float | None = None,
    focal_mm: float | None = None,
    f_number: float | None = None,
    distance_m: float | None = None,
    xml_path: str | Path | None = None,
    tolerances: str | Path | None = None,
) -> Any:
    """Compare a lensfun profile with the lens's prescription.

    Parameters
    ----------
    lens : name, path or Prescription
    model, maker, crop_factor, xml_path
        The profile (:func:`camval.lensfun.profile.find_profile`).
    focal_mm : float, optional
        Focal length of the profile to use; default the profile's own for a prime,
        required for a zoom.
    f_number, distance_m : float, optional
        Restrict the vignetting comparison to this aperture / distance (default every
        setting lensfun has at that focal length). ``distance_m`` also sets the focus
        for the distortion and colour comparisons (default infinity).

    Returns
    -------
    LensValidation
        Comparisons (verdicts as for any claimed model) and ``data["lensfun"]``.
    """
    from camval.optics.library import load_lens
    from camval.optics.paraxial import paraxial_analysis
    from camval.validate.run import LensValidation, _lens_provenance
    from camval.validate.tolerances import load_tolerances

    p = lens if isinstance(lens, Prescription) else load_lens(lens)
    prof = find_profile(model, maker=maker, crop_factor=crop_factor, xml_path=xml_path)
    focal_mm = _profile_focal_mm(prof, focal_mm)
    focus = math.inf if distance_m is None or distance_m >= 1e3 else distance_m * 1000.0
    par = paraxial_analysis(p, focus_mm=focus)
    tol = load_tolerances(tolerances, p.name, LENSFUN_TOLERANCES)
    dist = distortion_comparison(p, prof, focal_mm, par)
    settings = _vignetting_settings(prof, focal_mm, f_number, distance_m)
    vig = _vignetting(p, prof, focal_mm, settings) if settings else []
    tca = _tca(p, prof, focal_mm, par)
    comps = _comparisons(dist, vig, tca, tol)
    doc = {
        "lens": {"maker": prof.maker, "model": prof.model, "source": prof.source},
        "crop_factor": prof.crop_factor,
        "aspect_ratio": prof.aspect_ratio,
        "focal_mm": focal_mm,
        "distortion": dist,
        "vignetting": vig,
        "vignetting_note": "" if vig else f"{prof.model}: lensfun has no vignetting data here",
        "tca": tca,
    }
    run_settings = {
        "lens": _lens_provenance(p),
        "lensfun": doc["lens"] | {"crop_factor": prof.crop_factor, "focal_mm": focal_mm},
        "focus_mm": None if math.isinf(par.focus_mm) else par.focus_mm,
        "f_eq_mm": par.f_eq_mm,
        "tolerances": {k: tol[k] for k in LENSFUN_TOLERANCES},
    }
    return LensValidation(
        p.name, all(c.passed for c in comps), comps, run_settings, {"lensfun": doc}
    )


def _profile_focal_mm(prof: LensfunProfile, focal_mm: float | None) -> float:
    """Return the focal length to compare at: the one asked for, or a prime's own.

    Raises
    ------
    CamvalError
        A zoom with no focal length asked for.
    """
    lo, hi = prof.focal_range_mm
    if focal_mm is None:
        if hi - lo > 1e-6:
            raise CamvalError(
                f"{prof.model} is a zoom ({lo:g}-{hi:g} mm): pass --focal with the focal length"
            )
        focal_mm = lo
    return focal_mm


def _vignetting_settings(
    prof: LensfunProfile, focal_mm: float, f_number: float | None, distance_m: float | None
) -> list[tuple[float, float]]:
    """Return the (f-number, distance) settings to compare the falloff at.

    The profile's own at ``focal_mm``, restricted to ``f_number`` and ``distance_m``
    where given (a setting the profile lacks is asked of it as given: lensfun
    interpolates).
    """
    settings = sorted(
        {(n, d) for fo, n, d in prof.vignetting_settings if abs(fo - focal_mm) < 1e-6}
    )
    if f_number is not None:
        settings = [s for s in settings if abs(s[0] - f_number) < 1e-3] or [
            (f_number, distance_m or 1e4)
        ]
    if distance_m is not None:
        settings = [s for s in settings if abs(s[1] - distance_m) < 1e-3 * max(1, distance_m)] or [
            (s[0], distance_m) for s in settings
        ]
    return settings


def _comparisons(
    dist: dict[str, Any], vig: list[dict[str, Any]], tca: dict | None, tol: dict[str, float]
) -> list[Any]:
    """Return the verdicts of the distortion, falloff and colour comparisons, in that order."""
    from camval.validate.comparisons import Comparison, judged

    comps = [
        Comparison(
            "lensfun_distortion_max",
            dist["max_difference_mm"],
            tol["lensfun_distortion_max_mm"],
            "mm",
            dist["max_difference_mm"] <= tol["lensfun_distortion_max_mm"],
            f"{dist['model']} after a focal scale of {dist['focal_scale']:.5f}; the "
            f"prescription's distortion reaches {dist['max_prescription_pct']:+.2f} %"
            + (f"; {dist['note']}" if dist["note"] else ""),
        ),
        Comparison(
            "lensfun_distortion_rms",
            dist["rms_difference_mm"],
            tol["lensfun_distortion_rms_mm"],
            "mm",
            dist["rms_difference_mm"] <= tol["lensfun_distortion_rms_mm"],
            "",
        ),
    ]
    for v in vig:
        if "error" in v:
            continue
        detail = (
            "lensfun's falloff against traced relative illumination (a camera adds its "
            "sensor's angular response)"
        )
        if v.get("truth_sigma") is not None:
            detail += (
                f"; the lens file's clear apertures are estimates: σ {v['truth_sigma']:.3g} "
                "from narrowing them by their stated uncertainty"
            )
        comps.append(
            judged(
                f"lensfun_vignetting_f{v['f_number']:g}_{v['distance_m']:g}m",
                v["max_difference"],
                tol["lensfun_vignetting_max"],
                v.get("truth_sigma"),
                "",
                detail,
            )
        )
    if tca is not None:
        worst = max(tca["red"]["max_difference_mm"], tca["blue"]["max_difference_mm"])
        comps.append(
            Comparison(
                "lensfun_tca_max",
                worst,
                tol["lensfun_tca_max_mm"],
                "mm",
                worst <= tol["lensfun_tca_max_mm"],
                f"{tca['model']}; red vs C line, blue vs F line (bands, not lines)",
            )
        )
    return comps
