"""Cross-validation of a calibration: two halves of the views, two models, one difference.

Residuals and covariances say how well a model fits its own data and how noise
moves its parameters; they say nothing of whether the model family is right
(mrcal's argument). Splitting the views into two halves (seeded), calibrating
each and comparing the two models' projections over the image measures what the
calibration really pins down. Each grid pixel is unprojected to a ray by model
A, and projected by model B after the rotation between their camera frames that
best aligns them (a pose difference is not a model difference); the covariance
predicts that difference too, by propagating each half's intrinsic covariance
(:mod:`camval.calibrate.covariance`) through the same comparison.

The verdict compares the two inside the region the boards covered, where the
models were measured (outside it they extrapolate, and the first-order
prediction with them: there it overstates a right fisheye's difference 2x).
The ratio measured / predicted is about 1 for a right model, but from one
split it is a noisy number: the difference lies mostly along one or two
directions of the intrinsics, so its square is close to a χ² of one degree of
freedom, and a right model's ratio exceeds 1.5 in up to 13 % of splits. So a
ratio over 1.5 fails only where a right model gives one that large in under
1 % of splits (``p_value``, from the prediction's own distribution); between,
one split cannot tell and the verdict is inconclusive. Where it fails, the
halves' residuals are checked for the usual causes
(:mod:`camval.calibrate.misfit`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from camval.calibrate.corner_errors import CornerErrorModel
from camval.calibrate.covariance import (
    calibration_points,
    covariance_root,
    intrinsic_covariance,
    intrinsic_vector,
    numerical_jacobian,
    spread_after_refit,
    with_intrinsics,
)
from camval.calibrate.misfit import ResidualChecks, residual_checks
from camval.calibrate.opencv import (
    CalibrationError,
    CalibrationResult,
    CameraModel,
    project_points,
    usable_views,
)
from camval.calibrate.projection_uncertainty import unproject
from camval.calibrate.robust import calibrate_robust
from camval.calibrate.uncertainty import reduced_views, scaled_inverse
from camval.detect.checkerboard import Detection

__all__ = [
    "FAIL_PROBABILITY",
    "MIN_COVERED_POINTS",
    "RATIO_LIMIT",
    "CrossValidation",
    "cross_validate",
    "ratio_tail_probability",
]

GRID = (33, 25)
"""Grid points across and down the image where the two halves' models are compared."""

RATIO_LIMIT = 1.5
"""Measured over predicted RMS inside the coverage up to which the cross-validation passes."""

FAIL_PROBABILITY = 0.01
"""A ratio over :data:`RATIO_LIMIT` fails where a right model gives one that large less often."""

MIN_COVERED_POINTS = 20
"""Grid points inside the boards' coverage below which no verdict is given."""

_CORRELATED_ERRORS = (
    "Not visible in residuals: corner errors correlated over the image (a detector's "
    "bias) make the covariance too small (1.6x on corners detected in rendered images); "
    "a CornerErrorModel (camval.calibrate.corner_errors) counts them where truth is known."
)


