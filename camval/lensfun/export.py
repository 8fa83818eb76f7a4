"""Export a lens prescription as a lensfun profile (distortion, TCA, vignetting).

The profile is fitted to camval's real-ray truths, never to a render; each model has
its own module:

* **Distortion** (``ptlens``, and ``poly3`` reported alongside):
  :mod:`camval.lensfun.distortion_fit`, the real chief-ray image height against the
  rectilinear height of the same field, from the axis to the sensor's corner.
* **Vignetting** (``pa``): :mod:`camval.lensfun.vignetting_fit`, the relative
  illumination by pupil integration at each aperture and distance.
* **TCA** (``poly3``): :mod:`camval.lensfun.tca_fit`, the real chief-ray heights at
  the C and F lines against the lens's reference wavelength.

This module checks the request and runs the fits (:func:`export_profile`), and holds
the result (:class:`LensfunExport`); :mod:`camval.lensfun.xml_writer` writes it as
the lensfun 0.3.4 database accepts it. lensfun keeps one distortion per focal length
(no distance): by default (more than one distance) the joint fit, one set of ptlens
terms of the least largest error over every exported distance and the whole frame
(each distance with its own pinhole focal length: focus breathing is a scale, not
distortion), or the fit at one distance (the farthest); each distance's residual is
reported either way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from camval.lensfun.distortion_fit import (
    DistortionFit,
    DistortionResidual,
    fit_distortions,
)
from camval.lensfun.profile import FULL_FRAME_DIAGONAL_MM, LensfunError
from camval.lensfun.tca_fit import TcaFit, fit_tca
from camval.lensfun.vignetting_fit import VignettingFit, fit_vignetting
from camval.lensfun.xml_writer import (
    INFINITY_DISTANCE_M,
    check_writable,
    distance_text,
    lensfun_xml,
    write_lensfun_xml,
)
from camval.optics.glass import LAMBDA_C_NM, LAMBDA_F_NM
from camval.optics.paraxial import paraxial_analysis
from camval.optics.prescription import Prescription
from camval.progress import progress_bar

__all__ = [
    "DISTORTION_FITS",
    "INFINITY_DISTANCE_M",
    "DistortionFit",
    "DistortionResidual",
    "LensfunExport",
    "TcaFit",
    "VignettingFit",
    "calibration_sensor_mm",
    "check_writable",
    "export_profile",
    "write_lensfun_xml",
]

DISTORTION_FITS = ("joint", "farthest")
"""The distortion fits :func:`export_profile` writes: one set of terms of the least
largest error over every exported distance, or the fit at one distance."""

_WIDE_OPEN_TOLERANCE = 0.01
"""An aperture this much faster than the traced wide-open f-number is exported at
wide open (a lens marked f/2.8 whose prescription traces at f/2.8003)."""


def calibration_sensor_mm(crop_factor: float, aspect_ratio: float = 1.5) -> tuple[float, float]:
    """(width, height) of lensfun's calibration sensor of a crop factor, mm."""
    diag = FULL_FRAME_DIAGONAL_MM / crop_factor
    short = diag / math.hypot(1.0, aspect_ratio)
    return aspect_ratio * short, short


