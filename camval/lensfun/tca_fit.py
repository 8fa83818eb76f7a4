"""lensfun's ``poly3`` lateral colour (TCA) fitted to real chief rays at three wavelengths.

``r_red = r_g (b r_g² + c r_g + v)`` (and blue) fitted to the real chief-ray heights
(:func:`~camval.lensfun.chief_mapping.chief_ray_mapping`) at the C line (656.27 nm,
red) and the F line (486.13 nm, blue) against the lens's reference wavelength
(green; d line, 587.56 nm, for the shipped lenses), the reference of the distortion
fit too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camval.lensfun.chief_mapping import chief_ray_mapping
from camval.optics.prescription import Prescription

__all__ = ["TcaFit", "fit_tca"]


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


def fit_tca(
    p: Prescription,
    distance_m: float,
    unit_mm: float,
    corner_mm: float,
    red_nm: float,
    blue_nm: float,
) -> TcaFit:
    """Fit lensfun's ``poly3`` TCA (red and blue against green) at one focus distance.

    Parameters
    ----------
    p : Prescription
    distance_m : float
        Focus distance from the image plane, m (``inf`` allowed).
    unit_mm : float
        lensfun's TCA unit (half the shorter side of the sensor), mm.
    corner_mm : float
        Half the sensor's diagonal: how far the chief rays are fitted, mm.
    red_nm, blue_nm : float
        The red and blue wavelengths; green is the lens's reference wavelength.

    Returns
    -------
    TcaFit
    """
    focus_mm = math.inf if math.isinf(distance_m) else 1000.0 * distance_m
    green_nm = p.reference_wavelength_nm
    _, (hg, hr, hb), _, _ = chief_ray_mapping(p, focus_mm, corner_mm, [green_nm, red_nm, blue_nm])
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
