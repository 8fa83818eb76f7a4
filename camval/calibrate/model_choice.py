"""The cheapest camera model the photographs require (``calibrate --camera-model auto``).

The families are fitted in order of their parameter count, and the first is
chosen whose two tests hold:

- its cross-validation agrees with its predicted uncertainty
  (:func:`camval.calibrate.crossval.cross_validate`'s verdict is ``pass``: the two
  halves of the views differ as their covariances predict);
- its residuals show no structure over the image: the mean residual vector of
  each cell of an 8 x 6 grid over the image (4 x 3 or 2 x 2 where too few views
  overlap), over the views, is what the views' scatter gives
  (:func:`residual_structure`);
- its residuals are no larger than the noise: their variance is not more than the
  richest holding family's by more than noise gives (:func:`excess_residual_p_value`,
  an F test). A misfit the poses partly absorb can differ from view to view and
  escape the structure test: on a 70° fisheye the double sphere passed it (p 0.3)
  with residuals 26 % above the noise's 0.134 px RMS.

Where none holds, the family leaving the least structure is taken, and the
reason says that none held. Every family's figures are in the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from camval.calibrate.central_models import is_central_model
from camval.calibrate.opencv import CalibrationResult
from camval.calibrate.results import n_dist
from camval.calibrate.uncertainty import intrinsic_names_for
from camval.detect.checkerboard import Detection
from camval.errors import CamvalError

__all__ = [
    "AUTO_FAMILIES",
    "HELD_VARIANTS",
    "STRUCTURE_GRIDS",
    "STRUCTURE_PROBABILITY",
    "BinnedResiduals",
    "FamilyFit",
    "ModelChoice",
    "binned_residuals",
    "choose_photo_model",
    "residual_maps",
    "residual_structure",
]

AUTO_FAMILIES = (
    "pinhole_k1",
    "pinhole_k1k2",
    "ds",
    "eucm",
    "fisheye",
    "pinhole5",
    "rational8",
    "thinprism12",
)
"""The models ``--camera-model auto`` tries, in order of parameter count (5, 6, 6,
6, 8, 9, 12, 16): pinhole5 with only k1, or k1 and k2, free (the rest held at
zero, the OpenCV solver only), the double sphere and EUCM (camval's torch solver
whatever the solver asked), then OpenCV's families whole; the omnidirectional
model has no cross-validation."""

HELD_VARIANTS = {
    "pinhole_k1": ("pinhole5", ("k2", "p1", "p2", "k3")),
    "pinhole_k1k2": ("pinhole5", ("p1", "p2", "k3")),
}
"""The reduced models: the family solved and the terms held at zero."""

STRUCTURE_GRIDS = ((8, 6), (4, 3), (2, 2))
"""Cells across and down the image whose mean residual vectors are tested: the
finest grid with :data:`MIN_CELLS` cells that enough views see."""

MIN_CELLS = 4
"""Cells a grid needs for its test."""

STRUCTURE_PROBABILITY = 0.01
"""Residuals are structured where noise alone gives their cells' means in under this."""

MIN_CELL_VIEWS = 4
"""Views a cell needs to be tested (its standard error comes from their scatter)."""


