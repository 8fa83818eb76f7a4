"""camval's own calibrator on torch and kornia.

Zhang initialisation, then a joint Levenberg-Marquardt over intrinsics, distortion
and every pose.

kornia provides the differentiable projections (``distort_points`` for OpenCV's
Brown-Conrady family, ``distort_points_kannala_brandt`` for the fisheye) and the
axis-angle rotation; this module adds what kornia lacks: the initialisation from
homographies (Zhang 2000), the damped Gauss-Newton solve with the Jacobian from
autograd, and the parameter covariance ``σ² (JᵀJ)⁻¹``. It runs on CPU or CUDA
(``device``) in float64, and reproduces OpenCV's answer on the same detections.

With ``board_deformation`` the board is not held flat: mrcal's two-parameter
``calobject_warp`` model (:func:`board_warp_basis`) is solved with the rest.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from camval.calibrate.central_models import (
    central_names,
    is_central_model,
    project_central,
    project_central_torch,
    start_terms,
    unproject_central,
)
from camval.calibrate.opencv import _check_views, _measured_view, usable_views
from camval.calibrate.results import (
    _INTRINSIC_NAMES,
    CAMERA_MODELS,
    CalibrationError,
    CalibrationResult,
    InitialIntrinsics,
    ViewResult,
    n_dist,
)
from camval.detect.checkerboard import Detection

if TYPE_CHECKING:
    import torch

    Residual = Callable[[torch.Tensor], torch.Tensor]

__all__ = [
    "SPLINE_REGULARISATION",
    "board_warp_basis",
    "calibrate_torch",
    "central_start",
    "spline_ridge_px",
    "warped_board_mm",
    "zhang_initialisation",
]


def zhang_initialisation(
    obj: list[np.ndarray], img: list[np.ndarray]
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """Closed-form intrinsics (zero skew) and poses from board-to-image homographies.

    Parameters
    ----------
    obj : list of ndarray of shape (N, 3)
        Board corners (z = 0), mm.
    img : list of ndarray of shape (N, 2)
        Their pixels.

    Returns
    -------
    K : ndarray of shape (3, 3)
    rvecs, tvecs : lists of ndarray of shape (3,)
    """
    import cv2

    hs = []
    for o, p in zip(obj, img, strict=True):
        h, _ = cv2.findHomography(o[:, :2], p)
        if h is None:
            raise CalibrationError(
                "a view's homography could not be estimated (degenerate corner layout)"
            )
        hs.append(h / h[2, 2])

    def v(h: np.ndarray, i: int, j: int) -> np.ndarray:
        a, b = h[:, i], h[:, j]
        return np.array(
            [
                a[0] * b[0],
                a[0] * b[1] + a[1] * b[0],
                a[1] * b[1],
                a[2] * b[0] + a[0] * b[2],
                a[2] * b[1] + a[1] * b[2],
                a[2] * b[2],
            ]
        )

    rows = []
    for h in hs:
        rows.append(v(h, 0, 1))
        rows.append(v(h, 0, 0) - v(h, 1, 1))
    rows.append(np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]))  # zero skew: B12 = 0
    _, _, vt = np.linalg.svd(np.array(rows))
    b11, b12, b22, b13, b23, b33 = vt[-1]
    v0 = (b12 * b13 - b11 * b23) / (b11 * b22 - b12 * b12)
    lam = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11
    if not (lam / b11 > 0 and lam * b11 / (b11 * b22 - b12 * b12) > 0):
        raise CalibrationError(
            "Zhang's initialisation failed: the views do not constrain the focal length"
        )
    alpha = math.sqrt(lam / b11)
    beta = math.sqrt(lam * b11 / (b11 * b22 - b12 * b12))
    u0 = -b13 * alpha * alpha / lam
    K = np.array([[alpha, 0.0, u0], [0.0, beta, v0], [0.0, 0.0, 1.0]])
    k_inv = np.linalg.inv(K)
    rvecs, tvecs = [], []
    for h in hs:
        scale = 1.0 / np.linalg.norm(k_inv @ h[:, 0])
        r1, r2 = scale * k_inv @ h[:, 0], scale * k_inv @ h[:, 1]
        t = scale * k_inv @ h[:, 2]
        if t[2] < 0:
            r1, r2, t = -r1, -r2, -t
        u, _, wt = np.linalg.svd(np.stack([r1, r2, np.cross(r1, r2)], axis=1))
        r = u @ wt
        rvecs.append(cv2.Rodrigues(r)[0].ravel())
        tvecs.append(t)
    return K, rvecs, tvecs


def calibrate_torch(
    detections: list[Detection],
    corners_mm: np.ndarray,
    image_size: tuple[int, int],
    *,
    camera_model: str = "pinhole5",
    device: str = "cpu",
    iterations: int = 100,
    guess: InitialIntrinsics | None = None,
    board_deformation: bool = False,
) -> CalibrationResult:
    """Calibrate with camval's Levenberg-Marquardt solver on torch (see the module doc).

    Parameters are those of :func:`camval.calibrate.opencv.calibrate_opencv`, plus
    ``device`` (``"cpu"``, ``"cuda"``) and the iteration limit. With ``guess`` the
    intrinsics start from it (the poses from Zhang's initialisation either way).
    With ``board_deformation`` the board's two warp terms (mm, mrcal's
    ``calobject_warp``, see :func:`board_warp_basis`) are solved jointly with the
    intrinsics and poses, from a flat start, and their σ comes from the same
    covariance; the result's ``board_warp_mm`` and ``board_warp_std_mm`` hold them.
    """
    import torch

    _check_torch_model(camera_model)
    used, rejected = usable_views(detections)
    obj = [np.ascontiguousarray(corners_mm[d.ids], dtype=np.float64) for d in used]
    img = [np.ascontiguousarray(d.corners_px, dtype=np.float64) for d in used]
    _check_views(obj, img, image_size, detections)
    nd = n_dist(camera_model)
    nv = len(obj)
    if is_central_model(camera_model):
        K0, rv0, tv0 = central_start(camera_model, obj, img, image_size)
        d0 = start_terms(camera_model)
    else:
        K0, rv0, tv0 = zhang_initialisation(obj, img)
        d0 = np.zeros(nd)
    if guess is not None:
        K0, d0 = np.asarray(guess.K, float), guess.dist_for(camera_model)
    packed = _pack_parameters(K0, d0, rv0, tv0)
    warp_basis = None
    if board_deformation:
        basis = board_warp_basis(corners_mm)
        warp_basis = np.concatenate([basis[d.ids] for d in used])
        packed = np.concatenate([packed, np.zeros(2)])
    theta = torch.as_tensor(packed, dtype=torch.float64, device=device)
    ridge = spline_ridge_px(camera_model, image_size)
    problem = _reprojection_problem(
        obj, img, camera_model, nd, device=device, warp_basis=warp_basis, ridge_px=ridge
    )
    m_data = problem.m_data
    theta, r, _ = _levenberg_marquardt(problem, theta, iterations)
    data_cost = float(r[:m_data] @ r[:m_data])
    cov = _parameter_covariance(problem, theta, data_cost)
    p = theta.detach().cpu().numpy()
    std_all = np.sqrt(np.clip(np.diag(cov.detach().cpu().numpy()), 0, None))
    res = r[:m_data].detach().cpu().numpy().reshape(-1, 2)
    per_view = np.split(res, np.cumsum([len(o) for o in obj])[:-1])
    view_rms = [float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) for e in per_view]
    warp = {}
    if board_deformation:
        warp = {
            "board_warp_mm": (float(p[-2]), float(p[-1])),
            "board_warp_std_mm": (float(std_all[-2]), float(std_all[-1])),
        }
    return CalibrationResult(
        camera_model,
        tuple(image_size),
        np.array([[p[0], 0.0, p[2]], [0.0, p[1], p[3]], [0.0, 0.0, 1.0]]),
        p[4 : 4 + nd].copy(),
        float(np.sqrt(np.mean(np.sum(res**2, axis=1)))),
        _intrinsic_std(std_all, camera_model, nd),
        _view_results(detections, used, rejected, view_rms),
        list(p[4 + nd : 4 + nd + 3 * nv].reshape(nv, 3)),
        list(p[4 + nd + 3 * nv : 4 + nd + 6 * nv].reshape(nv, 3)),
        solver="torch",
        notes=tuple(f"{d.image}: {rejected[id(d)]}" for d in detections if id(d) in rejected),
        **warp,
    )


def board_warp_basis(corners_mm: np.ndarray) -> np.ndarray:
    """Return the two shapes of mrcal's board warp at each board corner.

    mrcal's ``calobject_warp`` (``mrcal.ref_calibration_object``) bows the board
    along x and along y with a parabola each, zero at the corner grid's edges and
    ``k`` at its middle: the corner at board position (x, y) moves along the
    board's z by ``k_x (1 - u²) + k_y (1 - v²)``, with ``u = 2 (x - x_min) /
    (x_max - x_min) - 1`` and ``v`` likewise, over the extent of all the board's
    corners (mrcal: ``4 xr (1 - xr)``, ``xr = i / (W - 1)``; the same thing).

    Parameters
    ----------
    corners_mm : ndarray of shape (N, 3)
        Every corner of the board (board frame, mm, z = 0).

    Returns
    -------
    ndarray of shape (N, 2)
        ``1 - u²`` and ``1 - v²`` of each corner (dimensionless).
    """
    xy = np.asarray(corners_mm, dtype=np.float64)[:, :2]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    uv = 2.0 * (xy - lo) / span - 1.0
    return 1.0 - uv**2


def warped_board_mm(corners_mm: np.ndarray, warp_mm: tuple[float, float] | None) -> np.ndarray:
    """Board corners moved by mrcal's warp (:func:`board_warp_basis`).

    Parameters
    ----------
    corners_mm : ndarray of shape (N, 3)
        Every corner of the flat board (board frame, mm).
    warp_mm : (k_x, k_y) or None
        The deflection at the middle along x and along y, mm; None is flat.

    Returns
    -------
    ndarray of shape (N, 3)
        The corners, mm; a copy.
    """
    out = np.array(corners_mm, dtype=np.float64)
    if warp_mm is not None:
        out[:, 2] += board_warp_basis(corners_mm) @ np.asarray(warp_mm, dtype=np.float64)
    return out


def _pack_parameters(
    K: np.ndarray, dist: np.ndarray, rvecs: list[np.ndarray], tvecs: list[np.ndarray]
) -> np.ndarray:
    """Pack the solver's parameter vector ``(fx, fy, cx, cy, dist..., rvecs..., tvecs...)``.

    A solve with board deformation appends the two warp terms ``(k_x, k_y)``, mm.

    Parameters
    ----------
    K : ndarray of shape (3, 3)
    dist : ndarray of shape (D,)
    rvecs, tvecs : lists of V ndarrays of shape (3,)
        Every view's pose (board to camera, mm).

    Returns
    -------
    ndarray of shape (4 + D + 6 V,)
    """
    return np.concatenate(
        [
            [K[0, 0], K[1, 1], K[0, 2], K[1, 2]],
            dist,
            np.concatenate(rvecs),
            np.concatenate(tvecs),
        ]
    )


SPLINE_REGULARISATION = 1e-3
"""Weight of a splined model's values in its solve: each value ``v`` adds the residual
``0.001 (D / 2) v`` px, ``D`` the image diagonal (``f v`` is the pixel shift a value
makes at its knot, and ``D / 2`` about the focal length of the wide lenses these
models are for; the weight is the image's, not the solve's). Knots no corner
reaches have no data: without it their columns of the Jacobian are zero and the
solve is singular. mrcal regularises its splined models the same way; a value the
corners determine moves by about ``(0.01 f / (f √N))²`` of its own size for N
corners in its patch, far below their noise."""


def spline_ridge_px(camera_model: str, image_size: tuple[int, int]) -> float:
    """Return the regularisation weight of a model's terms, px (0 but for a splined model)."""
    if not camera_model.startswith("splined_"):
        return 0.0
    return SPLINE_REGULARISATION * math.hypot(*image_size) / 2


