"""The flat-field profile's σ, held to the scatter of its errors over noise seeds.

A known falloff ``V(r) = 1 - 0.25 r² - 0.05 r⁴`` (r over half the diagonal) times
1000 DN, with independent Gaussian pixel noise of 20 DN, fitted over 30 seeds:
with a right σ the z-scores ``(profile - V) / σ`` of every annulus are N(0, 1),
and their RMS is 1 within a few per cent (about 1200 values, correlated within a
seed through the shared centre). The window [0.85, 1.15] misses a σ a fifth too
small or too large.
"""

from __future__ import annotations

import numpy as np

from camval.calibrate.vignetting import fit_vignetting

W, H = 640, 480
NORM = 0.5 * np.hypot(W, H)


def _true(r_px: np.ndarray) -> np.ndarray:
    r2 = (np.asarray(r_px) / NORM) ** 2
    return 1.0 - 0.25 * r2 - 0.05 * r2**2


def _flat(seed: int, noise_dn: float = 20.0) -> np.ndarray:
    ys, xs = np.mgrid[0:H, 0:W]
    r = np.hypot(xs - (W - 1) / 2, ys - (H - 1) / 2)
    return 1000.0 * _true(r) + np.random.default_rng(seed).normal(0.0, noise_dn, (H, W))


def test_profile_sigma_describes_the_scatter_over_noise_seeds() -> None:
    z = []
    for seed in range(30):
        fit = fit_vignetting([_flat(seed)])
        r = np.array(fit.profile_radius_px)
        sigma = np.array(fit.profile_sigma)
        assert len(sigma) == len(r) > 10 and np.all(sigma > 0)
        z.append((np.array(fit.profile_falloff) - _true(r)) / sigma)
    rms = float(np.sqrt(np.mean(np.concatenate(z) ** 2)))
    assert 0.85 <= rms <= 1.15, rms


def test_averaging_flats_narrows_the_profile() -> None:
    one = fit_vignetting([_flat(0)])
    four = fit_vignetting([_flat(s) for s in range(4)])
    ratio = np.median(
        np.array(four.profile_sigma)
        / np.interp(four.profile_radius_px, one.profile_radius_px, one.profile_sigma)
    )
    assert 0.4 <= ratio <= 0.6, ratio  # 1 / sqrt(4)
    assert four.measured_falloff_sigma(np.array([0.0]))[0] == 0.0  # 1 at the centre by definition
    assert np.isnan(four.measured_falloff_sigma(np.array([10 * NORM]))[0])
