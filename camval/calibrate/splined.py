"""mrcal's ``LENSMODEL_SPLINED_STEREOGRAPHIC`` camera model, in numpy and in torch.

The model (mrcal 2.x, ``mrcal.c``: ``_project_point_splined``) maps a camera-frame
point ``p`` to the normalised stereographic plane,

    u = 2 p_xy / (|p| + p_z)            (|u| = 2 tan(θ/2), θ off the optical axis)

looks up a correction ``Δu(u)`` on two uniform tensor-product B-spline surfaces
(quadratic, ``order=2``, or cubic, ``order=3``) and returns

    q = f (u + Δu(u)) + c               pixels, fx, fy, cx, cy as the first intrinsics.

With every spline value zero this is the plain stereographic projection. The
conventions, as read in mrcal's source and checked against ``mrcal.project``:

* Intrinsics: ``fx, fy, cx, cy`` then ``2 Nx Ny`` control values, knot by knot in
  row-major order (``y`` the slow index, ``x`` the fast one), each knot's ``Δu_x``
  then ``Δu_y``: the value of surface ``k`` at knot ``(ix, iy)`` is
  ``intrinsics[4 + 2 (iy Nx + ix) + k]``.
* Knots: evenly spaced in ``u``, the same spacing on both axes and centred on
  ``u = 0``. ``fov_x_deg`` fixes the spacing: the spline's fully supported region,
  where a point's patch of ``order + 1`` knots per axis is centred on it, spans
  ``|u_x| <= 2 tan(fov_x / 4)``, which takes ``Nx - 1 - m`` knot intervals, with
  ``m = 2`` knots of margin for cubic and ``m = 1`` for quadratic splines. The
  vertical support follows from ``Ny`` with the same spacing; no image size enters.
* Outside that region mrcal does not stop: it evaluates the nearest edge patch's
  polynomial (extrapolates), so projection stays continuous and grows quickly. This
  module does the same. Only points the stereographic map cannot take, the antipode
  ``p = (0, 0, -z)`` and the origin, give NaN (mrcal gives NaN there too); so does a
  projection that overflows.
* Pixels: mrcal, like OpenCV, puts pixel centres at integer coordinates (the image
  spans ``[-0.5, W - 0.5]``; mrcal's own code treats ``(W-1)/2`` as the centre).
* The lens-model string stores ``order``, ``Nx``, ``Ny`` and ``fov_x_deg`` as
  unsigned 16-bit integers: a fractional field of view cannot be written.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from camval.errors import CamvalError

if TYPE_CHECKING:
    from collections.abc import Callable

    import torch

__all__ = [
    "SplineConfig",
    "SplinedModelError",
    "fov_x_for",
    "knots",
    "parse_lensmodel",
    "project_splined",
    "project_splined_torch",
    "unproject_splined",
]

_PREFIX = "LENSMODEL_SPLINED_STEREOGRAPHIC"
_FIELDS = ("order", "Nx", "Ny", "fov_x_deg")
_UINT16_MAX = 65535


class SplinedModelError(CamvalError, ValueError):
    """A splined-model name, configuration or intrinsics vector mrcal would not accept."""


@dataclass(frozen=True)
class SplineConfig:
    """The fixed (not optimised) configuration of a splined stereographic model.

    Parameters
    ----------
    order : int
        Spline degree: 2 (quadratic, C1) or 3 (cubic, C2).
    nx, ny : int
        Knots along x and y (mrcal's ``Nx``, ``Ny``): at least ``order + 1`` each.
    fov_x_deg : float
        Horizontal field of view covered by the fully supported spline region,
        degrees. A whole number in [1, 359], as mrcal stores it as an integer.

    Raises
    ------
    SplinedModelError
        For an unsupported order, too few knots or a field of view mrcal cannot hold.
    """

    order: int = 3
    nx: int = 16
    ny: int = 12
    fov_x_deg: float = 100.0

    def __post_init__(self) -> None:
        if self.order not in (2, 3) or isinstance(self.order, bool):
            raise SplinedModelError(f"order={self.order!r}: mrcal supports order 2 or 3")
        for name, n in (("nx", self.nx), ("ny", self.ny)):
            if not isinstance(n, int | np.integer) or not self.order + 1 <= n <= _UINT16_MAX:
                raise SplinedModelError(
                    f"{name}={n!r}: order {self.order} splines need an integer "
                    f"number of knots from {self.order + 1} to {_UINT16_MAX}"
                )
        fov = self.fov_x_deg
        if not np.isfinite(fov) or fov != round(fov) or not 1 <= fov <= 359:
            raise SplinedModelError(
                f"fov_x_deg={fov!r}: mrcal stores a whole number of degrees, 1 to 359"
            )

    def lensmodel(self) -> str:
        """Return mrcal's lens-model string for this configuration.

        Returns
        -------
        str
            ``LENSMODEL_SPLINED_STEREOGRAPHIC_order=.._Nx=.._Ny=.._fov_x_deg=..``.
        """
        return (
            f"{_PREFIX}_order={int(self.order)}_Nx={int(self.nx)}_Ny={int(self.ny)}"
            f"_fov_x_deg={round(self.fov_x_deg)}"
        )

    @property
    def n_values(self) -> int:
        """Return the number of spline control values, ``2 * nx * ny``."""
        return 2 * int(self.nx) * int(self.ny)

    @property
    def segments_per_u(self) -> float:
        """Knot intervals per unit of the stereographic coordinate ``u`` (both axes)."""
        margin = 2 if self.order == 3 else 1
        th_edge = float(self.fov_x_deg) / 2.0 * math.pi / 180.0
        u_edge = math.tan(th_edge / 2.0) * 2.0
        return (int(self.nx) - 1 - margin) / (u_edge * 2.0)


def parse_lensmodel(name: str) -> SplineConfig:
    """Read a configured ``LENSMODEL_SPLINED_STEREOGRAPHIC_...`` string.

    Parameters
    ----------
    name : str
        For instance ``LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=100``;
        the fields in mrcal's order, each a non-negative integer.

    Returns
    -------
    SplineConfig

    Raises
    ------
    SplinedModelError
        Naming the string and the field that is missing, malformed or out of range.
    """
    if not isinstance(name, str) or not name.startswith(_PREFIX):
        raise SplinedModelError(f"{name!r} is not a {_PREFIX}_... lens model")
    rest, values = name[len(_PREFIX) :], []
    for field in _FIELDS:
        match = re.match(rf"_{field}=(\d+)", rest)
        if match is None:
            raise SplinedModelError(
                f"{name!r}: expected '_{field}=<integer>' at {rest!r}"
                f" (fields: {', '.join(_FIELDS)})"
            )
        values.append(int(match.group(1)))
        rest = rest[match.end() :]
    if rest:
        raise SplinedModelError(f"{name!r}: unexpected {rest!r} after the configuration")
    order, nx, ny, fov = values
    try:
        return SplineConfig(order=order, nx=nx, ny=ny, fov_x_deg=float(fov))
    except SplinedModelError as err:
        raise SplinedModelError(f"{name!r}: {err}") from None


def knots(config: SplineConfig) -> tuple[np.ndarray, np.ndarray]:
    """Knot positions in the stereographic plane, as ``mrcal.knots_for_splined_models``.

    Parameters
    ----------
    config : SplineConfig

    Returns
    -------
    ux : ndarray of shape (nx,)
        Knot ``u_x`` coordinates (unitless, focal length 1), increasing.
    uy : ndarray of shape (ny,)
        Knot ``u_y`` coordinates, same spacing.
    """
    spu = config.segments_per_u
    ux = (np.arange(config.nx, dtype=float) - (config.nx - 1) / 2.0) / spu
    uy = (np.arange(config.ny, dtype=float) - (config.ny - 1) / 2.0) / spu
    return ux, uy


def fov_x_for(half_field_x_rad: float, margin: float = 0.05) -> float:
    """Return a ``fov_x_deg`` whose supported spline region covers a horizontal half-field.

    Parameters
    ----------
    half_field_x_rad : float
        Widest angle off the optical axis seen along the image's horizontal, rad,
        in (0, π).
    margin : float
        Fraction added to the full field so edge pixels sit inside, not on, the
        supported region.

    Returns
    -------
    float
        Whole degrees, ``ceil(2 θ (1 + margin))``, at most 359. Choose ``ny`` so
        that ``knots(config)[1]`` covers the vertical field too.

    Raises
    ------
    SplinedModelError
        For a half-field outside (0, π) or a negative margin.
    """
    if not 0.0 < half_field_x_rad < math.pi or margin < 0:
        raise SplinedModelError(
            f"half_field_x_rad={half_field_x_rad!r} must be in (0, π) and margin={margin!r} >= 0"
        )
    return float(min(math.ceil(math.degrees(2.0 * half_field_x_rad) * (1.0 + margin)), 359))


def _basis(t, order: int, stack: Callable) -> tuple:
    """Uniform B-spline weights of a patch's ``order + 1`` knots and their derivatives.

    ``t`` is the position in knot intervals: in [0, 1] between the 2nd and 3rd knot
    (cubic), in [-1/2, 1/2] around the middle knot (quadratic); outside, the same
    polynomials extrapolate. Works on numpy arrays and torch tensors (``stack``).
    """
    t2 = t * t
    if order == 3:
        t3 = t2 * t
        w = [(1 - t) ** 3 / 6, t3 / 2 - t2 + 2 / 3, (-3 * t3 + 3 * t2 + 3 * t + 1) / 6, t3 / 6]
        dw = [-((1 - t) ** 2) / 2, 1.5 * t2 - 2 * t, (-3 * t2 + 2 * t + 1) / 2, t2 / 2]
    else:
        w = [(2 * t - 1) ** 2 / 8, (3 - 4 * t2) / 4, (2 * t + 1) ** 2 / 8]
        dw = [t - 0.5, -2 * t, t + 0.5]
    return stack(w, -1), stack(dw, -1)


def _contract(wx, wy, patch):
    """Sum a patch (N, K, K, 2) of knot values, weights wx (N, K) then wy (N, K).

    Row by row along x, then the rows along y, as mrcal does, with the same
    elementwise operations in numpy and torch so that both give the same bits.
    """
    k = wx.shape[1]
    total = 0.0
    for j in range(k):
        row = wx[:, 0, None] * patch[:, j, 0]
        for i in range(1, k):
            row = row + wx[:, i, None] * patch[:, j, i]
        total = total + wy[:, j, None] * row
    return total


def _axis_numpy(u: np.ndarray, n: int, order: int, spu: float) -> tuple[np.ndarray, np.ndarray]:
    """First knot of each point's patch along one axis, and the position ``t`` in it."""
    i = u * spu + (n - 1) / 2.0
    shift = 0.0 if order == 3 else 0.5
    safe = np.where(np.isfinite(i), i, 0.0)  # the antipode: NaN comes through t
    i0 = np.clip(np.floor(safe + shift), 1, n - order)
    return i0.astype(np.int64) - 1, i - i0


def _check_intrinsics(intrinsics_shape: tuple, config: SplineConfig) -> None:
    if tuple(intrinsics_shape) != (4 + config.n_values,):
        raise SplinedModelError(
            f"intrinsics of shape {tuple(intrinsics_shape)}: {config.lensmodel()} "
            f"needs (4 + {config.n_values},) = ({4 + config.n_values},)"
        )


def _delta_numpy(
    u: np.ndarray, intrinsics: np.ndarray, config: SplineConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Spline correction Δu (N, 2) at stereographic points u (N, 2), and dΔu/du (N, 2, 2)."""
    spu, k = config.segments_per_u, config.order + 1
    x0, tx = _axis_numpy(u[:, 0], config.nx, config.order, spu)
    y0, ty = _axis_numpy(u[:, 1], config.ny, config.order, spu)
    wx, dwx = _basis(tx, config.order, np.stack)
    wy, dwy = _basis(ty, config.order, np.stack)
    grid = intrinsics[4:].reshape(config.ny, config.nx, 2)
    steps = np.arange(k)
    patch = grid[(y0[:, None] + steps)[:, :, None], (x0[:, None] + steps)[:, None, :]]
    d_dux = _contract(dwx, wy, patch) * spu
    d_duy = _contract(wx, dwy, patch) * spu
    return _contract(wx, wy, patch), np.stack([d_dux, d_duy], axis=-1)


def project_splined(points: np.ndarray, intrinsics: np.ndarray, config: SplineConfig) -> np.ndarray:
    """Project camera-frame points with the splined stereographic model, as mrcal does.

    Parameters
    ----------
    points : ndarray of shape (N, 3)
        Camera frame (x right, y down, z forward), any length unit; any leading
        shape ``(..., 3)`` works.
    intrinsics : ndarray of shape (4 + 2 nx ny,)
        ``fx, fy, cx, cy`` (pixels) then the spline values (module docstring).
    config : SplineConfig

    Returns
    -------
    ndarray of shape (N, 2)
        Pixels, centres at integers. Points outside the supported region are
        extrapolated as mrcal does; NaN for the antipode ``(0, 0, -z)``, the origin
        and non-finite results.

    Raises
    ------
    SplinedModelError
        For intrinsics of the wrong length.
    """
    p = np.asarray(points, dtype=float)
    intrinsics = np.asarray(intrinsics, dtype=float)
    _check_intrinsics(intrinsics.shape, config)
    flat = p.reshape(-1, 3)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        mag = np.sqrt(np.sum(flat * flat, axis=1))
        u = flat[:, :2] * (2.0 / (mag + flat[:, 2]))[:, None]
        delta, _ = _delta_numpy(u, intrinsics, config)
        q = (u + delta) * intrinsics[:2] + intrinsics[2:4]
    q[~np.isfinite(q).all(axis=1)] = np.nan
    return q.reshape(*p.shape[:-1], 2)


def _axis_torch(u: torch.Tensor, n: int, order: int, spu: float) -> tuple:
    """Torch twin of :func:`_axis_numpy`; the patch choice carries no derivative."""
    import torch

    i = u * spu + (n - 1) / 2.0
    shift = 0.0 if order == 3 else 0.5
    safe = torch.where(torch.isfinite(i), i, torch.zeros_like(i))
    i0 = torch.clamp(torch.floor(safe + shift), 1, n - order)
    return i0.to(torch.int64) - 1, i - i0


def project_splined_torch(
    points: torch.Tensor, intrinsics: torch.Tensor, config: SplineConfig
) -> torch.Tensor:
    """Differentiable :func:`project_splined`, for autograd and ``torch.func``.

    Parameters
    ----------
    points : Tensor of shape (N, 3)
        Camera frame; any leading shape ``(..., 3)`` works. float64 for mrcal's
        numbers.
    intrinsics : Tensor of shape (4 + 2 nx ny,)
        ``fx, fy, cx, cy`` (pixels) then the spline values, same dtype and device.
    config : SplineConfig

    Returns
    -------
    Tensor of shape (N, 2)
        Pixels; NaN where :func:`project_splined` gives NaN. Differentiable in both
        arguments, and usable under ``torch.func.jacfwd``/``jacrev``/``vmap``: no
        in-place writes, no branching on tensor values (the patch index is
        piecewise constant, so it carries no gradient, as in mrcal).

    Raises
    ------
    SplinedModelError
        For intrinsics of the wrong length.
    """
    import torch

    _check_intrinsics(intrinsics.shape, config)
    spu, k = config.segments_per_u, config.order + 1
    flat = points.reshape(-1, 3)
    mag = torch.sqrt(torch.sum(flat * flat, dim=1))
    u = flat[:, :2] * (2.0 / (mag + flat[:, 2]))[:, None]
    x0, tx = _axis_torch(u[:, 0], config.nx, config.order, spu)
    y0, ty = _axis_torch(u[:, 1], config.ny, config.order, spu)
    wx, _ = _basis(tx, config.order, torch.stack)
    wy, _ = _basis(ty, config.order, torch.stack)
    grid = intrinsics[4:].reshape(config.ny, config.nx, 2)
    steps = torch.arange(k, device=flat.device)
    patch = grid[(y0[:, None] + steps)[:, :, None], (x0[:, None] + steps)[:, None, :]]
    q = (u + _contract(wx, wy, patch)) * intrinsics[:2] + intrinsics[2:4]
    ok = torch.isfinite(q).all(dim=1, keepdim=True)
    q = torch.where(ok, q, torch.full_like(q, float("nan")))
    return q.reshape(*points.shape[:-1], 2)


def _newton(
    w: np.ndarray, intrinsics: np.ndarray, config: SplineConfig, tol_px: float, max_iter: int
) -> tuple[np.ndarray, np.ndarray]:
    """Solve ``u + Δu(u) = w`` for u (N, 2); return u and the final residual in pixels."""
    f = intrinsics[:2]

    def residual(u, target):
        return (u + _delta_numpy(u, intrinsics, config)[0] - target) * f

    u = w.copy()
    r = residual(u, w)
    for _ in range(max_iter):
        active = np.isfinite(r).all(axis=1) & (np.abs(r).max(axis=1) > tol_px / 10)
        if not active.any():
            break
        ua, ra, wa = u[active], r[active], w[active]
        (a, b), (c, d) = np.moveaxis(_delta_numpy(ua, intrinsics, config)[1] + np.eye(2), 0, -1)
        e = ra / f  # 2x2 solve by hand: a singular Jacobian gives NaN, not an exception
        step = -np.column_stack([d * e[:, 0] - b * e[:, 1], a * e[:, 1] - c * e[:, 0]])
        step /= (a * d - b * c)[:, None]
        for _halving in range(20):  # backtrack while the step makes things worse
            trial = ua + step
            rt = residual(trial, wa)
            worse = ~(np.hypot(*rt.T) < np.hypot(*ra.T))
            if not worse.any():
                break
            step = np.where(worse[:, None], step / 2, step)
        u[active], r[active] = trial, rt
    return u, r


def unproject_splined(
    pixels: np.ndarray,
    intrinsics: np.ndarray,
    config: SplineConfig,
    tol_px: float = 1e-9,
    max_iter: int = 50,
) -> np.ndarray:
    """Unproject pixels to unit observation rays: the inverse of :func:`project_splined`.

    Newton's method (with step halving) on the stereographic plane, from the
    spline-free inverse ``u = (q - c) / f``, solving ``u + Δu(u) = (q - c) / f``;
    then ``v ∝ (u_x, u_y, 1 - |u|²/4)``. mrcal's ``unproject`` solves the same
    equation from the same start, with its dogleg solver.

    Parameters
    ----------
    pixels : ndarray of shape (N, 2)
        Pixel coordinates (centres at integers); any leading shape ``(..., 2)``.
    intrinsics : ndarray of shape (4 + 2 nx ny,)
    config : SplineConfig
    tol_px : float
        Largest reprojection error accepted, pixels, per coordinate.
    max_iter : int
        Newton iterations at most.

    Returns
    -------
    ndarray of shape (N, 3)
        Unit rays in the camera frame (``z`` may be negative past 180° of field);
        NaN where the iteration does not reach ``tol_px``.

    Raises
    ------
    SplinedModelError
        For intrinsics of the wrong length.
    """
    q = np.asarray(pixels, dtype=float)
    intrinsics = np.asarray(intrinsics, dtype=float)
    _check_intrinsics(intrinsics.shape, config)
    w = (q.reshape(-1, 2) - intrinsics[2:4]) / intrinsics[:2]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        u, r = _newton(w, intrinsics, config, tol_px, max_iter)
        n2 = np.sum(u * u, axis=1)
        v = np.column_stack([u, 1.0 - n2 / 4.0]) / (1.0 + n2 / 4.0)[:, None]
    v[~(np.abs(r).max(axis=1) <= tol_px)] = np.nan
    return v.reshape(*q.shape[:-1], 3)
