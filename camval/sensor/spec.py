"""The image sensor: geometry, conversion gain, noise, bit depth, mosaic, tone curve."""

from __future__ import annotations

import math
from dataclasses import dataclass

from camval.errors import CamvalError

__all__ = ["SensorError", "SensorModel"]


class SensorError(CamvalError, ValueError):
    """A sensor description that is not physical."""


@dataclass(frozen=True)
class SensorModel:
    """A linear image sensor.

    Attributes
    ----------
    width_px, height_px : int
    pixel_pitch_um : float
        Square pixels.
    quantum_efficiency : float
        Electrons per photon (at the reference wavelength).
    gain_e_per_dn : float
        Conversion gain, electrons per digital number.
    full_well_e : float
    read_noise_e : float
        Gaussian read noise, electrons RMS.
    black_level_dn : float
        Dark offset added to every pixel.
    bit_depth : int
    bayer : {"RGGB", "BGGR", "GRBG", "GBRG"} or None
        Colour filter array; ``bayer_qe`` scales the QE of its R, G, B sites.
    bayer_qe : tuple of 3 floats
        Relative response of R, G and B sites.
    tone_curve : {"linear", "srgb"}
        ``"srgb"`` encodes the output with the sRGB curve (not linear any more).
    """

    width_px: int = 1280
    height_px: int = 960
    pixel_pitch_um: float = 20.0
    quantum_efficiency: float = 0.6
    gain_e_per_dn: float = 2.0
    full_well_e: float = 100_000.0
    read_noise_e: float = 3.0
    black_level_dn: float = 64.0
    bit_depth: int = 16
    bayer: str | None = None
    bayer_qe: tuple[float, float, float] = (0.55, 1.0, 0.75)
    tone_curve: str = "linear"

    def __post_init__(self) -> None:
        if not (self.width_px > 0 and self.height_px > 0):
            raise SensorError(
                f"sensor size must be positive, got {self.width_px} x {self.height_px}"
            )
        if not (self.pixel_pitch_um > 0 and math.isfinite(self.pixel_pitch_um)):
            raise SensorError(f"pixel pitch must be > 0 um, got {self.pixel_pitch_um}")
        if not 1 <= self.bit_depth <= 16:
            raise SensorError(f"bit depth must be 1..16, got {self.bit_depth}")
        if not (0 < self.quantum_efficiency <= 1):
            raise SensorError(
                f"quantum efficiency must be in (0, 1], got {self.quantum_efficiency}"
            )
        if self.bayer not in (None, "RGGB", "BGGR", "GRBG", "GBRG"):
            raise SensorError(f"unknown Bayer pattern {self.bayer!r}; use RGGB, BGGR, GRBG or GBRG")
        if self.tone_curve not in ("linear", "srgb"):
            raise SensorError(f"tone curve must be 'linear' or 'srgb', got {self.tone_curve!r}")
        if self.black_level_dn >= self.white_level_dn:
            raise SensorError("black level must be below the white level")

    @property
    def pixel_pitch_mm(self) -> float:
        """Pixel pitch, mm."""
        return self.pixel_pitch_um / 1000.0

    @property
    def size_mm(self) -> tuple[float, float]:
        """Active area (width, height), mm."""
        return (self.width_px * self.pixel_pitch_mm, self.height_px * self.pixel_pitch_mm)

    @property
    def half_diagonal_mm(self) -> float:
        """Half the diagonal of the active area, mm."""
        return 0.5 * math.hypot(*self.size_mm)

    @property
    def white_level_dn(self) -> int:
        """Largest code value."""
        return 2**self.bit_depth - 1

    @property
    def saturation_e(self) -> float:
        """Signal at which the pixel saturates: the full well or the ADC's white level."""
        return min(
            self.full_well_e, (self.white_level_dn - self.black_level_dn) * self.gain_e_per_dn
        )

    @property
    def principal_point_px(self) -> tuple[float, float]:
        """Where the optical axis meets the sensor: the centre, pixel centres at integers."""
        return ((self.width_px - 1) / 2.0, (self.height_px - 1) / 2.0)
