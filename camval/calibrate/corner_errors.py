"""Corner errors that are not independent, and what they do to the intrinsics' covariance.

``σ² (JᵀJ)⁻¹`` (:mod:`camval.calibrate.uncertainty`) holds for corner errors
independent of each other, as synthetic projected points with Gaussian noise
have. A detector's errors on real or rendered images are not: on boards imaged
by a known camera (``tests/outside_camera.py``, 14 views, camval's default
detector) about half the error variance is a smooth field over each view
(neighbouring corners correlate at 0.5, corners 200 px apart at 0.2) and a few
per cent is a field every view shares. A view's pose and the intrinsics absorb
most of such fields, so the residuals look independent (their correlation is
that of synthetic noise) and their RMS is 20-30 % under the corners' error, while
the part not absorbed moves the intrinsics: there σ from the residuals is 1.6x
too small (z-score RMS over 9 sets). :class:`CornerErrorModel` describes such
errors; :func:`estimate_corner_error_model` measures one from corners with known
truth, and :func:`field_intrinsic_covariance` carries it to the intrinsics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from camval.calibrate.uncertainty import intrinsic_names_for, reduced_views, scaled_inverse

__all__ = ["CornerErrorModel", "estimate_corner_error_model", "field_intrinsic_covariance"]

CORRELATION_LENGTHS_PX = (50.0, 100.0, 200.0, 400.0, 800.0)
"""The correlation lengths :func:`estimate_corner_error_model` chooses from."""

_DISTANCE_BINS_PX = np.array([0.0, 10, 20, 40, 70, 110, 160, 230, 330, 480, 700, 1e9])


def _pair_distances(positions_px: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Distances between every two corners of every view (M, M), px, and which share a view."""
    pos = np.concatenate(positions_px)
    view_of = np.repeat(np.arange(len(positions_px)), [len(p) for p in positions_px])
    d = np.hypot(pos[:, None, 0] - pos[None, :, 0], pos[:, None, 1] - pos[None, :, 1])
    return d, view_of[:, None] == view_of[None]


@dataclass(frozen=True)
class CornerErrorModel:
    """Corner errors as independent noise plus fields over the image.

    Per axis, the errors of corner i (view v, pixel p) and corner j (view w,
    pixel q) have the covariance ``iid_px² [i = j] + view_px² exp(-|p - q| /
    view_length_px) [v = w] + shared_px² exp(-|p - q| / shared_length_px)``:
    independent noise, a field over each view (its own in every view) and a
    field every view shares (a bias that depends on where in the image a corner
    lies); x and y independent of each other.
    """

    iid_px: float
    view_px: float = 0.0
    view_length_px: float = 200.0
    shared_px: float = 0.0
    shared_length_px: float = 200.0

    @property
    def rms_px(self) -> float:
        """The corners' error RMS per axis, px."""
        return float(np.sqrt(self.iid_px**2 + self.view_px**2 + self.shared_px**2))

    def sandwich(
        self, positions_px: list[np.ndarray], J: np.ndarray, rows: int = 2048
    ) -> np.ndarray:
        """``Jᵀ C J`` for C of :meth:`covariance`, without forming C whole.

        ``J`` (M, P) holds one row per corner (one axis). C is built ``rows``
        corners at a time, so memory stays at ``rows x M`` however many corners.
        """
        pos = np.concatenate(positions_px)
        view_of = np.repeat(np.arange(len(positions_px)), [len(p) for p in positions_px])
        out = self.iid_px**2 * (J.T @ J)
        for lo in range(0, len(pos), rows):
            hi = min(lo + rows, len(pos))
            d = np.hypot(
                pos[lo:hi, None, 0] - pos[None, :, 0], pos[lo:hi, None, 1] - pos[None, :, 1]
            )
            block = self.shared_px**2 * np.exp(-d / self.shared_length_px)
            same = view_of[lo:hi, None] == view_of[None]
            block += np.where(same, self.view_px**2 * np.exp(-d / self.view_length_px), 0.0)
            out += J[lo:hi].T @ (block @ J)
        return out

    def covariance(self, positions_px: list[np.ndarray]) -> np.ndarray:
        """Per-axis covariance of every corner's error, shape (M, M), M corners in all.

        ``positions_px`` holds each view's corner pixels (N_v, 2).
        """
        d, same = _pair_distances(positions_px)
        C = self.shared_px**2 * np.exp(-d / self.shared_length_px)
        C += np.where(same, self.view_px**2 * np.exp(-d / self.view_length_px), 0.0)
        C[np.diag_indices_from(C)] += self.iid_px**2
        return C


