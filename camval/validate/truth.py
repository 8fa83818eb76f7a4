"""The prescription-derived camera: where each pixel looks, and how bright it is.

From the real chief rays (aimed at the real stop centre) at the focus: the radial
map between field angle and image height on the sensor, inverted for pixels, and
the relative illumination. These are what a calibrated camera is compared with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camval.optics.paraxial import ParaxialData
from camval.optics.prescription import Prescription
from camval.sensor.spec import SensorModel
from camval.trace.analysis import distortion_curve, reachable_field_rad
from camval.trace.tracer import lens_geometry

__all__ = ["LensTruth", "lens_truth"]


@dataclass(frozen=True)
class LensTruth:
    """The radial mapping of the real lens on a sensor.

    Attributes
    ----------
    field_rad : ndarray of shape (F,)
        Field angles from the axis to the widest the sensor (or the lens) reaches.
    height_px : ndarray of shape (F,)
        Real chief-ray image height, px (monotonic).
    f_eq_px : float
        Pinhole-equivalent focal length, px.
    principal_point_px : tuple of float
    covers_sensor : bool
        False when the lens's chief rays do not reach the sensor's corners.
    entrance_pupil_shift_mm : float
        How far the entrance pupil moves between the axis and the widest field.
    """

    field_rad: np.ndarray
    height_px: np.ndarray
    f_eq_px: float
    principal_point_px: tuple[float, float]
    covers_sensor: bool
    entrance_pupil_shift_mm: float

    def field_of_radius(self, radius_px: np.ndarray) -> np.ndarray:
        """Field angle (rad) of pixels at ``radius_px`` from the principal point (NaN beyond)."""
        r = np.asarray(radius_px, dtype=float)
        out = np.interp(r, self.height_px, self.field_rad)
        return np.where(r <= self.height_px[-1], out, np.nan)

    def rays_of_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Return unit camera-frame directions (..., 3) that the real lens images at pixels (..., 2)."""
        cu, cv = self.principal_point_px
        du, dv = uv[..., 0] - cu, uv[..., 1] - cv
        r = np.hypot(du, dv)
        theta = self.field_of_radius(r)
        c = np.where(r > 0, du / np.where(r > 0, r, 1.0), 0.0)
        s = np.where(r > 0, dv / np.where(r > 0, r, 1.0), 0.0)
        st = np.sin(theta)
        return np.stack([st * c, st * s, np.cos(theta)], axis=-1)


def lens_truth(
    p: Prescription, par: ParaxialData, sensor: SensorModel, samples: int = 121
) -> LensTruth:
    """Trace the chief-ray mapping out to the sensor's corner (or the lens's limit)."""
    g = lens_geometry(p, par)
    pitch = sensor.pixel_pitch_mm
    corner_mm = sensor.half_diagonal_mm
    limit = reachable_field_rad(par, g)
    # the field at the sensor corner, from the paraxial estimate refined by the trace
    theta_corner = min(
        limit, math.atan(corner_mm / par.f_eq_mm) * 1.5 if par.f_eq_mm > 0 else limit
    )
    fields = np.linspace(0.0, math.degrees(theta_corner) * 0.999, samples)
    c = distortion_curve(
        p, field_deg=fields, focus_mm=par.focus_mm, wavelength_nm=par.wavelength_nm
    )
    h = c.image_height_mm / pitch
    # keep the monotonic part
    keep = np.concatenate([[True], np.diff(h) > 0])
    end = int(np.argmin(keep)) if not keep.all() else len(h)
    h, th = h[:end], np.radians(c.field_deg[:end])
    covers = h[-1] * pitch >= corner_mm
    ep = c.entrance_pupil_z_mm[:end]
    return LensTruth(
        th,
        h,
        par.f_eq_mm / pitch,
        sensor.principal_point_px,
        bool(covers),
        float(np.nanmax(ep) - np.nanmin(ep)),
    )