@dataclass(frozen=True)
class CrossValidation:
    """Two halves of the views calibrated apart and compared.

    Attributes
    ----------
    rms_px, max_px : float
        Projection difference of the two halves' models over the image grid.
    predicted_rms_px : float
        What the two halves' covariances predict for that RMS.
    covered_rms_px, covered_predicted_rms_px : float
        The same inside the region the boards covered (the convex hull of every
        detected corner), the rotation refitted there: outside it a model
        extrapolates. NaN where fewer than :data:`MIN_COVERED_POINTS` grid
        points are covered.
    views_a, views_b : list of str
        The images of each half.
    rotation_deg : float
        The rotation between the halves' camera frames taken out before comparing
        (over the whole grid).
    ratio : float or None
        ``covered_rms_px / covered_predicted_rms_px``; None where there is no
        prediction or too little coverage.
    p_value : float or None
        How often a right model (corner errors as the prediction assumes) gives
        a ratio at least this large: the tail of the covered difference's
        first-order distribution (:func:`ratio_tail_probability`).
    verdict : str
        ``pass`` (ratio at most :data:`RATIO_LIMIT`), ``fail`` (over it, and
        ``p_value`` under :data:`FAIL_PROBABILITY`) or ``inconclusive`` (over
        it but a right model does so often enough, or no ratio).
    detail : str
        Why, in numbers; for a ratio over the limit, the likely causes the
        residuals show, ranked.
    residual_checks : ResidualChecks or None
        The checks of both halves' residuals (:mod:`camval.calibrate.misfit`).
    corner_errors : str
        ``independent`` (σ from the residuals) or ``field`` (a
        :class:`~camval.calibrate.corner_errors.CornerErrorModel`).
    """

    rms_px: float
    max_px: float
    predicted_rms_px: float
    covered_rms_px: float
    covered_predicted_rms_px: float
    views_a: list[str]
    views_b: list[str]
    rotation_deg: float
    ratio: float | None = None
    p_value: float | None = None
    verdict: str = "inconclusive"
    detail: str = ""
    residual_checks: ResidualChecks | None = None
    corner_errors: str = "independent"

    def as_dict(self) -> dict[str, Any]:
        """JSON document (``cross_validation``); numbers that are not finite are null."""
        checks = self.residual_checks
        return {
            "rms_px": _finite(self.rms_px),
            "max_px": _finite(self.max_px),
            "predicted_rms_px": _finite(self.predicted_rms_px),
            "covered_rms_px": _finite(self.covered_rms_px),
            "covered_predicted_rms_px": _finite(self.covered_predicted_rms_px),
            "views_a": self.views_a,
            "views_b": self.views_b,
            "rotation_deg": self.rotation_deg,
            "ratio": _finite(self.ratio),
            "p_value": _finite(self.p_value),
            "verdict": self.verdict,
            "detail": self.detail,
            "residual_checks": None if checks is None else checks.as_dict(),
            "corner_errors": self.corner_errors,
        }


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _difference(
    model: str, pix: np.ndarray, theta_a: np.ndarray, theta_b: np.ndarray, rvec: np.ndarray
) -> np.ndarray:
    """Model B's projection of model A's rays, rotated, less the pixels (N, 2)."""
    Ka, da = with_intrinsics(theta_a)
    Kb, db = with_intrinsics(theta_b)
    rays = unproject(model, pix, Ka, da)
    out = np.full_like(pix, np.nan)
    ok = np.all(np.isfinite(rays), axis=1)
    out[ok] = project_points(model, rays[ok], rvec, np.zeros(3), Kb, db) - pix[ok]
    return out


