"""The comparisons of a validation: a camera model against the prescription's truth.

Each :class:`Comparison` is one checked quantity with its tolerance and verdict;
:class:`LensValidation` holds those of one lens. The builders here compare a
camera model (calibrated or claimed) with the prescription-derived truth
(:class:`camval.trace.mapping.LensTruth`), a measured falloff with the traced
relative illumination, and a calibration's reprojection error with its budget.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from camval.calibrate.central_models import axis_focal_px, is_central_model
from camval.calibrate.opencv import CalibrationResult
from camval.sensor.spec import SensorModel
from camval.targets.definitions import Checkerboard
from camval.trace.analysis import aperture_sigma, relative_illumination
from camval.trace.mapping import LensTruth
from camval.trace.system import OpticalSystem
from camval.validate.compare import (
    CameraIntrinsics,
    comparison_spread,
    distortion_mapping_difference,
    projection_difference,
)
from camval.verdicts import EXIT_CODES, VERDICTS, judge, overall_verdict

__all__ = [
    "EXIT_CODES",
    "VERDICTS",
    "Comparison",
    "LensValidation",
    "covariance_or_none",
    "falloff_comparison",
    "judge",
    "judged",
    "model_comparisons",
    "overall_verdict",
    "reprojection_comparison",
    "residual_vectors",
]


@dataclass(frozen=True)
class Comparison:
    """One checked quantity.

    Attributes
    ----------
    name : str
    value : float
    tolerance : float
        As asked (the defaults or a tolerances file), never raised.
    unit : str
    passed : bool
        ``verdict == "pass"`` (kept for the readers of earlier reports).
    detail : str
        What was compared; for an inconclusive verdict, why.
    noise_sigma : float or None
        1σ of the value (same unit): from the calibration's covariance and the
        truth's own uncertainty; None where the value is known exactly (a claimed
        model against the prescription).
    verdict : str
        One of :data:`VERDICTS`; left empty by a caller that decides by ``passed``
        alone (then ``pass`` or ``fail`` from it).
    """

    name: str
    value: float
    tolerance: float
    unit: str
    passed: bool
    detail: str = ""
    noise_sigma: float | None = None
    verdict: str = ""

    def __post_init__(self) -> None:
        if not self.verdict:
            object.__setattr__(self, "verdict", "pass" if self.passed else "fail")
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}, got {self.verdict!r}")
        object.__setattr__(self, "passed", self.verdict == "pass")

    @property
    def sigma(self) -> float | None:
        """1σ of the value, its unit (``noise_sigma``)."""
        return self.noise_sigma

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        value = self.value if math.isfinite(self.value) else None
        return {
            "name": self.name,
            "value": value,
            "tolerance": self.tolerance,
            "unit": self.unit,
            "verdict": self.verdict,
            "sigma": self.noise_sigma,
            "passed": self.passed,
            "detail": self.detail,
            "noise_sigma": self.noise_sigma,
        }


def judged(
    name: str,
    value: float,
    tolerance: float,
    sigma: float | None,
    unit: str,
    detail: str = "",
) -> Comparison:
    """Build a comparison whose verdict :func:`judge` gives (the reason joins ``detail``)."""
    verdict, why = judge(value, tolerance, sigma, unit)
    if why:
        detail = f"{detail}; {why}" if detail else why
    return Comparison(name, value, tolerance, unit, verdict == "pass", detail, sigma, verdict)


@dataclass(frozen=True)
class LensValidation:
    """The validation of one lens.

    Attributes
    ----------
    lens : str
    passed : bool
        Every comparison passes.
    comparisons : list of Comparison
    settings : dict
        Inputs (with file hashes), model, seed, sensor.
    data : dict
        Curves and maps for the report's plots (JSON-ready).
    """

    lens: str
    passed: bool
    comparisons: list[Comparison]
    settings: dict[str, Any]
    data: dict[str, Any] = field(repr=False)

    @property
    def verdict(self) -> str:
        """``fail`` if a comparison fails, else ``inconclusive`` if one is, else ``pass``."""
        return overall_verdict([c.verdict for c in self.comparisons])

    @property
    def exit_code(self) -> int:
        """0 all pass, 1 a comparison fails, 3 none fails but one is inconclusive."""
        return EXIT_CODES[self.verdict]

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "lens": self.lens,
            "verdict": self.verdict,
            "passed": self.passed,
            "settings": self.settings,
            "comparisons": [c.as_dict() for c in self.comparisons],
            "data": self.data,
        }


def covariance_or_none(
    cal: CalibrationResult, dets: list[Any], corners_mm: np.ndarray
) -> np.ndarray | None:
    """Return the intrinsics' covariance (:func:`~camval.calibrate.covariance.intrinsic_covariance`).

    None for the omnidirectional model, which it does not cover: its comparisons
    then hold to their tolerances alone.
    """
    from camval.calibrate.covariance import intrinsic_covariance

    if cal.camera_model == "omnidir":
        return None
    return intrinsic_covariance(cal, dets, corners_mm)


def model_comparisons(
    cam: CameraIntrinsics,
    truth: LensTruth,
    sensor: SensorModel,
    tol: dict[str, float],
    std: dict[str, float] | None,
    covariance: np.ndarray | None = None,
    truth_sigma: dict[str, float] | None = None,
) -> tuple[list[Comparison], dict[str, Any]]:
    """Compare a camera model with the prescription-derived truth.

    ``std`` (per intrinsic) and ``covariance`` (of ``fx, fy, cx, cy, dist...``)
    are a calibration's; with them each comparison passes within its tolerance
    or three standard deviations of what calibration noise alone gives it, if
    larger (a difference the views cannot resolve is not the model's). A claimed
    model has neither. ``truth_sigma`` (by comparison name, its unit) is the
    truth's own uncertainty for these views
    (:func:`camval.validate.view_bias.non_central_bias`), added in quadrature.

    Returns
    -------
    comparisons : list of Comparison
        Focal lengths, principal point, distortion mapping and projection.
    data : dict
        The distortion curves and the projection-difference vectors (the report's plots).
    """
    out = _focal_and_centre(cam, truth, tol, std, truth_sigma or {})
    mapping, data = _mapping_comparisons(cam, truth, sensor, tol, covariance)
    return out + mapping, data


def _focal_and_centre(
    cam: CameraIntrinsics,
    truth: LensTruth,
    tol: dict[str, float],
    std: dict[str, float] | None,
    truth_sigma: dict[str, float],
) -> list[Comparison]:
    """Compare the focal lengths with ``f_eq / pitch``, the principal point with the axis."""
    out: list[Comparison] = []
    f_true = truth.f_eq_px
    # Mei's omnidirectional model images near the axis with fx / (1 + xi); a central
    # model of camval.calibrate.central_models with its own slope on the axis
    scale = 1.0 + cam.xi if cam.camera_model == "omnidir" and cam.xi is not None else 1.0
    scales = {"fx": scale, "fy": scale}
    axis_px = (cam.K[0, 2], cam.K[1, 2])
    if is_central_model(cam.camera_model):
        (fx_axis, fy_axis), axis_px = axis_focal_px(cam.camera_model, cam.K, cam.dist)
        scales = {"fx": cam.K[0, 0] / fx_axis, "fy": cam.K[1, 1] / fy_axis}
    for axis, f_model in (("fx", cam.K[0, 0]), ("fy", cam.K[1, 1])):
        scale = scales[axis]
        value = f_model / scale
        err = 100 * abs(value / f_true - 1)
        sigma_pct = 100 * std[axis] / scale / f_true if std and axis in std else None
        extra = f" ± {std[axis]:.3g}" if std and axis in std else ""
        name = f"focal_length_{axis}"
        sigma_pct, note = _with_truth_sigma(sigma_pct, truth_sigma.get(name), "%")
        out.append(
            judged(
                name,
                err,
                tol["focal_length_pct"],
                sigma_pct,
                "%",
                f"{axis}{_on_axis(cam.camera_model) if scale != 1.0 else ''} {value:.3f}{extra} px "
                f"against f_eq / pitch {f_true:.3f} px{note}",
            )
        )
    cu, cv = truth.principal_point_px
    dpp = math.hypot(axis_px[0] - cu, axis_px[1] - cv)
    sigma_pp = math.hypot(std.get("cx", 0.0), std.get("cy", 0.0)) if std else None
    sigma_pp, note = _with_truth_sigma(sigma_pp, truth_sigma.get("principal_point"), "px")
    out.append(
        judged(
            "principal_point",
            dpp,
            tol["principal_point_px"],
            sigma_pp,
            "px",
            f"({axis_px[0]:.2f}, {axis_px[1]:.2f}) against the axis at ({cu:.2f}, {cv:.2f})" + note,
        )
    )
    return out


def _on_axis(camera_model: str) -> str:
    """How the detail names a focal length taken on the axis."""
    return " / (1 + xi)" if camera_model in ("omnidir", "ds") else " on the axis"


def _with_truth_sigma(
    sigma: float | None, truth_sigma: float | None, unit: str
) -> tuple[float | None, str]:
    """Add the truth's own σ to a calibration's in quadrature; say so for the detail."""
    if sigma is None or truth_sigma is None:
        return sigma, ""
    combined = math.hypot(sigma, truth_sigma)
    if truth_sigma < 0.1 * combined:
        return combined, ""
    return combined, (
        f"; σ includes {truth_sigma:.2g} {unit} that the boards' spread in distance alone "
        "gives (the lens is not central)"
    )


def _mapping_comparisons(
    cam: CameraIntrinsics,
    truth: LensTruth,
    sensor: SensorModel,
    tol: dict[str, float],
    covariance: np.ndarray | None,
) -> tuple[list[Comparison], dict[str, Any]]:
    """Compare the radial mapping and the 2-D projection with the real chief rays; plot data."""
    r_max = sensor.half_diagonal_mm / sensor.pixel_pitch_mm
    th, r_true, r_model = distortion_mapping_difference(cam, truth, r_max)
    d = r_model - r_true
    dmax = (
        float(np.nanmax(np.abs(d))) if np.isfinite(d).any() and not np.isnan(d).any() else math.inf
    )
    drms = float(np.sqrt(np.mean(d**2))) if not np.isnan(d).any() else math.inf
    uv, diff, rvec = projection_difference(cam, truth)
    mag = np.hypot(diff[:, 0], diff[:, 1])
    pmax = float(np.max(mag)) if np.isfinite(mag).all() else math.inf
    prms = float(np.sqrt(np.mean(mag**2))) if np.isfinite(mag).all() else math.inf
    ang = math.degrees(float(np.linalg.norm(rvec)))
    sig: list[float | None] = [None] * 4
    if covariance is not None:
        s_map, s_proj = comparison_spread(cam, truth, r_max, covariance, rvec)
        sig = [
            float(np.max(s_map)),
            float(np.sqrt(np.mean(s_map**2))),
            float(np.max(s_proj)),
            float(np.sqrt(np.mean(s_proj**2))),
        ]
    out = [
        judged(name, value, tol[f"{name}_px"], sigma, "px", detail)
        for (name, value, detail), sigma in zip(
            (
                (
                    "distortion_mapping_max",
                    dmax,
                    "radial image height, model vs real chief ray, out to the sensor corner",
                ),
                ("distortion_mapping_rms", drms, ""),
                ("projection_difference_max", pmax, f"after a best-fit rotation of {ang:.4f}°"),
                ("projection_difference_rms", prms, ""),
            ),
            sig,
            strict=True,
        )
    ]
    data = {
        "distortion": {
            "field_deg": np.degrees(th).tolist(),
            "true_px": r_true.tolist(),
            "model_px": [None if not np.isfinite(v) else float(v) for v in r_model],
        },
        "projection_difference": {
            "uv": uv.tolist(),
            "diff": [[None if not np.isfinite(v) else float(v) for v in row] for row in diff],
        },
    }
    return out, data


def reprojection_comparison(cal: CalibrationResult, tol: dict[str, float]) -> Comparison:
    """Compare the calibration's RMS reprojection error with its tolerance."""
    return Comparison(
        "reprojection_rms",
        cal.rms_px,
        tol["reprojection_rms_px"],
        "px",
        cal.rms_px <= tol["reprojection_rms_px"],
        f"{sum(v.found for v in cal.views)} of {len(cal.views)} views",
    )


def falloff_comparison(
    system: OpticalSystem,
    truth: LensTruth,
    sensor: SensorModel,
    fall: Any,
    tol: dict[str, float],
    seed: int,
    *,
    real_lens: bool = False,
) -> tuple[Comparison, dict[str, Any]]:
    """Compare the measured falloff with the traced relative illumination, over the sensor.

    The measured falloff is the flat field's radial profile about the fitted centre
    (:class:`camval.calibrate.vignetting.VignettingResult`); the r⁶ polynomial's
    departure from it is reported alongside (a correction format, not the lens).
    The comparison's σ is the profile's noise where the difference is largest
    (``measured_falloff_sigma``: the flat field's pixel scatter, a render's
    sampling noise or a capture's photon noise).
    ``real_lens``: the flat field is a real lens's, so where the lens file's clear
    apertures are estimates the traced falloff carries their σ
    (:func:`camval.trace.analysis.aperture_sigma`); a render through the file itself
    has none.
    """
    top = min(truth.height_px[-1], sensor.half_diagonal_mm / sensor.pixel_pitch_mm)
    if fall.profile_radius_px:
        top = min(top, fall.profile_radius_px[-1])
    radii_px = np.linspace(0, top, 15)
    ri = relative_illumination(
        system,
        heights=15,
        max_height_mm=float(radii_px[-1]) * sensor.pixel_pitch_mm,
        samples=128,
        seed=seed,
    )
    measured = fall.measured_falloff(radii_px)
    polynomial = fall.falloff(radii_px)
    diff = np.abs(measured - ri.relative_illumination)
    fdiff = float(np.max(diff)) if np.isfinite(diff).all() else math.inf
    poly_dev = float(np.nanmax(np.abs(polynomial - measured)))
    detail = (
        f"measured radial profile about the fitted centre ({fall.center_px[0]:.1f}, "
        f"{fall.center_px[1]:.1f}) px; the r⁶ polynomial departs from it by up to {poly_dev:.3f}; "
        + (
            "flare not measurable (no dark reference)"
            if fall.flare_offset is None
            else f"flare {fall.flare_offset:.3g}"
        )
    )
    worst = int(np.argmax(np.nan_to_num(diff, nan=-1.0)))
    # the profile's own noise (the flat field's pixels) where the difference is largest
    noise = float(fall.measured_falloff_sigma(radii_px)[worst])
    if math.isfinite(noise):
        detail += f"; the profile's noise σ {noise:.2g}"
    apertures = 0.0
    if real_lens and system.prescription.semi_diameter_rel_sigma > 0:
        apertures = _estimated_apertures_sigma(system, sensor, radii_px, ri, seed)[worst]
        detail += f"; the lens file's clear apertures are estimates: σ {apertures:.3g}"
    known = math.isfinite(noise) or apertures > 0
    sigma = math.hypot(noise if math.isfinite(noise) else 0.0, apertures) if known else None
    comp = _with_flats_needed(
        judged(
            "falloff_vs_relative_illumination", fdiff, tol["falloff_max_abs"], sigma, "", detail
        ),
        noise,
        apertures,
    )
    data = {
        "radius_px": radii_px.tolist(),
        "measured": [None if not np.isfinite(v) else float(v) for v in measured],
        "fitted": polynomial.tolist(),
        "polynomial_departure_max": poly_dev,
        "relative_illumination": ri.relative_illumination.tolist(),
        "cos4": ri.cos4.tolist(),
    }
    return comp, data


def _estimated_apertures_sigma(
    system: OpticalSystem, sensor: SensorModel, radii_px: np.ndarray, ri: Any, seed: int
) -> np.ndarray:
    """σ of the traced falloff at ``radii_px`` from the lens file's estimated clear apertures.

    :func:`camval.trace.analysis.aperture_sigma` at the comparison's heights, reusing
    the nominal relative illumination ``ri`` already traced.
    """
    return aperture_sigma(
        system,
        heights=len(radii_px),
        max_height_mm=float(radii_px[-1]) * sensor.pixel_pitch_mm,
        samples=128,
        seed=seed,
        nominal=ri.relative_illumination,
    )


def _with_flats_needed(c: Comparison, noise: float, apertures: float) -> Comparison:
    """Add to a falloff the profile's noise leaves unresolved how much more light would resolve it.

    The profile's σ falls as one over the root of the flat fields averaged (or of a
    render's samples per pixel): ``(3 σ_noise / tolerance)²`` of them. Where the
    rest of the σ (estimated apertures, ``apertures``) alone is at or over a
    third of the tolerance, averaging cannot resolve it and nothing is added.
    """
    third = c.tolerance / 3
    if c.verdict != "inconclusive" or not math.isfinite(noise) or noise <= third:
        return c
    if apertures >= third:
        return c
    factor = math.ceil(noise**2 / (third**2 - apertures**2))
    hint = (
        f"about {factor} flat fields like this one averaged (or {factor}x a render's "
        "samples per pixel) would resolve it (σ falls as 1/√light)"
    )
    return replace(c, detail=f"{c.detail}; {hint}")


def residual_vectors(
    dets: list, cal: CalibrationResult, board: Checkerboard
) -> list[dict[str, Any]]:
    """Reprojection residuals (model - detection) of the corners the calibration used."""
    from camval.calibrate.opencv import corners_used
    from camval.calibrate.robust import corner_residuals_px

    used = corners_used(dets, cal)
    return [
        {"image": d.image, "uv": d.corners_px.tolist(), "residual": (-res).tolist()}
        for d, res in zip(used, corner_residuals_px(cal, dets, board.corners_mm), strict=True)
        if d is not None
    ]
