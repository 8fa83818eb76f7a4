"""The fixed maps between the lens frame, the camera frame and pixels.

* lens frame: z along the axis toward the image, first vertex at 0, y up, x right
  seen from behind the camera (mm).
* camera frame (OpenCV): x right, y down, z forward toward the scene, origin at the
  paraxial entrance pupil: ``p_cam = (x, -y, z_ep - z)`` (a rotation of 180° about x
  plus the pupil offset, det +1).
* pixels: ``u = c_u - x_film / pitch``, ``v = c_v + y_film / pitch`` with pixel
  centres at integer coordinates and ``(c_u, c_v) = ((W - 1)/2, (H - 1)/2)``: the
  lens inverts the image and the readout turns it upright.
"""

from __future__ import annotations

from typing import Any

from camval.backend import get_ops
from camval.sensor.spec import SensorModel

__all__ = [
    "cam_from_lens",
    "dir_cam_from_lens",
    "film_from_pixel",
    "lens_from_cam",
    "pixel_from_film",
]


def _stack(parts: list[Any]) -> Any:
    return get_ops(*parts).stack_last(parts)


def cam_from_lens(p_lens: Any, z_ep_mm: float) -> Any:
    """Points (..., 3) from the lens frame to the camera frame (numpy or torch)."""
    return _stack([p_lens[..., 0], -p_lens[..., 1], z_ep_mm - p_lens[..., 2]])


def lens_from_cam(p_cam: Any, z_ep_mm: float) -> Any:
    """Points (..., 3) from the camera frame to the lens frame."""
    return _stack([p_cam[..., 0], -p_cam[..., 1], z_ep_mm - p_cam[..., 2]])


def dir_cam_from_lens(d_lens: Any) -> Any:
    """Directions (..., 3) from the lens frame to the camera frame."""
    return _stack([d_lens[..., 0], -d_lens[..., 1], -d_lens[..., 2]])


def pixel_from_film(xy_mm: Any, sensor: SensorModel) -> Any:
    """Film points (..., 2), lens frame, to pixel coordinates (..., 2)."""
    cu, cv = sensor.principal_point_px
    pitch = sensor.pixel_pitch_mm
    return _stack([cu - xy_mm[..., 0] / pitch, cv + xy_mm[..., 1] / pitch])


def film_from_pixel(uv: Any, sensor: SensorModel) -> Any:
    """Pixel coordinates (..., 2) to film points (..., 2), lens frame, mm."""
    cu, cv = sensor.principal_point_px
    pitch = sensor.pixel_pitch_mm
    return _stack([(cu - uv[..., 0]) * pitch, (uv[..., 1] - cv) * pitch])
