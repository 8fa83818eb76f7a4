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
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from camval.backend import ArrayOps, get_ops, to_numpy
from camval.errors import CamvalError
from camval.models.base import LensModel
from camval.optics.paraxial import ParaxialData
from camval.progress import progress_bar
from camval.render.frames import cam_from_lens, dir_cam_from_lens, film_from_pixel
from camval.sensor.spec import SensorModel
from camval.targets.definitions import Checkerboard, FlatField, Target
from camval.targets.poses import Pose

if TYPE_CHECKING:
    from camval.models.approximate import PinholeDofModel
    from camval.models.geometric import GeometricModel
    from camval.models.spectral import SpectralModel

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

    def radiance(self, origin_lens: Any, direction_lens: Any) -> Any:
        """Radiance along rays (lens frame, toward the scene), numpy or torch."""
        ops = get_ops(origin_lens, direction_lens)
        d = dir_cam_from_lens(direction_lens)
        if isinstance(self.target, FlatField):
            out = 0.0 * d[..., 2] + self.target.radiance_W_m2_sr
            if self.target.black_patch_deg is not None:
                cos_patch = math.cos(math.radians(self.target.black_patch_deg))
                out = ops.where(d[..., 2] >= cos_patch, 0.0, out)
            return out
        o = cam_from_lens(origin_lens, self.z_ep_mm)
        # plain floats: a numpy scalar on the left of a torch tensor would make numpy
        r, t = self.pose.R.tolist(), self.pose.t_mm.tolist()
        n = [r[0][2], r[1][2], r[2][2]]
        denom = d[..., 0] * n[0] + d[..., 1] * n[1] + d[..., 2] * n[2]
        gap = (t[0] - o[..., 0]) * n[0] + (t[1] - o[..., 1]) * n[1] + (t[2] - o[..., 2]) * n[2]
        s = gap / ops.where(denom != 0, denom, 1.0)
        hit = (denom != 0) & (s > 0)
        q = [o[..., k] + s * d[..., k] - t[k] for k in range(3)]
        bx = q[0] * r[0][0] + q[1] * r[1][0] + q[2] * r[2][0]
        by = q[0] * r[0][1] + q[1] * r[1][1] + q[2] * r[2][1]
        lum = self.target.radiance(bx, by)
        return ops.where(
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
    device: str | None = None,
    dtype: str = "float64",
    window_px: tuple[int, int, int, int] | None = None,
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
        Show a progress bar of the rows on stderr, on a terminal only (the fused
        kernel renders the whole image in one call and shows none).
    fused : bool, optional
        Use the fused numba kernel (default: when numba is installed, the target
        is a checkerboard or a flat field and no ``device`` is named). Both paths
        compute the same.
    device : str, optional
        Render on torch on this device (``"cpu"``, ``"cuda"``, ``"cuda:1"``); the
        result comes back as numpy (float64).
    dtype : {"float64", "float32"}
        Arithmetic of the torch path (the numpy and fused paths are float64).
    window_px : (x0, y0, width, height), optional
        Render only this window of the sensor's pixels (columns ``x0`` to
        ``x0 + width - 1``, rows ``y0`` to ``y0 + height - 1``): the same values as
        those pixels of the whole image with the same seed (pinhole_dof: to the
        blur's border handling at the window's margin).

    Returns
    -------
    ndarray of float64, shape (H, W), or (height, width) of the window
    """
    window = _checked_window(target, pose, sensor, window_px, spp)
    from camval.models.approximate import PinholeDofModel
    from camval.models.spectral import SpectralModel

    # the composite rungs render through the plain ones with the same options
    same = dict(
        tile_samples=tile_samples, progress=progress, fused=fused, device=device, dtype=dtype
    )
    if isinstance(model, PinholeDofModel):
        return _blurred_by_depth(
            model, par, target, pose, sensor, window, spp=spp, seed=seed, **same
        )
    if isinstance(model, SpectralModel):
        return _spectral_sum(
            model, par, target, pose, sensor, window_px, spp=spp, seed=seed, **same
        )
    samples = _PixelSamples(sample_pattern(spp, seed), _pixel_shifts(seed, sensor.width_px, window))
    if _use_fused(model, target, fused, device, dtype):
        return _fused(model, target, pose, sensor, samples, par.entrance_pupil_z_mm, window)
    ops, like = _array_backend(device, dtype)
    scene = _Scene(target, pose, par.entrance_pupil_z_mm)
    return _render_tiles(model, scene, sensor, samples, window, ops, like, tile_samples, progress)


def _checked_window(
    target: Target,
    pose: Pose | None,
    sensor: SensorModel,
    window_px: tuple[int, int, int, int] | None,
    spp: int,
) -> tuple[int, int, int, int]:
    """Check a render request; return ``(x0, y0, width, height)`` of the pixels to render.

    Raises
    ------
    RenderError
        For a board without a pose, a window off the sensor, or ``spp < 1``.
    """
    if not isinstance(target, FlatField) and pose is None:
        raise RenderError(f"{target.name}: a board needs a pose")
    window = _window(window_px, sensor)
    if spp < 1:
        raise RenderError(f"samples per pixel must be >= 1, got {spp}")
    return window


class _PixelSamples(NamedTuple):
    """The sample points of every pixel: one pattern, shifted per pixel.

    Attributes
    ----------
    pattern : ndarray of shape (spp, 4)
        The scrambled Halton points of :func:`sample_pattern` (pixel x, y, aperture u, v).
    shifts : ndarray of shape (height, width, 4)
        Each pixel's Cranley-Patterson offset (:func:`_pixel_shifts`).
    """

    pattern: np.ndarray
    shifts: np.ndarray


def _blurred_by_depth(
    model: PinholeDofModel,
    par: ParaxialData,
    target: Target,
    pose: Pose | None,
    sensor: SensorModel,
    window: tuple[int, int, int, int],
    *,
    spp: int,
    seed: int,
    **options: Any,
) -> np.ndarray:
    """Render a pinhole-with-depth-of-field model: the pinhole image, blurred by depth.

    The blur reaches past the window, so the pinhole image is rendered with a
    margin of the largest blur radius (from the depth of the window's pixels only:
    a pilot renders many small windows) and cut back to the window after blurring.
    ``options`` are :func:`film_irradiance`'s.
    """
    from camval.render.postdof import blur_by_depth, pixel_depth_mm

    x0, y0, w, h = window
    depth = pixel_depth_mm(model, pose, sensor, window)
    radius = 0.5 * np.max(model.coc_diameter_mm(depth))
    m = math.ceil(float(radius) / sensor.pixel_pitch_mm) + 2
    wx0, wy0 = max(0, x0 - m), max(0, y0 - m)
    wx1, wy1 = min(sensor.width_px, x0 + w + m), min(sensor.height_px, y0 + h + m)
    wide = (wx0, wy0, wx1 - wx0, wy1 - wy0)
    sharp = film_irradiance(
        model.pinhole(), par, target, pose, sensor, spp=spp, seed=seed, window_px=wide, **options
    )
    blurred = blur_by_depth(sharp, model, pixel_depth_mm(model, pose, sensor, wide), sensor)
    return blurred[y0 - wy0 : y0 - wy0 + h, x0 - wx0 : x0 - wx0 + w]


def _spectral_sum(
    model: SpectralModel,
    par: ParaxialData,
    target: Target,
    pose: Pose | None,
    sensor: SensorModel,
    window_px: tuple[int, int, int, int] | None,
    *,
    spp: int,
    seed: int,
    **options: Any,
) -> np.ndarray:
    """Render a spectral model: each wavelength node with its share of the samples, weighted.

    Node ``k`` renders with the seed ``seed * 7919 + k``; ``options`` are
    :func:`film_irradiance`'s.
    """
    share = max(1, math.ceil(spp / len(model.members)))
    return sum(
        wt
        * film_irradiance(
            m,
            par,
            target,
            pose,
            sensor,
            spp=share,
            seed=seed * 7919 + k,
            window_px=window_px,
            **options,
        )
        for k, (m, wt) in enumerate(zip(model.members, model.weights, strict=True))
    )


def _use_fused(
    model: LensModel, target: Target, fused: bool | None, device: str | None, dtype: str
) -> bool:
    """Return True to render with the fused kernel; check that the options agree.

    ``fused=None`` takes it where numba is installed, the target is a checkerboard or
    a flat field, the kernel knows the model and no ``device`` is named.

    Raises
    ------
    RenderError
        For float32 without a ``device``, or the fused kernel with one.
    """
    from camval.models.approximate import PinholeModel, ThickLensModel
    from camval.models.geometric import GeometricModel
    from camval.models.mapped import MappedModel
    from camval.render.fused import fused_render_available

    if fused is None:
        fused = (
            device is None
            and fused_render_available()
            and isinstance(target, Checkerboard | FlatField)
            and isinstance(model, PinholeModel | ThickLensModel | GeometricModel | MappedModel)
        )
    if dtype != "float64" and device is None:
        raise RenderError("float32 renders run on torch: give device= as well")
    if fused and device is not None:
        raise RenderError("the fused kernel runs on the CPU with numpy; drop device= or fused=True")
    return fused


def _array_backend(device: str | None, dtype: str) -> tuple[ArrayOps, Any]:
    """Return the array operations and a one-element array of the render's backend and dtype.

    numpy float64 without a ``device``; torch on ``device`` in ``dtype`` with one.
    """
    if device is None:
        return get_ops(backend="numpy"), np.zeros(1)
    ops = get_ops(backend="torch")
    if dtype not in ("float64", "float32"):
        raise RenderError(f"dtype must be float64 or float32, got {dtype!r}")
    return ops, ops.xp.zeros(1, dtype=getattr(ops.xp, dtype), device=device)


def _render_tiles(
    model: LensModel,
    scene: _Scene,
    sensor: SensorModel,
    samples: _PixelSamples,
    window: tuple[int, int, int, int],
    ops: ArrayOps,
    like: Any,
    tile_samples: int,
    progress: bool,
) -> np.ndarray:
    """Render a window with the model's ray generator, in tiles of rows (numpy or torch).

    Each tile's samples, shape (rows, cols, spp, 4), are the pattern shifted per pixel
    and wrapped into [0, 1); a pixel's irradiance is the mean of its samples' ray
    weight times the scene radiance (0 for dead rays). The arrays take the backend,
    dtype and device of ``like``; the result is numpy float64.
    """
    x0, y0, w, h = window
    spp = len(samples.pattern)
    pattern_b = ops.to_backend(samples.pattern, like=like)
    out = np.zeros((h, w))
    rows_per_tile = max(1, tile_samples // (w * spp))
    cols = ops.to_backend(np.arange(x0, x0 + w, dtype=float), like=like)
    bar = progress_bar(h, "rendering", enabled=progress, unit="row")
    for r0 in range(0, h, rows_per_tile):
        r1 = min(h, r0 + rows_per_tile)
        rows = ops.to_backend(np.arange(y0 + r0, y0 + r1, dtype=float), like=like)
        # samples: (rows, cols, spp, 4), shifted per pixel, wrapped into [0, 1)
        shifts = ops.to_backend(samples.shifts[r0:r1], like=like)
        smp = (pattern_b[None, None, :, :] + shifts[:, :, None, :]) % 1.0
        u = cols[None, :, None] + smp[..., 0] - 0.5
        v = rows[:, None, None] + smp[..., 1] - 0.5
        film = film_from_pixel(ops.stack_last([u + 0.0 * v, v + 0.0 * u]), sensor)
        rays = model.generate_rays(film, smp[..., 2:4])
        lum = scene.radiance(rays.origin, rays.direction)
        e = ops.where(rays.alive, rays.weight * lum, 0.0)
        out[r0:r1] = to_numpy(ops.mean_last(e))
        bar.update(r1 - r0)
    bar.close()
    if not np.all(np.isfinite(out)):
        raise RenderError("the render produced non-finite irradiance")
    return out


def _pixel_shifts(seed: int, sensor_width_px: int, window: tuple[int, int, int, int]) -> np.ndarray:
    """Per-pixel Cranley-Patterson offsets of a window, shape (height, width, 4).

    The whole image's offsets are one stream of ``default_rng(seed)`` in row-major
    pixel order; a window takes its rows out of that stream (PCG64 jumps ahead), so
    a window renders exactly what the whole image has there.
    """
    x0, y0, w, h = window
    state = np.random.PCG64(seed).state
    # whole rows are one run of the stream; a narrower window jumps ahead row by row
    whole_rows = x0 == 0 and w == sensor_width_px
    rows = [(y0, h)] if whole_rows else [(y, 1) for y in range(y0, y0 + h)]
    parts = []
    for y, n_rows in rows:
        bits = np.random.PCG64()
        bits.state = state
        bits.advance((y * sensor_width_px + x0) * 4)
        parts.append(np.random.Generator(bits).random((n_rows, w, 4)))
    return np.concatenate(parts)


def _window(
    window_px: tuple[int, int, int, int] | None, sensor: SensorModel
) -> tuple[int, int, int, int]:
    """Return ``(x0, y0, width, height)`` of the pixels to render, checked against the sensor."""
    if window_px is None:
        return 0, 0, sensor.width_px, sensor.height_px
    x0, y0, w, h = (int(v) for v in window_px)
    if not (x0 >= 0 and y0 >= 0 and w > 0 and h > 0):
        raise RenderError(f"render window {window_px} must start at >= 0 and have a positive size")
    if x0 + w > sensor.width_px or y0 + h > sensor.height_px:
        raise RenderError(
            f"render window {window_px} reaches past the {sensor.width_px} x {sensor.height_px} sensor"
        )
    return x0, y0, w, h


class _KernelLens(NamedTuple):
    """A lens model as the fused kernel's arguments (zeros where the kind has none).

    Attributes
    ----------
    kind : int
        ``MAPPED``, ``PINHOLE``, ``THICK`` or ``GEOMETRIC`` of :mod:`camval.render.fused`.
    params : ndarray
        The model's numbers (per kind, in the kernel's order).
    radii, bounds : ndarray
        A table over film radius: the mapped model's (bounds column 0: the weight in
        sr), or the geometric model's exit-pupil bounds.
    vertex_z, curvature, semi_diameter, eta, skip : ndarray of shape (S,)
        The geometric model's surfaces in the order of travel toward the scene:
        vertex (mm), curvature (1/mm), clear aperture (mm), index ratio ``n_after /
        n_before``, and True where both sides are the same medium.
    aspheric, conic : ndarray of shape (S,)
    coefficients : ndarray of shape (S, 10)
        As :meth:`camval.trace.tracer.LensGeometry.asphere_arrays`.
    """

    kind: int
    params: np.ndarray
    radii: np.ndarray
    bounds: np.ndarray
    vertex_z: np.ndarray
    curvature: np.ndarray
    semi_diameter: np.ndarray
    eta: np.ndarray
    skip: np.ndarray
    aspheric: np.ndarray
    conic: np.ndarray
    coefficients: np.ndarray


def _kernel_lens(model: LensModel, sensor: SensorModel) -> _KernelLens:
    """Return the fused kernel's arguments for a mapped, pinhole, thick or geometric model."""
    from camval.models.approximate import PinholeModel, ThickLensModel
    from camval.models.geometric import GeometricModel
    from camval.models.mapped import MappedModel
    from camval.render import fused as fk

    radii, bounds = np.zeros(2), np.zeros((2, 4))
    zs = np.zeros(1)
    skip = np.zeros(1, bool)
    none = (zs, zs, zs, zs, skip, skip, zs, np.zeros((1, 10)))
    if isinstance(model, MappedModel):
        radii = np.nan_to_num(np.asarray(model.field_rad, float), nan=-1.0)
        bounds = np.zeros((len(radii), 4))
        bounds[:, 0] = model.weight_sr
        mp = np.array([model.centre_z_mm, model.radius_step_mm])
        return _KernelLens(fk.MAPPED, mp, radii, bounds, *none)
    if isinstance(model, PinholeModel):
        mp = np.array([model.centre_z_mm, model.f_eq_mm, model.working_f_number])
        return _KernelLens(fk.PINHOLE, mp, radii, bounds, *none)
    if isinstance(model, ThickLensModel):
        mp = np.array(
            [
                model.front_principal_z_mm,
                model.aperture_radius_mm,
                model.image_distance_mm,
                model.focus_a_mm,
                model.working_f_number,
            ]
        )
        return _KernelLens(fk.THICK, mp, radii, bounds, *none)
    if isinstance(model, GeometricModel):
        return _geometric_kernel_lens(model, sensor)
    raise RenderError(f"the fused renderer does not know the model {type(model).__name__}")