def field_intrinsic_covariance(
    camera_model: str,
    corners_mm: list[np.ndarray],
    corners_px: list[np.ndarray],
    K: np.ndarray,
    dist: np.ndarray,
    rvecs: list[np.ndarray],
    tvecs: list[np.ndarray],
    xi: float | None,
    errors: CornerErrorModel,
    *,
    held_zero: tuple[str, ...] = (),
) -> np.ndarray:
    """Return the intrinsics' covariance, shape (P, P), under corner errors of ``errors``.

    To first order corner errors ``e`` move the intrinsics by ``S⁻¹ Σ_v J̃_vᵀ e_v``
    (:class:`~camval.calibrate.uncertainty.ReducedView`, ``S`` the Schur
    complement of the poses in ``JᵀJ``), so their covariance is
    ``S⁻¹ J̃ᵀ C J̃ S⁻¹``, C the model's covariance of every corner's error. With
    independent errors alone (``view_px = shared_px = 0``) it is the intrinsic
    block of ``σ² (JᵀJ)⁻¹`` with ``σ = iid_px``. Other parameters are those of
    :func:`~camval.calibrate.uncertainty.parameter_covariance`; ``held_zero``
    names the terms the solve held (no variance).
    """
    names = intrinsic_names_for(camera_model, len(np.ravel(dist)))
    held = np.isin(names, held_zero)
    views = reduced_views(
        camera_model, corners_mm, corners_px, K, dist, rvecs, tvecs, xi, None, held
    )
    S_inv = scaled_inverse(np.concatenate([v.triangle for v in views]))
    Jt = np.concatenate([v.intrinsics for v in views])
    # rows of J̃ alternate u, v: each axis sees C
    meat = errors.sandwich(corners_px, Jt[0::2]) + errors.sandwich(corners_px, Jt[1::2])
    return S_inv @ meat @ S_inv


def _binned_covariance(
    errors_px: list[np.ndarray], positions_px: list[np.ndarray]
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Per-axis error variance, and the mean per-axis products of pairs by distance.

    Returns
    -------
    variance : float
    distance : ndarray of shape (2, B)
        Mean distance of the pairs in each bin, px: within a view, across views.
    product : ndarray of shape (2, B)
        Their mean ``(e_i · e_j) / 2``, px².
    count : ndarray of shape (2, B)
    """
    e = np.concatenate(errors_px)
    d, same = _pair_distances(positions_px)
    prod = (e @ e.T) / 2
    off = ~np.eye(len(e), dtype=bool)
    nb = len(_DISTANCE_BINS_PX) - 1
    dist, mean, count = np.zeros((2, nb)), np.zeros((2, nb)), np.zeros((2, nb))
    for k, mask in enumerate((same & off, ~same)):
        b = np.clip(np.digitize(d[mask], _DISTANCE_BINS_PX) - 1, 0, nb - 1)
        count[k] = np.bincount(b, minlength=nb)
        n = np.maximum(count[k], 1)
        dist[k] = np.bincount(b, d[mask], minlength=nb) / n
        mean[k] = np.bincount(b, prod[mask], minlength=nb) / n
    return float(np.mean(e**2)), dist, mean, count


def _thinned(
    errors_px: list[np.ndarray], positions_px: list[np.ndarray], max_corners: int
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Keep at most ``max_corners`` corners in all, chosen with a fixed seed."""
    total = sum(len(e) for e in errors_px)
    if total <= max_corners:
        return errors_px, positions_px
    keep = np.zeros(total, dtype=bool)
    keep[np.random.default_rng(0).choice(total, max_corners, replace=False)] = True
    cuts = np.cumsum([len(e) for e in errors_px])[:-1]
    masks = np.split(keep, cuts)
    return [e[m] for e, m in zip(errors_px, masks, strict=True)], [
        p[m] for p, m in zip(positions_px, masks, strict=True)
    ]


def estimate_corner_error_model(
    errors_px: list[np.ndarray], positions_px: list[np.ndarray], max_corners: int = 4000
) -> CornerErrorModel:
    """Measure a :class:`CornerErrorModel` from corners whose truth is known.

    Parameters
    ----------
    errors_px : list of ndarray of shape (N_v, 2)
        Each view's detected less true corners, px.
    positions_px : list of ndarray of shape (N_v, 2)
        Where they lie in the image, px.
    max_corners : int
        More corners than this are thinned to this many, the same seeded choice
        every time (the pairs' products take memory as the square of the count).

    The pairs' mean products, binned by distance within a view and across views,
    are fitted by least squares (weighted by the pairs in each bin) with the
    model's two fields (amplitudes at least zero) for each pair of lengths in
    :data:`CORRELATION_LENGTHS_PX`; the best fit is kept, and the independent
    part is the rest of the variance.
    """
    from scipy.optimize import nnls

    errors_px, positions_px = _thinned(errors_px, positions_px, max_corners)
    variance, dist, mean, count = _binned_covariance(errors_px, positions_px)
    w = np.sqrt(count.ravel())
    best = None
    for lv in CORRELATION_LENGTHS_PX:
        for ls in CORRELATION_LENGTHS_PX:
            view_col = np.r_[np.exp(-dist[0] / lv), np.zeros(dist.shape[1])]
            shared_col = np.exp(-dist / ls).ravel()
            A = np.stack([view_col, shared_col], axis=1) * w[:, None]
            amp, _ = nnls(A, mean.ravel() * w)
            if amp.sum() > variance:
                amp *= variance / amp.sum()
            sse = float(np.sum((A @ amp - mean.ravel() * w) ** 2))
            if best is None or sse < best[0]:
                best = (sse, lv, ls, amp)
    _, lv, ls, (a_view, a_shared) = best
    iid = np.sqrt(max(variance - a_view - a_shared, 0.0))
    return CornerErrorModel(float(iid), float(np.sqrt(a_view)), lv, float(np.sqrt(a_shared)), ls)
