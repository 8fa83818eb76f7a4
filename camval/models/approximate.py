"""Pinhole, thin-lens and thick-lens models, all derived from the paraxial analysis.

* Pinhole: projection through the entrance-pupil centre with the pinhole-equivalent
  focal length ``f_eq`` (DESIGN.md), so that a calibrated camera's fx equals
  ``f_eq / pitch``. No blur.
* Thin lens: one plane at distance ``b`` in front of the image plane (``1/a + 1/b =
  1/f``), an aperture disk of diameter ``EFL / N`` in it; rays through the disk
  aim at the conjugate point of the film point (depth of field).
* Thick lens: the same with the front and rear principal planes apart (Kolb,
  Heidrich): a ray reaching the rear principal plane leaves the front one at the
  same height.

Radiometric weight of all three: the simplified law ``E / L = (π / 4) cos⁴θ / N_w²``,
with N_w the working f-number (``f_number`` at infinity) and θ the angle of the
film point seen from the centre of projection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camval.backend import broadcast_inputs, get_ops
from camval.models.base import CameraRays, disk_sample
from camval.optics.approx import thick_lens, thin_lens
from camval.optics.paraxial import ParaxialData

__all__ = [
    "PinholeDofModel",
    "PinholeModel",
    "ThickLensModel",
    "pinhole_dof_model",
    "pinhole_model",
    "thick_lens_model",
    "thin_lens_model",
]


def _film_points(par: ParaxialData, film_xy_mm: np.ndarray) -> np.ndarray:
    xy = np.asarray(film_xy_mm, dtype=float)
    return np.concatenate([xy, np.full((*xy.shape[:-1], 1), par.image_plane_z_mm)], axis=-1)


@dataclass(frozen=True)
class PinholeModel:
    """Perspective projection through the entrance pupil centre.

    Attributes
    ----------
    name : str
    image_plane_z_mm : float
    centre_z_mm : float
        Centre of projection (the paraxial entrance pupil), lens frame.
    f_eq_mm : float
        Pinhole-equivalent focal length at the focus.
    working_f_number : float
    """

    name: str
    image_plane_z_mm: float
    centre_z_mm: float
    f_eq_mm: float
    working_f_number: float

    def generate_rays(
        self,
        film_xy_mm: np.ndarray,
        pupil_u: np.ndarray | None = None,
        *,
        wavelength_nm: float | None = None,
    ) -> CameraRays:
        """Rays through the centre; ``pupil_u`` is ignored (a pinhole has no aperture)."""
        ops = get_ops(film_xy_mm)
        xy = film_xy_mm if ops.name == "torch" else np.asarray(film_xy_mm, dtype=float)
        if pupil_u is not None:
            xy = ops.broadcast_to(
                xy, tuple(np.broadcast_shapes(tuple(xy.shape), tuple(pupil_u.shape)))
            )
        d = ops.cat_last([-xy, ops.full((*xy.shape[:-1], 1), -self.f_eq_mm, like=xy)])
        d = d / ops.norm_last(d)
        origin = ops.cat_last([0.0 * d[..., :2], 0.0 * d[..., 2:] + self.centre_z_mm])
        cos_t = -d[..., 2]
        weight = (math.pi / 4.0) * cos_t**4 / self.working_f_number**2
        return CameraRays(origin, d, weight, weight >= 0)


def pinhole_model(par: ParaxialData) -> PinholeModel:
    """Pinhole model of a lens at the focus and f-number of ``par``."""
    return PinholeModel(
        name="pinhole",
        image_plane_z_mm=par.image_plane_z_mm,
        centre_z_mm=par.entrance_pupil_z_mm,
        f_eq_mm=par.f_eq_mm,
        working_f_number=par.working_f_number,
    )


@dataclass(frozen=True)
class ThickLensModel:
    """Thin or thick lens: principal planes, focal length, aperture at the rear plane.

    Attributes
    ----------
    name : {"thin", "thick"}
    image_plane_z_mm : float
    front_principal_z_mm, rear_principal_z_mm : float
        H and H' in the lens frame (equal for the thin lens).
    efl_mm, aperture_radius_mm, image_distance_mm, focus_a_mm : float
        Focal length, aperture radius (``EFL / 2N``), ``b`` (H' to the image plane)
        and ``a`` (object to H, ``inf`` at infinity).
    working_f_number : float
        ``b / (2 aperture_radius)``.
    """

    name: str
    image_plane_z_mm: float
    front_principal_z_mm: float
    rear_principal_z_mm: float
    efl_mm: float
    aperture_radius_mm: float
    image_distance_mm: float
    focus_a_mm: float

    @property
    def working_f_number(self) -> float:
        """Working f-number of the model."""
        return self.image_distance_mm / (2.0 * self.aperture_radius_mm)

    def generate_rays(
        self, film_xy_mm: np.ndarray, pupil_u: np.ndarray, *, wavelength_nm: float | None = None
    ) -> CameraRays:
        """Rays from aperture samples toward the conjugate of each film point."""
        ops, (xy, u) = broadcast_inputs(film_xy_mm, pupil_u)
        ax, ay = disk_sample(u, self.aperture_radius_mm)
        b = self.image_distance_mm
        # chief direction: from the film point through H', continuing from H (nodal points)
        if math.isinf(self.focus_a_mm):
            d = ops.stack_last([-xy[..., 0], -xy[..., 1], 0.0 * ax - b])
        else:
            # the conjugate point lies a / b times the film point's offset, on the far side
            scale = self.focus_a_mm / b
            d = ops.stack_last(
                [-xy[..., 0] * scale - ax, -xy[..., 1] * scale - ay, 0.0 * ax - self.focus_a_mm]
            )
        d = d / ops.norm_last(d)
        origin = ops.stack_last([ax, ay, 0.0 * ax + self.front_principal_z_mm])
        cos_t = b / ops.xp.sqrt(b * b + ops.sum_last(xy * xy))
        weight = (math.pi / 4.0) * cos_t**4 / self.working_f_number**2
        return CameraRays(origin, d, weight, weight >= 0)


def _from_approx(par: ParaxialData, thick: bool) -> ThickLensModel:
    lens = thick_lens(par) if thick else thin_lens(par)
    z_rear = par.image_plane_z_mm - lens.image_distance_mm
    return ThickLensModel(
        name="thick" if thick else "thin",
        image_plane_z_mm=par.image_plane_z_mm,
        front_principal_z_mm=z_rear - lens.hh_mm,
        rear_principal_z_mm=z_rear,
        efl_mm=lens.efl_mm,
        aperture_radius_mm=lens.aperture_diameter_mm / 2.0,
        image_distance_mm=lens.image_distance_mm,
        focus_a_mm=lens.focus_a_mm,
    )


def thin_lens_model(par: ParaxialData) -> ThickLensModel:
    """Thin-lens model (EFL and f-number from ``par``), focused as ``par``."""
    return _from_approx(par, thick=False)


def thick_lens_model(par: ParaxialData) -> ThickLensModel:
    """Thick-lens model (EFL, principal planes, f-number from ``par``)."""
    return _from_approx(par, thick=True)


@dataclass(frozen=True)
class PinholeDofModel(PinholeModel):
    """Pinhole rays, then depth of field as a post-process (Potmesil and Chakravarty 1981).

    The renderer images the scene through the pinhole, then blurs each pixel by its
    circle of confusion, ``c = A (f_eq / D_f) |D - D_f| / D`` on the film: the cone
    from a scene point at axial distance D through the entrance pupil (diameter A)
    cuts the focused plane at D_f in a disk of diameter ``A |D - D_f| / D``, which
    the lens images at magnification ``f_eq / D_f`` (``c = A f_eq / D`` at infinity
    focus). See :func:`camval.render.postdof.blur_by_depth`.

    Attributes
    ----------
    focus_distance_mm : float
        Object distance in focus, from the entrance pupil (inf at infinity).
    pupil_diameter_mm : float
        Entrance pupil diameter at the f-number.
    """

    focus_distance_mm: float = math.inf
    pupil_diameter_mm: float = 0.0

    def pinhole(self) -> PinholeModel:
        """Return the plain pinhole model whose image this model blurs."""
        return PinholeModel(
            self.name, self.image_plane_z_mm, self.centre_z_mm, self.f_eq_mm, self.working_f_number
        )

    def coc_diameter_mm(self, distance_mm: np.ndarray) -> np.ndarray:
        """Circle of confusion on the film (mm) of scene points at axial distances (mm)."""
        d = np.maximum(np.asarray(distance_mm, dtype=float), 1e-9)
        f, a = self.f_eq_mm, self.pupil_diameter_mm
        if math.isinf(self.focus_distance_mm):
            return f * a / d
        df = self.focus_distance_mm
        return a * (f / df) * np.abs(d - df) / d


def pinhole_dof_model(par: ParaxialData) -> PinholeDofModel:
    """Pinhole model with post-process depth of field at the focus and f-number of ``par``."""
    focus = math.inf if math.isinf(par.focus_mm) else par.entrance_pupil_z_mm - par.object_z_mm
    base = pinhole_model(par)
    return PinholeDofModel(
        **{**base.__dict__, "name": "pinhole_dof"},
        focus_distance_mm=focus,
        pupil_diameter_mm=par.entrance_pupil.diameter_mm,
    )
