"""Compare a camera model (calibrated or claimed) with the prescription-derived truth.

Models are compared by their projections, not their coefficients: where does the
model put each ray that the real lens images at a pixel. Two such comparisons:
the radial distortion mapping against the real chief-ray mapping, and a projection
difference map over a grid of pixels after fitting the small rotation that the
pose/intrinsics trade-off allows.
"""

from __future__ import annotations

import numpy as np

from camval.calibrate.opencv import CameraIntrinsics, project_points
from camval.trace.mapping import LensTruth

__all__ = [
    "CameraIntrinsics",
    "comparison_jacobians",
    "comparison_spread",
    "distortion_mapping_difference",
    "project_rays",
    "projection_difference",
    "spreads_of",
]


def project_rays(
    cam: CameraIntrinsics, rays: np.ndarray, rvec: np.ndarray | None = None
) -> np.ndarray:
    """Pixels (N, 2) where the camera model images camera-frame rays (N, 3)."""
    r = np.zeros(3) if rvec is None else np.asarray(rvec, float)
    pts = np.ascontiguousarray(rays, dtype=np.float64)
    # a pinhole model cannot image rays at or behind 90°: mark them
    behind = np.zeros(len(pts), bool)
    if cam.camera_model not in ("fisheye", "omnidir"):
        behind = pts[:, 2] <= 1e-9
        pts = np.where(behind[:, None], np.array([0.0, 0.0, 1.0]), pts)
    out = project_points(cam.camera_model, pts, r, np.zeros(3), cam.K, cam.dist, cam.xi)
    out[behind] = np.nan
    return out


