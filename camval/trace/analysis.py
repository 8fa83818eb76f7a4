"""What real rays say about a lens: distortion, relative illumination, pupil shift.

These are the prescription-derived truths of DESIGN.md that calibration is
compared with. They use the real-ray tracer, never the renderer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camval.errors import CamvalError
from camval.optics.paraxial import ParaxialData
from camval.optics.prescription import Prescription
from camval.trace.chief import trace_chief_rays
from camval.trace.pupil import exit_pupil_bounds, rear_plane_rays, rear_plane_weight
from camval.trace.system import OpticalSystem, reachable_field_rad, system_of
from camval.trace.tracer import LensGeometry, lens_geometry, trace_rays

__all__ = [
    "DistortionCurve",
    "FieldError",
    "RelativeIllumination",
    "Spot",
    "aperture_sigma",
    "distortion_curve",
    "full_field_rad",
    "pupil_irradiance",
    "reachable_field_rad",
    "relative_illumination",
    "spot",
]


class FieldError(CamvalError, ValueError):
    """A field angle that no chief ray of the lens can reach."""


def full_field_rad(
    lens: Prescription | OpticalSystem,
    par: ParaxialData | None = None,
    geometry: LensGeometry | None = None,
) -> float:
    """Return the lens's full field (rad) at its setting.

    The design half field of the lens file (the field that fills the design image
    circle) where a chief ray reaches it; else, and for files without one, the
    widest field a chief ray reaches the image plane through the stop centre (the
    pbrt fisheye's clear apertures stop chief rays at about 74.7°, short of the
    design's 77.95°). ``full_field_rad(prescription, paraxial, geometry)``, the
    form before :class:`OpticalSystem`, still works.
    """
    if par is None:
        system = system_of(lens)
        p, limit = system.prescription, system.reachable_field_rad
    else:
        p = lens
        limit = reachable_field_rad(par, geometry or lens_geometry(p, par))
    if p.half_field_deg is not None:
        return min(math.radians(p.half_field_deg), limit)
    return limit


@dataclass(frozen=True)
class DistortionCurve:
    """Real chief-ray image height and distortion against field angle.

    Attributes
    ----------
    field_deg : ndarray of shape (F,)
    image_height_mm : ndarray of shape (F,)
        Real chief ray on the image plane (NaN where no chief ray exists).
    ideal_height_mm : ndarray of shape (F,)
        ``f_eq tan θ`` (rectilinear reference; NaN at and beyond 90°).
    distortion_pct : ndarray of shape (F,)
        ``100 (h_real - f_eq tan θ) / (f_eq tan θ)``; 0 on the axis.
    equidistant_height_mm, equidistant_distortion_pct : ndarray of shape (F,)
        The angle-based reference ``f_eq θ`` for fisheye lenses.
    entrance_pupil_z_mm : ndarray of shape (F,)
        Where the object-space chief ray crosses the axis (from the first vertex).
    f_eq_mm : float
    """

    field_deg: np.ndarray
    image_height_mm: np.ndarray
    ideal_height_mm: np.ndarray
    distortion_pct: np.ndarray
    equidistant_height_mm: np.ndarray
    equidistant_distortion_pct: np.ndarray
    entrance_pupil_z_mm: np.ndarray
    f_eq_mm: float


def distortion_curve(
    lens: Prescription | OpticalSystem,
    *,
    fields: int = 23,
    max_field_deg: float | None = None,
    field_deg: np.ndarray | None = None,
    focus_mm: float | None = None,
    wavelength_nm: float | None = None,
) -> DistortionCurve:
    """Distortion of the real chief ray against field, from the axis to the full field.

    Parameters
    ----------
    lens : Prescription or OpticalSystem
        A system keeps its setting where ``focus_mm`` or ``wavelength_nm`` is None.
    fields : int
        Number of evenly spaced fields from 0 to the full field.
    max_field_deg : float, optional
        Override the full field (the design half field, or the chief-ray limit).
    field_deg : ndarray, optional
        Explicit fields instead of ``fields``/``max_field_deg``.
    focus_mm, wavelength_nm : float, optional
        As in :func:`camval.optics.paraxial_analysis`.

    Raises
    ------
    FieldError
        If a requested field is beyond what any chief ray reaches.
    """
    system = system_of(lens, focus_mm=focus_mm, wavelength_nm=wavelength_nm)
    p, par, g = system.prescription, system.paraxial, system.geometry
    if field_deg is None:
        top = math.degrees(full_field_rad(system)) if max_field_deg is None else max_field_deg
        field_deg = np.linspace(0.0, top, fields)
    theta = np.radians(np.asarray(field_deg, dtype=float))
    chief = trace_chief_rays(g, par, theta)
    ep_z = np.where(theta == 0, par.entrance_pupil_z_mm, chief.entrance_pupil_z_mm)
    if not np.all(chief.found):
        bad = np.degrees(theta[~chief.found])
        limit = math.degrees(system.reachable_field_rad)
        raise FieldError(
            f"{p.name}: no chief ray reaches the image plane at field {bad[0]:.4g}° "
            f"(the chief rays of this lens reach at most about {limit:.4g}°); "
            "lower --max-field-deg"
        )
    h = chief.image_height_mm
    f = par.f_eq_mm
    rect = np.where(theta < math.pi / 2, f * np.tan(np.minimum(theta, 1.5)), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        dist = np.where(theta > 0, 100.0 * (h - rect) / rect, 0.0)
        equi = f * theta
        dist_eq = np.where(theta > 0, 100.0 * (h - equi) / equi, 0.0)
    return DistortionCurve(
        field_deg=np.degrees(theta),
        image_height_mm=h,
        ideal_height_mm=rect,
        distortion_pct=dist,
        equidistant_height_mm=equi,
        equidistant_distortion_pct=dist_eq,
        entrance_pupil_z_mm=ep_z,
        f_eq_mm=f,
    )


def pupil_irradiance(
    g: LensGeometry,
    par: ParaxialData,
    height_mm: np.ndarray,
    *,
    samples: int = 128,
    bounds_grid: int = 64,
    seed: int = 0,
    wavelength_nm: float | None = None,
) -> np.ndarray:
    """Irradiance per unit scene radiance at film points, by pupil integration.

    ``E / L = ∫ cos⁴θ / Δz² dA`` over the plane of the rear vertex (Δz from the
    film to that plane), counting the directions whose rays leave the front of the
    lens. The integration region is bounded per film point as pbrt does (a coarse
    grid over the rear element finds the box of rays that pass) and sampled by a
    jittered ``samples x samples`` grid (seeded).

    Parameters
    ----------
    height_mm : ndarray of shape (H,)
        Film points at radius ``h`` on the image plane.

    Returns
    -------
    ndarray of shape (H,)
        ``E / L`` in steradians (projected solid angle of the effective pupil).
    """
    rng = np.random.default_rng(seed)
    heights = np.asarray(height_mm, dtype=float)
    boxes = exit_pupil_bounds(g, par, heights, grid=bounds_grid, wavelength_nm=wavelength_nm)
    out = np.zeros(len(heights))
    for i, (h, (x0, x1, y0, y1)) in enumerate(zip(heights, boxes, strict=True)):
        if x1 <= x0:
            continue
        # Jittered samples inside the box; film point (h, 0) (the lens is symmetric)
        j = (np.arange(samples)[None, :] + rng.random((samples, samples))) / samples
        k = (np.arange(samples)[:, None] + rng.random((samples, samples))) / samples
        plane = np.stack([x0 + (x1 - x0) * j, y0 + (y1 - y0) * k], axis=-1)
        r, d = rear_plane_rays(g, par, np.array([h, 0.0]), plane, wavelength_nm=wavelength_nm)
        w = rear_plane_weight(g, par, (x1 - x0) * (y1 - y0), d)
        out[i] = np.mean(np.where(r.alive, w, 0.0))
    return out


@dataclass(frozen=True)
class RelativeIllumination:
    """Relative illumination against image height.

    Attributes
    ----------
    image_height_mm : ndarray of shape (H,)
    relative_illumination : ndarray of shape (H,)
        ``E(h) / E(0)`` by pupil integration (natural and mechanical vignetting).
    cos4 : ndarray of shape (H,)
        ``cos⁴θ'`` with θ' the angle from the exit-pupil centre to the film point.
    irradiance_per_radiance_sr : ndarray of shape (H,)
        ``E / L`` itself.
    """

    image_height_mm: np.ndarray
    relative_illumination: np.ndarray
    cos4: np.ndarray
    irradiance_per_radiance_sr: np.ndarray


def relative_illumination(
    lens: Prescription | OpticalSystem,
    *,
    heights: int = 21,
    max_height_mm: float | None = None,
    f_number: float | None = None,
    focus_mm: float | None = None,
    samples: int = 128,
    seed: int = 0,
) -> RelativeIllumination:
    """Relative illumination from the axis to the full-field image height.

    Parameters
    ----------
    lens : Prescription or OpticalSystem
        A system keeps its setting where ``f_number`` or ``focus_mm`` is None.
    heights : int
        Number of evenly spaced image heights.
    max_height_mm : float, optional
        Default: the real chief-ray image height at the full field.
    f_number, focus_mm : float, optional
        As in :func:`camval.optics.paraxial_analysis`.
    samples : int
        Pupil samples per axis for each image height.
    seed : int
        Seed of the jittered pupil sampling.
    """
    system = system_of(lens, f_number=f_number, focus_mm=focus_mm)
    p, par, g = system.prescription, system.paraxial, system.geometry
    if max_height_mm is None:
        theta = full_field_rad(system)
        max_height_mm = float(trace_chief_rays(g, par, np.array([theta])).image_height_mm[0])
        if not math.isfinite(max_height_mm):
            # without this, every height is NaN and the axis looks dark ("is the stop open?")
            raise FieldError(
                f"{p.name}: no chief ray reaches the image plane at the full field "
                f"{math.degrees(theta):.4g}° at this focus and f-number; pass max_height_mm"
            )
    h = np.linspace(0.0, max_height_mm, heights)
    e = pupil_irradiance(g, par, h, samples=samples, seed=seed)
    if e[0] <= 0:
        raise CamvalError(f"{p.name}: no ray reaches the axis of the image; is the stop open?")
    cos_t = (par.image_plane_z_mm - par.exit_pupil_z_mm) / np.hypot(
        h, par.image_plane_z_mm - par.exit_pupil_z_mm
    )
    return RelativeIllumination(h, e / e[0], cos_t**4, e)


@dataclass(frozen=True)
class Spot:
    """Where the light of one field lands, against its chief ray.

    Attributes
    ----------
    field_deg : float
    chief_height_mm : float
        Real chief ray on the image plane (y; x is 0 by symmetry).
    centroid_mm : tuple of float
        ``(x, y)`` centroid of the spot on the image plane.
    centroid_minus_chief_mm : float
        ``centroid_y - chief_height``: how far a centroid-based calibration
        target moves from the chief-ray mapping.
    rms_radius_mm : float
        RMS radius about the centroid.
    rays : int
        Rays that reached the image plane.
    lateral_colour_mm : float
        Chief-ray height at the F line (486.13 nm) minus the C line (656.27 nm).
    """

    field_deg: float
    chief_height_mm: float
    centroid_mm: tuple[float, float]
    centroid_minus_chief_mm: float
    rms_radius_mm: float
    rays: int
    lateral_colour_mm: float


def spot(
    lens: Prescription | OpticalSystem,
    field_deg: float,
    *,
    focus_mm: float | None = None,
    f_number: float | None = None,
    wavelength_nm: float | None = None,
    samples: int = 201,
) -> Spot:
    """Spot centroid and RMS radius of a field point, and its lateral colour.

    The pupil is filled by a ``samples x samples`` grid of equal-area points on the
    paraxial entrance-pupil plane, around the real chief ray's crossing and wide
    enough for the pupil's shift with field; the rays that pass every aperture
    form the spot.
    """
    from camval.optics.glass import LAMBDA_C_NM, LAMBDA_F_NM
    from camval.trace.chief import object_space_origin

    system = system_of(lens, focus_mm=focus_mm, f_number=f_number, wavelength_nm=wavelength_nm)
    p, par, g = system.prescription, system.paraxial, system.geometry
    theta = np.array([math.radians(field_deg)])
    chief = trace_chief_rays(g, par, theta)
    if not chief.found[0]:
        raise FieldError(f"{p.name}: no chief ray reaches the image plane at field {field_deg:g}°")
    # chief-ray crossing of the entrance-pupil plane
    o, d = chief.origin[0], chief.direction[0]
    z_ep = par.entrance_pupil_z_mm
    centre = o + d * (z_ep - o[2]) / d[2]
    half = 0.75 * par.entrance_pupil.diameter_mm + abs(centre[1])
    u = np.linspace(-half, half, samples)
    px, py = np.meshgrid(u, u + centre[1], indexing="xy")
    aim = np.stack([px, py, np.full_like(px, z_ep)], axis=-1).reshape(-1, 3)
    origin, direction = object_space_origin(par, theta[0], aim, lead_mm=2.0 * par.total_track_mm)
    r = trace_rays(
        g, origin, direction, wavelength_nm=par.wavelength_nm, to_z_mm=par.image_plane_z_mm
    )
    hit = r.origin[r.alive]
    if len(hit) == 0:
        raise FieldError(f"{p.name}: no ray of field {field_deg:g}° reaches the image plane")
    cx, cy = hit[:, 0].mean(), hit[:, 1].mean()
    rms = math.sqrt(np.mean((hit[:, 0] - cx) ** 2 + (hit[:, 1] - cy) ** 2))
    h_f = trace_chief_rays(g, par, theta, wavelength_nm=LAMBDA_F_NM).image_height_mm[0]
    h_c = trace_chief_rays(g, par, theta, wavelength_nm=LAMBDA_C_NM).image_height_mm[0]
    h = float(chief.image_height_mm[0])
    return Spot(
        field_deg=float(field_deg),
        chief_height_mm=h,
        centroid_mm=(float(cx), float(cy)),
        centroid_minus_chief_mm=float(cy - h),
        rms_radius_mm=rms,
        rays=len(hit),
        lateral_colour_mm=float(h_f - h_c),
    )


def aperture_sigma(
    lens: Prescription | OpticalSystem,
    *,
    heights: int = 21,
    max_height_mm: float | None = None,
    f_number: float | None = None,
    focus_mm: float | None = None,
    samples: int = 128,
    seed: int = 0,
    nominal: np.ndarray | None = None,
) -> np.ndarray:
    """1σ of the relative illumination that estimated clear apertures leave, shape (heights,).

    Where the lens file calls its clear apertures estimates
    (``Prescription.semi_diameter_rel_sigma`` δ > 0), the relative illumination is
    traced again with every aperture but the stop's narrowed by δ (the same
    pupil samples, so the sampling noise cancels); its difference from the nominal
    trace is the σ. Narrowed, not widened: the derived apertures pass the whole
    beam, so a real mount can only clip more of it. Zero where δ is 0. ``nominal``:
    the nominal trace's relative illumination at the same heights, samples and
    seed, where the caller has it already (it is not traced again).
    """
    from dataclasses import replace

    system = system_of(lens, f_number=f_number, focus_mm=focus_mm)
    p = system.prescription
    if p.semi_diameter_rel_sigma <= 0:
        return np.zeros(heights)
    narrow = 1.0 - p.semi_diameter_rel_sigma
    surfaces = tuple(
        s if s.is_stop else replace(s, semi_diameter_mm=s.semi_diameter_mm * narrow)
        for s in p.surfaces
    )
    narrowed = system_of(
        replace(p, surfaces=surfaces), f_number=system.f_number, focus_mm=system.focus_mm
    )
    kw = {"heights": heights, "max_height_mm": max_height_mm, "samples": samples, "seed": seed}
    if nominal is None:
        nominal = relative_illumination(system, **kw).relative_illumination
    return np.abs(relative_illumination(narrowed, **kw).relative_illumination - nominal)
