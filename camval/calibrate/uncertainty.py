"""The covariance of every calibrated parameter, from the Jacobian of its residuals.

For every camera family camval calibrates (``pinhole5``, ``rational8``,
``thinprism12``, ``fisheye``, ``omnidir``) the Jacobian of the reprojection
residuals with respect to the intrinsics and every view's pose comes from
OpenCV's own analytic derivatives (``projectPoints``, ``fisheye.projectPoints``,
``omnidir.projectPoints``). Its columns are scaled to unit norm and it is
inverted by SVD, so that directions the views hardly fix (a rational model's
k4-k6, a thin-prism model's principal point) keep their large variance instead of
being dropped by a pseudo-inverse of an unscaled ``JᵀJ`` (what OpenCV's
``stdDeviations`` do). The noise level comes from the residuals:
``σ² = SSR / (2N - n)``, N corners, n free parameters. The covariance is
``Σ = σ² (JᵀJ)⁻¹``, exact to first order for corner errors independent of each
other; :mod:`camval.calibrate.corner_errors` gives the one for errors that are
fields over the image (a detector's bias), see ``docs/calibration.md``.

Parameter order: the intrinsics in :func:`intrinsic_names_for` order, then each
view's ``rvec`` (3) and ``tvec`` (3, mm).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from camval.calibrate.central_models import central_names, is_central_model, project_central_torch
from camval.calibrate.results import _INTRINSIC_NAMES, CalibrationError

__all__ = [
    "WARP_NAMES",
    "ParameterCovariance",
    "ReducedView",
    "ViewJacobian",
    "intrinsic_names_for",
    "parameter_covariance",
    "reduced_views",
    "reprojection_jacobian",
    "scaled_inverse",
    "view_jacobian",
]

WARP_NAMES = ("warp_x_mm", "warp_y_mm")
"""The board warp's terms in a covariance (mrcal's ``calobject_warp``, mm)."""

_FISHEYE_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")
_OMNIDIR_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "xi")
# columns of cv2.omnidir.projectPoints' jacobian (rvec 0-2, tvec 3-5, fx fy s cx cy xi
# k1 k2 p1 p2) taken for _OMNIDIR_NAMES; the skew (8) is fixed
_OMNIDIR_COLUMNS = [6, 7, 9, 10, 12, 13, 14, 15, 11]


def intrinsic_names_for(camera_model: str, n_dist: int) -> tuple[str, ...]:
    """Names of a family's intrinsics in the covariance's order.

    ``fx, fy, cx, cy`` and the distortion in OpenCV's order (``k1..k4`` for the
    fisheye); the omnidirectional model's ``xi`` last.
    """
    if camera_model == "fisheye":
        return _FISHEYE_NAMES
    if camera_model == "omnidir":
        return _OMNIDIR_NAMES
    if is_central_model(camera_model):
        return central_names(camera_model)
    return tuple(_INTRINSIC_NAMES[: 4 + n_dist])


class ViewJacobian(NamedTuple):
    """One view's projection and its derivatives.

    Attributes
    ----------
    px : ndarray of shape (N, 2)
        The corners' projections.
    intrinsics : ndarray of shape (2 N, P)
        Derivatives of ``(u0, v0, u1, v1, ...)`` in the intrinsics.
    pose : ndarray of shape (2 N, 6)
        Derivatives in the view's ``rvec`` and ``tvec``.
    """

    px: np.ndarray
    intrinsics: np.ndarray
    pose: np.ndarray


def view_jacobian(
    camera_model: str,
    corners_mm: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    rvec: np.ndarray,
    tvec: np.ndarray,
    xi: float | None = None,
) -> ViewJacobian:
    """Project one view's corners (N, 3) and take OpenCV's analytic derivatives.

    A model of :mod:`camval.calibrate.central_models` has its derivatives from
    torch's forward-mode autograd instead.
    """
    import cv2

    obj = np.ascontiguousarray(corners_mm, dtype=np.float64)
    r = np.asarray(rvec, dtype=np.float64).reshape(3)
    t = np.asarray(tvec, dtype=np.float64).reshape(3)
    dist = np.asarray(dist, dtype=np.float64)
    if is_central_model(camera_model):
        return _central_view_jacobian(camera_model, obj, K, dist, r, t)
    if camera_model == "fisheye":
        p, jac = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3), r, t, K, dist)
        # columns: f (2), c (2), k (4), rvec (3), tvec (3), alpha (1, fixed)
        return ViewJacobian(p.reshape(-1, 2), jac[:, :8], jac[:, 8:14])
    if camera_model == "omnidir":
        if xi is None:
            raise CalibrationError("the omnidirectional model needs its xi")
        p, jac = cv2.omnidir.projectPoints(obj.reshape(1, -1, 3), r, t, K, float(xi), dist)
        return ViewJacobian(p.reshape(-1, 2), jac[:, _OMNIDIR_COLUMNS], jac[:, :6])
    p, jac = cv2.projectPoints(obj, r, t, K, dist)
    # columns: rvec (3), tvec (3), f (2), c (2), dist (as many as given)
    intr = np.concatenate([jac[:, 6:10], jac[:, 10 : 10 + len(dist)]], axis=1)
    return ViewJacobian(p.reshape(-1, 2), intr, jac[:, :6])


def _central_view_jacobian(
    camera_model: str,
    obj: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    rvec: np.ndarray,
    tvec: np.ndarray,
) -> ViewJacobian:
    """:func:`view_jacobian` of a central model, by autograd through its torch projection."""
    import torch
    from kornia.geometry.conversions import axis_angle_to_rotation_matrix

    X = torch.as_tensor(obj, dtype=torch.float64)
    intr = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], dist])
    n_intr = len(intr)

    def pixels(theta: torch.Tensor) -> torch.Tensor:
        R = axis_angle_to_rotation_matrix(theta[n_intr : n_intr + 3][None])[0]
        Xc = X @ R.T + theta[n_intr + 3 :]
        return project_central_torch(camera_model, Xc, theta[:n_intr]).reshape(-1)

    theta = torch.as_tensor(np.concatenate([intr, rvec, tvec]), dtype=torch.float64)
    jac = torch.func.jacfwd(pixels)(theta).numpy()
    px = pixels(theta).detach().numpy().reshape(-1, 2)
    return ViewJacobian(px, jac[:, :n_intr], jac[:, n_intr:])


def reprojection_jacobian(
    camera_model: str,
    corners_mm: list[np.ndarray],
    corners_px: list[np.ndarray],
    K: np.ndarray,
    dist: np.ndarray,
    rvecs: list[np.ndarray],
    tvecs: list[np.ndarray],
    xi: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Return the Jacobian of every residual and the residuals (projected less detected).

    Parameters
    ----------
    camera_model : str
        One of :data:`~camval.calibrate.results.CAMERA_MODELS`.
    corners_mm, corners_px : lists of V ndarrays of shapes (N_v, 3) and (N_v, 2)
        Each view's board corners and their detected pixels.
    K, dist, rvecs, tvecs, xi
        The calibration (poses board to camera, mm).

    Returns
    -------
    J : ndarray of shape (2 M, P + 6 V)
        M corners in all; the columns in this module's parameter order.
    residuals : ndarray of shape (2 M,)
    """
    nv = len(corners_mm)
    blocks, residuals = [], []
    for k in range(nv):
        jv = view_jacobian(camera_model, corners_mm[k], K, dist, rvecs[k], tvecs[k], xi)
        ni = jv.intrinsics.shape[1]
        rows = np.zeros((len(jv.intrinsics), ni + 6 * nv))
        rows[:, :ni] = jv.intrinsics
        rows[:, ni + 6 * k : ni + 6 * k + 6] = jv.pose
        blocks.append(rows)
        residuals.append((jv.px - corners_px[k]).ravel())
    return np.concatenate(blocks), np.concatenate(residuals)


