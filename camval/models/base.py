"""The one interface of camval's lens models, from pinhole to the full real-ray trace.

A lens model turns film points and aperture samples into object-space rays with
radiometric weights. Conventions (lens frame: z along the axis toward the image,
first vertex at z = 0, mm):

* ``film_xy_mm`` of shape (..., 2): points on the image plane ``z = image_plane_z_mm``.
* ``pupil_u`` of shape (..., 2): aperture samples in [0, 1)², uniform (stratified or
  low-discrepancy by the caller).
* The rays leave toward the scene (direction with z < 0), from a point on or in
  front of the lens.
* ``weight``: irradiance per unit scene radiance carried by the sample, in sr; its
  mean over uniform ``pupil_u`` is ``E / L`` at that film point, so an image is
  ``L`` times the sample mean. Dead samples have weight 0 and ``alive`` False.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from camval.backend import get_ops

__all__ = ["CameraRays", "LensModel", "disk_sample"]


@dataclass(frozen=True)
class CameraRays:
    """Object-space rays of film samples.

    Attributes
    ----------
    origin, direction : ndarray of shape (..., 3)
        Lens frame, mm; unit directions toward the scene.
    weight : ndarray of shape (...)
        Irradiance per unit radiance, sr (0 for dead samples).
    alive : ndarray of bool, shape (...)
    """

    origin: np.ndarray
    direction: np.ndarray
    weight: np.ndarray
    alive: np.ndarray


class LensModel(Protocol):
    """What every lens model provides."""

    name: str
    image_plane_z_mm: float

    def generate_rays(
        self, film_xy_mm: np.ndarray, pupil_u: np.ndarray, *, wavelength_nm: float | None = None
    ) -> CameraRays:
        """Object-space rays for film points and aperture samples (broadcast together)."""
        ...


def disk_sample(u: Any, radius_mm: Any) -> tuple[Any, Any]:
    """Map [0, 1)² samples to a disk, area-preserving (Shirley-Chiu concentric map).

    Parameters
    ----------
    u : array of shape (..., 2)
        numpy or torch.
    radius_mm : float

    Returns
    -------
    x, y : arrays of shape (...)
    """
    ops = get_ops(u)
    xp = ops.xp
    a = 2.0 * u[..., 0] - 1.0
    b = 2.0 * u[..., 1] - 1.0
    use_a = xp.abs(a) > xp.abs(b)
    safe_a = ops.where(a == 0, 1.0, a)
    safe_b = ops.where(b == 0, 1.0, b)
    r = ops.where(use_a, a, b)
    phi = ops.where(
        use_a, (math.pi / 4) * (b / safe_a), (math.pi / 2) - (math.pi / 4) * (a / safe_b)
    )
    r = ops.where((a == 0) & (b == 0), 0.0, r)
    return radius_mm * r * xp.cos(phi), radius_mm * r * xp.sin(phi)
