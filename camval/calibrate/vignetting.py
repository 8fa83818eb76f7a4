"""Vignetting falloff from flat-field images.

The falloff model is the one lens-correction profiles use,

    V(r) = 1 + k1 r² + k2 r⁴ + k3 r⁶,

with r the distance from a free centre (cx, cy), normalised by half the image
diagonal, and the image modelled as ``I = A V(r) + F``. A uniform offset F (veiling
flare) cannot be told apart from the falloff in a plain flat field (A V + F has one
degree of freedom too many), so F is estimated only where the capture holds a dark
reference (a black patch or an occluded region, as flare measurement does): its
mean signal is F, and the falloff is fitted to the rest. Otherwise ``flare_offset``
is None and the fit assumes F = 0. The fit is robust (soft-L1 loss) on the image
binned into blocks, per colour channel for a Bayer mosaic.

The polynomial is a correction format; it cannot follow every lens (a fisheye's
image circle cuts the light off within a few pixels). Each fit therefore also
measures the falloff without a model: the mean signal in thin annuli about the
fitted centre, normalised by its own extrapolation to the centre. That profile is
what a lens's relative illumination is compared with; the polynomial's departure
from it says how well the correction format represents this lens.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from camval.errors import CamvalError

__all__ = ["VignettingError", "VignettingResult", "fit_vignetting", "read_flat_field"]


class VignettingError(CamvalError, ValueError):
    """Flat fields that cannot be fitted (empty, saturated, mismatched sizes)."""


@dataclass(frozen=True)
class FlatField:
    """A flat-field capture ready for fitting: linear signal above black, and its mosaic."""

    signal: np.ndarray
    white_level: float
    pattern: np.ndarray | None
    name: str


def read_flat_field(path: str, *, black_level: float | None = None) -> FlatField:
    """Read a linear flat field: PNG/TIFF/npy (black level as given, default 0) or RAW.

    RAW files are read through rawpy: the visible raw data, the black level of each
    channel and the white level, with no automatic brightening or maximum
    adjustment; the CFA pattern comes along.
    """
    from pathlib import Path

    p = Path(path)
    if p.suffix.lower() in {".dng", ".cr2", ".cr3", ".nef", ".arw", ".orf", ".rw2", ".raf", ".pef"}:
        import rawpy

        with rawpy.imread(str(p)) as raw:
            data = raw.raw_image_visible.astype(np.float64)
            pattern = np.array(raw.raw_pattern)
            blacks = np.array(raw.black_level_per_channel, dtype=float)
            black = blacks[pattern] if pattern.shape == (2, 2) else np.full((2, 2), blacks[0])
            h, w = data.shape
            tile = np.tile(black, (math.ceil(h / 2), math.ceil(w / 2)))[:h, :w]
            return FlatField(
                data - tile, float(raw.white_level) - float(blacks.max()), pattern, p.name
            )
    from camval.detect.checkerboard import load_image

    img = load_image(p).astype(np.float64)
    white = float(np.iinfo(np.uint16).max if img.max() > 255 else 255)
    b = 0.0 if black_level is None else black_level
    return FlatField(img - b, white - b, None, p.name)


@dataclass(frozen=True)
class VignettingResult:
    """A fitted falloff.

    Attributes
    ----------
    center_px : tuple of float
        Centre of the falloff (pixel centres at integers).
    coefficients : tuple of float
        ``(k1, k2, k3)`` with r normalised by ``radius_norm_px``.
    radius_norm_px : float
        Half the image diagonal.
    flare_offset : float or None
        Uniform offset F from a dark reference, in the input's units above black;
        None where the data cannot give it.
    amplitude : float
        A (signal at the centre without flare).
    rms_residual : float
        RMS of the fit residual relative to A.
    profile_radius_px, profile_falloff : tuple of float
        The measured radial profile: median radius and mean signal (flare removed,
        over its extrapolation to the centre) of each annulus about the centre.
    profile_sigma : tuple of float
        The noise's σ of each ``profile_falloff`` value (its pixels' scatter, the
        centre's included).
    channels : dict of str to VignettingResult
        Per colour channel for a Bayer mosaic (empty otherwise).
    note : str
    """

    center_px: tuple[float, float]
    coefficients: tuple[float, float, float]
    radius_norm_px: float
    flare_offset: float | None
    amplitude: float
    rms_residual: float
    profile_radius_px: tuple[float, ...] = ()
    profile_falloff: tuple[float, ...] = ()
    channels: dict[str, VignettingResult] = field(default_factory=dict)
    note: str = ""
    profile_sigma: tuple[float, ...] = ()

    def measured_falloff(self, radius_px: np.ndarray) -> np.ndarray:
        """Interpolate the measured profile at radii in pixels (NaN beyond the measured range)."""
        # the profile is 1 at the centre by its normalisation
        return self._profile_at(radius_px, self.profile_falloff, 1.0)

    def measured_falloff_sigma(self, radius_px: np.ndarray) -> np.ndarray:
        """Interpolate the profile's noise σ at radii in pixels (0 at the centre, NaN beyond)."""
        return self._profile_at(radius_px, self.profile_sigma, 0.0)

    def _profile_at(
        self, radius_px: np.ndarray, values: tuple[float, ...], at_centre: float
    ) -> np.ndarray:
        """Interpolate per-annulus ``values`` (``at_centre`` at r = 0) at radii in pixels."""
        r = np.asarray(radius_px, dtype=float)
        if not values:
            return np.full(r.shape, np.nan)
        pr = np.r_[0.0, self.profile_radius_px]
        pv = np.r_[at_centre, values]
        return np.where((r >= 0) & (r <= pr[-1]), np.interp(r, pr, pv), np.nan)

    def falloff(self, radius_px: np.ndarray) -> np.ndarray:
        """``V(r)`` at radii in pixels."""
        r2 = (np.asarray(radius_px, dtype=float) / self.radius_norm_px) ** 2
        k1, k2, k3 = self.coefficients
        return 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3

    def as_dict(self, samples: int = 21) -> dict[str, Any]:
        """Return the ``camval vignetting --json`` document."""
        rmax = self.radius_norm_px
        radii = np.linspace(0, rmax, samples)
        doc: dict[str, Any] = {
            "center_px": list(self.center_px),
            "coefficients": list(self.coefficients),
            "radius_norm_px": self.radius_norm_px,
            "flare_offset": self.flare_offset,
            "amplitude": self.amplitude,
            "rms_residual": self.rms_residual,
            "profile": {
                "radius_px": list(self.profile_radius_px),
                "falloff": list(self.profile_falloff),
                "sigma": list(self.profile_sigma),
            },
            "samples": [
                {"radius_px": float(r), "falloff": float(f)}
                for r, f in zip(radii, self.falloff(radii), strict=True)
            ],
            "note": self.note,
        }
        if self.channels:
            doc["channels"] = {k: v.as_dict(samples) for k, v in self.channels.items()}
        return doc


