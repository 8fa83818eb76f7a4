"""A real lens's falloff against a file whose clear apertures are estimates: judged with their σ."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from camval.optics import load_lens
from camval.sensor.spec import SensorModel
from camval.trace.analysis import relative_illumination
from camval.trace.system import optical_system
from camval.validate.comparisons import falloff_comparison
from camval.validate.tolerances import DEFAULT_TOLERANCES

SENSOR = SensorModel(width_px=360, height_px=240, pixel_pitch_um=100.0)  # 36 x 24 mm


@dataclass
class _Truth:
    height_px: np.ndarray


@dataclass
class _Falloff:
    """A flat field's profile: the traced RI darkened by ``darker`` toward the corner."""

    ri_radius_px: np.ndarray
    ri: np.ndarray
    darker: float
    center_px: tuple = (179.5, 119.5)
    flare_offset: float | None = None

    @property
    def profile_radius_px(self):
        return list(self.ri_radius_px)

    def measured_falloff(self, r):
        ri = np.interp(r, self.ri_radius_px, self.ri)
        return ri - self.darker * (r / self.ri_radius_px[-1]) ** 2

    def falloff(self, r):
        return self.measured_falloff(r)

    def measured_falloff_sigma(self, r):
        return np.zeros_like(np.asarray(r, float))  # a noiseless profile


def test_estimated_apertures_make_a_wide_open_difference_inconclusive():
    system = optical_system(load_lens("canon.ef50mm.f1.8"), f_number=1.8)
    top_px = SENSOR.half_diagonal_mm / SENSOR.pixel_pitch_mm
    radii = np.linspace(0.0, top_px, 15)
    ri = relative_illumination(
        system, heights=15, max_height_mm=top_px * SENSOR.pixel_pitch_mm, samples=128
    ).relative_illumination
    tol = {k: v[0] for k, v in DEFAULT_TOLERANCES.items()}
    # 0.03 darker at the corner than the file's trace: 3x the 0.01 tolerance
    fall = _Falloff(radii, ri, 0.03)
    real, _ = falloff_comparison(system, _Truth(radii), SENSOR, fall, tol, 0, real_lens=True)
    assert real.sigma > 0.01 and real.verdict == "inconclusive", real.detail
    assert "estimates" in real.detail
    # the same difference from a render through the file itself (no estimate): a failure
    render, _ = falloff_comparison(system, _Truth(radii), SENSOR, fall, tol, 0)
    assert render.sigma == 0.0 and render.verdict == "fail"
    assert abs(real.value - render.value) < 1e-12
