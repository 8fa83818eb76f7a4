"""What a calibration is given and gives: camera models, intrinsics, per-view results.

The data types every calibrator shares (OpenCV's, :mod:`camval.calibrate.opencv`,
and camval's own, :mod:`camval.calibrate.torch_solver`); they are also importable
from :mod:`camval.calibrate.opencv`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from camval.errors import CamvalError

__all__ = [
    "CAMERA_MODELS",
    "CalibrationError",
    "CalibrationResult",
    "CameraIntrinsics",
    "CameraModel",
    "InitialIntrinsics",
    "OutlierRejection",
    "ViewResult",
    "n_dist",
]

CameraModel = Literal["pinhole5", "rational8", "thinprism12", "fisheye", "omnidir", "ds", "eucm"]
OPENCV_MODELS = ("pinhole5", "rational8", "thinprism12", "fisheye", "omnidir")
"""The families OpenCV calibrates and projects."""
CAMERA_MODELS = (*OPENCV_MODELS, "ds", "eucm")
"""Every family by its plain name; mrcal's splined model is named with its options
(``splined_order=3_Nx=16_Ny=12_fov_x_deg=100``, see
:mod:`camval.calibrate.central_models`)."""
_INTRINSIC_NAMES = [
    "fx",
    "fy",
    "cx",
    "cy",
    "k1",
    "k2",
    "p1",
    "p2",
    "k3",
    "k4",
    "k5",
    "k6",
    "s1",
    "s2",
    "s3",
    "s4",
    "tx",
    "ty",
]
_N_DIST = {"pinhole5": 5, "rational8": 8, "thinprism12": 12, "fisheye": 4, "omnidir": 4}


def n_dist(camera_model: str) -> int:
    """Return the number of ``dist`` terms of a family (:data:`CAMERA_MODELS` or a splined name)."""
    if camera_model in _N_DIST:
        return _N_DIST[camera_model]
    from camval.calibrate.central_models import is_central_model, n_central_terms

    if not is_central_model(camera_model):
        raise CalibrationError(
            f"unknown camera model {camera_model!r}; use one of {', '.join(CAMERA_MODELS)} "
            "or splined"
        )
    return n_central_terms(camera_model)


@dataclass(frozen=True)
class CameraIntrinsics:
    """A camera model to hold against the lens.

    Attributes
    ----------
    camera_model : str
        ``pinhole5``, ``rational8``, ``thinprism12`` (any OpenCV Brown-Conrady
        length), ``fisheye``, ``omnidir``, ``ds``, ``eucm`` or a ``splined_...``
        name (:mod:`camval.calibrate.central_models`).
    K : ndarray of shape (3, 3)
    dist : ndarray of shape (D,)
        The family's terms (the double sphere's ``xi, alpha``, EUCM's ``alpha,
        beta``, the splined model's spline values).
    image_size : (width, height)
    xi : float or None
        Omnidirectional model parameter.
    """

    camera_model: str
    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]
    xi: float | None = None


@dataclass(frozen=True)
class InitialIntrinsics:
    """A starting point for a calibration (another tool's model, read with ``read_camera``).

    Attributes
    ----------
    K : ndarray of shape (3, 3)
        Camera matrix, px, pixel centres at integers.
    dist : ndarray of shape (D,)
        Distortion in OpenCV's order; padded with zeros or cut to the family's length.
    xi : float or None
        Mei's ξ (``omnidir``).
    """

    K: np.ndarray
    dist: np.ndarray
    xi: float | None = None

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise CalibrationError(
                f"a starting camera matrix must be 3 x 3 and finite, got {K.tolist()}"
            )
        if K[2, 2] != 1.0 or K[2, 0] != 0.0 or K[2, 1] != 0.0 or K[1, 0] != 0.0:
            raise CalibrationError(
                f"a starting camera matrix has last row [0, 0, 1] and no K[1, 0], got "
                f"{K.tolist()}: divide it by K[2, 2] or give the camera file's own"
            )
        if not (K[0, 0] > 0 and K[1, 1] > 0):
            raise CalibrationError(
                f"a starting camera matrix needs fx, fy > 0, got {K[0, 0]}, {K[1, 1]}"
            )
        if not np.all(np.isfinite(np.asarray(self.dist, dtype=float))):
            raise CalibrationError("a starting distortion must be finite (no nan or inf)")

    def dist_for(self, camera_model: str) -> np.ndarray:
        """Return the distortion vector sized for ``camera_model`` (zeros past the guess's terms)."""
        d = np.zeros(n_dist(camera_model))
        src = np.asarray(self.dist, float).ravel()[: len(d)]
        d[: len(src)] = src
        return d


@dataclass(frozen=True)
class OutlierRejection:
    """What iterative outlier rejection by the estimated noise did.

    Attributes
    ----------
    sigma_px : float
        The residual spread per axis of the inliers at the end, px.
    reject_sigma, trigger_sigma : float
        Corners beyond ``reject_sigma`` σ (either axis) were rejected in each pass
        that found a corner beyond ``trigger_sigma`` σ (mrcal's 4 and 5).
    rejected : int
        Corners rejected.
    corners : int
        Corners of the views used, before any rejection.
    iterations : int
        Passes that rejected corners (each followed by a re-solve).
    converged : bool
        The last solve found no new outlier (else the pass limit stopped it).
    """

    sigma_px: float
    reject_sigma: float
    trigger_sigma: float
    rejected: int
    corners: int
    iterations: int
    converged: bool

    def as_dict(self) -> dict[str, Any]:
        """JSON document (``outlier_rejection``)."""
        return {
            "sigma_px": self.sigma_px,
            "reject_sigma": self.reject_sigma,
            "trigger_sigma": self.trigger_sigma,
            "rejected": self.rejected,
            "corners": self.corners,
            "iterations": self.iterations,
            "converged": self.converged,
        }


class CalibrationError(CamvalError, RuntimeError):
    """A calibration that cannot be done: too few views, all views fronto-parallel."""


@dataclass(frozen=True)
class ViewResult:
    """One image in a calibration.

    Attributes
    ----------
    image : str
    found : bool
    rms_px : float or None
        Reprojection RMS of the view (None when the board was not found).
    reason : str
        Why not found, why the view was dropped, or why it is an outlier.
    outlier : bool
        RMS above three times the median of the views.
    dropped_corners : tuple of int
        Corners (board indices) dropped as outliers before the final solve.
    square_px, sharpness_px : float or None
        The detection's imaged square size and edge width (see
        :class:`~camval.detect.checkerboard.Detection`).
    accuracy_path : str
        Which detection path produced the corners (a key of
        :data:`~camval.detect.checkerboard.ACCURACY_PATHS`; ``""`` when not found).
    """

    image: str
    found: bool
    rms_px: float | None
    reason: str = ""
    outlier: bool = False
    dropped_corners: tuple[int, ...] = ()
    square_px: float | None = None
    sharpness_px: float | None = None
    accuracy_path: str = ""


@dataclass(frozen=True)
class CalibrationResult:
    """A calibrated camera.

    Attributes
    ----------
    camera_model : str
        ``pinhole5``, ``rational8``, ``thinprism12``, ``fisheye``, ``omnidir``,
        ``ds``, ``eucm`` or a ``splined_...`` name.
    image_size : tuple of int
        (width, height).
    K : ndarray of shape (3, 3)
    dist : ndarray of shape (D,)
        OpenCV's order (k1 k2 p1 p2 k3 [k4 k5 k6 [s1 s2 s3 s4]]), the fisheye's
        (k1 k2 k3 k4), the omnidirectional model's (k1 k2 p1 p2), or a central
        model's own terms (:mod:`camval.calibrate.central_models`).
    xi : float or None
        The omnidirectional (Mei) model's mirror parameter ξ.
    rms_px : float
        Reprojection RMS over every corner.
    std : dict of str to float
        Standard deviation of each intrinsic (``fx, fy, cx, cy`` and the
        distortion's names; the omnidirectional model's ``xi`` last), from the
        covariance of every parameter, intrinsics and poses, with the noise level
        from the residuals (:mod:`camval.calibrate.uncertainty`). Right for
        independent corner errors; corners whose errors are fields over the image
        (a detector's bias) move the intrinsics more (see
        :mod:`camval.calibrate.corner_errors`).
    views : list of ViewResult
    rvecs, tvecs : list of ndarray of shape (3,)
        Pose of each found view (board to camera, mm).
    solver : str
    xi : float or None
    notes : tuple of str
        What was dropped (views, corners) and why, one line each.
    held_zero : tuple of str
        Distortion terms held at zero instead of solved (``pinhole5`` only; their
        σ is 0).
    board_warp_mm, board_warp_std_mm : (float, float) or None
        The board's warp (mrcal's ``calobject_warp``, the deflection at the middle
        along x and along y, mm; see
        :func:`camval.calibrate.torch_solver.board_warp_basis`) and its σ, when
        solved (``board_deformation``); None for a flat board.
    outlier_rejection : OutlierRejection or None
        What the iterative outlier rejection did, when asked.
    """

    camera_model: str
    image_size: tuple[int, int]
    K: np.ndarray
    dist: np.ndarray
    rms_px: float
    std: dict[str, float]
    views: list[ViewResult]
    rvecs: list[np.ndarray] = field(repr=False)
    tvecs: list[np.ndarray] = field(repr=False)
    solver: str = "opencv"
    xi: float | None = None
    notes: tuple[str, ...] = ()
    held_zero: tuple[str, ...] = ()
    board_warp_mm: tuple[float, float] | None = None
    board_warp_std_mm: tuple[float, float] | None = None
    outlier_rejection: OutlierRejection | None = None

    @property
    def fx(self) -> float:
        """Focal length in x, px."""
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        """Focal length in y, px."""
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        """Principal point x, px."""
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        """Principal point y, px."""
        return float(self.K[1, 2])

    def as_dict(self) -> dict[str, Any]:
        """JSON document (the ``camval calibrate --json`` keys)."""
        return {
            "solver": self.solver,
            "camera_model": self.camera_model,
            "image_size": list(self.image_size),
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "camera_matrix": self.K.tolist(),
            "dist": self.dist.tolist(),
            "rms_px": self.rms_px,
            "xi": self.xi,
            "std": self.std,
            "held_zero": list(self.held_zero),
            **self._optional_dict(),
            "notes": list(self.notes),
            "views": [
                {
                    "image": v.image,
                    "found": v.found,
                    "rms_px": v.rms_px,
                    "reason": v.reason,
                    "outlier": v.outlier,
                    "dropped_corners": list(v.dropped_corners),
                    "square_px": v.square_px,
                    "sharpness_px": v.sharpness_px,
                    "accuracy_path": v.accuracy_path,
                }
                for v in self.views
            ],
        }

    def _optional_dict(self) -> dict[str, Any]:
        """Return the keys present only when solved (``board_deformation``, ``outlier_rejection``)."""
        out: dict[str, Any] = {}
        if self.board_warp_mm is not None:
            sx, sy = self.board_warp_std_mm or (float("nan"), float("nan"))
            out["board_deformation"] = {
                "x_mm": self.board_warp_mm[0],
                "y_mm": self.board_warp_mm[1],
                "x_std_mm": sx,
                "y_std_mm": sy,
            }
        if self.outlier_rejection is not None:
            out["outlier_rejection"] = self.outlier_rejection.as_dict()
        return out
