"""What a calibration's residuals show about why a model does not hold.

When two halves of the views disagree by more than their covariances predict
(:mod:`camval.calibrate.crossval`), the model or the data is wrong, and the
residuals of the fits often say which. Four checks, each a number with what
independent Gaussian corner noise alone would give:

- too few parameters: the fraction of the residual variance that is a function
  of the image radius alone (the radial component fitted by a Chebyshev
  polynomial of degree 7 in the distance from the principal point); a lens
  whose distortion the family cannot follow leaves a radial pattern no pose
  absorbs;
- a board that is not flat: the fraction explained by a paraboloid
  ``z = a x² + b x y + c y²`` over the board, the same for every view, carried
  into each view's pixels by the derivative of its projection in the board's z;
- outliers: the residuals' RMS over ``1.4826 · MAD`` (1 for Gaussian residuals,
  more for heavy tails);
- views that disagree: the largest per-view RMS over the median one.

A check is *seen* where its number exceeds its threshold; seen checks are ranked
by how far over it they are (:meth:`ResidualChecks.ranked`). Corner errors that
are correlated over the image (a detector's bias,
:mod:`camval.calibrate.corner_errors`) leave residuals that look independent:
no check here sees them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from camval.calibrate.opencv import CalibrationResult, corners_used, project_points
from camval.detect.checkerboard import Detection

__all__ = ["Cause", "ResidualChecks", "residual_checks"]

RADIAL_DEGREE = 7
"""Degree of the Chebyshev polynomial in the image radius of the radial check."""

FRACTION_FLOOR = 0.05
"""A pattern is seen where it explains at least this fraction of the residual variance..."""

FRACTION_OVER_NOISE = 10.0
"""... and at least this many times what independent noise gives (its fitted terms / 2 M)."""

TAIL_THRESHOLD = 1.3
"""RMS / (1.4826 MAD) above which the residuals are heavy-tailed (Gaussian: 1.0)."""

VIEW_SPREAD_THRESHOLD = 1.5
"""Largest over median per-view RMS above which the views disagree (noise alone: about 1.15)."""


@dataclass(frozen=True)
class Cause:
    """One check of the residuals.

    Attributes
    ----------
    name : str
        ``too few parameters``, ``board not flat``, ``outliers`` or ``views disagree``.
    value, threshold : float
        The check's number and the value above which it is seen.
    text : str
        The number in words, with what noise alone gives.
    """

    name: str
    value: float
    threshold: float
    text: str

    @property
    def seen(self) -> bool:
        """Whether the check's number exceeds its threshold."""
        return bool(self.value > self.threshold)

    @property
    def score(self) -> float:
        """How far over its threshold (value / threshold)."""
        return float(self.value / self.threshold)


@dataclass(frozen=True)
class ResidualChecks:
    """The four checks of :func:`residual_checks`.

    Attributes
    ----------
    radial_fraction, radial_noise_fraction : float
        Fraction of the residual variance radial in the image radius, and what
        independent noise gives.
    bend_fraction, bend_noise_fraction : float
        The same for a paraboloid over the board.
    bend_mm : float
        That paraboloid's largest height over the board's corners, mm: what of a
        bend the fit left in the residuals (the poses and intrinsics absorb most
        of one: a 0.6 mm sag leaves 0.13-0.15 mm), so a lower bound of the board's.
    tail_ratio : float
        RMS over ``1.4826 · MAD`` of the residual components.
    view_spread : float
        Largest over median per-view RMS.
    worst_view : str
        The image of the largest per-view RMS.
    corners : int
        Corners the checks saw.
    """

    radial_fraction: float
    radial_noise_fraction: float
    bend_fraction: float
    bend_noise_fraction: float
    bend_mm: float
    tail_ratio: float
    view_spread: float
    worst_view: str
    corners: int

    def causes(self) -> list[Cause]:
        """Every check as a :class:`Cause`, in a fixed order."""
        radial_t = max(FRACTION_FLOOR, FRACTION_OVER_NOISE * self.radial_noise_fraction)
        bend_t = max(FRACTION_FLOOR, FRACTION_OVER_NOISE * self.bend_noise_fraction)
        return [
            Cause(
                "too few parameters",
                self.radial_fraction,
                radial_t,
                f"{100 * self.radial_fraction:.1f} % of the residual variance is radial in the "
                f"image radius (noise alone: {100 * self.radial_noise_fraction:.1f} %)",
            ),
            Cause(
                "board not flat",
                self.bend_fraction,
                bend_t,
                f"a paraboloid over the board explains {100 * self.bend_fraction:.1f} % of the "
                f"residual variance (noise alone: {100 * self.bend_noise_fraction:.1f} %)",
            ),
            Cause(
                "outliers",
                self.tail_ratio,
                TAIL_THRESHOLD,
                f"residual RMS / (1.4826 MAD) {self.tail_ratio:.2f} (Gaussian: 1.00)",
            ),
            Cause(
                "views disagree",
                self.view_spread,
                VIEW_SPREAD_THRESHOLD,
                f"per-view RMS up to {self.view_spread:.2f}x the median ({self.worst_view}; "
                "noise alone: about 1.15x)",
            ),
        ]

    def ranked(self) -> list[Cause]:
        """Return the seen causes, most over its threshold first."""
        return sorted((c for c in self.causes() if c.seen), key=lambda c: -c.score)

    def as_dict(self) -> dict[str, Any]:
        """JSON document (``residual_checks``); numbers that are not finite are null."""
        numbers = {
            "radial_fraction": self.radial_fraction,
            "radial_noise_fraction": self.radial_noise_fraction,
            "bend_fraction": self.bend_fraction,
            "bend_noise_fraction": self.bend_noise_fraction,
            "bend_mm": self.bend_mm,
            "tail_ratio": self.tail_ratio,
            "view_spread": self.view_spread,
        }
        return {
            **{k: float(v) if np.isfinite(v) else None for k, v in numbers.items()},
            "worst_view": self.worst_view,
            "corners": self.corners,
            "seen": [c.name for c in self.ranked()],
        }


