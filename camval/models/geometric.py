"""The geometric lens model (Kolb 1995): every ray traced through the prescription.

Film samples are turned into rays toward the rear of the lens and traced out of the
front with the real-ray tracer. The aperture samples are spread over precomputed
exit-pupil bounds, as pbrt does: for a table of film radii, a coarse grid over the
plane of the rear vertex finds the box through which rays pass; a film point uses
the union of the boxes at the two radii around it, rotated to its azimuth. Each
sample's weight is ``A cos⁴θ / Δz²`` (``A`` the box area, ``Δz`` film to rear
plane, θ the ray's angle to the axis), so the mean over uniform samples is the
pupil-integrated irradiance per unit radiance of DESIGN.md; dead rays weigh 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from camval.backend import broadcast_inputs, get_ops
from camval.models.base import CameraRays
from camval.optics.paraxial import ParaxialData
from camval.trace.pupil import exit_pupil_bounds, rear_plane_rays, rear_plane_weight
from camval.trace.system import OpticalSystem
from camval.trace.tracer import LensGeometry

__all__ = ["GeometricModel", "geometric_model"]


@dataclass(frozen=True)
class GeometricModel:
    """Real-ray lens model with exit-pupil bounds.

    Attributes
    ----------
    name : str
        ``"geometric"``.
    image_plane_z_mm : float
    geometry : LensGeometry
    paraxial : ParaxialData
    radii_mm : ndarray of shape (R,)
        Film radii of the bounds table.
    bounds : ndarray of shape (R, 4)
        From :func:`exit_pupil_bounds`.
    """

    name: str
    image_plane_z_mm: float
    geometry: LensGeometry
    paraxial: ParaxialData
    radii_mm: np.ndarray = field(repr=False)
    bounds: np.ndarray = field(repr=False)
    fused: bool = False
    fresnel: bool = False

    def _box(self, r: Any) -> Any:
        """Union of the bounds at the two table radii around each film radius."""
        ops = get_ops(r)
        radii = ops.to_backend(self.radii_mm, like=r)
        table = ops.to_backend(self.bounds, like=r)
        i = ops.clip(ops.searchsorted(radii, r) - 1, 0, len(self.radii_mm) - 2)
        a, b = table[i], table[i + 1]
        empty_a = (a[..., 1] <= a[..., 0])[..., None]
        empty_b = (b[..., 1] <= b[..., 0])[..., None]
        a = ops.where(empty_a, b, a)
        b = ops.where(empty_b, a, b)
        xp = ops.xp
        return ops.stack_last(
            [
                xp.minimum(a[..., 0], b[..., 0]),
                xp.maximum(a[..., 1], b[..., 1]),
                xp.minimum(a[..., 2], b[..., 2]),
                xp.maximum(a[..., 3], b[..., 3]),
            ]
        )

    def generate_rays(
        self, film_xy_mm: Any, pupil_u: Any, *, wavelength_nm: float | np.ndarray | None = None
    ) -> CameraRays:
        """Trace film samples out of the front of the lens (numpy or torch arrays).

        ``wavelength_nm`` may be one per sample (spectral rendering).
        """
        lam = self.paraxial.wavelength_nm if wavelength_nm is None else wavelength_nm
        ops, (xy, u) = broadcast_inputs(film_xy_mm, pupil_u)
        r = ops.xp.hypot(xy[..., 0], xy[..., 1])
        if float(r.max()) > self.radii_mm[-1] * (1 + 1e-12):
            from camval.errors import CamvalError

            raise CamvalError(
                f"film point at radius {float(r.max()):.4g} mm is beyond the model's bounds table "
                f"({self.radii_mm[-1]:.4g} mm); build the model with a larger max_film_radius_mm"
            )
        box = self._box(r)
        bx = box[..., 0] + u[..., 0] * (box[..., 1] - box[..., 0])
        by = box[..., 2] + u[..., 1] * (box[..., 3] - box[..., 2])
        area = (box[..., 1] - box[..., 0]) * (box[..., 3] - box[..., 2])
        # rotate the box from the film point's azimuth 0 to its azimuth
        safe = ops.where(r > 0, r, 1.0)
        c = ops.where(r > 0, xy[..., 0] / safe, 1.0)
        s = ops.where(r > 0, xy[..., 1] / safe, 0.0)
        plane = ops.stack_last([c * bx - s * by, s * bx + c * by])
        use_fused = self.fused and ops.name == "numpy"
        out, d = rear_plane_rays(
            self.geometry,
            self.paraxial,
            xy,
            plane,
            wavelength_nm=lam,
            fused=use_fused,
            fresnel=self.fresnel,
        )
        alive = out.alive & (area > 0)
        weight = ops.where(alive, rear_plane_weight(self.geometry, self.paraxial, area, d), 0.0)
        if self.fresnel:
            weight = weight * out.transmittance
        return CameraRays(out.origin, out.direction, weight, alive)


def geometric_model(
    system: OpticalSystem,
    *,
    max_film_radius_mm: float,
    table_radii: int = 64,
    grid: int = 64,
    fused: bool | None = None,
    fresnel: bool = False,
) -> GeometricModel:
    """Geometric model of a lens at its focus and f-number.

    Parameters
    ----------
    max_film_radius_mm : float
        Largest film radius the model will be asked for (the sensor's half diagonal).
    table_radii, grid : int
        Size of the exit-pupil bounds table and of its coarse grid.
    fused : bool, optional
        Trace with the fused numba kernel (default: when numba is installed).
    fresnel : bool
        Weight each ray by its Fresnel transmittance through the (uncoated) lens.
    """
    from camval.trace.fused import fused_available

    use_fused = fused_available() if fused is None else fused
    g, par = system.geometry, system.paraxial
    radii = np.linspace(0.0, max_film_radius_mm, table_radii)
    bounds = exit_pupil_bounds(g, par, radii, grid=grid)
    return GeometricModel(
        "geometric", par.image_plane_z_mm, g, par, radii, bounds, use_fused, fresnel
    )
