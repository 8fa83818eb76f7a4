"""The sampling-noise pilot of ``--model auto``: a rung's detected corners in small windows.

:func:`camval.scene.auto.choose_model` asks :class:`CornerPilot` how far a rung's
rendered corners scatter (and are biased) at a number of samples per pixel, where
the model error alone leaves room for noise.
"""

from __future__ import annotations

import math

import numpy as np

from camval.detect.checkerboard import SUBPIX_HALF_WINDOW_PX
from camval.errors import CamvalError
from camval.models.base import LensModel
from camval.models.mapped import MappedModel
from camval.optics.paraxial import ParaxialData
from camval.sensor.spec import SensorModel
from camval.targets.definitions import Checkerboard
from camval.targets.poses import Pose

__all__ = ["CornerPilot"]


class CornerPilot:
    """Detected corners of a rung's renders in small windows around some of the scene's corners.

    Parameters
    ----------
    par : ParaxialData
    target : Checkerboard
    poses : list of Pose
    sensor : SensorModel
    reference : LensModel
        What the rungs are held to (the spectral trace in :func:`choose_model`).
    mapped : MappedModel
        Places the corners (the refinement then finds them).
    asymmetry_px : ndarray of shape (N,), optional
        PSF centroid minus chief ray of each corner, px (NaN where not traced).
    seed : int
    corners, repeats : int
        Pilot corners and renders of each.

    Windows of ``2 * HALF + 1`` px about ``corners`` pilot corners (moved inside the
    frame where they would reach past it) are rendered
    ``repeats`` times with different seeds and refined as the detector refines
    (:func:`camval.detect.checkerboard.refine_corners`), and once with the
    reference (the spectral trace) at ``REFERENCE_SPP`` samples. The pilot corners are the hardest
    of the scene by three measures (a quarter each): the largest image radius (most
    vignetting), the smallest local square size (neighbouring corners inside the
    refinement window) and the largest offset of the traced PSF centroid from its
    chief ray (asymmetric blur); then a seeded draw of the others.
    """

    HALF = SUBPIX_HALF_WINDOW_PX[0] + 5
    REFERENCE_SPP = 256

    def __init__(
        self,
        par: ParaxialData,
        target: Checkerboard,
        poses: list[Pose],
        sensor: SensorModel,
        reference: LensModel,
        *,
        mapped: MappedModel,
        asymmetry_px: np.ndarray | None = None,
        seed: int = 0,
        corners: int = 24,
        repeats: int = 6,
    ) -> None:
        from camval.render.frames import lens_from_cam, pixel_from_film
        from camval.render.truth import image_points

        self.par, self.target, self.poses, self.sensor = par, target, poses, sensor
        self.repeats, self.seed = repeats, seed
        # every corner placed by the mapped model (cheap; the refinement finds it exactly)
        cam = np.concatenate([q.to_cam(target.corners_mm) for q in poses])
        _, placed_mm, placed = image_points(mapped, lens_from_cam(cam, par.entrance_pupil_z_mm))
        corners_px = np.where(placed[:, None], pixel_from_film(placed_mm, sensor), np.nan)
        if asymmetry_px is None:
            asymmetry_px = np.zeros(len(cam))
        self.total_corners = len(corners_px)
        cols, rows = target.inner_corners
        per_view = cols * rows
        grid = corners_px.reshape(len(poses), rows, cols, 2)
        step = np.full(grid.shape[:3], np.inf)
        dx = np.hypot(*np.moveaxis(np.diff(grid, axis=2), -1, 0))
        dy = np.hypot(*np.moveaxis(np.diff(grid, axis=1), -1, 0))
        step[:, :, :-1] = np.fmin(step[:, :, :-1], dx)
        step[:, :, 1:] = np.fmin(step[:, :, 1:], dx)
        step[:, :-1, :] = np.fmin(step[:, :-1, :], dy)
        step[:, 1:, :] = np.fmin(step[:, 1:, :], dy)
        step = step.reshape(-1)
        # the refinement window (and a pixel to move) inside the frame
        m = SUBPIX_HALF_WINDOW_PX[0] + 1
        xy = np.nan_to_num(corners_px, nan=-1.0)
        inside = (
            (xy[:, 0] >= m)
            & (xy[:, 0] <= sensor.width_px - 1 - m)
            & (xy[:, 1] >= m)
            & (xy[:, 1] <= sensor.height_px - 1 - m)
        )
        idx = np.flatnonzero(inside)
        if len(idx) == 0:
            raise CamvalError(
                f"no board corner lies {m} px inside the frame, so the sampling noise cannot be "
                "piloted; place the boards further inside or give a larger sensor"
            )
        cu, cv = sensor.principal_point_px
        radius = np.hypot(corners_px[:, 0] - cu, corners_px[:, 1] - cv)
        chosen: list[int] = []
        for score in (radius, -step, np.nan_to_num(asymmetry_px, nan=0.0)):
            order = idx[np.argsort(-score[idx], kind="stable")]
            chosen += [int(i) for i in order if i not in chosen][: corners // 4]
        rest = np.setdiff1d(idx, chosen)
        rng = np.random.default_rng(seed)
        chosen += [int(i) for i in rng.choice(rest, min(len(rest), corners - len(chosen)), False)]
        self.chosen = np.array(chosen)
        self.corners_px = corners_px[self.chosen]
        self.view_index = self.chosen // per_view
        self.reference = reference
        self._references: dict[int, np.ndarray] = {}

    def reference_px(self, spp: int) -> np.ndarray:
        """Return the reference's refined pilot corners at ``spp`` samples, (corners, 2).

        Rendered once for each ``spp``.
        """
        if spp not in self._references:
            self._references[spp] = self._detect(self.reference, spp, 1, stream=1)[:, 0]
        return self._references[spp]

    def _detect(self, model: LensModel, spp: int, repeats: int, stream: int = 0) -> np.ndarray:
        """Refined corners of ``repeats`` renders of each window, shape (corners, repeats, 2).

        ``stream`` separates the seeds of the reference's renders from the rungs'.
        """
        from camval.detect.checkerboard import refine_corners, to_uint8
        from camval.render.renderer import film_irradiance

        size_x = min(2 * self.HALF + 1, self.sensor.width_px)
        size_y = min(2 * self.HALF + 1, self.sensor.height_px)
        out = np.zeros((len(self.chosen), repeats, 2))
        for k, (xy, view) in enumerate(zip(self.corners_px, self.view_index, strict=True)):
            # centred on the corner, moved inside the frame where it would reach past
            x0 = min(max(round(xy[0]) - self.HALF, 0), self.sensor.width_px - size_x)
            y0 = min(max(round(xy[1]) - self.HALF, 0), self.sensor.height_px - size_y)
            images = np.stack(
                [
                    film_irradiance(
                        model,
                        self.par,
                        self.target,
                        self.poses[view],
                        self.sensor,
                        spp=spp,
                        seed=((self.seed + 1) * 100_003 + k * repeats + r) * 2 + stream,
                        window_px=(x0, y0, size_x, size_y),
                    )
                    for r in range(repeats)
                ]
            )
            # one 8-bit scaling for the window's renders, as the detector scales an image
            gray = to_uint8(images)
            start = (xy - np.array([x0, y0], float))[None]
            out[k] = [refine_corners(g, start)[0] + (x0, y0) for g in gray]
        return out

    def measure(self, model: LensModel, spp: int) -> tuple[float, float, float]:
        """Return the detected bias, the part of it beyond noise, and the sampling noise, px.

        bias: the largest distance of a pilot corner's mean position over the repeats
        from the reference's, the reference rendered with at least four times the
        samples (its noise then at most half the rung's, for noise falling as
        ``spp^-1/2`` or faster). Beyond noise: the largest such distance less twice
        its standard error (the mean's and the reference's), 0 at least; a bias that
        more samples cannot remove. noise: the largest per-corner RMS scatter σ
        times √(ln N) for the scene's N corners.
        """
        ref_spp = max(self.REFERENCE_SPP, 4 * spp)
        found = self._detect(model, spp, self.repeats)
        mean = found.mean(axis=1)
        scatter = found - mean[:, None, :]
        rms = np.sqrt(np.sum(scatter**2, axis=(1, 2)) / (self.repeats - 1))
        dist = np.hypot(*(mean - self.reference_px(ref_spp)).T)
        standard_error = rms * np.sqrt(1.0 / self.repeats + spp / ref_spp)
        beyond = float(max(0.0, np.max(dist - 2.0 * standard_error)))
        noise = float(np.max(rms)) * math.sqrt(math.log(max(self.total_corners, 2)))
        return float(np.max(dist)), beyond, noise
