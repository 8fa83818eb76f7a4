"""Render targets through a lens model onto a sensor.

Per-pixel supersampling over the pixel area and the aperture, radiance lookup on
the target, exposure, sensor.

Pixel (i, j) covers ``[i - 0.5, i + 0.5) x [j - 0.5, j + 0.5)``: pixel centres sit at
integer coordinates, as OpenCV and camval's truth files use. Samples are a
scrambled Halton sequence in four dimensions (pixel x, pixel y, aperture u, v),
offset per pixel by a seeded random Cranley-Patterson rotation. The image is built
in tiles of rows to bound memory.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from camval.errors import CamvalError
from camval.models.base import LensModel
from camval.optics.paraxial import ParaxialData
from camval.render.frames import cam_from_lens, dir_cam_from_lens, film_from_pixel
from camval.sensor.spec import SensorModel
from camval.targets.definitions import Checkerboard, FlatField, Target
from camval.targets.poses import Pose

__all__ = ["RenderError", "film_irradiance", "sample_pattern"]


class RenderError(CamvalError, ValueError):
    """A render request that cannot be met."""


def sample_pattern(spp: int, seed: int) -> np.ndarray:
    """``spp`` points of a scrambled 4-D Halton sequence in [0, 1)⁴, shape (spp, 4)."""
    from scipy.stats import qmc

    if spp < 1:
        raise RenderError(f"samples per pixel must be >= 1, got {spp}")
    return qmc.Halton(d=4, scramble=True, seed=seed).random(spp)


@dataclass(frozen=True)
class _Scene:
    target: Target
    pose: Pose | None
    z_ep_mm: float

    def radiance(self, origin_lens: np.ndarray, direction_lens: np.ndarray) -> np.ndarray:
        d = dir_cam_from_lens(direction_lens)
        if isinstance(self.target, FlatField):
            out = np.full(d.shape[:-1], self.target.radiance_W_m2_sr)
            if self.target.black_patch_deg is not None:
                cos_patch = math.cos(math.radians(self.target.black_patch_deg))
                out = np.where(d[..., 2] >= cos_patch, 0.0, out)
            return out
        o = cam_from_lens(origin_lens, self.z_ep_mm)
        r, t = self.pose.R, self.pose.t_mm
        n = r[:, 2]
        denom = d @ n
        s = ((t - o) @ n) / np.where(denom != 0, denom, 1.0)
        hit = (denom != 0) & (s > 0)
        p_board = (o + s[..., None] * d - t) @ r
        lum = self.target.radiance(p_board[..., 0], p_board[..., 1])
        return np.where(
            hit, lum, self.target.white_radiance_W_m2_sr * self.target.background_reflectance
        )


def film_irradiance(
    model: LensModel,
    par: ParaxialData,
    target: Target,
    pose: Pose | None,
    sensor: SensorModel,
    *,
    spp: int,
    seed: int,
    tile_samples: int = 2_000_000,
    progress: bool = False,
    fused: bool | None = None,
) -> np.ndarray:
    """Scene irradiance on each pixel (before transmittance and flare), W/m².

    Parameters
    ----------
    model : LensModel
    par : ParaxialData
        Paraxial data of the same focus (for the camera frame's origin).
    target : Target
    pose : Pose or None
        Board pose (None for a flat field).
    sensor : SensorModel
    spp : int
        Samples per pixel, over the pixel area and the aperture.
    seed : int
    tile_samples : int
        Samples per tile (bounds memory).
    progress : bool
        Print a progress bar on stderr.
    fused : bool, optional
        Use the fused numba kernel (default: when numba is installed and the
        target is a checkerboard or a flat field). Both paths compute the same.

    Returns
    -------
    ndarray of float64, shape (H, W)
    """
    if not isinstance(target, FlatField) and pose is None:
        raise RenderError(f"{target.name}: a board needs a pose")
    scene = _Scene(target, pose, par.entrance_pupil_z_mm)
    h, w = sensor.height_px, sensor.width_px
    pattern = sample_pattern(spp, seed)
    rng = np.random.default_rng(seed)
    shifts = rng.random((h, w, 4))
    if fused is None:
        from camval.render.fused import fused_render_available

        fused = fused_render_available() and isinstance(target, Checkerboard | FlatField)
    if fused:
        return _fused(model, target, pose, sensor, pattern, shifts, par.entrance_pupil_z_mm)
    out = np.zeros((h, w))
    rows_per_tile = max(1, tile_samples // (w * spp))
    cols = np.arange(w, dtype=float)
    for r0 in range(0, h, rows_per_tile):
        r1 = min(h, r0 + rows_per_tile)
        rows = np.arange(r0, r1, dtype=float)
        # samples: (rows, cols, spp, 4), shifted per pixel, wrapped into [0, 1)
        smp = (pattern[None, None, :, :] + shifts[r0:r1, :, None, :]) % 1.0
        u = cols[None, :, None] + smp[..., 0] - 0.5
        v = rows[:, None, None] + smp[..., 1] - 0.5
        film = film_from_pixel(np.stack([u, v], axis=-1), sensor)
        rays = model.generate_rays(film, smp[..., 2:4])
        lum = scene.radiance(rays.origin, rays.direction)
        e = np.where(rays.alive, rays.weight * lum, 0.0)
        out[r0:r1] = e.mean(axis=-1)
        if progress:
            done = r1 / h
            bar = "#" * int(30 * done)
            print(
                f"\rrendering [{bar:<30}] {100 * done:5.1f} %", end="", file=sys.stderr, flush=True
            )
    if progress:
        print(file=sys.stderr)
    if not np.all(np.isfinite(out)):
        raise RenderError("the render produced non-finite irradiance")
    return out


def _fused(model, target, pose, sensor, pattern, shifts, z_ep) -> np.ndarray:
    """Run the fused kernel with the parameters of the model and target."""
    from camval.models.approximate import PinholeModel, ThickLensModel
    from camval.models.geometric import GeometricModel
    from camval.render import fused as fk

    h, w = sensor.height_px, sensor.width_px
    empty = np.zeros(2)
    radii, bounds = empty, np.zeros((2, 4))
    zs = cs = semis = etas = np.zeros(1)
    skip = np.zeros(1, bool)
    if isinstance(model, PinholeModel):
        kind, mp = fk.PINHOLE, np.array([model.centre_z_mm, model.f_eq_mm, model.working_f_number])
    elif isinstance(model, ThickLensModel):
        kind = fk.THICK
        mp = np.array(
            [
                model.front_principal_z_mm,
                model.aperture_radius_mm,
                model.image_distance_mm,
                model.focus_a_mm,
                model.working_f_number,
            ]
        )
    elif isinstance(model, GeometricModel):
        kind = fk.GEOMETRIC
        g = model.geometry
        mp = np.array([model.image_plane_z_mm, g.vertex_z_mm[-1]])
        radii, bounds = np.asarray(model.radii_mm, float), np.asarray(model.bounds, float)
        order = list(range(len(g.vertex_z_mm) - 1, -1, -1))
        n = g.indices(model.paraxial.wavelength_nm)
        zs = np.array([g.vertex_z_mm[k] for k in order])
        cs = np.array([g.curvature_per_mm[k] for k in order])
        semis = np.array([g.semi_diameter_mm[k] for k in order])
        etas = np.array([n[k + 1] / n[k] for k in order])
        skip = np.array([g.same_medium[k] for k in order])
        r_max = float(np.max(np.hypot(*sensor.size_mm)) / 2)
        if r_max > radii[-1] * (1 + 1e-12):
            raise RenderError(
                f"the sensor's half diagonal {r_max:.4g} mm is beyond the geometric model's bounds "
                f"table ({radii[-1]:.4g} mm); build it with max_film_radius_mm >= {r_max:.4g}"
            )
    else:
        raise RenderError(f"the fused renderer does not know the model {type(model).__name__}")
    if isinstance(target, FlatField):
        tk = fk.FLAT
        patch = (
            -3.0
            if target.black_patch_deg is None
            else math.cos(math.radians(target.black_patch_deg))
        )
        tp = np.array([target.radiance_W_m2_sr, patch])
        rot, trans = np.eye(3), np.zeros(3)
    else:
        tk = fk.CHECKER
        cols, rows = target.inner_corners
        tp = np.array(
            [
                target.white_radiance_W_m2_sr,
                cols,
                rows,
                target.square_size_mm,
                target.margin_mm,
                target.reflectance_black,
                target.reflectance_white,
                target.background_reflectance,
            ],
            float,
        )
        rot, trans = np.ascontiguousarray(pose.R), np.ascontiguousarray(pose.t_mm)
    cu, cv = sensor.principal_point_px
    out = np.zeros((h, w))
    fk.render_kernel(
        out,
        np.ascontiguousarray(pattern),
        np.ascontiguousarray(shifts),
        cu,
        cv,
        sensor.pixel_pitch_mm,
        kind,
        mp,
        radii,
        bounds,
        zs,
        cs,
        semis,
        etas,
        skip,
        tk,
        tp,
        rot,
        trans,
        z_ep,
        bool(getattr(model, "fresnel", False)),
    )
    if not np.all(np.isfinite(out)):
        raise RenderError("the render produced non-finite irradiance")
    return out
