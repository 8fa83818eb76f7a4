"""Depth of field as a post-process on a pinhole image (Potmesil and Chakravarty 1981).

Each pixel is replaced by the mean of the pinhole image over a disk of its own
circle of confusion (a gather: for the planar targets camval renders there is no
occlusion to get wrong). The disk radii are quantised to levels half a pixel
apart; each level is one convolution of the whole image, and each pixel takes the
linear blend of the two levels around its radius. Blending two levels matches
this module's (8x supersampled) disk of the radius between them to 0.2 % of an
edge's contrast, and an exact-area disk to 0.29 % (measured at 1.1, 2.4 and
4.6 px: no better with levels a quarter pixel apart, which cost twice as much).
"""

from __future__ import annotations

import math

import numpy as np

from camval.models.approximate import PinholeDofModel
from camval.render.frames import film_from_pixel
from camval.sensor.spec import SensorModel
from camval.targets.poses import Pose

__all__ = ["LEVEL_STEP_PX", "blur_by_depth", "pixel_depth_mm"]

LEVEL_STEP_PX = 0.5


def pixel_depth_mm(
    model: PinholeDofModel,
    pose: Pose | None,
    sensor: SensorModel,
    window_px: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """Axial distance from the entrance pupil of what each pixel centre sees, shape (H, W).

    The board plane (extended beyond the board, whose background is uniform); the
    focused distance where the pixel's ray misses the plane, and for a flat field.
    ``window_px`` ``(x0, y0, width, height)``: only those pixels, shape (height, width).
    """
    x0, y0, w, h = window_px or (0, 0, sensor.width_px, sensor.height_px)
    focus = model.focus_distance_mm
    if pose is None:
        return np.full((h, w), focus)
    jj, ii = np.mgrid[y0 : y0 + h, x0 : x0 + w].astype(float)
    film = film_from_pixel(np.stack([ii, jj], axis=-1), sensor)
    # pinhole rays in the camera frame (x right, y down, z forward): film (x, y) looks
    # toward (-x, -y) in the lens frame, i.e. (-x, +y) in the camera frame
    d = np.stack([-film[..., 0], film[..., 1], np.full((h, w), model.f_eq_mm)], axis=-1)
    n = pose.R[:, 2]
    denom = d @ n
    s = np.where(np.abs(denom) > 1e-12, (pose.t_mm @ n) / np.where(denom != 0, denom, 1.0), -1.0)
    depth = s * d[..., 2]
    return np.where(s > 0, depth, focus)


def blur_by_depth(
    image: np.ndarray, model: PinholeDofModel, depth_mm: np.ndarray, sensor: SensorModel
) -> np.ndarray:
    """Blur a pinhole image by each pixel's circle of confusion.

    Parameters
    ----------
    image : ndarray of shape (H, W)
    model : PinholeDofModel
    depth_mm : ndarray of shape (H, W)
        Axial distance of each pixel's scene point from the entrance pupil.
    sensor : SensorModel

    Returns
    -------
    ndarray of shape (H, W)
    """
    import cv2

    radius_px = 0.5 * model.coc_diameter_mm(depth_mm) / sensor.pixel_pitch_mm
    step = LEVEL_STEP_PX
    top = float(np.max(radius_px))
    if not math.isfinite(top):
        raise ValueError("a circle of confusion is not finite (scene point at the pupil?)")
    levels = np.arange(0.0, top + step, step)
    src = image.astype(np.float64)
    pos = np.clip(radius_px / step, 0, len(levels) - 1)
    lo = np.floor(pos).astype(int)
    hi = np.minimum(lo + 1, len(levels) - 1)
    frac = pos - lo
    out = np.zeros_like(src)
    h, w = src.shape
    for k, r in enumerate(levels):
        near = (lo == k) | (hi == k)
        rows, cols = np.flatnonzero(near.any(axis=1)), np.flatnonzero(near.any(axis=0))
        if len(rows) == 0:
            continue
        # only the pixels of this level, and the kernel's reach about them: the same
        # as filtering the whole image (the border is reflected where the image ends)
        y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        kernel = _disk(r) if r > 0 else None
        m = 0 if kernel is None else kernel.shape[0] // 2
        py0, py1, px0, px1 = max(0, y0 - m), min(h, y1 + m), max(0, x0 - m), min(w, x1 + m)
        part = src[py0:py1, px0:px1]
        if kernel is not None:
            part = cv2.filter2D(part, -1, kernel, borderType=cv2.BORDER_REFLECT)
        part = part[y0 - py0 : y1 - py0, x0 - px0 : x1 - px0]
        lo_k, hi_k, f_k = lo[y0:y1, x0:x1], hi[y0:y1, x0:x1], frac[y0:y1, x0:x1]
        weight = np.where(lo_k == k, 1 - f_k, 0.0) + np.where(hi_k == k, f_k, 0.0)
        out[y0:y1, x0:x1] += weight * part
    return out


def _disk(radius_px: float) -> np.ndarray:
    """Return a normalised disk kernel of a radius in pixels, pixel coverage by 8x supersampling."""
    half = math.ceil(radius_px + 0.5)
    fine = 8
    ax = (np.arange(-half * fine, (half + 1) * fine) + 0.5) / fine - 0.5
    xx, yy = np.meshgrid(ax, ax)
    inside = (xx**2 + yy**2 <= radius_px**2).astype(float)
    k = inside.reshape(2 * half + 1, fine, 2 * half + 1, fine).mean(axis=(1, 3))
    if k.sum() == 0:
        k[half, half] = 1.0
    return k / k.sum()
