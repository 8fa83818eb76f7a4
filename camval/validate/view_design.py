"""Board views designed to decide: poses chosen by the uncertainty they predict.

A validation's comparisons can only pass where their σ is at most a third of
their tolerance (:mod:`camval.verdicts`). That σ follows, before anything is
rendered or photographed, from the views: each view's corners, projected by the
camera model that holds the lens's real mapping, give the Jacobian of their
residuals in the intrinsics and the view's pose; with the pose eliminated (a
Schur step, :func:`camval.calibrate.uncertainty.reduced_views`) each view adds
an information matrix of the intrinsics alone, and the views' sum, inverted and
scaled by the corner noise, is the calibration's intrinsic covariance. Carried
through each comparison (:func:`camval.validate.compare.comparison_jacobians`)
it predicts every comparison's σ.

:func:`design_views` chooses views from a pool of candidates (boards placed at
the run's distances, tilted up to 45°, their centres over the frame) one at a
time, each the candidate that most lowers ``Σ (σ_i / (tol_i / 3))⁴`` (a smooth
stand-in for the worst comparison), in the spirit of next-best-view calibration
(Peng and Sturm, "Calibration Wizard", ICCV 2019). Choosing the count, it takes
the fewest views (at least :data:`MIN_VIEWS`) at which every comparison is
predicted to resolve; a comparison that even :data:`MAX_VIEWS` views leave
unresolved gets no views spent on it (the others are designed for), and the plan
says what would resolve it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from camval.calibrate.opencv import CameraIntrinsics
from camval.calibrate.uncertainty import intrinsic_names_for, reduced_views
from camval.errors import CamvalError
from camval.sensor.spec import SensorModel
from camval.targets.definitions import Checkerboard
from camval.targets.poses import Pose
from camval.trace.mapping import LensTruth
from camval.validate.compare import comparison_jacobians, projection_difference

__all__ = [
    "CORNER_NOISE_PX",
    "DRAWN_VIEWS",
    "MAX_VIEWS",
    "MIN_VIEWS",
    "PredictedComparison",
    "ViewPlan",
    "design_views",
]

CORNER_NOISE_PX = 0.1
"""Corner noise per axis a plan assumes, px: camval's detector leaves 0.07 px on its
renders at validate's defaults, and their errors are correlated over the image so
that they move the intrinsics as independent errors of about 0.11 px would."""

MIN_VIEWS = 8
"""Fewest views a design takes: the noise level is estimated from the residuals."""

MAX_VIEWS = 40
"""Most views a design takes when it chooses the count."""

DRAWN_VIEWS = 15
"""Views taken where no comparison can be resolved within :data:`MAX_VIEWS`."""

# the comparisons a calibration's covariance predicts, and the tolerance each uses
_PREDICTED = {
    "focal_length_fx": "focal_length_pct",
    "focal_length_fy": "focal_length_pct",
    "principal_point": "principal_point_px",
    "distortion_mapping_max": "distortion_mapping_max_px",
    "distortion_mapping_rms": "distortion_mapping_rms_px",
    "projection_difference_max": "projection_difference_max_px",
    "projection_difference_rms": "projection_difference_rms_px",
}


@dataclass(frozen=True)
class PredictedComparison:
    """One comparison's predicted σ against the third of its tolerance it must reach.

    Attributes
    ----------
    name : str
    sigma : float
        σ the chosen views predict, in the comparison's unit.
    tolerance : float
    sigma_at_most : float
        σ the most views the design could take predict (:data:`MAX_VIEWS`, or
        the count asked for).
    most_views : int
        That count.
    bias : float
        The truth's own uncertainty for the chosen views, same unit: what the
        boards' spread in distance alone moves the comparison by
        (:func:`camval.validate.view_bias.predicted_non_central_bias`); more
        views of the same design do not lower it.
    """

    name: str
    sigma: float
    tolerance: float
    sigma_at_most: float
    most_views: int
    bias: float = 0.0

    @property
    def ratio(self) -> float:
        """``hypot(σ, bias) / (tolerance / 3)``: at most 1 resolves."""
        if self.tolerance <= 0:
            return math.inf
        return math.hypot(self.sigma, self.bias) / (self.tolerance / 3)

    @property
    def views_to_resolve(self) -> int | None:
        """Views like the most the design takes that would resolve it (σ falls as 1/√views).

        None where the bias alone exceeds a third of the tolerance.
        """
        room = (self.tolerance / 3) ** 2 - self.bias**2
        if room <= 0:
            return None
        return math.ceil(self.most_views * self.sigma_at_most**2 / room)

    def remedy(self) -> str:
        """Say what the design predicts for this comparison and what would resolve it."""
        text = (
            f"predicted σ {self.sigma:.3g} with these views, {self.sigma_at_most:.3g} with "
            f"{self.most_views}, against {self.tolerance / 3:.3g} (a third of its tolerance)"
        )
        if self.bias > 0.1 * self.tolerance / 3:
            text += (
                f", plus {self.bias:.2g} that the boards' spread in distance alone gives "
                "(the lens is not central)"
            )
        needed = self.views_to_resolve
        if needed is None:
            return text + "; more views of this design do not lower that part"
        return text + f", about {needed} views to resolve"

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "name": self.name,
            "sigma": self.sigma,
            "bias": self.bias,
            "tolerance": self.tolerance,
        }


@dataclass(frozen=True)
class ViewPlan:
    """Views chosen to resolve the comparisons, and what they are predicted to give.

    Attributes
    ----------
    poses : tuple of Pose
        The chosen views, in the order chosen.
    candidates : int
        Size of the pool they were chosen from.
    predicted : tuple of PredictedComparison
        Each comparison's σ the chosen views predict.
    corner_noise_px : float
        The corner noise per axis assumed, px.
    """

    poses: tuple[Pose, ...]
    candidates: int
    predicted: tuple[PredictedComparison, ...]
    corner_noise_px: float

    @property
    def resolved(self) -> bool:
        """Every comparison predicted at σ ≤ tolerance / 3."""
        return all(p.ratio <= 1.0 for p in self.predicted)

    @property
    def advice(self) -> str:
        """What would resolve the comparisons these views leave unresolved (empty if none)."""
        unresolved = [p for p in self.predicted if p.ratio > 1.0]
        if not unresolved:
            return ""
        text = "; ".join(f"{p.name}: {p.remedy()}" for p in unresolved)
        if any(p.views_to_resolve is not None for p in unresolved):
            text += (
                " (a board with more corners, or more perspective than the lens's field "
                "gives, would need fewer views)"
            )
        return text

    def with_bias(self, bias: dict[str, float]) -> ViewPlan:
        """Return the plan with each named comparison's bias (its unit) set."""
        predicted = tuple(replace(p, bias=bias.get(p.name, p.bias)) for p in self.predicted)
        return replace(self, predicted=predicted)

    def unresolved(self, name: str) -> PredictedComparison | None:
        """Return the named comparison's prediction where these views leave it unresolved."""
        return next((p for p in self.predicted if p.name == name and p.ratio > 1.0), None)

    def as_dict(self) -> dict[str, Any]:
        """JSON form (the ``view_plan`` of a validation's settings)."""
        return {
            "views": len(self.poses),
            "candidates": self.candidates,
            "corner_noise_px": self.corner_noise_px,
            "resolved": self.resolved,
            "advice": self.advice,
            "predicted": [p.as_dict() for p in self.predicted],
        }