def scaled_inverse(factor: np.ndarray) -> np.ndarray:
    """``(FᵀF)⁻¹`` from the SVD of F with its columns scaled to unit norm, shape (n, n).

    Singular values below 1e-12 of the largest (a direction no residual moves)
    are left out. Unscaled, a rational model's ``FᵀF`` reaches condition numbers
    of 1e20, and a pseudo-inverse then drops directions only the scale made weak.
    """
    scale = np.linalg.norm(factor, axis=0)
    scale[scale == 0] = 1.0
    _, s, vt = np.linalg.svd(factor / scale, full_matrices=False)
    keep = s > s[0] * 1e-12
    return (vt[keep].T / s[keep] ** 2) @ vt[keep] / np.outer(scale, scale)


class ReducedView(NamedTuple):
    """One view's share of the normal equations, its pose eliminated (a Schur step).

    Attributes
    ----------
    intrinsics : ndarray of shape (2 N, P)
        ``J̃``: the intrinsic columns less their projection onto the pose columns.
    triangle : ndarray of shape (P, P)
        R of the QR of ``J̃`` (``RᵀR = J̃ᵀJ̃``).
    pose_of_intrinsics : ndarray of shape (6, P)
        ``G = (J_pᵀJ_p)⁻¹ J_pᵀ J_i``: how the pose follows the intrinsics.
    pose_inverse : ndarray of shape (6, 6)
        ``(J_pᵀJ_p)⁻¹``.
    residuals : ndarray of shape (2 N,)
    """

    intrinsics: np.ndarray
    triangle: np.ndarray
    pose_of_intrinsics: np.ndarray
    pose_inverse: np.ndarray
    residuals: np.ndarray


