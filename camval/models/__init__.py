"""Lens models behind one interface: pinhole, thin lens, thick lens, geometric."""

from __future__ import annotations

from typing import Literal

from camval.models.approximate import (
    PinholeModel,
    ThickLensModel,
    pinhole_model,
    thick_lens_model,
    thin_lens_model,
)
from camval.models.base import CameraRays, LensModel, disk_sample
from camval.models.geometric import GeometricModel, geometric_model
from camval.optics.paraxial import paraxial_analysis
from camval.optics.prescription import Prescription

__all__ = [
    "CameraRays",
    "GeometricModel",
    "LensModel",
    "ModelName",
    "PinholeModel",
    "ThickLensModel",
    "disk_sample",
    "geometric_model",
    "make_model",
    "pinhole_model",
    "thick_lens_model",
    "thin_lens_model",
]

ModelName = Literal["pinhole", "thin", "thick", "geometric"]


def make_model(
    kind: ModelName,
    p: Prescription,
    *,
    focus_mm: float | None = None,
    f_number: float | None = None,
    wavelength_nm: float | None = None,
    max_film_radius_mm: float = 25.0,
    fresnel: bool = False,
) -> LensModel:
    """Build the lens model ``kind`` of a prescription at a focus and f-number.

    ``fresnel`` makes the geometric model weight each ray by its own Fresnel
    transmittance (the approximate models take a transmittance in the exposure).
    """
    par = paraxial_analysis(p, focus_mm=focus_mm, f_number=f_number, wavelength_nm=wavelength_nm)
    if kind == "pinhole":
        return pinhole_model(par)
    if kind == "thin":
        return thin_lens_model(par)
    if kind == "thick":
        return thick_lens_model(par)
    if kind == "geometric":
        return geometric_model(p, par, max_film_radius_mm=max_film_radius_mm, fresnel=fresnel)
    from camval.errors import CamvalError

    raise CamvalError(f"unknown lens model {kind!r}; use pinhole, thin, thick or geometric")