def _check_torch_model(camera_model: str) -> None:
    """Refuse a family the torch solver does not calibrate."""
    if camera_model == "omnidir" or (
        camera_model not in CAMERA_MODELS and not is_central_model(camera_model)
    ):
        supported = ", ".join(m for m in CAMERA_MODELS if m != "omnidir")
        raise CalibrationError(
            f"the torch solver calibrates {supported} and splined; got {camera_model!r} "
            "(the omnidirectional model is OpenCV's only)"
        )


def central_start(
    camera_model: str,
    obj: list[np.ndarray],
    img: list[np.ndarray],
    image_size: tuple[int, int],
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """Start a central model: its focal length by a scan, the poses by PnP at each.

    Zhang's homographies assume a pinhole, and on a fisheye they start the focal
    length 3x short, from where the joint solve of an EUCM model of a 160° lens
    ended in a wrong minimum (0.61 px RMS against 0.14 px). Here the model is held
    at its start terms (the stereographic mapping,
    :func:`~camval.calibrate.central_models.start_terms`) with the principal point at
    the image centre; for each of 41 focal lengths, geometric from 0.05 to 5 times
    the image's half-diagonal, every view's corners are unprojected to rays, its
    pose solved from those in front of the camera (``cv2.solvePnP`` on the rays'
    tangent-plane coordinates), and the corners reprojected; the focal length with
    the least squared reprojection error wins.

    Returns
    -------
    K : ndarray of shape (3, 3)
    rvecs, tvecs : lists of ndarray of shape (3,)
    """
    import cv2

    d0 = start_terms(camera_model)
    centre = ((image_size[0] - 1) / 2, (image_size[1] - 1) / 2)
    half_diagonal = math.hypot(*image_size) / 2
    best = (math.inf, None, [], [])
    for f in half_diagonal * np.geomspace(0.05, 5.0, 41):
        K = np.array([[f, 0.0, centre[0]], [0.0, f, centre[1]], [0.0, 0.0, 1.0]])
        cost, rvecs, tvecs = 0.0, [], []
        for o, p in zip(obj, img, strict=True):
            rays = unproject_central(camera_model, p, K, d0)
            front = rays[:, 2] > 0.05
            if front.sum() < 6:
                cost = math.inf
                break
            plane = rays[front, :2] / rays[front, 2:]
            ok, rv, tv = cv2.solvePnP(o[front], plane, np.eye(3), None)
            R, _ = cv2.Rodrigues(rv)
            back = project_central(camera_model, o @ R.T + tv.ravel(), K, d0)
            err = np.where(np.isfinite(back), back - p, half_diagonal)
            cost += float(np.sum(err**2)) if ok else math.inf
            rvecs.append(rv.ravel())
            tvecs.append(tv.ravel())
        if cost < best[0]:
            best = (cost, K, rvecs, tvecs)
    if best[1] is None:
        raise CalibrationError(
            f"no focal length starts the {camera_model} model: too few corners in front of "
            "the camera in some view"
        )
    return best[1], best[2], best[3]


class _Problem(NamedTuple):
    """The joint solve: its residuals and, from the problem's structure, their derivatives.

    Attributes
    ----------
    residual : callable
        Parameters (:func:`_pack_parameters`' order) to residuals: x and y of each
        corner of every view, px, then a splined model's regularisation.
    jacobian : callable
        Parameters to the dense Jacobian of ``residual``, shape (m, n).
    normal : callable
        Parameters and their residuals to ``(JᵀJ, Jᵀr)``, built without the dense
        Jacobian.
    m_data : int
        The corners' residual count (the first ``m_data`` of ``residual``).
    """

    residual: Residual
    jacobian: Callable[[torch.Tensor], torch.Tensor]
    normal: Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]
    m_data: int