@dataclass(frozen=True)
class LensfunExport:
    """A fitted lensfun profile of a prescription, ready to write.

    Attributes
    ----------
    lens_name : str
        camval's name of the prescription.
    maker, model, mount : str
    crop_factor, aspect_ratio : float
        Of the calibration sensor.
    focals_mm : tuple of float
        Nominal focal lengths the entries are written at (one prime: same terms).
    efl_mm : float
        Paraxial EFL (written as lensfun's real focal length).
    f_number_wide_open : float
    distortion : tuple of DistortionFit
        Each exported distance's own fit, nearest first.
    written_distortion : DistortionFit
        The terms written (lensfun's distortion has no distance). A one-distance fit:
        that distance's own fit. The joint fit: its terms, with the pinhole focal
        length and the mapping of ``distance_m`` (the distance the TCA is fitted at)
        and the residuals over every distance.
    distortion_fit : str
        ``"joint"`` or ``"farthest"`` (one distance: the farthest or the one asked for).
    distortion_residuals : tuple of DistortionResidual
        Per distance (nearest first), the written terms against that distance's mapping.
    tca : TcaFit
    vignetting : tuple of VignettingFit
        One per (aperture, distance).
    pixel_pitch_mm : float or None
        Pixel pitch the residuals are also given in, mm.
    """

    lens_name: str
    maker: str
    model: str
    mount: str
    crop_factor: float
    aspect_ratio: float
    focals_mm: tuple[float, ...]
    efl_mm: float
    f_number_wide_open: float
    distortion: tuple[DistortionFit, ...]
    written_distortion: DistortionFit
    distortion_fit: str
    distortion_residuals: tuple[DistortionResidual, ...]
    tca: TcaFit
    vignetting: tuple[VignettingFit, ...]
    pixel_pitch_mm: float | None = None

    @property
    def sensor_mm(self) -> tuple[float, float]:
        """Calibration sensor (width, height), mm."""
        return calibration_sensor_mm(self.crop_factor, self.aspect_ratio)

    @property
    def distortion_unit_mm(self) -> float:
        """Lensfun's distortion and TCA unit: half the shorter side, mm."""
        return 0.5 * self.sensor_mm[1]

    @property
    def vignetting_unit_mm(self) -> float:
        """Lensfun's vignetting unit: half the diagonal, mm."""
        return 0.5 * math.hypot(*self.sensor_mm)

    @property
    def distortion_residual_mm(self) -> tuple[float, ...]:
        """Per distance (nearest first), the largest written-ptlens residual, mm."""
        return tuple(r.max_mm for r in self.distortion_residuals)

    @property
    def max_distortion_residual_mm(self) -> float:
        """Largest written-ptlens residual over every exported distance, mm."""
        return max(self.distortion_residual_mm)

    @property
    def max_vignetting_residual(self) -> float:
        """Largest pa residual over every exported aperture and distance (RI)."""
        return max(v.residual for v in self.vignetting)

    def to_xml(self) -> str:
        """Return the lensfun database (version 1) text of this profile."""
        return lensfun_xml(self)


class _Names(NamedTuple):
    """lensfun's names of the exported lens (checked non-empty)."""

    maker: str
    model: str
    mount: str


@dataclass(frozen=True)
class _Grid:
    """The checked settings an export traces.

    Attributes
    ----------
    crop_factor : float
        Of the calibration sensor.
    apertures : tuple of float
        f-numbers as given.
    distances_m : tuple of float
        Focus distances, nearest first.
    focals_mm : tuple of float
        Nominal focal lengths the entries are written at, shortest first.
    traced_f_numbers : dict
        Per aperture, the f-number traced (wide open where the aperture rounds it).
    efl_mm, f_number_wide_open : float
        Of the prescription (paraxial, at its own focus).
    """

    crop_factor: float
    apertures: tuple[float, ...]
    distances_m: tuple[float, ...]
    focals_mm: tuple[float, ...]
    traced_f_numbers: dict[float, float]
    efl_mm: float
    f_number_wide_open: float


class _DistortionChoice(NamedTuple):
    """Which distortion fit is written, at which distance, and the pixel pitch of its residuals."""

    fit: str
    distance_m: float
    pixel_mm: float | None


def _check_list(
    name: str, values: Sequence[float], *, allow_inf: bool = False
) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if not out:
        raise LensfunError(f"{name}: give at least one value")
    for v in out:
        if not (v > 0 and (math.isfinite(v) or (allow_inf and v == math.inf))):
            raise LensfunError(
                f"{name}: {v:g} is not a positive {'distance' if allow_inf else 'number'}"
            )
    if len(set(out)) != len(out):
        raise LensfunError(f"{name}: a value is repeated")
    return out


