"""lensfun's ``pa`` vignetting fitted to the relative illumination by pupil integration.

``1 + k1 r² + k2 r⁴ + k3 r⁶`` fitted (minimax) to the relative illumination
(:func:`camval.trace.analysis.relative_illumination`) at each aperture and distance,
``r`` in half diagonals, on the real (distorted) image, where lensfun applies it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camval.lensfun.minimax import minimax_coefficients
from camval.optics.prescription import Prescription

__all__ = ["VignettingFit", "fit_vignetting"]

_HEIGHTS = 41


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


def fit_vignetting(
    p: Prescription,
    f_number: float,
    traced_f_number: float,
    distance_m: float,
    half_diag_mm: float,
    samples: int,
) -> VignettingFit:
    """Fit lensfun's ``pa`` falloff (minimax) to the relative illumination at one setting.

    Parameters
    ----------
    p : Prescription
    f_number : float
        The f-number written.
    traced_f_number : float
        The f-number traced (wide open where ``f_number`` rounds it).
    distance_m : float
        Focus distance from the image plane, m (``inf`` allowed).
    half_diag_mm : float
        lensfun's vignetting unit (half the sensor's diagonal), mm.
    samples : int
        Pupil samples per axis of the relative-illumination integration.

    Returns
    -------
    VignettingFit
    """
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
    k = minimax_coefficients(m, target)
    residual = float(np.abs(m @ k - target).max())
    return VignettingFit(
        f_number=float(f_number),
        distance_m=float(distance_m),
        traced_f_number=float(traced_f_number),
        k=(float(k[0]), float(k[1]), float(k[2])),
        residual=residual,
        corner_ri=float(ri.relative_illumination[-1]),
    )
