"""The distortion-and-vignetting map: a central camera that carries the real lens's tables.

One rung of the fidelity ladder between the thick lens and the full trace: every
film point sends one ray from the centre of the paraxial entrance pupil, in the
direction the real chief ray of that image height comes from (the prescription's
distortion), weighted by the traced relative illumination (natural and mechanical
vignetting) instead of cos⁴. It has no aperture and so no defocus blur or
aberrations; it costs what a pinhole costs. Both tables are traced once from the
prescription (:func:`camval.trace.analysis.distortion_curve` and
:func:`camval.trace.analysis.relative_illumination`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from camval.backend import broadcast_inputs
from camval.models.base import CameraRays
from camval.trace.analysis import distortion_curve, relative_illumination
from camval.trace.system import OpticalSystem

__all__ = ["MappedModel", "mapped_model"]


@dataclass(frozen=True)
class MappedModel:
    """Central projection with the real chief-ray mapping and relative illumination.

    Attributes
    ----------
    name : str
        ``"mapped"``.
    image_plane_z_mm : float
    centre_z_mm : float
        Centre of projection (the paraxial entrance pupil), lens frame.
    radius_step_mm : float
        Spacing of the tables' film radii (from 0).
    field_rad : ndarray of shape (R,)
        Field angle of the chief ray that lands at each film radius (NaN beyond the
        lens's reach).
    weight_sr : ndarray of shape (R,)
        Irradiance per unit radiance at each film radius, sr (0 beyond the reach).
    """

    name: str
    image_plane_z_mm: float
    centre_z_mm: float
    radius_step_mm: float
    field_rad: np.ndarray = field(repr=False)
    weight_sr: np.ndarray = field(repr=False)

    def generate_rays(
        self,
        film_xy_mm: Any,
        pupil_u: Any = None,
        *,
        wavelength_nm: float | None = None,
    ) -> CameraRays:
        """One ray per film point from the pupil centre; ``pupil_u`` only sets the shape."""
        if pupil_u is None:
            ops, (xy,) = broadcast_inputs(film_xy_mm)
        else:
            ops, (xy, _) = broadcast_inputs(film_xy_mm, pupil_u)
        xp = ops.xp
        r = xp.hypot(xy[..., 0], xy[..., 1])
        n = len(self.field_rad)
        pos = r / self.radius_step_mm
        i = ops.clip(ops.floor_int(pos), 0, n - 2)
        frac = ops.clip(pos - i, 0.0, 1.0)
        theta_t = ops.to_backend(np.nan_to_num(self.field_rad, nan=-1.0), like=r)
        weight_t = ops.to_backend(self.weight_sr, like=r)
        theta = theta_t[i] * (1 - frac) + theta_t[i + 1] * frac
        weight = weight_t[i] * (1 - frac) + weight_t[i + 1] * frac
        # a film radius whose table neighbours are not both reached is dead
        alive = (theta_t[i] >= 0) & (theta_t[i + 1] >= 0) & (pos <= n - 1)
        theta = ops.where(alive, theta, 0.0)
        safe = ops.where(r > 0, r, 1.0)
        c = ops.where(r > 0, xy[..., 0] / safe, 1.0)
        s = ops.where(r > 0, xy[..., 1] / safe, 0.0)
        st = xp.sin(theta)
        d = ops.stack_last([-c * st, -s * st, -xp.cos(theta)])
        origin = ops.stack_last([0.0 * r, 0.0 * r, 0.0 * r + self.centre_z_mm])
        return CameraRays(origin, d, ops.where(alive, weight, 0.0), alive)


def mapped_model(
    system: OpticalSystem, *, max_film_radius_mm: float, table_radii: int = 257
) -> MappedModel:
    """Trace the distortion and relative-illumination tables of a lens at its focus and f-number.

    Parameters
    ----------
    max_film_radius_mm : float
        Largest film radius the model will be asked for (the sensor's half diagonal).
    table_radii : int
        Film radii in the tables (evenly spaced from 0).
    """
    par = system.paraxial
    fields = np.linspace(0.0, math.degrees(system.reachable_field_rad) * 0.9999, 513)
    c = distortion_curve(system, field_deg=fields)
    h = np.abs(c.image_height_mm)
    ok = np.isfinite(h)
    rising = np.concatenate([[True], np.diff(np.where(ok, h, -1.0)) > 0]) & ok
    end = int(np.argmin(rising)) if not rising.all() else len(h)
    h, th = h[:end], np.radians(fields[:end])
    radii = np.linspace(0.0, max_film_radius_mm, table_radii)
    theta = np.where(radii <= h[-1], np.interp(radii, h, th), np.nan)
    reach = float(min(max_film_radius_mm, h[-1]))
    ri = relative_illumination(system, heights=65, max_height_mm=reach, samples=128, seed=0)
    weight = np.interp(radii, ri.image_height_mm, ri.irradiance_per_radiance_sr)
    weight = np.where(np.isfinite(theta), weight, 0.0)
    return MappedModel(
        "mapped",
        par.image_plane_z_mm,
        par.entrance_pupil_z_mm,
        float(radii[1] - radii[0]),
        theta,
        weight,
    )
