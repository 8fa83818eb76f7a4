"""Radiometry of the exposure and the sensor's response (the lecture's model).

Film irradiance ``E_i`` comes from a lens model (``L x`` the mean sample weight,
which is ``L (π/4N²) cos⁴θ`` for the approximate models and the pupil integral for
the geometric one). The exposure is

    H = (τ E_i + E_f) η t

with transmittance τ (0.95 per glass-air surface by default, or Fresnel),
veiling flare ``E_f = E_i,mean · flare_fraction + flare_irradiance``, shutter
efficiency η and exposure time t (which a focal-plane shutter makes vary across
the frame). The sensor turns H into photons (at the reference wavelength),
electrons (QE, Bayer site response), adds photon shot noise, saturates at the
full well, adds read noise about the black level, and quantises to DN; only the
ADC clips the result, at 0 and the white level (dark pixels read below black).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from camval.errors import CamvalError
from camval.optics.prescription import Prescription
from camval.sensor.spec import SensorModel

__all__ = [
    "ExposureSettings",
    "FocalPlaneShutter",
    "LeafShutter",
    "expose",
    "fresnel_normal_transmittance",
    "photons_per_joule",
    "simple_transmittance",
]

PLANCK_J_S = 6.62607015e-34
LIGHT_M_S = 299_792_458.0


def photons_per_joule(wavelength_nm: float) -> float:
    """Photons per joule at a wavelength: ``λ / (h c)``."""
    return wavelength_nm * 1e-9 / (PLANCK_J_S * LIGHT_M_S)


def simple_transmittance(p: Prescription, per_surface: float = 0.95) -> float:
    """``τ = per_surface ** k`` with k the number of glass-air surfaces."""
    return per_surface**p.n_glass_air_surfaces


def fresnel_normal_transmittance(p: Prescription, wavelength_nm: float) -> float:
    """Return the uncoated Fresnel transmittance of the lens at normal incidence.

    The product of ``1 - ((n1 - n2) / (n1 + n2))²`` over every surface.
    """
    n = p.indices(wavelength_nm)
    t = 1.0
    for a, b in itertools.pairwise(n):
        t *= 1.0 - ((a - b) / (a + b)) ** 2
    return float(t)


@dataclass(frozen=True)
class LeafShutter:
    """A leaf shutter at the stop.

    The blades take ``opening_s`` to uncover the full stop and ``closing_s`` to
    cover it; a narrower stop is uncovered sooner, in proportion to its diameter.
    """

    opening_s: float = 0.001
    open_s: float = 0.01
    closing_s: float = 0.001

    def times(self, stop_fraction: float) -> tuple[float, float, float]:
        """``(t1, t2, t3)``: opening, fully open, closing at a stop diameter fraction."""
        t1 = self.opening_s * stop_fraction
        t3 = self.closing_s * stop_fraction
        # the rated time counts from half open to half closed
        t2 = self.open_s + (self.opening_s - t1) / 2 + (self.closing_s - t3) / 2
        return t1, t2, t3

    def efficiency(self, stop_fraction: float = 1.0) -> float:
        """``η = (t1/2 + t2 + t3/2) / (t1 + t2 + t3)``."""
        t1, t2, t3 = self.times(stop_fraction)
        return (t1 / 2 + t2 + t3 / 2) / (t1 + t2 + t3)

    def total_s(self, stop_fraction: float = 1.0) -> float:
        """``t1 + t2 + t3``."""
        return sum(self.times(stop_fraction))


@dataclass(frozen=True)
class FocalPlaneShutter:
    """A focal-plane shutter: a slit between two curtains crossing the frame top to bottom.

    Each row is exposed from the first curtain's passage to the second's; when the
    curtains travel at different speeds, the exposure time changes down the frame.
    """

    exposure_s: float = 0.01
    first_curtain_travel_s: float = 0.003
    second_curtain_travel_s: float = 0.003

    def row_exposure_s(self, rows: int) -> np.ndarray:
        """Exposure time of each row (top to bottom), shape (rows,)."""
        frac = (np.arange(rows) + 0.5) / rows
        return self.exposure_s + (self.second_curtain_travel_s - self.first_curtain_travel_s) * frac


@dataclass(frozen=True)
class ExposureSettings:
    """Everything between film irradiance and the sensor.

    Attributes
    ----------
    exposure_time_s : float or None
        Used unless a shutter model is given. None: automatic, so that the
        brightest 1 % of the image reaches ``auto_level`` of saturation.
    auto_level : float
        Target signal of the automatic exposure, a fraction of saturation (the
        full well, or the white level if the ADC clips first).
    transmittance : {"simple", "fresnel"} or float
        ``"simple"``: 0.95 per glass-air surface; ``"fresnel"``: uncoated Fresnel
        at each surface, per ray and angle-dependent with the geometric model, at
        normal incidence with the approximate ones; a number: that τ.
    flare_fraction : float
        Scene-dependent veiling flare, a fraction of the mean image irradiance.
    flare_irradiance_W_m2 : float
        A fixed flare irradiance.
    shutter : LeafShutter or FocalPlaneShutter or None
    """

    exposure_time_s: float | None = None
    auto_level: float = 0.7
    transmittance: str | float = "simple"
    flare_fraction: float = 0.0
    flare_irradiance_W_m2: float = 0.0
    shutter: LeafShutter | FocalPlaneShutter | None = None

    def tau(self, p: Prescription, wavelength_nm: float) -> float:
        """Return the transmittance τ of the lens."""
        if isinstance(self.transmittance, int | float):
            if not 0 < self.transmittance <= 1:
                raise CamvalError(f"transmittance must be in (0, 1], got {self.transmittance}")
            return float(self.transmittance)
        if self.transmittance == "simple":
            return simple_transmittance(p)
        if self.transmittance == "fresnel":
            return fresnel_normal_transmittance(p, wavelength_nm)
        raise CamvalError(
            f"transmittance must be 'simple', 'fresnel' or a number, got {self.transmittance!r}"
        )

    def time_map_s(self, rows: int, stop_fraction: float) -> np.ndarray:
        """Effective exposure ``η t`` per row, shape (rows, 1)."""
        if isinstance(self.shutter, LeafShutter):
            s = self.shutter
            t = np.full(rows, s.efficiency(stop_fraction) * s.total_s(stop_fraction))
        elif isinstance(self.shutter, FocalPlaneShutter):
            t = self.shutter.row_exposure_s(rows)
        else:
            if self.exposure_time_s is None:
                raise CamvalError("automatic exposure time not resolved; call resolve_auto() first")
            t = np.full(rows, self.exposure_time_s)
        return t[:, None]

    def resolve_auto(
        self, irradiance_W_m2: np.ndarray, sensor: SensorModel, *, tau: float, wavelength_nm: float
    ) -> ExposureSettings:
        """Return settings with the automatic exposure time fixed for this image."""
        if self.exposure_time_s is not None or self.shutter is not None:
            return self
        from dataclasses import replace

        bright = float(np.percentile(irradiance_W_m2, 99.0))
        if not bright > 0:
            raise CamvalError("the image is black: no automatic exposure possible")
        area_m2 = (sensor.pixel_pitch_mm * 1e-3) ** 2
        e_per_s = (
            (tau * bright) * area_m2 * photons_per_joule(wavelength_nm) * sensor.quantum_efficiency
        )
        return replace(self, exposure_time_s=self.auto_level * sensor.saturation_e / e_per_s)


def _mosaic_gain(sensor: SensorModel) -> np.ndarray:
    """Relative response of each site of the 2 x 2 Bayer tile, shape (2, 2)."""
    if sensor.bayer is None:
        return np.ones((2, 2))
    qe = {"R": sensor.bayer_qe[0], "G": sensor.bayer_qe[1], "B": sensor.bayer_qe[2]}
    c = sensor.bayer
    return np.array([[qe[c[0]], qe[c[1]]], [qe[c[2]], qe[c[3]]]])


def expose(
    irradiance_W_m2: np.ndarray,
    sensor: SensorModel,
    settings: ExposureSettings,
    *,
    tau: float,
    wavelength_nm: float,
    stop_fraction: float = 1.0,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Turn scene irradiance on the film into digital numbers.

    Parameters
    ----------
    irradiance_W_m2 : ndarray of shape (H, W)
        ``E_i`` before transmittance and flare, W/m².
    sensor : SensorModel
    settings : ExposureSettings
    tau : float
        Lens transmittance.
    wavelength_nm : float
        For the photon count.
    stop_fraction : float
        Stop diameter over its maximum (leaf-shutter timing).
    rng : numpy Generator, optional
        Noise source; None renders without noise (the expected signal).

    Returns
    -------
    dn : ndarray of uint16, shape (H, W)
        Raw digital numbers (black level included), tone curve applied if set.
    electrons : ndarray of float64, shape (H, W)
        Expected electrons per pixel before noise and clipping.
    """
    e_i = np.asarray(irradiance_W_m2, dtype=float)
    if not np.all(np.isfinite(e_i)):
        raise CamvalError("irradiance has non-finite values; a lens model leaked a dead ray")
    h, w = e_i.shape
    flare = settings.flare_fraction * float(e_i.mean()) + settings.flare_irradiance_W_m2
    exposure_J_m2 = (tau * e_i + flare) * settings.time_map_s(h, stop_fraction)
    area_m2 = (sensor.pixel_pitch_mm * 1e-3) ** 2
    photons = exposure_J_m2 * area_m2 * photons_per_joule(wavelength_nm)
    gain = np.tile(_mosaic_gain(sensor), (math.ceil(h / 2), math.ceil(w / 2)))[:h, :w]
    electrons = photons * sensor.quantum_efficiency * gain
    # the photodiode saturates at its full well (charge, before the read-out chain)
    if rng is None:
        signal = np.minimum(electrons, sensor.full_well_e)
    else:
        signal = np.minimum(rng.poisson(electrons).astype(float), sensor.full_well_e)
        # read noise is added after the well and about the black level: dark pixels
        # read below it; only the ADC clips (at 0 and the white level, in DN, below)
        signal = signal + rng.normal(0.0, sensor.read_noise_e, electrons.shape)
    dn = signal / sensor.gain_e_per_dn + sensor.black_level_dn
    white = sensor.white_level_dn
    if sensor.tone_curve == "srgb":
        x = np.clip((dn - sensor.black_level_dn) / (white - sensor.black_level_dn), 0, 1)
        x = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
        dn = x * white
    return np.clip(np.rint(dn), 0, white).astype(np.uint16), electrons
