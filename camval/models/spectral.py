"""Spectral geometric model: the full trace at several wavelengths, weighted by the sensor.

The top rung of the fidelity ladder. Glass dispersion moves and blurs images with
wavelength (lateral and axial colour); a monochrome trace at the reference
wavelength misses both. This model holds one geometric model per wavelength node
and the renderer sums their images with the nodes' weights (each node rendered
with its share of the samples per pixel, so the cost is that of one geometric
render plus a bounds table per node).

The default spectrum is the photopic luminous efficiency V(λ) (a Gaussian fit to
the CIE 1924 curve) over five nodes from 470 to 650 nm: what a monochrome sensor
behind a luminance filter, or the green-weighted luminance of a colour one, sees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camval.models.base import CameraRays
from camval.models.geometric import GeometricModel, geometric_model
from camval.optics.paraxial import ParaxialData, paraxial_analysis
from camval.optics.prescription import Prescription

__all__ = ["DEFAULT_WAVELENGTHS_NM", "SpectralModel", "photopic_weight", "spectral_model"]

DEFAULT_WAVELENGTHS_NM = (470.0, 515.0, 560.0, 605.0, 650.0)


def photopic_weight(wavelength_nm: np.ndarray) -> np.ndarray:
    """Return V(λ), Gaussian fit to the CIE 1924 photopic curve (peak 1 near 559 nm)."""
    lam_um = np.asarray(wavelength_nm, dtype=float) / 1000.0
    return 1.019 * np.exp(-285.4 * (lam_um - 0.559) ** 2)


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
    p: Prescription,
    par: ParaxialData,
    *,
    max_film_radius_mm: float,
    wavelengths_nm: tuple[float, ...] = DEFAULT_WAVELENGTHS_NM,
    fresnel: bool = False,
    reference: GeometricModel | None = None,
) -> SpectralModel:
    """Build geometric models at each node, focused (image plane) as ``par``.

    ``reference``: the geometric model at ``par`` when the caller has built it
    already (its bounds table is not traced again).
    """
    lam = np.asarray(wavelengths_nm, dtype=float)
    if lam.ndim != 1 or lam.size < 1 or not np.all(lam > 0):
        raise ValueError(f"wavelengths must be positive nm, got {wavelengths_nm!r}")
    w = photopic_weight(lam)
    w = w / w.sum()
    members = []
    full_stop_mm = p.surfaces[p.stop_index].semi_diameter_mm
    for node in lam:
        # the same stop opening (the f-number follows the wavelength's EFL and pupil)
        # and the same image plane (the camera is focused once) at every wavelength
        open_k = paraxial_analysis(p, wavelength_nm=float(node))
        par_k = paraxial_analysis(
            p,
            focus_mm=None if math.isinf(par.focus_mm) else par.focus_mm,
            f_number=max(
                open_k.f_number_wide_open,
                open_k.f_number_wide_open * full_stop_mm / par.stop_semi_diameter_mm,
            ),
            wavelength_nm=float(node),
        )
        par_k = _with_image_plane(par_k, par)
        members.append(
            geometric_model(p, par_k, max_film_radius_mm=max_film_radius_mm, fresnel=fresnel)
        )
    if reference is None:
        reference = geometric_model(p, par, max_film_radius_mm=max_film_radius_mm, fresnel=fresnel)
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