def export_profile(
    lens: Prescription | str,
    crop_factor: float,
    apertures: Sequence[float],
    distances_m: Sequence[float],
    *,
    focals_mm: Sequence[float] | None = None,
    maker: str = "camval",
    model: str | None = None,
    mount: str = "Generic",
    red_nm: float = LAMBDA_C_NM,
    blue_nm: float = LAMBDA_F_NM,
    distortion_distance_m: float | None = None,
    distortion_fit: str | None = None,
    pixel_pitch_um: float | None = None,
    samples: int = 192,
    progress: bool = False,
) -> LensfunExport:
    """Fit a lensfun profile (ptlens, poly3 TCA, pa) to a prescription's real-ray truths.

    Parameters
    ----------
    lens : Prescription or str
        A prescription, or a shipped lens name or lens file (:func:`camval.optics.load_lens`).
    crop_factor : float
        Of the calibration sensor (aspect 3:2; 1 = 36 x 24 mm).
    apertures : sequence of float
        f-numbers of the vignetting entries (each no faster than wide open; up to
        1 % faster is taken as wide open, as a lens's marking rounds).
    distances_m : sequence of float
        Focus distances from the image plane, m (``inf`` allowed; written as 1000).
    focals_mm : sequence of float, optional
        Nominal focal lengths to write the entries at (default: the EFL to 0.1 mm).
    maker, model, mount : str
        lensfun's names (model default: ``"camval <lens name>"``).
    red_nm, blue_nm : float
        TCA wavelengths against the lens's reference (C and F lines by default).
    distortion_distance_m : float, optional
        Which exported distance's TCA fit is written (lensfun 0.3.4 keeps one per
        focal length), and the distance of a one-distance distortion fit (the
        reference of the joint one); default the farthest.
    distortion_fit : {"joint", "farthest"}, optional
        ``"joint"``: one set of ptlens terms of the least largest error (minimax) over
        every exported distance, axis to corner, each distance with its best pinhole
        focal length. ``"farthest"``: the fit at the farthest distance (or at
        ``distortion_distance_m``) only. Default: joint where more than one distance
        is exported and ``distortion_distance_m`` is not given.
    pixel_pitch_um : float, optional
        Pixel pitch, µm: the distortion residuals are also given in pixels.
    samples : int
        Pupil samples per axis of the relative-illumination integration.
    progress : bool
        Show a bar of the vignetting fits on stderr (on a terminal only).

    Raises
    ------
    LensfunError
        Bad lists or names, or a mapping the models cannot take.
    FocusError
        An aperture faster than wide open, or a distance closer than the lens focuses.
    """
    if isinstance(lens, str):
        from camval.optics import load_lens

        lens = load_lens(lens)
    names = _checked_names(maker, model, mount, lens.name)
    grid = _checked_grid(lens, crop_factor, apertures, distances_m, focals_mm)
    choice = _checked_distortion_choice(
        distortion_fit, distortion_distance_m, pixel_pitch_um, grid.distances_m
    )
    return _fit_profile(
        lens,
        grid,
        names,
        choice,
        red_nm=red_nm,
        blue_nm=blue_nm,
        samples=samples,
        progress=progress,
    )


def _checked_names(maker: str, model: str | None, mount: str, lens_name: str) -> _Names:
    """Check that lensfun's names are not blank; the model defaults to ``camval <lens>``."""
    for name, text in (("maker", maker), ("mount", mount), ("model", model or "x")):
        if not text.strip():
            raise LensfunError(f"{name}: give a non-empty name")
    return _Names(maker, model or f"camval {lens_name}", mount)


def _checked_grid(
    lens: Prescription,
    crop_factor: float,
    apertures: Sequence[float],
    distances_m: Sequence[float],
    focals_mm: Sequence[float] | None,
) -> _Grid:
    """Check the sensor, apertures, distances and focal lengths of an export.

    Every (aperture, distance) is checked against the lens (paraxially) here, before
    the long traces.

    Raises
    ------
    LensfunError
        A bad crop factor or list.
    FocusError
        An aperture faster than wide open, or a distance closer than the lens focuses.
    """
    if not (crop_factor > 0 and math.isfinite(crop_factor)):
        raise LensfunError(f"crop factor must be a positive number, got {crop_factor:g}")
    aps = _check_list("apertures", apertures)
    dists = tuple(sorted(_check_list("distances", distances_m, allow_inf=True)))
    par = paraxial_analysis(lens)
    foc = (
        (round(par.efl_mm, 1),)
        if focals_mm is None
        else tuple(sorted(_check_list("focals", focals_mm)))
    )
    wide = par.f_number_wide_open
    traced = {n: wide if wide * (1.0 - _WIDE_OPEN_TOLERANCE) <= n < wide else n for n in aps}
    for d in dists:
        for n in aps:
            paraxial_analysis(lens, f_number=traced[n], focus_mm=1000.0 * d)
    return _Grid(crop_factor, aps, dists, foc, traced, par.efl_mm, par.f_number_wide_open)