def _reduce_view(intrinsics: np.ndarray, pose: np.ndarray, residuals: np.ndarray) -> ReducedView:
    """Eliminate a view's pose from its Jacobian (small QRs: no large LAPACK call)."""
    q, r_pose = np.linalg.qr(pose)
    qt_i = q.T @ intrinsics
    reduced = intrinsics - q @ qt_i
    r_pose_inv = np.linalg.inv(r_pose)
    return ReducedView(
        reduced,
        np.linalg.qr(reduced, mode="r"),
        r_pose_inv @ qt_i,
        r_pose_inv @ r_pose_inv.T,
        residuals,
    )


def _aspect_map(n_intrinsics: int, fx: float, fy: float) -> np.ndarray:
    """Map the free intrinsics to all when ``fx / fy`` is held: a matrix (P, P - 1).

    The one focal parameter is ``fy`` (``fx = (fx / fy) fy``); its column stands
    for the first two.
    """
    T = np.zeros((n_intrinsics, n_intrinsics - 1))
    T[0, 0], T[1, 0] = fx / fy, 1.0
    T[2:, 1:] = np.eye(n_intrinsics - 2)
    return T


def reduced_views(
    camera_model: str,
    corners_mm: list[np.ndarray],
    corners_px: list[np.ndarray],
    K: np.ndarray,
    dist: np.ndarray,
    rvecs: list[np.ndarray],
    tvecs: list[np.ndarray],
    xi: float | None = None,
    aspect: np.ndarray | None = None,
    held: np.ndarray | None = None,
    warp_basis: list[np.ndarray] | None = None,
) -> list[ReducedView]:
    """Every view's :class:`ReducedView`, in the free intrinsics (``aspect`` maps them).

    ``held`` (P,) bool marks intrinsics the solve held: their columns are zero, so
    they get no variance. ``warp_basis`` (one (N_v, 2) array a view, the shapes
    of a board warp at its corners, :func:`~camval.calibrate.torch_solver.board_warp_basis`)
    adds the warp's two terms (mm) after the intrinsics: a corner moved along the
    board's normal moves its pixel as the view's translation along that normal
    does, so their columns come from OpenCV's derivative in ``tvec``.
    """
    out = []
    for k in range(len(corners_mm)):
        jv = view_jacobian(camera_model, corners_mm[k], K, dist, rvecs[k], tvecs[k], xi)
        intr = jv.intrinsics if held is None else np.where(held, 0.0, jv.intrinsics)
        intr = intr if aspect is None else intr @ aspect
        if warp_basis is not None:
            import cv2

            normal = cv2.Rodrigues(np.asarray(rvecs[k], dtype=np.float64).reshape(3))[0][:, 2]
            along = jv.pose[:, 3:] @ normal  # (2 N,): pixel motion per mm along the normal
            intr = np.concatenate([intr, along[:, None] * np.repeat(warp_basis[k], 2, axis=0)], 1)
        out.append(_reduce_view(intr, jv.pose, (jv.px - corners_px[k]).ravel()))
    return out


