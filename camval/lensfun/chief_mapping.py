"""The real chief-ray mapping the lensfun export fits (distortion and TCA).

camval's tracer gives, at one focus, the image height of the chief ray of each field
angle at each wavelength: the real-ray truth that lensfun's distortion and lateral
colour models are fitted to (:mod:`camval.lensfun.distortion_fit`,
:mod:`camval.lensfun.tca_fit`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from camval.lensfun.profile import LensfunError
from camval.optics.paraxial import paraxial_analysis
from camval.optics.prescription import Prescription

__all__ = ["chief_ray_mapping"]

_FIELDS = 64


def chief_ray_mapping(
    p: Prescription, focus_mm: float, corner_mm: float, wavelengths: Sequence[float]
) -> tuple[np.ndarray, list[np.ndarray], float, bool]:
    """Fields (rad) evenly spaced in image height to the corner, and heights (mm) per wavelength.

    Parameters
    ----------
    p : Prescription
    focus_mm : float
        Focus distance from the image plane, mm (``inf`` allowed).
    corner_mm : float
        Image height of the calibration sensor's corner, mm.
    wavelengths : sequence of float
        The wavelengths traced, nm (the fields are spaced evenly in the image height
        of the tracer's default wavelength).

    Returns
    -------
    theta : ndarray of shape (F,)
        Field angles, rad, from the axis to the corner (or as far as the chief rays reach).
    heights : list of ndarray of shape (F,)
        Real chief-ray image heights per wavelength, mm.
    f_eq_mm : float
        Paraxial pinhole-equivalent focal length at this focus, mm.
    covers : bool
        False when the chief rays do not reach the corner.

    Raises
    ------
    LensfunError
        Chief rays that reach too little of the image, or miss it at a wavelength.
    """
    from camval.trace.analysis import reachable_field_rad
    from camval.trace.chief import trace_chief_rays
    from camval.trace.tracer import lens_geometry

    par = paraxial_analysis(p, focus_mm=focus_mm)
    g = lens_geometry(p, par)
    limit = min(reachable_field_rad(par, g), 1.5)
    coarse = np.linspace(0.0, limit * 0.9999, 801)
    h = trace_chief_rays(g, par, coarse).image_height_mm
    ok = np.isfinite(h) & np.concatenate([[True], np.diff(h) > 0])
    end = int(np.argmin(ok)) if not ok.all() else len(h)
    coarse, h = coarse[:end], h[:end]
    if end < 8:
        raise LensfunError(f"{p.name}: chief rays reach too little of the image to fit")
    covers = bool(h[-1] >= corner_mm)
    top = corner_mm if covers else float(h[-1])
    heights = np.linspace(0.0, top, _FIELDS)
    theta = np.interp(heights, h, coarse)
    out = []
    for lam in wavelengths:
        c = trace_chief_rays(g, par, theta, wavelength_nm=lam)
        if not np.all(c.found):
            raise LensfunError(
                f"{p.name}: a chief ray at {lam:g} nm misses the image plane within "
                f"{math.degrees(theta[-1]):.3g}°"
            )
        out.append(np.abs(c.image_height_mm))
    return theta, out, par.f_eq_mm, covers
