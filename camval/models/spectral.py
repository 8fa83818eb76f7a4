"""Spectral geometric model: the full trace at several wavelengths, weighted by the sensor.

The top rung of the fidelity ladder. Glass dispersion moves and blurs images with
wavelength (lateral and axial colour); a monochrome trace at the reference
wavelength misses both. This model holds one geometric model per wavelength node
and the renderer sums their images with the nodes' weights (each node rendered
with its share of the samples per pixel, so the cost is that of one geometric
render plus a bounds table per node).

The default spectrum is the photopic luminous efficiency V(λ) (the CIE 1924
table, interpolated linearly) over five nodes from 470 to 650 nm: what a monochrome sensor
behind a luminance filter, or the green-weighted luminance of a colour one, sees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camval.models.base import CameraRays
from camval.models.geometric import GeometricModel, geometric_model
from camval.optics.paraxial import ParaxialData
from camval.trace.system import OpticalSystem, from_paraxial

__all__ = ["DEFAULT_WAVELENGTHS_NM", "SpectralModel", "photopic_weight", "spectral_model"]

DEFAULT_WAVELENGTHS_NM = (470.0, 515.0, 560.0, 605.0, 650.0)


# CIE 1924 photopic luminous efficiency V(λ) (identical to the CIE 1931 ȳ): every
# 10 nm from 380 to 780 nm, and every 5 nm from 470 to 650 nm where the nodes lie
_V_TABLE_NM = np.concatenate(
    [np.arange(380.0, 470.0, 10.0), np.arange(470.0, 650.0, 5.0), np.arange(650.0, 781.0, 10.0)]
)
_V_TABLE = np.array(
    [
        *(0.000039, 0.00012, 0.000396, 0.00121, 0.004, 0.0116, 0.023, 0.038, 0.06),
        *(0.09098, 0.1126, 0.13902, 0.1693, 0.20802, 0.2586, 0.323, 0.4073, 0.503, 0.6082),
        *(0.71, 0.7932, 0.862, 0.91485, 0.954, 0.9803, 0.99495, 1.0, 0.995, 0.9786, 0.952),
        *(0.9154, 0.87, 0.8163, 0.757, 0.6949, 0.631, 0.5668, 0.503, 0.4412, 0.381, 0.321),
        *(0.265, 0.217, 0.175, 0.1382),
        *(0.107, 0.061, 0.032, 0.017, 0.00821, 0.004102, 0.002091, 0.001047, 0.00052),
        *(0.000249, 0.00012, 0.00006, 0.00003, 0.000015),
    ]
)


def photopic_weight(wavelength_nm: np.ndarray) -> np.ndarray:
    """Return V(λ), the CIE 1924 photopic table interpolated linearly (1 at 555 nm).

    Zero outside 380-780 nm.
    """
    lam = np.asarray(wavelength_nm, dtype=float)
    return np.interp(lam, _V_TABLE_NM, _V_TABLE, left=0.0, right=0.0)


@dataclass(frozen=True)
class SpectralModel:
    """Geometric models at wavelength nodes with their weights.

    Attributes
    ----------
    name : str
        ``"spectral"``.
    image_plane_z_mm : float
    members : tuple of GeometricModel
        One per node, all with the same image plane (the reference focus).
    wavelengths_nm : tuple of float
    weights : tuple of float
        Sum to 1.
    reference : GeometricModel
        The model at the reference wavelength (for where points image).
    """

    name: str
    image_plane_z_mm: float
    members: tuple[GeometricModel, ...]
    wavelengths_nm: tuple[float, ...]
    weights: tuple[float, ...]
    reference: GeometricModel

    def generate_rays(
        self, film_xy_mm: np.ndarray, pupil_u: np.ndarray, *, wavelength_nm: float | None = None
    ) -> CameraRays:
        """Rays of the node nearest ``wavelength_nm`` (default: the reference model)."""
        if wavelength_nm is None:
            return self.reference.generate_rays(film_xy_mm, pupil_u)
        k = int(np.argmin(np.abs(np.asarray(self.wavelengths_nm) - wavelength_nm)))
        return self.members[k].generate_rays(film_xy_mm, pupil_u)


def spectral_model(
    system: OpticalSystem,
    *,
    max_film_radius_mm: float,
    wavelengths_nm: tuple[float, ...] = DEFAULT_WAVELENGTHS_NM,
    fresnel: bool = False,
    reference: GeometricModel | None = None,
) -> SpectralModel:
    """Build geometric models at each node, focused (image plane) as ``system``.

    ``reference``: the geometric model of ``system`` when the caller has built it
    already (its bounds table is not traced again).
    """
    lam = np.asarray(wavelengths_nm, dtype=float)
    if lam.ndim != 1 or lam.size < 1 or not np.all(lam > 0):
        raise ValueError(f"wavelengths must be positive nm, got {wavelengths_nm!r}")
    w = photopic_weight(lam)
    w = w / w.sum()
    p, par = system.prescription, system.paraxial
    members = []
    full_stop_mm = p.surfaces[p.stop_index].semi_diameter_mm
    for node in lam:
        # the same stop opening (the f-number follows the wavelength's EFL and pupil)
        # and the same image plane (the camera is focused once) at every wavelength
        open_k = system.at(f_number=None, focus_mm=None, wavelength_nm=float(node)).paraxial
        par_k = system.at(
            focus_mm=None if math.isinf(par.focus_mm) else par.focus_mm,
            f_number=max(
                open_k.f_number_wide_open,
                open_k.f_number_wide_open * full_stop_mm / par.stop_semi_diameter_mm,
            ),
            wavelength_nm=float(node),
        ).paraxial
        member = from_paraxial(p, _with_image_plane(par_k, par))
        members.append(
            geometric_model(member, max_film_radius_mm=max_film_radius_mm, fresnel=fresnel)
        )
    if reference is None:
        reference = geometric_model(system, max_film_radius_mm=max_film_radius_mm, fresnel=fresnel)
    return SpectralModel(
        "spectral",
        par.image_plane_z_mm,
        tuple(members),
        tuple(float(x) for x in lam),
        tuple(float(x) for x in w),
        reference,
    )


def _with_image_plane(par: ParaxialData, reference: ParaxialData) -> ParaxialData:
    """Give another wavelength's paraxial data the reference's sensor position."""
    from dataclasses import replace

    return replace(
        par,
        total_track_mm=reference.total_track_mm,
        film_distance_mm=reference.film_distance_mm,
        focus_mm=reference.focus_mm,
    )