@dataclass(frozen=True)
class ParameterCovariance:
    """The covariance of a calibration's intrinsics and poses.

    Attributes
    ----------
    names : tuple of str
        The intrinsics, then the board warp's terms where it was solved
        (:data:`WARP_NAMES`): the covariance's first rows and columns.
    covariance : ndarray of shape (P + 6 V, P + 6 V)
        Those, then each view's ``rvec``, ``tvec`` (rad, mm).
    sigma_px : float
        The corner noise per axis estimated from the residuals, px:
        ``sqrt(SSR / (2 N - n))``.
    residuals : int
        ``2 N``.
    parameters : int
        ``n``, the parameters the solve was free to move.
    """

    names: tuple[str, ...]
    covariance: np.ndarray
    sigma_px: float
    residuals: int
    parameters: int

    @property
    def intrinsic_names(self) -> tuple[str, ...]:
        """The intrinsics' names (the board warp's left out)."""
        return tuple(n for n in self.names if n not in WARP_NAMES)

    @property
    def intrinsic_covariance(self) -> np.ndarray:
        """The intrinsics' block, shape (P, P)."""
        p = len(self.intrinsic_names)
        return self.covariance[:p, :p]

    def std(self) -> dict[str, float]:
        """Return each intrinsic's standard deviation, by name (``CalibrationResult.std``)."""
        sd = np.sqrt(np.clip(np.diag(self.intrinsic_covariance), 0.0, None))
        return {n: float(s) for n, s in zip(self.intrinsic_names, sd, strict=True)}

    def warp_std_mm(self) -> tuple[float, float] | None:
        """Return the board warp's two standard deviations, mm (None where not solved)."""
        if WARP_NAMES[0] not in self.names:
            return None
        p = len(self.intrinsic_names)
        sd = np.sqrt(np.clip(np.diag(self.covariance)[p : p + 2], 0.0, None))
        return float(sd[0]), float(sd[1])

    def pose_std(self) -> np.ndarray:
        """Return each view's ``rvec`` (rad) and ``tvec`` (mm) standard deviations, (V, 6)."""
        sd = np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))
        return sd[len(self.names) :].reshape(-1, 6)


def parameter_covariance(
    camera_model: str,
    corners_mm: list[np.ndarray],
    corners_px: list[np.ndarray],
    K: np.ndarray,
    dist: np.ndarray,
    rvecs: list[np.ndarray],
    tvecs: list[np.ndarray],
    xi: float | None = None,
    *,
    fix_aspect: bool = False,
    held_zero: tuple[str, ...] = (),
    warp_basis: list[np.ndarray] | None = None,
) -> ParameterCovariance:
    """``σ² (JᵀJ)⁻¹`` of a calibration's intrinsics and poses, σ² from its residuals.

    Parameters are those of :func:`reprojection_jacobian`; ``fix_aspect`` says
    the solve held ``fx / fy`` (one focal parameter, whose variance both carry),
    ``held_zero`` the distortion terms it held at zero (no variance, not counted
    as free). With ``warp_basis`` (a solve that bowed the board, ``corners_mm``
    the bowed corners; see :func:`reduced_views`) the warp's two terms follow
    the intrinsics, named ``warp_x_mm`` and ``warp_y_mm``.
    The poses are eliminated view by view (the Schur complement of the normal
    matrix, :class:`ReducedView`), and the intrinsics' block is inverted by
    :func:`scaled_inverse`; the pose blocks follow from it.

    Raises
    ------
    CalibrationError
        No more residuals than free parameters.
    """
    names = intrinsic_names_for(camera_model, len(np.ravel(dist)))
    if fix_aspect and warp_basis is not None:
        raise CalibrationError("no solve holds fx / fy and bows the board")
    T = _aspect_map(len(names), float(K[0, 0]), float(K[1, 1])) if fix_aspect else None
    held = np.isin(names, held_zero)
    views = reduced_views(
        camera_model, corners_mm, corners_px, K, dist, rvecs, tvecs, xi, T, held, warp_basis
    )
    if warp_basis is not None:
        names = (*names, *WARP_NAMES)
    m = sum(len(v.residuals) for v in views)
    n = views[0].triangle.shape[1] - int(held.sum()) + 6 * len(views)
    if m <= n:
        raise CalibrationError(f"{m} residuals cannot determine {n} parameters")
    sigma2 = sum(float(v.residuals @ v.residuals) for v in views) / (m - n)
    cov_int = sigma2 * scaled_inverse(np.concatenate([v.triangle for v in views]))
    G = np.concatenate([v.pose_of_intrinsics for v in views])
    if T is not None:
        cov_int, G = T @ cov_int @ T.T, G @ np.linalg.pinv(T)
    p = len(names)
    cov = np.zeros((p + len(G), p + len(G)))
    cov[:p, :p] = cov_int
    cov[p:, :p] = -G @ cov_int
    cov[:p, p:] = cov[p:, :p].T
    cov[p:, p:] = G @ cov_int @ G.T
    for k, v in enumerate(views):
        cov[p + 6 * k : p + 6 * k + 6, p + 6 * k : p + 6 * k + 6] += sigma2 * v.pose_inverse
    return ParameterCovariance(names, cov, float(np.sqrt(sigma2)), m, n)