def _reprojection_problem(
    obj: list[np.ndarray],
    img: list[np.ndarray],
    camera_model: str,
    nd: int,
    *,
    device: str,
    warp_basis: np.ndarray | None = None,
    ridge_px: float = 0.0,
) -> _Problem:
    """Build the joint solve (:class:`_Problem`): parameters to (projected - detected).

    A corner's residual depends on the shared parameters (intrinsics, the board's
    warp) and on its own view's pose only. So the Jacobian is taken in ``G + 6``
    forward passes (``G`` shared parameters; the six pose directions applied to
    every view at once) instead of one per parameter, and the normal equations are
    summed view by view: on 186 views of 100 corners the joint Jacobian has 1,122
    columns, and forward mode over all of them took minutes an iteration.

    Parameters
    ----------
    obj, img : lists of ndarray of shapes (N, 3) and (N, 2)
        Every view's board corners (mm) and their pixels.
    camera_model : str
        ``fisheye`` (Kannala-Brandt), a Brown-Conrady family, or a model of
        :mod:`camval.calibrate.central_models`.
    nd : int
        Number of distortion terms.
    device : str
        Torch device.
    warp_basis : ndarray of shape (N_all, 2), optional
        :func:`board_warp_basis` of every corner of every view, in order: the
        parameters then end with the board's two warp terms (mm).
    ridge_px : float
        Weight of the distortion terms as residuals of their own (``ridge_px v``,
        px): a splined model's regularisation (:data:`SPLINE_REGULARISATION`).
    """
    import torch

    nv = len(obj)
    dt = torch.float64
    counts = [len(o) for o in obj]
    X = torch.as_tensor(np.concatenate(obj), dtype=dt, device=device)
    U = torch.as_tensor(np.concatenate(img), dtype=dt, device=device)
    view_of = torch.as_tensor(np.repeat(np.arange(nv), counts), device=device)
    B = None if warp_basis is None else torch.as_tensor(warp_basis, dtype=dt, device=device)
    ni = 4 + nd
    project = _projector(camera_model, nd)
    shared = list(range(ni)) + ([] if B is None else [ni + 6 * nv, ni + 6 * nv + 1])
    shared_idx = torch.as_tensor(shared, device=device)
    starts = np.concatenate([[0], np.cumsum(counts)])

    def points(g: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
        """Residuals (N, 2) from the shared parameters and each corner's pose (N, 6)."""
        from kornia.geometry.conversions import axis_angle_to_rotation_matrix

        R = axis_angle_to_rotation_matrix(pose[:, :3])
        Xb = X if B is None else torch.cat([X[:, :2], X[:, 2:] + B @ g[ni:, None]], dim=1)
        Xc = torch.einsum("nij,nj->ni", R, Xb) + pose[:, 3:]
        return project(Xc, g[:ni]) - U

    def split(p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        rvec = p[ni : ni + 3 * nv].reshape(nv, 3)
        tvec = p[ni + 3 * nv : ni + 6 * nv].reshape(nv, 3)
        return p[shared_idx], torch.cat([rvec, tvec], dim=1)[view_of]

    def residual(p: torch.Tensor) -> torch.Tensor:
        g, pose = split(p)
        r = points(g, pose).reshape(-1)
        return torch.cat([r, ridge_px * p[4:ni]]) if ridge_px else r

    def blocks(p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Return the Jacobian in the shared parameters (2N, G) and in each own pose (2N, 6)."""
        g, pose = split(p)
        j_shared = torch.func.jacfwd(lambda q: points(q, pose).reshape(-1))(g)
        j_pose = torch.func.jacfwd(lambda d: points(g, pose + d).reshape(-1))(
            torch.zeros(6, dtype=dt, device=device)
        )
        return j_shared, j_pose

    def pose_columns(v: int) -> list[int]:
        return [ni + 3 * v + k for k in range(3)] + [ni + 3 * nv + 3 * v + k for k in range(3)]

    def jacobian(p: torch.Tensor) -> torch.Tensor:
        j_shared, j_pose = blocks(p)
        m = 2 * len(X) + (nd if ridge_px else 0)
        J = torch.zeros((m, p.numel()), dtype=dt, device=device)
        J[: 2 * len(X), shared_idx] = j_shared
        for v in range(nv):
            rows = slice(2 * int(starts[v]), 2 * int(starts[v + 1]))
            J[rows, pose_columns(v)] = j_pose[rows]
        if ridge_px:
            J[2 * len(X) :, 4:ni] = ridge_px * torch.eye(nd, dtype=dt, device=device)
        return J

    def normal(p: torch.Tensor, r: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        j_shared, j_pose = blocks(p)
        rd = r[: 2 * len(X)]
        A = torch.zeros((p.numel(), p.numel()), dtype=dt, device=device)
        g = torch.zeros(p.numel(), dtype=dt, device=device)
        A[shared_idx[:, None], shared_idx[None, :]] = j_shared.T @ j_shared
        g[shared_idx] = j_shared.T @ rd
        for v in range(nv):
            rows = slice(2 * int(starts[v]), 2 * int(starts[v + 1]))
            cols = torch.as_tensor(pose_columns(v), device=device)
            jp = j_pose[rows]
            cross = j_shared[rows].T @ jp
            A[shared_idx[:, None], cols[None, :]] = cross
            A[cols[:, None], shared_idx[None, :]] = cross.T
            A[cols[:, None], cols[None, :]] = jp.T @ jp
            g[cols] = jp.T @ rd[rows]
        if ridge_px:
            A[4:ni, 4:ni] += ridge_px**2 * torch.eye(nd, dtype=dt, device=device)
            g[4:ni] += ridge_px * r[2 * len(X) :]
        return A, g

    return _Problem(residual, jacobian, normal, 2 * len(X))


def _projector(camera_model: str, nd: int) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """Camera-frame points (N, 3) and intrinsics ``(fx, fy, cx, cy, dist...)`` to pixels (N, 2)."""
    import torch
    from kornia.geometry.calibration import distort_points
    from kornia.geometry.camera import distort_points_kannala_brandt

    if is_central_model(camera_model):
        return lambda Xc, k: project_central_torch(camera_model, Xc, k)

    def project(Xc: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        xy = Xc[:, :2] / Xc[:, 2:3]
        if camera_model == "fisheye":
            return distort_points_kannala_brandt(xy, k)
        fx, fy, cx, cy = k[0], k[1], k[2], k[3]
        zero, one = torch.zeros_like(fx), torch.ones_like(fx)
        K = torch.stack(
            [
                torch.stack([fx, zero, cx]),
                torch.stack([zero, fy, cy]),
                torch.stack([zero, zero, one]),
            ]
        )
        ideal = torch.stack([fx * xy[:, 0] + cx, fy * xy[:, 1] + cy], dim=-1)
        return distort_points(ideal, K, k[4 : 4 + nd])

    return project


def _levenberg_marquardt(
    problem: _Problem, theta: torch.Tensor, iterations: int
) -> tuple[torch.Tensor, torch.Tensor, float]:
    """Damped Gauss-Newton from ``theta``, the Jacobian by forward-mode autograd.

    The damping (Marquardt's, on the diagonal of ``JᵀJ``) starts at 1e-3, is divided
    by ten after a step that lowers the cost and multiplied by ten (at most 20 times
    an iteration) after one that does not. The solve ends after ``iterations``, or
    at the first iteration that lowers the cost by no more than 1e-14 of itself.

    Returns
    -------
    theta : tensor
        The parameters reached.
    r : tensor
        The residuals there.
    cost : float
        Their sum of squares.
    """
    import torch

    residual = problem.residual
    lam = 1e-3
    r = residual(theta)
    cost = float(r @ r)
    for _ in range(iterations):
        JtJ, g = problem.normal(theta, r)
        improved = False
        for _ in range(20):
            A = JtJ + lam * torch.diag(torch.diagonal(JtJ))
            step = torch.linalg.solve(A, -g)
            r_new = residual(theta + step)
            new_cost = float(r_new @ r_new)
            if math.isfinite(new_cost) and new_cost < cost:
                theta, r, lam = theta + step, r_new, max(lam / 10, 1e-12)
                improved = cost - new_cost > 1e-14 * cost
                cost = new_cost
                break
            lam *= 10
        if not improved:
            break
    return theta, r, cost


def _parameter_covariance(problem: _Problem, theta: torch.Tensor, cost: float) -> torch.Tensor:
    """``σ² (JᵀJ)⁻¹`` of every parameter at the solution, ``σ² = cost / (m - n)``.

    Every parameter of the solve: intrinsics, poses and, when solved, the board's
    warp terms (their σ, mm, are the last two diagonal elements' roots).

    Parameters
    ----------
    problem : _Problem
        The solve (:func:`_reprojection_problem`).
    theta : tensor
        The solution.
    cost : float
        The corners' sum of squares there (a regularisation's left out); ``m`` is
        ``problem.m_data``.

    Returns
    -------
    tensor of shape (n, n)
    """
    import torch

    n = theta.numel()
    J = problem.jacobian(theta)
    sigma2 = cost / max(problem.m_data - n, 1)
    # columns scaled to unit norm, then the SVD of J itself: an unscaled JᵀJ of a
    # rational model reaches condition numbers of 1e20, and a pseudo-inverse of even
    # the scaled JᵀJ (its condition squared) drops the weak directions of a rational
    # fit (k1-k6 σ 1-2 % of the right ones); as camval.calibrate.uncertainty does
    scale = torch.linalg.vector_norm(J, dim=0)
    scale = torch.where(scale > 0, scale, torch.ones_like(scale))
    Js = J / scale
    _, s, vt = torch.linalg.svd(Js, full_matrices=False)
    keep = s > s[0] * 1e-12
    inv = (vt[keep].T / s[keep] ** 2) @ vt[keep]
    cov = sigma2 * inv / torch.outer(scale, scale)
    return cov


def _intrinsic_std(std_all: np.ndarray, camera_model: str, nd: int) -> dict[str, float]:
    """Name the standard deviation of each intrinsic (the first ``4 + nd`` of ``std_all``)."""
    if is_central_model(camera_model):
        names = list(central_names(camera_model))
    else:
        names = ["fx", "fy", "cx", "cy"] + (
            ["k1", "k2", "k3", "k4"] if camera_model == "fisheye" else _INTRINSIC_NAMES[4 : 4 + nd]
        )
    return {name: float(s) for name, s in zip(names, std_all[: 4 + nd], strict=True)}


def _view_results(
    detections: list[Detection],
    used: list[Detection],
    rejected: dict[int, str],
    view_rms: list[float],
) -> list[ViewResult]:
    """One :class:`ViewResult` per detection: measured, rejected as degenerate, or not found.

    ``view_rms`` is the reprojection RMS of each of ``used``, px; ``rejected`` maps
    ``id(detection)`` to why it was not used.
    """
    median = float(np.median(view_rms))
    rms_by_det = dict(zip((id(d) for d in used), view_rms, strict=True))
    views = []
    for d in detections:
        if id(d) in rms_by_det:
            views.append(_measured_view(d.image, rms_by_det[id(d)], median))
        elif id(d) in rejected:
            views.append(ViewResult(d.image, True, None, rejected[id(d)], outlier=True))
        else:
            views.append(ViewResult(d.image, False, None, d.reason or "too few corners"))
    return views