def _geometric_kernel_lens(model: GeometricModel, sensor: SensorModel) -> _KernelLens:
    """Return the fused kernel's arguments for a geometric model, surfaces from the film out.

    Raises
    ------
    RenderError
        When the sensor's half diagonal reaches past the model's bounds table.
    """
    from camval.render import fused as fk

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
    asph, kks, coefs = g.asphere_arrays(order)
    r_max = float(np.max(np.hypot(*sensor.size_mm)) / 2)
    if r_max > radii[-1] * (1 + 1e-12):
        raise RenderError(
            f"the sensor's half diagonal {r_max:.4g} mm is beyond the geometric model's bounds "
            f"table ({radii[-1]:.4g} mm); build it with max_film_radius_mm >= {r_max:.4g}"
        )
    return _KernelLens(fk.GEOMETRIC, mp, radii, bounds, zs, cs, semis, etas, skip, asph, kks, coefs)


def _kernel_target(
    target: Target, pose: Pose | None
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """Return the fused kernel's target arguments: kind, numbers, board rotation and translation.

    A flat field (with its black patch's cosine, or -3 for none) or a checkerboard.
    """
    from camval.render import fused as fk

    if isinstance(target, FlatField):
        patch = (
            -3.0
            if target.black_patch_deg is None
            else math.cos(math.radians(target.black_patch_deg))
        )
        return fk.FLAT, np.array([target.radiance_W_m2_sr, patch]), np.eye(3), np.zeros(3)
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
    return fk.CHECKER, tp, np.ascontiguousarray(pose.R), np.ascontiguousarray(pose.t_mm)


def _fused(
    model: LensModel,
    target: Target,
    pose: Pose | None,
    sensor: SensorModel,
    samples: _PixelSamples,
    z_ep: float,
    window: tuple[int, int, int, int],
) -> np.ndarray:
    """Run the fused kernel with the parameters of the model and target."""
    from camval.render import fused as fk

    x0, y0, w, h = window
    lens = _kernel_lens(model, sensor)
    tk, tp, rot, trans = _kernel_target(target, pose)
    cu, cv = sensor.principal_point_px
    out = np.zeros((h, w))
    # the window's pixel (0, 0) is the sensor's (x0, y0)
    cu, cv = cu - x0, cv - y0
    fresnel = bool(getattr(model, "fresnel", False))
    film = (np.ascontiguousarray(samples.pattern), np.ascontiguousarray(samples.shifts), cu, cv)
    lens_args = (lens.params, lens.radii, lens.bounds, lens.vertex_z, lens.curvature)
    lens_args += (lens.semi_diameter, lens.eta, lens.skip)
    scene_args = (tk, tp, rot, trans, z_ep)
    asph, kks, coefs = lens.aspheric, lens.conic, lens.coefficients
    if lens.kind == fk.GEOMETRIC and not fresnel and fk.geometric_kernel is not None:
        # each row's samples traced as one vectorised block (the same numbers)
        fk.geometric_kernel(
            out, *film, sensor.pixel_pitch_mm, *lens_args, *scene_args, asph, kks, coefs
        )
    else:
        fk.render_kernel(
            out,
            *film,
            sensor.pixel_pitch_mm,
            lens.kind,
            *lens_args,
            *scene_args,
            fresnel,
            asph,
            kks,
            coefs,
        )
    if not np.all(np.isfinite(out)):
        raise RenderError("the render produced non-finite irradiance")
    return out