@dataclass(frozen=True)
class _Predictor:
    """Linear map from an intrinsic covariance to each comparison's σ."""

    f_true_px: float
    mapping: np.ndarray  # (F, P)
    projection: np.ndarray  # (2 G, P)
    free: np.ndarray  # (P,) bool: not held

    def sigmas(self, cov_free: np.ndarray) -> np.ndarray:
        """σ of each comparison of ``_PREDICTED`` for a covariance of the free intrinsics."""
        cov = np.zeros((len(self.free), len(self.free)))
        cov[np.ix_(self.free, self.free)] = cov_free
        sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        var_map = np.einsum("ij,jk,ik->i", self.mapping, cov, self.mapping)
        var_proj = np.einsum("ij,jk,ik->i", self.projection, cov, self.projection)
        s_map = np.sqrt(np.clip(var_map, 0.0, None))
        s_proj = np.sqrt(np.clip(var_proj.reshape(-1, 2).sum(axis=1), 0.0, None))
        return np.array(
            [
                100 * sd[0] / self.f_true_px,
                100 * sd[1] / self.f_true_px,
                math.hypot(sd[2], sd[3]),
                float(np.max(s_map)),
                float(np.sqrt(np.mean(s_map**2))),
                float(np.max(s_proj)),
                float(np.sqrt(np.mean(s_proj**2))),
            ]
        )


def _view_information(
    cam: CameraIntrinsics, board: Checkerboard, poses: list[Pose], free: np.ndarray
) -> np.ndarray:
    """Each pose's information on the free intrinsics, its own pose eliminated: (V, P, P)."""
    import cv2

    rvecs = [cv2.Rodrigues(np.ascontiguousarray(q.R, dtype=np.float64))[0].ravel() for q in poses]
    tvecs = [np.asarray(q.t_mm, dtype=np.float64) for q in poses]
    corners = [np.ascontiguousarray(board.corners_mm, dtype=np.float64)] * len(poses)
    zeros = [np.zeros((len(board.corners_mm), 2))] * len(poses)
    views = reduced_views(cam.camera_model, corners, zeros, cam.K, cam.dist, rvecs, tvecs, cam.xi)
    out = []
    for v in views:
        r = v.triangle[:, free]
        out.append(r.T @ r)
    return np.stack(out)


def _covariance(information: np.ndarray, noise_px: float) -> np.ndarray:
    """``σ² I⁻¹`` with the matrix's scale taken out first (a nearly singular I stays finite)."""
    d = np.sqrt(np.clip(np.diag(information), 1e-300, None))
    scaled = information / np.outer(d, d) + 1e-12 * np.eye(len(d))
    return noise_px**2 * np.linalg.inv(scaled) / np.outer(d, d)