def _best_rotation(model: str, pix: np.ndarray, ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    from scipy.optimize import least_squares

    def residual(rvec: np.ndarray) -> np.ndarray:
        d = _difference(model, pix, ta, tb, rvec)
        return np.nan_to_num(d[np.all(np.isfinite(d), axis=1)].ravel())

    return least_squares(residual, np.zeros(3), method="lm", xtol=1e-14, ftol=1e-14).x


@dataclass(frozen=True)
class _Comparison:
    """One comparison of the halves' models over some pixels."""

    rms_px: float
    max_px: float
    predicted_rms_px: float
    spread: np.ndarray  # (2 N, P) first-order spread of the difference, rotation out
    rvec: np.ndarray  # (3,) the rotation refitted


def _compare(
    model: str,
    pix: np.ndarray,
    ta: np.ndarray,
    tb: np.ndarray,
    joint_root: np.ndarray | None,
    rvec: np.ndarray | None = None,
) -> _Comparison:
    """Measure the difference over ``pix`` (N, 2) and predict it from the joint covariance.

    ``joint_root`` (2 P', R) is a root of the covariance of ``(theta_a, theta_b)``
    (None: no prediction, NaN). The rotation is refitted over ``pix`` unless given.
    """
    rvec = _best_rotation(model, pix, ta, tb) if rvec is None else rvec
    diff = _difference(model, pix, ta, tb, rvec)
    length = np.hypot(*diff.T)
    predicted, spread = math.nan, np.zeros((2 * len(pix), 0))
    if joint_root is not None:
        J = np.concatenate(
            [
                numerical_jacobian(lambda t: _difference(model, pix, t, tb, rvec), ta),
                numerical_jacobian(lambda t: _difference(model, pix, ta, t, rvec), tb),
            ],
            axis=1,
        )
        J_rot = numerical_jacobian(lambda r: _difference(model, pix, ta, tb, r), rvec)
        spread = spread_after_refit(J @ joint_root, J_rot)
        predicted = float(np.sqrt(np.sum(spread**2) / len(pix)))
    return _Comparison(
        float(np.sqrt(np.mean(length**2))), float(length.max()), predicted, spread, rvec
    )


def cross_validate(
    detections: list[Detection],
    corners_mm: np.ndarray,
    image_size: tuple[int, int],
    *,
    camera_model: CameraModel = "pinhole5",
    solver: str = "opencv",
    device: str = "cpu",
    seed: int = 0,
    corner_errors: Literal["independent"] | CornerErrorModel = "independent",
    board_deformation: bool = False,
    reject_outliers: bool = False,
    held_zero: tuple[str, ...] = (),
) -> CrossValidation:
    """Calibrate two seeded halves of the views, compare their models, and judge the difference.

    Parameters
    ----------
    detections, corners_mm, image_size, camera_model, solver, device
        As in :func:`camval.calibrate.robust.calibrate_robust`.
    seed : int
        Seed of the split.
    board_deformation, reject_outliers, held_zero
        Each half solved as :func:`~camval.calibrate.robust.calibrate_robust` does
        with them (the warp's terms then in each half's covariance; held terms
        have none).
    corner_errors : "independent" or CornerErrorModel
        The corner errors the prediction assumes: independent, of the σ each
        half's residuals give (:func:`~camval.calibrate.covariance.intrinsic_covariance`),
        or those of a :class:`~camval.calibrate.corner_errors.CornerErrorModel`
        (fields over each view and over the image, measured where the corners'
        truth is known), whose shared field correlates the two halves.

    Raises
    ------
    CalibrationError
        Fewer than six usable views (three a half), the omnidirectional model,
        models that do not invert over half of the image, or ``corner_errors``
        neither ``"independent"`` nor a model.
    """
    used = _checked_views(detections, camera_model, corner_errors)
    how = {
        "camera_model": camera_model,
        "solver": solver,
        "device": device,
        "board_deformation": board_deformation,
        "reject_outliers": reject_outliers,
        "held_zero": held_zero,
    }
    halves = _calibrate_halves(detections, used, corners_mm, image_size, seed=seed, **how)
    w, h = image_size
    u, v = np.meshgrid(np.linspace(0, w - 1, GRID[0]), np.linspace(0, h - 1, GRID[1]))
    pix = np.stack([u.ravel(), v.ravel()], axis=1)
    ta, tb = (intrinsic_vector(fit) for fit, _, _ in halves)
    rvec = _best_rotation(camera_model, pix, ta, tb)
    ok = np.all(np.isfinite(_difference(camera_model, pix, ta, tb, rvec)), axis=1)
    if ok.sum() < 0.5 * len(pix):
        raise CalibrationError(
            "the two halves' models do not invert over half of the image: the views "
            "do not reach far enough into the frame for this model"
        )
    root = _joint_root(halves, corners_mm, corner_errors)
    full = _compare(camera_model, pix[ok], ta, tb, root, rvec)
    inside = pix[ok][_covered(pix[ok], used)]
    nan = _Comparison(math.nan, math.nan, math.nan, np.zeros((0, 0)), rvec)
    covered = _compare(camera_model, inside, ta, tb, root) if len(inside) >= 4 else nan
    checks = residual_checks([(fit, dets) for fit, dets, _ in halves], corners_mm)
    ratio, p_value, verdict, detail = _judge(covered, len(inside), checks, corner_errors)
    return CrossValidation(
        rms_px=full.rms_px,
        max_px=full.max_px,
        predicted_rms_px=full.predicted_rms_px,
        covered_rms_px=covered.rms_px,
        covered_predicted_rms_px=covered.predicted_rms_px,
        views_a=halves[0][2],
        views_b=halves[1][2],
        rotation_deg=float(np.degrees(np.linalg.norm(rvec))),
        ratio=ratio,
        p_value=p_value,
        verdict=verdict,
        detail=detail,
        residual_checks=checks,
        corner_errors="independent" if isinstance(corner_errors, str) else "field",
    )


def _checked_views(
    detections: list[Detection],
    camera_model: str,
    corner_errors: Literal["independent"] | CornerErrorModel,
) -> list[Detection]:
    """Return the usable views, or refuse what cross-validation cannot do."""
    if camera_model == "omnidir":
        raise CalibrationError("--cross-validate supports the pinhole models and fisheye")
    if isinstance(corner_errors, str) and corner_errors != "independent":
        raise CalibrationError(
            f"corner_errors: {corner_errors!r}; give 'independent' or a CornerErrorModel "
            "(camval.calibrate.corner_errors.estimate_corner_error_model measures one)"
        )
    used, _ = usable_views(detections)
    if len(used) < 6:
        raise CalibrationError(
            f"cross-validation needs at least 6 views with the board (3 a half), got {len(used)}"
        )
    return used


def _calibrate_halves(
    detections: list[Detection],
    used: list[Detection],
    corners_mm: np.ndarray,
    image_size: tuple[int, int],
    *,
    camera_model: CameraModel,
    solver: str,
    device: str,
    seed: int,
    board_deformation: bool = False,
    reject_outliers: bool = False,
    held_zero: tuple[str, ...] = (),
) -> list[tuple[CalibrationResult, list[Detection], list[str]]]:
    """Split the usable views into two seeded halves and calibrate each (robustly).

    Parameters
    ----------
    detections : list of Detection
        Every image's detection.
    used : list of Detection
        The usable ones (:func:`~camval.calibrate.opencv.usable_views`); half A is
        the first half of a seeded permutation of them, half B the rest.

    Returns
    -------
    list of (CalibrationResult, list of Detection, list of str)
        For half A then half B: the fit, the detections it was given (the other
        half's views marked not found) and the images it used.
    """
    order = np.random.default_rng(seed).permutation(len(used))
    half_a = {id(used[k]) for k in order[: len(used) // 2]}
    halves = []
    for in_half in (lambda d: id(d) in half_a, lambda d: id(d) not in half_a):
        dets = [
            d if in_half(d) or not d.found else replace(d, found=False, reason="other half")
            for d in detections
        ]
        fit = calibrate_robust(
            dets,
            corners_mm,
            image_size,
            camera_model=camera_model,
            solver=solver,
            device=device,
            board_deformation=board_deformation,
            reject_outliers=reject_outliers,
            held_zero=held_zero,
        )
        names = [d.image for d, v in zip(dets, fit.views, strict=True) if v.rms_px is not None]
        halves.append((fit, dets, names))
    return halves


def _covered(pix: np.ndarray, used: list[Detection]) -> np.ndarray:
    """Which pixels (N, 2) lie in the convex hull of every corner of ``used`` (N,) bool."""
    import cv2

    hull = cv2.convexHull(np.concatenate([d.corners_px for d in used]).astype(np.float32))
    return np.array(
        [cv2.pointPolygonTest(hull, (float(x), float(y)), False) >= 0 for x, y in pix], dtype=bool
    )


def _joint_root(
    halves: list[tuple[CalibrationResult, list[Detection], list[str]]],
    corners_mm: np.ndarray,
    corner_errors: Literal["independent"] | CornerErrorModel,
) -> np.ndarray | None:
    """Return a root (2 P, R) of the covariance of both halves' intrinsics (None: none).

    Independent errors: each half's :func:`intrinsic_covariance` (σ from its
    residuals), the halves uncorrelated. A :class:`CornerErrorModel`: each half's
    intrinsics move by ``S⁻¹ J̃ᵀ e`` for corner errors ``e`` (as in
    :func:`~camval.calibrate.corner_errors.field_intrinsic_covariance`), and the
    model's covariance of all corners, both halves together, gives the joint
    covariance: its shared field correlates the halves.
    """
    try:
        if isinstance(corner_errors, str):
            covs = [intrinsic_covariance(fit, dets, corners_mm) for fit, dets, _ in halves]
            p = [len(c) for c in covs]
            joint = np.zeros((sum(p), sum(p)))
            joint[: p[0], : p[0]], joint[p[0] :, p[0] :] = covs
        else:
            joint = _field_joint_covariance(halves, corners_mm, corner_errors)
    except (CalibrationError, np.linalg.LinAlgError):
        return None
    if not np.all(np.isfinite(joint)):
        return None
    return covariance_root(joint)


def _field_joint_covariance(
    halves: list[tuple[CalibrationResult, list[Detection], list[str]]],
    corners_mm: np.ndarray,
    errors: CornerErrorModel,
) -> np.ndarray:
    """Covariance (2 P, 2 P) of both halves' intrinsics under a corner error model."""
    maps, positions = [], []
    for fit, dets, _ in halves:
        obj, img, basis = calibration_points(fit, dets, corners_mm)
        views = reduced_views(
            fit.camera_model,
            obj,
            img,
            fit.K,
            fit.dist,
            fit.rvecs,
            fit.tvecs,
            fit.xi,
            None,
            None,
            basis,
        )
        S_inv = scaled_inverse(np.concatenate([v.triangle for v in views]))
        # (P, 2 M): intrinsic shift per corner error, rows of J̃ alternate u, v (a
        # bowed board's warp terms, after the intrinsics, left out)
        shift = S_inv @ np.concatenate([v.intrinsics for v in views]).T
        maps.append(shift[: len(intrinsic_vector(fit))])
        positions += img
    C = errors.covariance(positions)
    joint = 0.0
    for axis in (0, 1):
        L = np.zeros((sum(len(m) for m in maps), len(C)))
        row = col = 0
        for m in maps:
            part = m[:, axis::2]
            L[row : row + len(m), col : col + part.shape[1]] = part
            row, col = row + len(m), col + part.shape[1]
        joint = joint + L @ C @ L.T
    return np.asarray(joint)


def ratio_tail_probability(weights: np.ndarray, ratio: float) -> float:
    """Return ``P(Σ w_i z_i² ≥ ratio² Σ w_i)`` for independent standard normal ``z_i``.

    The squared covered difference's first-order distribution is such a sum, the
    weights being the squared singular values of its spread; divided by its mean
    it is the ratio squared. Computed by Imhof's (1961) inversion of the
    characteristic function: quadrature to ``u = 1``, then QUADPACK's Fourier
    integrals (QAWF) for the oscillating tail. Against the χ² tails of equal
    weights: within 1e-9.

    Parameters
    ----------
    weights : ndarray of shape (K,)
        Non-negative; those under 1e-12 of the largest are left out.
    ratio : float
        The measured ratio (at least 0).

    Far in the tail, where the oscillating integrals lose their accuracy, the
    bound ``P(χ²_K ≥ ratio² / max w)`` (the sum is at most ``max w Σ z_i²``) is
    returned instead once it is under 1e-9: the probability is at most that.
    Where QUADPACK does not converge, 400 000 seeded draws count it (standard
    error at most 8e-4).
    """
    from scipy.integrate import IntegrationWarning
    from scipy.stats import chi2

    w = np.asarray(weights, dtype=np.float64)
    w = w[w > 1e-12 * w.max()] / w.sum()
    bound = float(chi2.sf(float(ratio) ** 2 / w.max(), len(w)))
    if bound < 1e-9:
        return bound
    b = 0.5 * float(ratio) ** 2
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", IntegrationWarning)
            return _imhof(w, b)
    except IntegrationWarning:
        # the oscillating integrals did not converge: a seeded count of draws instead
        draws = np.random.default_rng(0).standard_normal((400_000, len(w))) ** 2 @ w
        return float(np.mean(draws >= 2.0 * b))


def _imhof(w: np.ndarray, b: float) -> float:
    """Imhof's inversion of ``P(Σ w_i z_i² ≥ 2 b)`` for weights summing to 1."""
    from scipy.integrate import quad

    def phase(u: float) -> float:
        return float(0.5 * np.sum(np.arctan(w * u)))

    def scale(u: float) -> float:
        return float(u * np.prod((1.0 + (w * u) ** 2) ** 0.25))

    head, _ = quad(lambda u: math.sin(phase(u) - b * u) / scale(u), 0.0, 1.0, limit=200)
    if b == 0.0:
        tail, _ = quad(lambda u: math.sin(phase(u)) / scale(u), 1.0, np.inf, limit=200)
    else:
        t_cos, _ = quad(lambda u: math.sin(phase(u)) / scale(u), 1.0, np.inf, weight="cos", wvar=b)
        t_sin, _ = quad(lambda u: math.cos(phase(u)) / scale(u), 1.0, np.inf, weight="sin", wvar=b)
        tail = t_cos - t_sin
    return float(min(max(0.5 + (head + tail) / math.pi, 0.0), 1.0))


def _judge(
    covered: _Comparison,
    n_covered: int,
    checks: ResidualChecks,
    corner_errors: Literal["independent"] | CornerErrorModel,
) -> tuple[float | None, float | None, str, str]:
    """Return ``(ratio, p_value, verdict, detail)`` of the covered comparison."""
    total = GRID[0] * GRID[1]
    if n_covered < MIN_COVERED_POINTS:
        return (
            None,
            None,
            "inconclusive",
            (
                f"the boards cover {n_covered} of the {total} grid points (at least "
                f"{MIN_COVERED_POINTS} needed): too little of the image to compare the halves"
            ),
        )
    predicted = covered.predicted_rms_px
    if not (math.isfinite(predicted) and predicted > 0):
        return (
            None,
            None,
            "inconclusive",
            ("the halves' covariances give no prediction (a singular or failed covariance)"),
        )
    ratio = covered.rms_px / predicted
    weights = np.linalg.svd(covered.spread, compute_uv=False) ** 2
    p_value = ratio_tail_probability(weights, ratio)
    directions = float(weights.sum() ** 2 / np.sum(weights**2))
    if ratio <= RATIO_LIMIT:
        return (
            ratio,
            p_value,
            "pass",
            (
                f"the halves differ as their covariances predict (within {RATIO_LIMIT:g}x), "
                f"inside the boards' coverage ({n_covered} of {total} grid points)"
            ),
        )
    if p_value >= FAIL_PROBABILITY:
        return (
            ratio,
            p_value,
            "inconclusive",
            (
                f"over {RATIO_LIMIT:g}x the prediction, but a right model gives a ratio this large "
                f"in {100 * p_value:.1f} % of splits (the difference lies along about "
                f"{directions:.1f} direction(s) of the intrinsics): one split cannot tell "
                "whether the model or the data does not hold; try other seeds or more views"
                + _suspects(checks)
            ),
        )
    return ratio, p_value, "fail", _fail_detail(ratio, p_value, checks, corner_errors)


def _suspects(checks: ResidualChecks) -> str:
    """Return the residual checks that point to a cause, as a sentence to append, or ""."""
    seen = checks.ranked()
    if not seen:
        return ""
    return ". If it does not hold, the residuals point to: " + "; ".join(
        f"{c.name} ({c.text})" for c in seen
    )


def _probability(p: float) -> str:
    return "under 1e-12" if p < 1e-12 else f"{p:.1g}"


def _fail_detail(
    ratio: float,
    p_value: float,
    checks: ResidualChecks,
    corner_errors: Literal["independent"] | CornerErrorModel,
) -> str:
    """Return the failing detail: what failed, then the residuals' likely causes, ranked."""
    text = (
        f"the model or the data does not hold: the halves differ {ratio:.1f}x more than "
        f"their covariances predict inside the boards' coverage (a right model: in "
        f"{_probability(p_value)} of splits)."
    )
    seen = checks.ranked()
    others = [c for c in checks.causes() if not c.seen]
    if seen:
        text += (
            " Likely causes, from both halves' residuals: "
            + "; ".join(f"{k}. {c.name} ({c.text})" for k, c in enumerate(seen, 1))
            + "."
        )
    else:
        text += " No residual check points to a cause."
    if others:
        text += " Not seen: " + "; ".join(f"{c.name} ({c.text})" for c in others) + "."
    if isinstance(corner_errors, str):
        text += " " + _CORRELATED_ERRORS
    return text