@dataclass(frozen=True)
class FamilyFit:
    """One family's fit and its two tests.

    Attributes
    ----------
    name : str
        The family, or a reduced model of :data:`HELD_VARIANTS`.
    parameters : int
        Its free intrinsic parameters.
    rms_px : float
        Reprojection RMS of the fit.
    cross_validation_rms_px, predicted_rms_px : float or None
        The halves' difference inside the boards' coverage, measured and predicted.
    cross_validation_verdict : str
        ``pass``, ``fail`` or ``inconclusive`` (or ``error``).
    structured_residual_px : float or None
        RMS of the cells' mean residual vectors beyond what noise gives them, px.
    structure_p_value : float or None
        How often noise alone gives cell means this far from zero.
    excess_residual_p_value : float or None
        How often noise alone leaves residuals this much above the best-fitting
        family's (:func:`excess_residual_p_value`); None before it is tested.
    sse_px2, dof : float, int
        Sum of squared residuals (px²) and residuals less parameters (poses
        included), for that test.
    error : str
        Why the family could not be fitted or tested ("" if it was).
    result : CalibrationResult or None
    cross_validation : CrossValidation or None
    """

    name: str
    parameters: int
    rms_px: float | None
    cross_validation_rms_px: float | None
    predicted_rms_px: float | None
    cross_validation_verdict: str
    structured_residual_px: float | None
    structure_p_value: float | None
    error: str = ""
    result: CalibrationResult | None = field(default=None, repr=False)
    excess_residual_p_value: float | None = None
    sse_px2: float = math.nan
    dof: int = 0
    cross_validation: Any = field(default=None, repr=False)

    @property
    def family(self) -> str:
        """The family solved (a reduced model's is pinhole5)."""
        return HELD_VARIANTS.get(self.name, (self.name, ()))[0]

    @property
    def held_zero(self) -> tuple[str, ...]:
        """The terms held at zero."""
        return HELD_VARIANTS.get(self.name, (self.name, ()))[1]

    @property
    def holds(self) -> bool:
        """Cross-validation passes, the residuals show no structure and are at the noise."""
        return (
            self.cross_validation_verdict == "pass"
            and self.structure_p_value is not None
            and self.structure_p_value >= STRUCTURE_PROBABILITY
            and self.excess_residual_p_value is not None
            and self.excess_residual_p_value >= STRUCTURE_PROBABILITY
        )

    def as_dict(self) -> dict[str, Any]:
        """JSON form (a row of ``camera_model_choice.table``)."""
        return {
            "name": self.name,
            "parameters": self.parameters,
            "rms_px": self.rms_px,
            "cross_validation_rms_px": self.cross_validation_rms_px,
            "predicted_rms_px": self.predicted_rms_px,
            "cross_validation_verdict": self.cross_validation_verdict,
            "structured_residual_px": self.structured_residual_px,
            "structure_p_value": self.structure_p_value,
            "excess_residual_p_value": self.excess_residual_p_value,
            "holds": self.holds,
            "error": self.error,
        }


@dataclass(frozen=True)
class ModelChoice:
    """The family chosen, why, and every family's figures."""

    chosen: str
    reason: str
    table: tuple[FamilyFit, ...]

    @property
    def result(self) -> CalibrationResult:
        """The chosen family's calibration."""
        result = self.chosen_fit.result
        assert result is not None
        return result

    @property
    def chosen_fit(self) -> FamilyFit:
        """The chosen model's row of the table."""
        return next(f for f in self.table if f.name == self.chosen)

    def as_dict(self) -> dict[str, Any]:
        """JSON form (``camera_model_choice``)."""
        return {
            "chosen": self.chosen,
            "reason": self.reason,
            "table": [f.as_dict() for f in self.table],
        }


def residual_structure(
    result: CalibrationResult,
    detections: list[Detection],
    corners_mm: np.ndarray,
    grids: tuple[tuple[int, int], ...] = STRUCTURE_GRIDS,
) -> tuple[float | None, float | None]:
    """Return the residuals' structure over the image: its RMS beyond noise (px) and p-value.

    A model that cannot follow the lens leaves the same residual at the same place
    in every view; a detector's errors are fields too, but each view's its own
    (:mod:`camval.calibrate.corner_errors`). So the used corners are binned by
    where they lie in a grid over the image, each view's mean residual in a cell
    is one sample, and a cell seen by at least :data:`MIN_CELL_VIEWS` views has
    the mean ``m`` of its ``K`` samples and, per axis, the standard error ``se``
    from their scatter. Each axis's ``m / se`` is a Student t of ``K - 1``
    degrees of freedom under no structure; their two-sided probabilities, as χ²
    of one degree each, sum to the statistic tested against χ² of ``2 C``
    (``p_value``). The structure is ``sqrt(Σ K (|m|² - se_x² - se_y²) / Σ K)``
    over the cells, 0 where the views' scatter explains it all. The first of
    ``grids`` with at least :data:`MIN_CELLS` such cells is used; (None, None)
    where none has (too few views overlap to tell).
    """
    res, pix, view = _used_residuals(result, detections, corners_mm)
    for grid in grids:
        found = _cells_test(res, pix, view, result.image_size, grid)
        if found is not None:
            return found
    return None, None


@dataclass(frozen=True)
class BinnedResiduals:
    """A fit's mean residual vector in each cell of a grid over the image.

    Attributes
    ----------
    grid : (columns, rows)
    centres_px : ndarray of shape (C, 2)
        Each cell's centre, px.
    mean_px : ndarray of shape (C, 2)
        The mean over the views of each view's mean residual (projected less
        detected) in the cell, px; NaN where fewer than :data:`MIN_CELL_VIEWS` views
        see it.
    standard_error_px : ndarray of shape (C, 2)
        Its standard error per axis from the views' scatter, px (NaN likewise).
    views : ndarray of shape (C,)
        Views with corners in each cell.
    """

    grid: tuple[int, int]
    centres_px: np.ndarray
    mean_px: np.ndarray
    standard_error_px: np.ndarray
    views: np.ndarray

    def as_dict(self) -> dict[str, Any]:
        """JSON form (NaN as null)."""

        def rows(a: np.ndarray) -> list[list[float | None]]:
            return [[None if not np.isfinite(v) else float(v) for v in row] for row in a]

        return {
            "grid": list(self.grid),
            "centres_px": rows(self.centres_px),
            "mean_px": rows(self.mean_px),
            "standard_error_px": rows(self.standard_error_px),
            "views": [int(v) for v in self.views],
        }


