"""The lens prescription: validated surfaces, materials and the aperture stop.

A :class:`Prescription` is plain, immutable data in millimetres, surfaces ordered
from the object (scene) side to the image side. It is built by the readers in
:mod:`camval.optics.lensfile`, :mod:`camval.optics.pbrt` and
:mod:`camval.optics.zemax`, and checked once, here, for what makes a lens
unphysical. Sign convention: a radius is positive when the centre of curvature lies
on the image side of the vertex; ``inf`` is a flat surface.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from camval.errors import PrescriptionError
from camval.optics.glass import AIR, Material

__all__ = ["MAX_ASPHERE_ORDER", "Prescription", "SensorSpec", "Surface", "sag_mm", "surface_sag_mm"]


def sag_mm(radius_mm: float, r_mm: np.ndarray | float) -> np.ndarray:
    """Sag of a spherical surface at radial height ``r_mm``.

    Uses the form ``c r² / (1 + sqrt(1 - c² r²))`` with ``c = 1 / radius``, which is
    exact for flat surfaces (``c = 0``) and free of cancellation for large radii.

    Parameters
    ----------
    radius_mm : float
        Signed radius of curvature in mm (``inf`` for flat).
    r_mm : float or ndarray of shape (...)
        Radial height in mm, ``|r| < |radius|``.

    Returns
    -------
    ndarray of shape (...)
        Axial displacement of the surface from its vertex plane, in mm
        (positive toward the image).
    """
    c = 0.0 if math.isinf(radius_mm) else 1.0 / radius_mm
    r2 = np.asarray(r_mm, dtype=float) ** 2
    return c * r2 / (1.0 + np.sqrt(np.maximum(1.0 - c * c * r2, 0.0)))


MAX_ASPHERE_ORDER = 20
"""Highest power of r in an even asphere's polynomial (``asphere`` holds A4 ... A20)."""


def surface_sag_mm(surface: Surface, r_mm: np.ndarray | float) -> np.ndarray:
    """Sag of a surface (sphere, conic or even asphere) at radial height ``r_mm``.

    ``z = c r² / (1 + sqrt(1 - (1 + k) c² r²)) + A2 r² + A4 r⁴ + ... + A20 r²⁰``
    with ``c`` the vertex curvature, ``k`` the conic constant, ``A2`` =
    ``surface.asphere_r2`` and ``(A4, A6, ...)`` = ``surface.asphere``.

    Parameters
    ----------
    surface : Surface
    r_mm : float or ndarray of shape (...)
        Radial height, mm.

    Returns
    -------
    ndarray of shape (...)
        Axial displacement from the vertex plane, mm (positive toward the image);
        NaN where the conic's square root is undefined (``(1 + k) c² r² > 1``).
    """
    c = surface.curvature_per_mm
    r2 = np.asarray(r_mm, dtype=float) ** 2
    arg = 1.0 - (1.0 + surface.conic) * c * c * r2
    with np.errstate(invalid="ignore"):
        z = np.where(arg >= 0.0, c * r2 / (1.0 + np.sqrt(np.maximum(arg, 0.0))), np.nan)
    z = z + surface.asphere_r2 * r2
    power = r2 * r2
    for a in surface.asphere:
        z = z + a * power
        power = power * r2
    return z


@dataclass(frozen=True)
class Surface:
    """One refracting surface or the aperture stop.

    Attributes
    ----------
    radius_mm : float
        Signed radius of curvature, mm; ``inf`` is flat.
    thickness_mm : float
        Axial distance to the next surface's vertex, mm. Ignored on the last
        surface: the image plane is placed by focusing.
    material : Material
        Medium after this surface (toward the image).
    semi_diameter_mm : float
        Clear aperture radius, mm. On the stop, the wide-open stop radius.
    is_stop : bool
        True for the aperture stop.
    line : int or None
        Line in the source file where the surface is defined (for messages).
    conic : float
        Conic constant ``k`` (0 sphere, -1 paraboloid, < -1 hyperboloid).
    asphere : tuple of float
        Even-asphere coefficients of r⁴, r⁶, ..., r²⁰ (A4 first; mm^(1-2i)).
    asphere_r2 : float
        Coefficient of r² (OpticStudio's EVENASPH PARM 1; 1/mm), added to the
        sag; the paraxial power comes from ``c + 2 A2``.
    """

    radius_mm: float
    thickness_mm: float
    material: Material
    semi_diameter_mm: float
    is_stop: bool = False
    line: int | None = None
    conic: float = 0.0
    asphere: tuple[float, ...] = ()
    asphere_r2: float = 0.0

    @property
    def paraxial_curvature_per_mm(self) -> float:
        """Curvature of the sag at the vertex, ``c + 2 A2`` (the conic and r⁴... add none)."""
        return self.curvature_per_mm + 2.0 * self.asphere_r2

    @property
    def is_aspheric(self) -> bool:
        """True for a conic or polynomial surface (anything but a plain sphere or plane)."""
        return self.conic != 0.0 or self.asphere_r2 != 0.0 or any(a != 0.0 for a in self.asphere)

    @property
    def curvature_per_mm(self) -> float:
        """Curvature ``1 / radius`` in 1/mm (0 for a flat surface)."""
        return 0.0 if math.isinf(self.radius_mm) else 1.0 / self.radius_mm