def _checked_distortion_choice(
    distortion_fit: str | None,
    distortion_distance_m: float | None,
    pixel_pitch_um: float | None,
    distances_m: tuple[float, ...],
) -> _DistortionChoice:
    """Check the distortion fit, its distance and the pixel pitch (see :func:`export_profile`)."""
    if distortion_fit is None:
        mode = "joint" if len(distances_m) > 1 and distortion_distance_m is None else "farthest"
    elif distortion_fit in DISTORTION_FITS:
        mode = distortion_fit
    else:
        raise LensfunError(
            f"distortion fit {distortion_fit!r} is not one of {', '.join(DISTORTION_FITS)}"
        )
    if pixel_pitch_um is not None and not (pixel_pitch_um > 0 and math.isfinite(pixel_pitch_um)):
        raise LensfunError(f"pixel pitch must be a positive number of um, got {pixel_pitch_um:g}")
    pixel_mm = None if pixel_pitch_um is None else 1e-3 * float(pixel_pitch_um)
    if distortion_distance_m is None:
        chosen = distances_m[-1]
    elif float(distortion_distance_m) in distances_m:
        chosen = float(distortion_distance_m)
    else:
        raise LensfunError(
            f"distortion distance {distortion_distance_m:g} m is not one of the exported "
            f"distances ({', '.join(distance_text(d) for d in distances_m)})"
        )
    return _DistortionChoice(mode, chosen, pixel_mm)


def _fit_profile(
    lens: Prescription,
    grid: _Grid,
    names: _Names,
    choice: _DistortionChoice,
    *,
    red_nm: float,
    blue_nm: float,
    samples: int,
    progress: bool,
) -> LensfunExport:
    """Fit distortion, TCA and vignetting over a checked grid (see :func:`export_profile`)."""
    w, h = calibration_sensor_mm(grid.crop_factor)
    unit = 0.5 * h
    half_diag = 0.5 * math.hypot(w, h)
    dists = grid.distances_m
    ref = dists.index(choice.distance_m)
    distortion = fit_distortions(
        lens, dists, ref, unit, half_diag, choice.pixel_mm, joint=choice.fit == "joint"
    )
    tca = fit_tca(lens, choice.distance_m, unit, half_diag, red_nm, blue_nm)
    vig = _fit_vignetting_grid(lens, grid, half_diag, samples, progress)
    return LensfunExport(
        lens_name=lens.name,
        maker=names.maker,
        model=names.model,
        mount=names.mount,
        crop_factor=float(grid.crop_factor),
        aspect_ratio=1.5,
        focals_mm=grid.focals_mm,
        efl_mm=float(grid.efl_mm),
        f_number_wide_open=float(grid.f_number_wide_open),
        distortion=distortion.fits,
        written_distortion=distortion.written,
        distortion_fit=choice.fit,
        distortion_residuals=distortion.residuals,
        tca=tca,
        vignetting=vig,
        pixel_pitch_mm=choice.pixel_mm,
    )


def _fit_vignetting_grid(
    lens: Prescription, grid: _Grid, half_diag_mm: float, samples: int, progress: bool
) -> tuple[VignettingFit, ...]:
    """Fit ``pa`` at every (aperture, distance), f-numbers ascending, with a progress bar."""
    settings = [(n, d) for n in sorted(grid.apertures) for d in grid.distances_m]
    with progress_bar(len(settings), "fitting vignetting", enabled=progress, unit="fit") as bar:
        vig = []
        for n, d in settings:
            vig.append(fit_vignetting(lens, n, grid.traced_f_numbers[n], d, half_diag_mm, samples))
            bar.update(1)
    return tuple(vig)