def binned_residuals(
    result: CalibrationResult,
    detections: list[Detection],
    corners_mm: np.ndarray,
    grid: tuple[int, int] = STRUCTURE_GRIDS[0],
) -> BinnedResiduals:
    """Bin a fit's residuals as :func:`residual_structure` does: per view, then over views.

    Parameters
    ----------
    result : CalibrationResult
    detections : list of Detection
        Those it was fitted to.
    corners_mm : ndarray of shape (N, 3)
    grid : (columns, rows)

    Returns
    -------
    BinnedResiduals
    """
    res, pix, view = _used_residuals(result, detections, corners_mm)
    w, h = result.image_size
    cell = _cell_of(pix, result.image_size, grid)
    n = grid[0] * grid[1]
    mean, se = np.full((n, 2), np.nan), np.full((n, 2), np.nan)
    views = np.zeros(n, dtype=int)
    for c in range(n):
        inside = cell == c
        if not inside.any():
            continue
        samples = np.array(
            [res[inside & (view == v)].mean(axis=0) for v in np.unique(view[inside])]
        )
        views[c] = len(samples)
        if len(samples) >= MIN_CELL_VIEWS:
            mean[c] = samples.mean(axis=0)
            se[c] = np.sqrt(samples.var(axis=0, ddof=1) / len(samples))
    col, row = np.arange(n) % grid[0], np.arange(n) // grid[0]
    centres = np.stack([(col + 0.5) * w / grid[0], (row + 0.5) * h / grid[1]], axis=-1)
    return BinnedResiduals(tuple(grid), centres, mean, se, views)


def residual_maps(
    result: CalibrationResult,
    detections: list[Detection],
    corners_mm: np.ndarray,
    choice: ModelChoice | None = None,
) -> list[dict[str, Any]]:
    """Return the residual maps a calibration's page shows, as JSON (``residual_maps``).

    The calibrated model's :func:`binned_residuals` on the 8 x 6 grid and, after an
    ``auto`` choice, those of the fitted model before it in the table (the leaner
    one it passed over): ``model``, ``role`` (``chosen`` / ``before``), ``rms_px``,
    ``structured_residual_px`` and the binned figures.
    """
    fits: list[tuple[str, str, CalibrationResult, float | None]] = []
    if choice is None:
        structure, _ = residual_structure(result, detections, corners_mm)
        fits.append((result.camera_model, "calibrated", result, structure))
    else:
        rows = list(choice.table)
        at = next(i for i, f in enumerate(rows) if f.name == choice.chosen)
        fits.append((choice.chosen, "chosen", result, rows[at].structured_residual_px))
        before = [f for f in rows[:at] if f.result is not None]
        if before:
            f = before[-1]
            fits.append((f.name, "before", f.result, f.structured_residual_px))
    return [
        {
            "model": name,
            "role": role,
            "rms_px": fit.rms_px,
            "structured_residual_px": structure,
            **binned_residuals(fit, detections, corners_mm).as_dict(),
        }
        for name, role, fit, structure in fits
    ]