@dataclass(frozen=True)
class SensorSpec:
    """Sensor size, as a lens file's default (the full sensor model comes later).

    Attributes
    ----------
    width_mm, height_mm : float
        Active area, mm.
    """

    width_mm: float
    height_mm: float

    @property
    def diagonal_mm(self) -> float:
        """Diagonal of the active area, mm."""
        return math.hypot(self.width_mm, self.height_mm)


@dataclass(frozen=True)
class Prescription:
    """A validated lens prescription.

    Construction validates the lens and raises :class:`PrescriptionError` naming
    the file and surface when it is not physical.

    Attributes
    ----------
    name : str
        Short identifier (the file stem for shipped lenses).
    surfaces : tuple of Surface
        From the object side to the image side; exactly one has ``is_stop``.
    reference_wavelength_nm : float
        Wavelength at which the design's values are quoted (d line by default).
    title : str
        Human-readable description.
    source : dict
        Provenance: ``citation``, ``via``, ``licence``, ``notes`` (all optional).
    f_number : float or None
        Default f-number setting (None: wide open).
    focus_mm : float
        Default focus distance, object to image plane, mm (``inf`` default).
    sensor : SensorSpec or None
        Default sensor.
    half_field_deg : float or None
        Design half field (the field that fills the design image circle), degrees.
    path : Path or None
        File the prescription was read from.
    source_format : str
        ``"camval-toml"``, ``"pbrt-dat"`` or ``"zemax-zmx"``.
    semi_diameter_rel_sigma : float
        Relative 1σ of every clear aperture but the stop's where the file calls
        them estimates (derived, not the maker's); 0 where they are the design's.
        The σ of what depends on them (the traced falloff) follows from it.
    estimates_reason : str
        Why they are estimates (the file's ``[estimates] reason``).
    """

    name: str
    surfaces: tuple[Surface, ...]
    reference_wavelength_nm: float = 587.5618
    title: str = ""
    source: dict[str, str] = field(default_factory=dict)
    f_number: float | None = None
    focus_mm: float = math.inf
    sensor: SensorSpec | None = None
    half_field_deg: float | None = None
    path: Path | None = None
    source_format: str = "camval-toml"
    semi_diameter_rel_sigma: float = 0.0
    estimates_reason: str = ""

    def __post_init__(self) -> None:
        _validate(self)

    # -- derived views -------------------------------------------------------
    @property
    def stop_index(self) -> int:
        """0-based index of the aperture stop surface."""
        return next(i for i, s in enumerate(self.surfaces) if s.is_stop)

    @property
    def lens_length_mm(self) -> float:
        """Axial distance from the first to the last vertex, mm."""
        return float(sum(s.thickness_mm for s in self.surfaces[:-1]))

    @property
    def vertex_z_mm(self) -> np.ndarray:
        """Vertex positions along the axis, first vertex at 0, shape (N,), mm."""
        t = [s.thickness_mm for s in self.surfaces[:-1]]
        return np.concatenate([[0.0], np.cumsum(t)])

    def media(self) -> tuple[Material, ...]:
        """Media in order: object space, then the medium after each surface (N + 1)."""
        return (AIR, *(s.material for s in self.surfaces))

    def indices(self, wavelength_nm: float) -> np.ndarray:
        """Refractive index of each medium at ``wavelength_nm``, shape (N + 1,)."""
        return np.array([float(m.index(wavelength_nm)) for m in self.media()])

    @property
    def n_glass_air_surfaces(self) -> int:
        """Number of glass-air interfaces (``k`` of the τ = 0.95^k transmittance rule)."""
        media = self.media()
        return sum(1 for a, b in itertools.pairwise(media) if a.is_air != b.is_air)

    def where(self, index: int) -> str:
        """Location prefix ``"file:line: surface k"`` for messages about a surface."""
        s = self.surfaces[index]
        loc = "" if self.path is None else f"{self.path}"
        if self.path is not None and s.line is not None:
            loc += f":{s.line}"
        return f"{loc}: surface {index + 1}" if loc else f"surface {index + 1}"

    # -- transformations -----------------------------------------------------
    def scaled(self, factor: float) -> Prescription:
        """Return the same design scaled by ``factor`` (radii, thicknesses, apertures).

        The sag scales with the lens: the coefficient A_2i of r^2i is multiplied by
        ``factor ** (1 - 2i)`` (A2 by ``1 / factor``); the conic is unchanged.
        """
        if not factor > 0:
            raise PrescriptionError(self.path, f"scale factor must be > 0, got {factor}")
        surfaces = tuple(
            replace(
                s,
                radius_mm=s.radius_mm * factor,
                thickness_mm=s.thickness_mm * factor,
                semi_diameter_mm=s.semi_diameter_mm * factor,
                **(_scaled_asphere(s, factor) if s.is_aspheric else {}),
            )
            for s in self.surfaces
        )
        sensor = None
        if self.sensor is not None:
            sensor = SensorSpec(self.sensor.width_mm * factor, self.sensor.height_mm * factor)
        return replace(
            self,
            name=f"{self.name}x{factor:g}",
            surfaces=surfaces,
            focus_mm=self.focus_mm * factor,
            sensor=sensor,
        )

    def reversed(self) -> Prescription:
        """Return the lens turned around: image side first, radii signs flipped.

        The sag changes sign: every asphere coefficient is negated, the conic kept.
        """
        n = len(self.surfaces)
        media = self.media()
        surfaces = []
        for j in range(n):
            s = self.surfaces[n - 1 - j]
            thickness = self.surfaces[n - 2 - j].thickness_mm if j < n - 1 else 0.0
            surfaces.append(
                replace(
                    s,
                    radius_mm=-s.radius_mm,
                    thickness_mm=thickness,
                    material=media[n - 1 - j],
                    line=None,
                    **(_reversed_asphere(s) if s.is_aspheric else {}),
                )
            )
        return replace(self, name=f"{self.name}-reversed", surfaces=tuple(surfaces))


