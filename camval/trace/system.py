"""A lens at its settings: the prescription with what is derived from it, computed once.

An :class:`OpticalSystem` is a prescription at one f-number, focus and
wavelength. Its paraxial data, tracer geometry and widest chief-ray field are
derived on first use and kept, and every layer above the tracer (the lens models,
the scene, the validation) takes the system instead of a prescription it would
derive the same data from again::

    system = optical_system(load_lens("dgauss.50mm"), f_number=8.0)
    system.paraxial.f_eq_mm          # paraxial_analysis, once
    near = system.at(focus_mm=800.0)  # the same lens focused at 800 mm
    near.at(focus_mm=800.0) is near  # settings already derived are reused

A system and the siblings :meth:`OpticalSystem.at` makes share one table of
systems by setting, so a walk that asks for the same setting twice derives it
once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from camval.optics.paraxial import ParaxialData, paraxial_analysis
from camval.optics.prescription import Prescription
from camval.trace.chief import max_chief_field_rad, trace_chief_rays
from camval.trace.tracer import LensGeometry, lens_geometry

__all__ = ["OpticalSystem", "from_paraxial", "optical_system", "reachable_field_rad", "system_of"]

# the setting a sibling keeps when :meth:`OpticalSystem.at` is not told otherwise
_KEEP: Any = object()

Setting = tuple[float | None, float, float]


@dataclass(frozen=True, eq=False)
class OpticalSystem:
    """A prescription at one setting, with its derived data computed once.

    Make one with :func:`optical_system`; the fields hold the resolved setting
    (the lens file's defaults filled in).

    Attributes
    ----------
    prescription : Prescription
    f_number : float or None
        The asked f-number (narrows the stop); None: wide open.
    focus_mm : float
        Object distance from the image plane, mm (``inf``: infinity).
    wavelength_nm : float
        Wavelength of the paraxial data and the chief rays, nm.
    """

    prescription: Prescription
    f_number: float | None
    focus_mm: float
    wavelength_nm: float
    _family: dict[Setting, OpticalSystem] = field(repr=False, compare=False)

    @property
    def name(self) -> str:
        """The lens's name."""
        return self.prescription.name

    @cached_property
    def paraxial(self) -> ParaxialData:
        """First-order data at this setting (:func:`camval.optics.paraxial_analysis`)."""
        return paraxial_analysis(
            self.prescription,
            wavelength_nm=self.wavelength_nm,
            focus_mm=self.focus_mm,
            f_number=self.f_number,
        )

    @cached_property
    def geometry(self) -> LensGeometry:
        """Tracer geometry, the stop narrowed to this f-number."""
        return lens_geometry(self.prescription, self.paraxial)

    @cached_property
    def reachable_field_rad(self) -> float:
        """Widest field whose chief ray reaches the image plane (:func:`reachable_field_rad`), rad."""
        return reachable_field_rad(self.paraxial, self.geometry)

    def at(
        self,
        *,
        f_number: float | None = _KEEP,
        focus_mm: float | None = _KEEP,
        wavelength_nm: float | None = _KEEP,
    ) -> OpticalSystem:
        """Return the same lens at another setting (a setting not given is kept).

        ``None`` means what it means to :func:`optical_system`: the lens file's
        default. A setting this system or a sibling already has returns that
        system, with what it has derived.
        """
        p = self.prescription
        key = (
            self.f_number if f_number is _KEEP else _f_number(p, f_number),
            self.focus_mm if focus_mm is _KEEP else _focus(p, focus_mm),
            self.wavelength_nm if wavelength_nm is _KEEP else _wavelength(p, wavelength_nm),
        )
        if key not in self._family:
            self._family[key] = OpticalSystem(p, *key, self._family)
        return self._family[key]


def _f_number(p: Prescription, f_number: float | None) -> float | None:
    return p.f_number if f_number is None else float(f_number)


def _focus(p: Prescription, focus_mm: float | None) -> float:
    return float(p.focus_mm if focus_mm is None else focus_mm)


def _wavelength(p: Prescription, wavelength_nm: float | None) -> float:
    return float(p.reference_wavelength_nm if wavelength_nm is None else wavelength_nm)


def optical_system(
    prescription: Prescription,
    *,
    f_number: float | None = None,
    focus_mm: float | None = None,
    wavelength_nm: float | None = None,
) -> OpticalSystem:
    """Make a lens at a setting; each setting left out is the lens file's default.

    Parameters
    ----------
    prescription : Prescription
    f_number : float, optional
        Narrows the stop; default: the file's f-number, else wide open.
    focus_mm : float, optional
        Object distance from the image plane, mm; default: the file's focus, else
        infinity.
    wavelength_nm : float, optional
        Default: the prescription's reference wavelength.

    Returns
    -------
    OpticalSystem
        Nothing is derived yet: the paraxial data is computed on first use
        (bad settings raise :class:`camval.errors.FocusError` then).
    """
    p = prescription
    key = (_f_number(p, f_number), _focus(p, focus_mm), _wavelength(p, wavelength_nm))
    family: dict[Setting, OpticalSystem] = {}
    family[key] = OpticalSystem(p, *key, family)
    return family[key]


def from_paraxial(prescription: Prescription, paraxial: ParaxialData) -> OpticalSystem:
    """Return the system at the setting ``paraxial`` was derived for, holding it.

    For code that already has the paraxial data of a setting: the system is keyed
    by the data's own f-number, focus and wavelength and uses ``paraxial`` itself
    (not a new analysis), so what it derives from it is what that data gives.
    """
    key = (float(paraxial.f_number), float(paraxial.focus_mm), float(paraxial.wavelength_nm))
    family: dict[Setting, OpticalSystem] = {}
    system = family[key] = OpticalSystem(prescription, *key, family)
    # cached_property stores its value in the instance's __dict__: this is that value
    system.__dict__["paraxial"] = paraxial
    return system


def system_of(
    lens: Prescription | OpticalSystem,
    *,
    f_number: float | None = None,
    focus_mm: float | None = None,
    wavelength_nm: float | None = None,
) -> OpticalSystem:
    """Return the system a function given a prescription or a system works on.

    A prescription becomes :func:`optical_system` at the settings given (None: the
    file's default). A system keeps its own setting where a keyword is None and
    moves to the settings given otherwise (:meth:`OpticalSystem.at`).
    """
    if isinstance(lens, OpticalSystem):
        asked = {
            k: v
            for k, v in (
                ("f_number", f_number),
                ("focus_mm", focus_mm),
                ("wavelength_nm", wavelength_nm),
            )
            if v is not None
        }
        return lens.at(**asked) if asked else lens
    if not isinstance(lens, Prescription):
        raise TypeError(f"expected a Prescription or an OpticalSystem, got {type(lens).__name__}")
    return optical_system(lens, f_number=f_number, focus_mm=focus_mm, wavelength_nm=wavelength_nm)


def reachable_field_rad(par: ParaxialData, geometry: LensGeometry) -> float:
    """Widest field whose chief ray reaches the image plane through the stop centre.

    The chief rays of every field from the axis out to it reach the image plane:
    the first gap in a scan from the axis ends the range, refined by bisection to
    1e-9 of the widest angle that leaves the front of the lens. (A lens whose rear
    elements clip chief rays that its front still passes, such as the telephoto at
    a close focus, reaches far less than that angle.)
    """
    limit = max_chief_field_rad(geometry, par)
    if limit <= 0:
        return 0.0
    fields = limit * np.linspace(0.0, 1.0, 801)
    found = trace_chief_rays(geometry, par, fields).found
    if found.all():
        return float(limit)
    first_gap = int(np.argmin(found))
    if first_gap == 0:
        return 0.0
    lo, hi = float(fields[first_gap - 1]), float(fields[first_gap])
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if trace_chief_rays(geometry, par, np.array([mid])).found[0]:
            lo = mid
        else:
            hi = mid
    return lo