def _used_residuals(
    result: CalibrationResult, detections: list[Detection], corners_mm: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals (M, 2), pixels (M, 2) and view index (M,) of every corner a fit used."""
    from camval.calibrate.opencv import corners_used
    from camval.calibrate.robust import corner_residuals_px

    used = [d for d in corners_used(detections, result) if d is not None]
    per_view = [r for r in corner_residuals_px(result, detections, corners_mm) if r is not None]
    res = np.concatenate(per_view)
    pix = np.concatenate([d.corners_px for d in used])
    view = np.repeat(np.arange(len(per_view)), [len(r) for r in per_view])
    return res, pix, view


def _cell_of(pix: np.ndarray, size: tuple[int, int], grid: tuple[int, int]) -> np.ndarray:
    """Index (row-major) of the grid cell each pixel lies in."""
    w, h = size
    col = np.clip((pix[:, 0] / w * grid[0]).astype(int), 0, grid[0] - 1)
    row = np.clip((pix[:, 1] / h * grid[1]).astype(int), 0, grid[1] - 1)
    return row * grid[0] + col


def _cells_test(
    res: np.ndarray, pix: np.ndarray, view: np.ndarray, size: tuple[int, int], grid: tuple[int, int]
) -> tuple[float, float] | None:
    """:func:`residual_structure` on one grid; None with fewer than MIN_CELLS cells."""
    from scipy.stats import chi2, t

    cell = _cell_of(pix, size, grid)
    stat, excess, weight, cells = 0.0, 0.0, 0, 0
    for c in np.unique(cell):
        inside = cell == c
        samples = np.array(
            [res[inside & (view == v)].mean(axis=0) for v in np.unique(view[inside])]
        )
        k = len(samples)
        if k < MIN_CELL_VIEWS:
            continue
        m = samples.mean(axis=0)
        se2 = samples.var(axis=0, ddof=1) / k
        if not np.all(se2 > 0):
            continue
        p_axis = 2 * t.sf(np.abs(m) / np.sqrt(se2), k - 1)
        stat += float(np.sum(chi2.isf(np.clip(p_axis, 1e-300, 1.0), 1)))
        excess += k * float(np.sum(m**2 - se2))
        weight += k
        cells += 1
    if cells < MIN_CELLS:
        return None
    return math.sqrt(max(excess, 0.0) / weight), float(chi2.sf(stat, 2 * cells))


def choose_photo_model(
    detections: list[Detection],
    corners_mm: np.ndarray,
    image_size: tuple[int, int],
    *,
    solver: str = "opencv",
    device: str = "cpu",
    seed: int = 0,
    board_deformation: bool = False,
    reject_outliers: bool = False,
    families: tuple[str, ...] = AUTO_FAMILIES,
) -> ModelChoice:
    """Fit each family in order of parameter count; choose the first that holds.

    Parameters are those of :func:`camval.calibrate.robust.calibrate_robust`
    (and ``seed``, the cross-validation's split). Raises CamvalError where no
    family can be fitted at all.
    """
    how = {
        "solver": solver,
        "device": device,
        "board_deformation": board_deformation,
        "reject_outliers": reject_outliers,
    }
    if solver != "opencv":
        # only OpenCV's solver holds terms at zero
        families = tuple(f for f in families if f not in HELD_VARIANTS)
    order = sorted(families, key=_parameter_count)
    table = [_fit_and_test(name, detections, corners_mm, image_size, seed, how) for name in order]
    table = _with_excess_tested(table)
    fitted = [f for f in table if f.result is not None]
    if not fitted:
        raise CamvalError(
            "no camera model family could be fitted: "
            + "; ".join(f"{f.name}: {f.error}" for f in table)
        )
    held = next((f for f in fitted if f.holds), None)
    if held is not None:
        before = [f.name for f in table if table.index(f) < table.index(held)]
        reason = (
            f"{held.name} ({held.parameters} parameters): the first whose cross-validation "
            f"agrees with its predicted uncertainty and whose residuals show no structure "
            f"(p {held.structure_p_value:.2g}) and are at the noise "
            f"(p {held.excess_residual_p_value:.2g})"
            + (f"; {', '.join(before)} did not" if before else "")
        )
        return ModelChoice(held.name, reason, tuple(table))
    tested = [f for f in fitted if f.structured_residual_px is not None]
    if not tested:
        raise CamvalError(
            "--camera-model auto cannot tell: no grid over the image is seen by enough views "
            f"(at least {MIN_CELL_VIEWS} in {MIN_CELLS} cells) to test the residuals; "
            "spread the board over the frame in more views, or name a --camera-model"
        )
    least = min(tested, key=lambda f: f.structured_residual_px)
    reason = (
        f"no family held (cross-validation passing, residuals without structure and at "
        f"the noise); "
        f"{least.name} leaves the least structure ({least.structured_residual_px:.3g} px): "
        "the photographs need a richer model, or the data does not hold (see the table)"
    )
    return ModelChoice(least.name, reason, tuple(table))


def excess_residual_p_value(sse_px2: float, dof: int, best_sse_px2: float, best_dof: int) -> float:
    """How often noise alone leaves a fit's residuals this far above the best fit's.

    With ``σ²`` estimated by a reference fit (``best``; see
    :func:`choose_photo_model`), a right model with fewer parameters leaves the extra sum ``SSE - SSE_best``
    over its ``dof - dof_best`` extra degrees of freedom, ``F = ((SSE - SSE_best)
    / (dof - dof_best)) / (SSE_best / dof_best)`` of Fisher's F distribution (exact
    for nested models, the usual approximation otherwise); one with as many or
    more parameters has ``F = (SSE / dof) / (SSE_best / dof_best)`` of ``F(dof,
    dof_best)``. Returns the upper tail probability (1 for the best fit itself).
    """
    from scipy.stats import f as fisher

    if dof > best_dof:
        extra = max(sse_px2 - best_sse_px2, 0.0) / (dof - best_dof)
        return float(fisher.sf(extra / (best_sse_px2 / best_dof), dof - best_dof, best_dof))
    ratio = (sse_px2 / dof) / (best_sse_px2 / best_dof)
    return float(fisher.sf(ratio, dof, best_dof))


def _with_excess_tested(table: list[FamilyFit]) -> list[FamilyFit]:
    """Test each fit of the table for :func:`excess_residual_p_value` against a reference fit.

    The reference is the richest family whose cross-validation passes and whose
    residuals show no structure (the full model of an F test: its ``σ²`` the
    noise's where it holds); where none does, the one with the least ``SSE /
    dof``. The least ``SSE / dof`` alone would be the wrong reference: the fits
    stop short of their minima by more than the test resolves (thinprism12 ends
    0.09 px² above rational8, which it contains), and against rational8 the true
    pinhole5 camera's fit was refused (p 0.005).
    """
    from dataclasses import replace

    fitted = [f for f in table if f.result is not None and f.dof > 0]
    if not fitted:
        return table
    passing = [
        f
        for f in fitted
        if f.cross_validation_verdict == "pass"
        and f.structure_p_value is not None
        and f.structure_p_value >= STRUCTURE_PROBABILITY
    ]
    ref = (
        max(passing, key=lambda f: f.parameters)
        if passing
        else min(fitted, key=lambda f: f.sse_px2 / f.dof)
    )
    return [
        replace(
            f,
            excess_residual_p_value=excess_residual_p_value(f.sse_px2, f.dof, ref.sse_px2, ref.dof),
        )
        if f in fitted
        else f
        for f in table
    ]


def _fit_and_test(
    name: str,
    detections: list[Detection],
    corners_mm: np.ndarray,
    image_size: tuple[int, int],
    seed: int,
    how: dict[str, Any],
) -> FamilyFit:
    """Fit one model of :data:`AUTO_FAMILIES` robustly; test its residuals and its halves."""
    from camval.calibrate.crossval import cross_validate
    from camval.calibrate.robust import calibrate_robust

    n = _parameter_count(name)
    family, held = HELD_VARIANTS.get(name, (name, ()))
    model = {"camera_model": family, "held_zero": held}
    if is_central_model(family):
        how = {**how, "solver": "torch"}  # OpenCV has no such model
    try:
        fit = calibrate_robust(detections, corners_mm, image_size, **model, **how)
    except CamvalError as exc:
        return FamilyFit(name, n, None, None, None, "error", None, None, str(exc))
    structure, p = residual_structure(fit, detections, corners_mm)
    sse, dof = _residual_sum(fit, detections, corners_mm, n)
    tested = {"result": fit, "sse_px2": sse, "dof": dof}
    try:
        cv = cross_validate(detections, corners_mm, image_size, seed=seed, **model, **how)
    except CamvalError as exc:
        return FamilyFit(name, n, fit.rms_px, None, None, "error", structure, p, str(exc), **tested)
    return FamilyFit(
        name,
        n,
        fit.rms_px,
        cv.covered_rms_px,
        cv.covered_predicted_rms_px,
        cv.verdict,
        structure,
        p,
        cross_validation=cv,
        **tested,
    )


def _residual_sum(
    fit: CalibrationResult, detections: list[Detection], corners_mm: np.ndarray, n_intrinsics: int
) -> tuple[float, int]:
    """Sum of squared residuals of the corners a fit used (px²), and its degrees of freedom."""
    from camval.calibrate.robust import corner_residuals_px

    per_view = [r for r in corner_residuals_px(fit, detections, corners_mm) if r is not None]
    sse = float(sum(np.sum(r**2) for r in per_view))
    dof = 2 * sum(len(r) for r in per_view) - n_intrinsics - 6 * len(per_view)
    return sse, dof


def _parameter_count(name: str) -> int:
    """Free intrinsic parameters of a family or reduced model of :data:`AUTO_FAMILIES`."""
    family, held = HELD_VARIANTS.get(name, (name, ()))
    return len(intrinsic_names_for(family, n_dist(family))) - len(held)