def _bin(
    a: np.ndarray, mask: np.ndarray, block: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    h, w = a.shape
    hb, wb = h // block, w // block
    a = a[: hb * block, : wb * block].reshape(hb, block, wb, block)
    m = mask[: hb * block, : wb * block].reshape(hb, block, wb, block)
    count = m.sum(axis=(1, 3))
    mean = np.where(count > 0, (a * m).sum(axis=(1, 3)) / np.maximum(count, 1), np.nan)
    ys = (np.arange(hb) * block + (block - 1) / 2.0)[:, None] * np.ones((1, wb))
    xs = (np.arange(wb) * block + (block - 1) / 2.0)[None, :] * np.ones((hb, 1))
    full = count >= block * block // 2
    return xs[full], ys[full], mean[full], count[full]


def _fit_plane(
    signal: np.ndarray,
    step: int,
    offset: tuple[int, int],
    full_size: tuple[int, int],
    dark: np.ndarray | None,
    block: int,
) -> VignettingResult:
    from scipy.optimize import least_squares

    h_full, w_full = full_size
    valid = np.isfinite(signal)
    flare = None
    note = "no dark reference in the capture: the flare offset cannot be told apart from the falloff, F = 0 assumed"
    if dark is not None and dark.any():
        flare = float(np.median(signal[dark & valid]))
        note = f"flare offset from {int(dark.sum())} dark-reference pixels"
        valid = valid & ~dark
    xs, ys, vals, _ = _bin(np.where(valid, signal, 0.0), valid, block)
    # binned coordinates back to full-image pixels
    xs = xs * step + offset[1]
    ys = ys * step + offset[0]
    f0 = 0.0 if flare is None else flare
    norm = 0.5 * math.hypot(w_full, h_full)
    a0 = float(np.percentile(vals, 99)) - f0
    if not a0 > 0:
        raise VignettingError("the flat field has no signal above the black level (and flare)")
    p0 = np.array([a0, (w_full - 1) / 2, (h_full - 1) / 2, 0.0, 0.0, 0.0])

    def resid(p: np.ndarray) -> np.ndarray:
        r2 = ((xs - p[1]) ** 2 + (ys - p[2]) ** 2) / norm**2
        model = p[0] * (1 + p[3] * r2 + p[4] * r2**2 + p[5] * r2**3) + f0
        return (model - vals) / a0

    sol = least_squares(
        resid, p0, loss="soft_l1", f_scale=0.01, x_scale=np.array([a0, norm, norm, 1, 1, 1])
    )
    a, cx, cy, k1, k2, k3 = sol.x
    rms = float(np.sqrt(np.mean(resid(sol.x) ** 2)) * a0 / a)
    pr, pf, ps = _radial_profile(signal - f0, valid, step, offset, (cx, cy), norm)
    return VignettingResult(
        (float(cx), float(cy)),
        (float(k1), float(k2), float(k3)),
        norm,
        flare,
        float(a),
        rms,
        tuple(pr),
        tuple(pf),
        profile_sigma=tuple(ps),
        note=note,
    )


def _radial_profile(
    signal: np.ndarray,
    valid: np.ndarray,
    step: int,
    offset: tuple[int, int],
    center_px: tuple[float, float],
    norm_px: float,
    width_px: float = 4.0,
    min_pixels: int = 2000,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean signal in annuli about the centre, over its value at the centre, and its σ.

    Annuli are ``width_px`` wide, merged outward until each holds ``min_pixels``.
    The mean, not the median: a rendered flat field's per-pixel noise (a few
    aperture samples per pixel, some stopped) is discrete and skewed, and its median
    is biased by several per cent.

    The centre value comes from a fit quadratic in r² to the annuli within 30 % of
    ``norm_px``, weighted by their pixel counts (the innermost annuli hold too few
    pixels to stand alone).

    The σ of each normalised value is the noise's: each annulus mean's standard
    error (the scatter of its pixels over the root of their count, pixel noise
    being independent from pixel to pixel), carried with the centre's through the
    ratio (the centre is a linear combination of the inner annuli, so its error
    and theirs are correlated and counted so).
    """
    h, w = signal.shape
    ys = np.arange(h)[:, None] * step + offset[0]
    xs = np.arange(w)[None, :] * step + offset[1]
    r = np.hypot(xs - center_px[0], ys - center_px[1])[valid]
    v = signal[valid]
    idx = np.floor(r / width_px).astype(np.int64)
    order = np.argsort(idx, kind="stable")
    idx, r, v = idx[order], r[order], v[order]
    ends = np.r_[np.flatnonzero(np.diff(idx) > 0) + 1, len(idx)]
    rad, val, n, se = [], [], [], []
    a = 0
    for b in ends:
        # thin annuli, merged outward until each holds enough pixels for a mean
        # good to a few 1e-3 (the frame's corners hold few pixels per annulus)
        if b - a >= min_pixels or (b == len(idx) and b - a >= min_pixels // 4):
            rad.append(float(np.median(r[a:b])))
            val.append(float(np.mean(v[a:b])))
            n.append(b - a)
            se.append(float(np.std(v[a:b], ddof=1) / math.sqrt(b - a)))
            a = b
    rad_a, val_a, n_a, se_a = np.array(rad), np.array(val), np.array(n, float), np.array(se)
    inner = rad_a <= 0.3 * norm_px
    if inner.sum() < 4:
        return np.array([]), np.array([]), np.array([])
    # quadratic in r², each annulus weighted by its pixel count (1 / its noise):
    # the centre is c · val over the inner annuli
    X = np.vander(rad_a[inner] ** 2, 3)
    wx = X * n_a[inner, None]
    c = np.zeros(len(rad_a))
    c[inner] = (np.linalg.solve(X.T @ wx, wx.T))[-1]
    centre = float(c @ val_a)
    if not centre > 0:
        return np.array([]), np.array([]), np.array([])
    p = val_a / centre
    var_c = float(np.sum((c * se_a) ** 2))
    var_p = (se_a**2 + p**2 * var_c - 2 * p * c * se_a**2) / centre**2
    return rad_a, p, np.sqrt(np.clip(var_p, 0.0, None))


def fit_vignetting(
    flats: list[FlatField] | list[np.ndarray],
    *,
    dark_mask: np.ndarray | None = None,
    auto_dark: bool = True,
    block: int = 8,
) -> VignettingResult:
    """Fit the falloff to one or more flat fields (averaged).

    Parameters
    ----------
    flats : list of FlatField or of ndarray of shape (H, W)
        Linear signal above black. Arrays are taken as monochrome.
    dark_mask : ndarray of bool, shape (H, W), optional
        Pixels of a dark reference (black patch, occluded region).
    auto_dark : bool
        Without ``dark_mask``, look for a dark reference: a compact region below
        5 % of the bright level.
    block : int
        Binning block for the fit, pixels.

    Raises
    ------
    VignettingError
        No images, images of different sizes, no signal.
    """
    if not flats:
        raise VignettingError("no flat-field images given")
    items = [
        f if isinstance(f, FlatField) else FlatField(np.asarray(f, float), float("inf"), None, "")
        for f in flats
    ]
    shape = items[0].signal.shape
    if any(f.signal.shape != shape for f in items):
        raise VignettingError(
            "flat-field images differ in size: "
            + ", ".join(f"{f.name} {f.signal.shape}" for f in items)
        )
    signal = np.mean([f.signal for f in items], axis=0)
    white = min(f.white_level for f in items)
    saturated = signal >= 0.98 * white if math.isfinite(white) else np.zeros(shape, bool)
    signal = np.where(saturated, np.nan, signal)
    if dark_mask is None and auto_dark:
        bright = np.nanpercentile(signal, 95)
        candidate = signal < 0.05 * bright
        # a real dark reference is a sizeable patch, not a few noisy pixels or black borders
        dark_mask = candidate if candidate.sum() > 0.001 * signal.size else None
    pattern = items[0].pattern
    if pattern is None:
        return _fit_plane(signal, 1, (0, 0), shape, dark_mask, block)
    names = {0: "R", 1: "G", 2: "B", 3: "G2"}
    channels = {}
    for dy in range(2):
        for dx in range(2):
            sub = signal[dy::2, dx::2]
            dm = None if dark_mask is None else dark_mask[dy::2, dx::2]
            key = names.get(int(pattern[dy, dx]), str(pattern[dy, dx]))
            if key in channels:
                key += "2"
            channels[key] = _fit_plane(sub, 2, (dy, dx), shape, dm, max(1, block // 2))
    g = channels.get("G") or next(iter(channels.values()))
    return VignettingResult(
        g.center_px,
        g.coefficients,
        g.radius_norm_px,
        g.flare_offset,
        g.amplitude,
        g.rms_residual,
        g.profile_radius_px,
        g.profile_falloff,
        channels,
        profile_sigma=g.profile_sigma,
        note=f"Bayer mosaic: green channel shown; {g.note}",
    )