@dataclass(frozen=True)
class _Corners:
    """Every used corner of the fits, stacked (M corners)."""

    residual_px: np.ndarray  # (M, 2) detected less projected
    pixel_px: np.ndarray  # (M, 2) detected
    centre_px: np.ndarray  # (M, 2) principal point of the corner's fit
    board_mm: np.ndarray  # (M, 2) corner on the board, x and y
    dz_px: np.ndarray  # (M, 2) pixel motion per mm of the board's z
    view_rms_px: dict[str, float]


def _gather(
    fits: list[tuple[CalibrationResult, list[Detection]]], corners_mm: np.ndarray
) -> _Corners:
    """Stack the used corners of every fit with their residuals and z derivatives."""
    parts: list[list[np.ndarray]] = [[], [], [], [], []]
    view_rms: dict[str, float] = {}
    for fit, dets in fits:
        used = [d for d in corners_used(dets, fit) if d is not None]
        for d, r, t in zip(used, fit.rvecs, fit.tvecs, strict=True):
            obj = np.asarray(corners_mm[d.ids], dtype=np.float64)
            up, down = obj.copy(), obj.copy()
            up[:, 2] += 0.5
            down[:, 2] -= 0.5
            at, above, below = (
                project_points(fit.camera_model, q, r, t, fit.K, fit.dist, fit.xi)
                for q in (obj, up, down)
            )
            res = np.asarray(d.corners_px, dtype=np.float64) - at
            parts[0].append(res)
            parts[1].append(np.asarray(d.corners_px, dtype=np.float64))
            parts[2].append(np.tile(fit.K[:2, 2], (len(obj), 1)))
            parts[3].append(obj[:, :2])
            parts[4].append(above - below)
            view_rms[d.image] = float(np.sqrt(np.mean(np.sum(res**2, axis=1))))
    return _Corners(*(np.concatenate(p) for p in parts), view_rms_px=view_rms)


def _explained(design: np.ndarray, target: np.ndarray, total: float) -> tuple[float, np.ndarray]:
    """Fraction of ``total`` that the least-squares fit of ``target`` by ``design`` explains."""
    coef = np.linalg.lstsq(design, target, rcond=None)[0]
    return float(np.sum((design @ coef) ** 2) / total), coef


def residual_checks(
    fits: list[tuple[CalibrationResult, list[Detection]]], corners_mm: np.ndarray
) -> ResidualChecks:
    """Check the residuals of one or more fits for the usual reasons a model does not hold.

    Parameters
    ----------
    fits : list of (CalibrationResult, list of Detection)
        Each fit with the detections it was made from (one per entry of its
        ``views``); their used corners are pooled.
    corners_mm : ndarray of shape (N, 3)
        The board's corners in the board frame, mm.

    Returns
    -------
    ResidualChecks
    """
    c = _gather(fits, corners_mm)
    m = len(c.residual_px)
    total = float(np.sum(c.residual_px**2))
    # radial component against a polynomial in the distance from the principal point
    offset = c.pixel_px - c.centre_px
    rho = np.hypot(*offset.T)
    unit = offset / np.maximum(rho, 1e-9)[:, None]
    radial = np.sum(c.residual_px * unit, axis=1)
    basis = np.polynomial.chebyshev.chebvander(2 * rho / rho.max() - 1, RADIAL_DEGREE)
    radial_fraction, _ = _explained(basis, radial, total)
    # a paraboloid in the board's z, centred and scaled to the board
    xy = c.board_mm - c.board_mm.mean(axis=0)
    xy /= np.abs(xy).max(axis=0)
    shape = np.stack([xy[:, 0] ** 2, xy[:, 0] * xy[:, 1], xy[:, 1] ** 2], axis=1)
    design = (c.dz_px[:, :, None] * shape[:, None, :]).reshape(2 * m, 3)
    bend_fraction, coef = _explained(design, c.residual_px.ravel(), total)
    comps = c.residual_px.ravel()
    mad = 1.4826 * np.median(np.abs(comps - np.median(comps)))
    rms = np.array(list(c.view_rms_px.values()))
    names = list(c.view_rms_px)
    return ResidualChecks(
        radial_fraction=radial_fraction,
        radial_noise_fraction=basis.shape[1] / (2 * m),
        bend_fraction=bend_fraction,
        bend_noise_fraction=3 / (2 * m),
        bend_mm=float(np.abs(shape @ coef).max()),
        tail_ratio=float(np.sqrt(np.mean(comps**2)) / mad) if mad > 0 else float("inf"),
        view_spread=float(rms.max() / np.median(rms)),
        worst_view=names[int(np.argmax(rms))],
        corners=m,
    )