def _validate(p: Prescription) -> None:
    """Raise PrescriptionError for the first unphysical property found."""
    path = p.path
    surfaces = p.surfaces
    if len(surfaces) < 2:
        raise PrescriptionError(path, "a lens needs at least two surfaces")
    stops = [i for i, s in enumerate(surfaces) if s.is_stop]
    if not stops:
        raise PrescriptionError(path, "no aperture stop: mark exactly one surface with stop = true")
    if len(stops) > 1:
        listed = ", ".join(str(i + 1) for i in stops)
        raise PrescriptionError(
            path, f"surfaces {listed} are all marked as the stop; keep exactly one"
        )
    if not (p.reference_wavelength_nm > 0 and math.isfinite(p.reference_wavelength_nm)):
        raise PrescriptionError(
            path, f"reference wavelength must be > 0 nm, got {p.reference_wavelength_nm}"
        )
    for i, s in enumerate(surfaces):
        where = p.where(i)
        for label, value in (
            ("radius", s.radius_mm),
            ("thickness", s.thickness_mm),
            ("semi_diameter", s.semi_diameter_mm),
            ("n_d", s.material.n_d),
        ):
            if math.isnan(value) or (label != "radius" and math.isinf(value)):
                raise PrescriptionError(None, f"{where}: {label} is {value}; give a number")
        if s.radius_mm == 0:
            raise PrescriptionError(
                None, f"{where}: radius 0 is not a surface; use inf for a flat surface"
            )
        if not s.semi_diameter_mm > 0:
            raise PrescriptionError(
                None, f"{where}: semi-diameter {s.semi_diameter_mm} mm must be > 0"
            )
        if s.is_aspheric:
            _check_asphere(p, i)
        elif s.semi_diameter_mm >= abs(s.radius_mm):
            raise PrescriptionError(
                None,
                f"{where}: semi-diameter {s.semi_diameter_mm} mm is not below |radius| "
                f"{abs(s.radius_mm)} mm; a sphere cannot be that wide (is the aperture a "
                "diameter? halve it)",
            )
        if s.material.n_d < 1.0:
            raise PrescriptionError(
                None, f"{where}: index n_d = {s.material.n_d} is below 1; glass has n_d > 1"
            )
        if not s.material.V_d > 0:
            raise PrescriptionError(
                None, f"{where}: Abbe number V_d = {s.material.V_d} must be > 0"
            )
    media = p.media()
    stop = stops[0]
    if media[stop + 1] != media[stop] and math.isinf(surfaces[stop].radius_mm):
        raise PrescriptionError(
            None,
            f"{p.where(stop)}: the flat stop changes the medium; give the stop the "
            "material of the space it sits in",
        )
    if not surfaces[-1].material.is_air:
        raise PrescriptionError(
            None, f"{p.where(len(surfaces) - 1)}: the last surface must exit into air"
        )
    for i in range(len(surfaces) - 1):
        _check_gap(p, i)