def distortion_mapping_difference(
    cam: CameraIntrinsics, truth: LensTruth, max_radius_px: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Radial image height of the model against the real chief ray, along +x.

    Returns
    -------
    field_rad, true_px, model_px : ndarray of shape (F,)
        Field angles out to ``max_radius_px`` of true image height, and the true and
        model radial heights (model measured from its own principal point).
    """
    keep = truth.height_px <= max_radius_px
    th = truth.field_rad[keep]
    rays = np.stack([np.sin(th), np.zeros_like(th), np.cos(th)], axis=-1)
    uv = project_rays(cam, rays)
    model_r = np.hypot(uv[:, 0] - cam.K[0, 2], uv[:, 1] - cam.K[1, 2])
    return th, truth.height_px[keep], model_r


def projection_difference(
    cam: CameraIntrinsics, truth: LensTruth, grid: tuple[int, int] = (33, 25)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel differences over the sensor, after the best small rotation.

    Returns
    -------
    uv : ndarray of shape (G, 2)
        Grid pixels (where the real lens images a ray).
    diff : ndarray of shape (G, 2)
        Model pixel minus grid pixel, px (NaN where the model cannot image the ray).
    rvec : ndarray of shape (3,)
        The fitted rotation (axis-angle).
    """
    from scipy.optimize import least_squares

    uv, rays = _grid_rays(cam, truth, grid)

    def resid(rvec: np.ndarray) -> np.ndarray:
        d = project_rays(cam, rays, rvec) - uv
        return np.nan_to_num(d, nan=1e3).ravel()

    sol = least_squares(resid, np.zeros(3), x_scale=1e-3)
    diff = project_rays(cam, rays, sol.x) - uv
    return uv, diff, sol.x


def _grid_rays(
    cam: CameraIntrinsics, truth: LensTruth, grid: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Grid pixels over the image (G, 2) and the rays the real lens images there (G, 3)."""
    w, h = cam.image_size
    gu, gv = np.meshgrid(np.linspace(0, w - 1, grid[0]), np.linspace(0, h - 1, grid[1]))
    uv = np.stack([gu.ravel(), gv.ravel()], axis=-1)
    rays = truth.rays_of_pixels(uv)
    ok = np.all(np.isfinite(rays), axis=-1)
    return uv[ok], rays[ok]


def comparison_jacobians(
    cam: CameraIntrinsics,
    truth: LensTruth,
    max_radius_px: float,
    rvec: np.ndarray,
    grid: tuple[int, int] = (33, 25),
) -> tuple[np.ndarray, np.ndarray]:
    """First-order change of the two comparisons' samples with the intrinsics.

    Parameters are those of :func:`comparison_spread`.

    Returns
    -------
    mapping : ndarray of shape (F, 4 + D)
        Derivative of each radial mapping sample in ``(fx, fy, cx, cy, dist...)``.
    projection : ndarray of shape (2 G, 4 + D)
        Derivative of each grid point's projection difference (x, y rows), less
        what the comparison's refit rotation absorbs.
    """
    from camval.calibrate.covariance import (
        intrinsic_vector_of,
        numerical_jacobian,
        spread_after_refit,
        with_intrinsics,
    )

    theta = intrinsic_vector_of(cam.K, cam.dist)

    def model(t: np.ndarray) -> CameraIntrinsics:
        K, dist = with_intrinsics(t)
        return CameraIntrinsics(cam.camera_model, K, dist, cam.image_size, cam.xi)

    def mapping(t: np.ndarray) -> np.ndarray:
        return distortion_mapping_difference(model(t), truth, max_radius_px)[2]

    J_map = numerical_jacobian(mapping, theta)
    _, rays = _grid_rays(cam, truth, grid)
    J_proj = numerical_jacobian(lambda t: project_rays(model(t), rays, rvec), theta)
    J_rot = numerical_jacobian(lambda r: project_rays(cam, rays, r), np.asarray(rvec, float))
    return J_map, spread_after_refit(J_proj, J_rot)


def spreads_of(
    jacobians: tuple[np.ndarray, np.ndarray], covariance: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """σ of each mapping sample (F,) and each grid point (G,), px, for an intrinsic covariance.

    ``jacobians`` from :func:`comparison_jacobians`; a grid point's σ is
    ``sqrt(var_x + var_y)``.
    """
    J_map, A_proj = jacobians
    var_map = np.einsum("ij,jk,ik->i", J_map, covariance, J_map)
    var_proj = np.einsum("ij,jk,ik->i", A_proj, covariance, A_proj).reshape(-1, 2).sum(axis=1)
    return np.sqrt(np.clip(var_map, 0.0, None)), np.sqrt(np.clip(var_proj, 0.0, None))


def comparison_spread(
    cam: CameraIntrinsics,
    truth: LensTruth,
    max_radius_px: float,
    covariance: np.ndarray,
    rvec: np.ndarray,
    grid: tuple[int, int] = (33, 25),
) -> tuple[np.ndarray, np.ndarray]:
    """How far calibration noise alone moves each sample of the two comparisons.

    The intrinsics' covariance carried to first order through the radial mapping
    difference and through the projection difference (there less what its refit
    rotation absorbs). A calibrated model whose difference from the prescription
    is within a few of these cannot be told from the right model by these views.

    Parameters
    ----------
    cam : CameraIntrinsics
        A pinhole-family or fisheye model.
    truth : LensTruth
    max_radius_px : float
        As in :func:`distortion_mapping_difference`.
    covariance : ndarray of shape (4 + D, 4 + D)
        Of ``(fx, fy, cx, cy, dist...)``
        (:func:`camval.calibrate.covariance.intrinsic_covariance`).
    rvec : ndarray of shape (3,)
        The rotation :func:`projection_difference` fitted.
    grid : (columns, rows)
        As in :func:`projection_difference`.

    Returns
    -------
    mapping_sigma_px : ndarray of shape (F,)
        Standard deviation of each radial mapping sample, px.
    projection_sigma_px : ndarray of shape (G,)
        ``sqrt(var_x + var_y)`` of each grid point's projection difference, px.
    """
    return spreads_of(comparison_jacobians(cam, truth, max_radius_px, rvec, grid), covariance)
