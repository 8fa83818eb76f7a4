"""Lens models behind one interface, the fidelity ladder from pinhole to spectral trace."""

from __future__ import annotations

from typing import Literal

from camval.models.approximate import (
    PinholeDofModel,
    PinholeModel,
    ThickLensModel,
    pinhole_dof_model,
    pinhole_model,
    thick_lens_model,
    thin_lens_model,
)
from camval.models.base import CameraRays, LensModel, disk_sample
from camval.models.geometric import GeometricModel, geometric_model
from camval.models.mapped import MappedModel, mapped_model
from camval.models.spectral import SpectralModel, spectral_model
from camval.optics.prescription import Prescription
from camval.trace.system import OpticalSystem, system_of

__all__ = [
    "LADDER",
    "CameraRays",
    "GeometricModel",
    "LensModel",
    "MappedModel",
    "ModelName",
    "PinholeDofModel",
    "PinholeModel",
    "SpectralModel",
    "ThickLensModel",
    "disk_sample",
    "geometric_model",
    "make_model",
    "mapped_model",
    "pinhole_dof_model",
    "pinhole_model",
    "spectral_model",
    "thick_lens_model",
    "thin_lens_model",
]

ModelName = Literal["pinhole", "pinhole_dof", "thin", "thick", "mapped", "geometric", "spectral"]

# the fidelity ladder, cheapest first
LADDER: tuple[str, ...] = (
    "pinhole",
    "pinhole_dof",
    "thin",
    "thick",
    "mapped",
    "geometric",
    "spectral",
)


def make_model(
    kind: ModelName,
    lens: Prescription | OpticalSystem,
    *,
    focus_mm: float | None = None,
    f_number: float | None = None,
    wavelength_nm: float | None = None,
    max_film_radius_mm: float = 25.0,
    fresnel: bool = False,
) -> LensModel:
    """Build the lens model ``kind`` of a lens at a focus and f-number.

    ``lens`` is a prescription (the settings left out are its file's defaults) or
    an :class:`camval.trace.system.OpticalSystem` (it keeps its own setting where
    ``focus_mm``, ``f_number`` or ``wavelength_nm`` is None). ``fresnel`` makes the geometric model weight each ray by its own Fresnel
    transmittance (the approximate models take a transmittance in the exposure).
    """
    system = system_of(lens, focus_mm=focus_mm, f_number=f_number, wavelength_nm=wavelength_nm)
    par = system.paraxial
    if kind == "pinhole":
        return pinhole_model(par)
    if kind == "pinhole_dof":
        return pinhole_dof_model(par)
    if kind == "mapped":
        return mapped_model(system, max_film_radius_mm=max_film_radius_mm)
    if kind == "spectral":
        return spectral_model(system, max_film_radius_mm=max_film_radius_mm, fresnel=fresnel)
    if kind == "thin":
        return thin_lens_model(par)
    if kind == "thick":
        return thick_lens_model(par)
    if kind == "geometric":
        return geometric_model(system, max_film_radius_mm=max_film_radius_mm, fresnel=fresnel)
    from camval.errors import CamvalError

    raise CamvalError(f"unknown lens model {kind!r}; use one of {', '.join(LADDER)}")