def _check_gap(p: Prescription, i: int) -> None:
    """Check that surfaces i and i+1 do not cross within their common aperture."""
    a, b = p.surfaces[i], p.surfaces[i + 1]
    if a.thickness_mm < 0:
        raise PrescriptionError(
            None,
            f"{p.where(i)}: thickness {a.thickness_mm} mm is negative, so surfaces "
            f"{i + 1} and {i + 2} cross; thicknesses must be >= 0",
        )
    r_max = min(a.semi_diameter_mm, b.semi_diameter_mm)
    r = np.linspace(0.0, r_max, 129)
    gap = a.thickness_mm + _profile_mm(b, r) - _profile_mm(a, r)
    if gap.min() >= -1e-12 * max(1.0, a.thickness_mm):
        return
    k = int(np.argmin(gap))
    if gap[1] < 0:
        raise PrescriptionError(
            None,
            f"{p.where(i)}: thickness {a.thickness_mm} mm makes surfaces {i + 1} and "
            f"{i + 2} cross near the axis; increase it",
        )
    kind = "glass" if not a.material.is_air else "air gap"
    raise PrescriptionError(
        None,
        f"{p.where(i)}: negative edge thickness: surfaces {i + 1} and {i + 2} collide "
        f"({kind} {gap[k]:.4g} mm thick at height {r[k]:.4g} mm); increase the "
        f"thickness {a.thickness_mm} mm or reduce the semi-diameters",
    )


def _profile_mm(s: Surface, r_mm: np.ndarray) -> np.ndarray:
    """Sag of ``s`` at ``r_mm``: the sphere formula for spheres (unchanged), else the real sag."""
    if s.is_aspheric:
        return surface_sag_mm(s, r_mm)
    return sag_mm(s.radius_mm, r_mm)


def _scaled_asphere(s: Surface, factor: float) -> dict[str, object]:
    """Asphere fields of ``s`` for the lens scaled by ``factor`` (A_2i times factor^(1-2i))."""
    return {
        "asphere_r2": s.asphere_r2 / factor,
        "asphere": tuple(a * factor ** (-3 - 2 * j) for j, a in enumerate(s.asphere)),
    }


def _reversed_asphere(s: Surface) -> dict[str, object]:
    """Asphere fields of ``s`` turned around (the sag changes sign; the conic does not)."""
    return {"asphere_r2": -s.asphere_r2, "asphere": tuple(-a for a in s.asphere)}


def _check_asphere(p: Prescription, i: int) -> None:
    """Check a conic or even-asphere surface: finite terms, at most r^20, sag defined."""
    s = p.surfaces[i]
    where = p.where(i)
    terms = (MAX_ASPHERE_ORDER - 2) // 2
    if len(s.asphere) > terms:
        raise PrescriptionError(
            None,
            f"{where}: {len(s.asphere)} asphere coefficients; at most {terms} (r^4 ... "
            f"r^{MAX_ASPHERE_ORDER}) are supported; drop the higher terms",
        )
    for label, value in (
        ("conic", s.conic),
        ("asphere_r2", s.asphere_r2),
        *tuple((f"asphere coefficient of r^{2 * j + 4}", a) for j, a in enumerate(s.asphere)),
    ):
        if not math.isfinite(value):
            raise PrescriptionError(None, f"{where}: {label} is {value}; give a finite number")
    c = s.curvature_per_mm
    rim = (1.0 + s.conic) * c * c * s.semi_diameter_mm**2
    r = np.linspace(0.0, s.semi_diameter_mm, 257)
    if rim >= 1.0 or not np.all(np.isfinite(surface_sag_mm(s, r))):
        r_max = math.inf if (1.0 + s.conic) <= 0 else 1.0 / (abs(c) * math.sqrt(1.0 + s.conic))
        raise PrescriptionError(
            None,
            f"{where}: the sag of this conic (radius {s.radius_mm} mm, conic {s.conic}) is "
            f"undefined beyond r = {r_max:.6g} mm, inside the semi-diameter "
            f"{s.semi_diameter_mm} mm; reduce the semi-diameter, or change the radius or "
            "conic (is the aperture a diameter? halve it)",
        )