def _prediction(
    cam: CameraIntrinsics, truth: LensTruth, sensor: SensorModel, held_zero: tuple[str, ...]
) -> _Predictor:
    """Linearise the comparisons in the intrinsics, at the camera that holds the lens."""
    if cam.camera_model == "omnidir":
        raise CamvalError("views are designed for the pinhole families and the fisheye")
    names = intrinsic_names_for(cam.camera_model, len(cam.dist))
    free = ~np.isin(names, held_zero)
    r_max = sensor.half_diagonal_mm / sensor.pixel_pitch_mm
    _, _, rvec = projection_difference(cam, truth)
    mapping, projection = comparison_jacobians(cam, truth, r_max, rvec)
    return _Predictor(truth.f_eq_px, mapping, projection, free)


def design_views(
    cam: CameraIntrinsics,
    truth: LensTruth,
    sensor: SensorModel,
    board: Checkerboard,
    candidates: list[Pose],
    tolerances: dict[str, float],
    *,
    held_zero: tuple[str, ...] = (),
    views: int | None = None,
    corner_noise_px: float = CORNER_NOISE_PX,
    max_views: int = MAX_VIEWS,
) -> ViewPlan:
    """Choose views from ``candidates`` so that every comparison is predicted to resolve.

    Parameters
    ----------
    cam : CameraIntrinsics
        The camera model that holds the lens's real mapping (its fit to the
        prescription), in the family the calibration solves.
    truth : LensTruth
        The prescription's truth the comparisons hold the calibration to.
    sensor : SensorModel
    board : Checkerboard
    candidates : list of Pose
        Board poses to choose from (every corner in the frame); the first, if
        any view is taken at all, is taken first.
    tolerances : dict
        The validation's tolerances (:func:`camval.validate.tolerances.load_tolerances`).
    held_zero : tuple of str
        Terms the calibration holds at zero.
    views : int, optional
        Take exactly this many; by default as many as resolve every comparison,
        from :data:`MIN_VIEWS` to ``max_views``.
    corner_noise_px : float
        Corner noise per axis, px.
    max_views : int

    Returns
    -------
    ViewPlan
    """
    # choosing the count, no more than the candidates hold
    want = views if views is not None else min(max_views, len(candidates))
    if want < 1 or want > len(candidates):
        raise CamvalError(
            f"cannot choose {want} views from {len(candidates)} candidate poses: "
            f"ask for 1 to {len(candidates)}"
        )
    predictor = _prediction(cam, truth, sensor, held_zero)
    info = _view_information(cam, board, candidates, predictor.free)
    thirds = np.array([tolerances[_PREDICTED[n]] / 3 for n in _PREDICTED])
    everything = np.ones(len(thirds), bool)
    # choosing the count: stop once everything resolves (no later view is needed)
    stop = None if views is not None else everything
    order, ratios = _greedy(predictor, info, thirds, everything, want, corner_noise_px, stop)
    at_most = ratios[-1] * thirds
    if views is None:
        # spend no views on what even the most views cannot resolve
        goal = ratios[-1] <= 1.0
        if goal.any() and not goal.all():
            order, ratios = _greedy(predictor, info, thirds, goal, want, corner_noise_px, goal)
        if not goal.any() or ratios[-1][goal].max() > 1.0:
            order, ratios = order[:DRAWN_VIEWS], ratios[:DRAWN_VIEWS]
    predicted = tuple(
        PredictedComparison(n, float(s), float(tolerances[_PREDICTED[n]]), float(m), want)
        for n, s, m in zip(_PREDICTED, ratios[-1] * thirds, at_most, strict=True)
    )
    return ViewPlan(
        tuple(candidates[k] for k in order), len(candidates), predicted, corner_noise_px
    )


def _greedy(
    predictor: _Predictor,
    info: np.ndarray,
    thirds: np.ndarray,
    goal: np.ndarray,
    count: int,
    noise_px: float,
    stop: np.ndarray | None = None,
) -> tuple[list[int], list[np.ndarray]]:
    """Add views one at a time, each the one that most lowers the goal comparisons' cost.

    Up to ``count`` views; with ``stop``, no more once those comparisons resolve
    with at least :data:`MIN_VIEWS`. Returns the views in the order taken (the
    first candidate first) and, after each, every comparison's
    ``σ / (tolerance / 3)``.
    """
    order = [0]
    total = info[0].copy()
    ratios = [predictor.sigmas(_covariance(total, noise_px)) / thirds]
    while len(order) < count:
        if stop is not None and len(order) >= MIN_VIEWS and ratios[-1][stop].max() <= 1.0:
            break
        best, best_cost = -1, math.inf
        for k in range(len(info)):
            if k in order:
                continue
            r = predictor.sigmas(_covariance(total + info[k], noise_px)) / thirds
            cost = float(np.sum(np.minimum(r[goal], 1e6) ** 4))
            if cost < best_cost:
                best, best_cost, best_r = k, cost, r
        order.append(best)
        total += info[best]
        ratios.append(best_r)
    return order, ratios
