"""A bounds-free reference for film irradiance: count the directions that get out.

Film irradiance per unit scene radiance is the projected solid angle of the
directions from a film point whose rays leave the front of the lens:
``E / L = ∫ cosθ dω = ∫∫ d(l) d(m)`` over the direction cosines (l, m) of those
rays. This module integrates it on a regular grid of direction cosines wide
enough to hold the whole rear element as seen from the film point: no exit-pupil
bounds, no rear-plane parametrisation or ``cos⁴θ / Δz²`` weights, no jitter
(the camval models and analyses share those; this shares only the tracer, which
is tested against Optiland on its own).
"""

from __future__ import annotations

import numpy as np

from camval.optics import paraxial_analysis
from camval.optics.paraxial import ParaxialData
from camval.optics.prescription import Prescription
from camval.trace.fused import trace_rays_fused
from camval.trace.tracer import lens_geometry


def _rear_element_points(g) -> np.ndarray:
    """Points spread over the last surface's clear cap, shape (N, 3), mm."""
    c, semi, z_v = g.curvature_per_mm[-1], g.semi_diameter_mm[-1], g.vertex_z_mm[-1]
    r, phi = np.meshgrid(np.linspace(0.0, semi, 17), np.linspace(0.0, 2 * np.pi, 145))
    sag = c * r**2 / (1.0 + np.sqrt(1.0 - (c * r) ** 2))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z_v + sag], -1).reshape(-1, 3)


def brute_force_irradiance(
    p: Prescription, par: ParaxialData | None, heights_mm: np.ndarray, *, n: int = 600
) -> np.ndarray:
    """E/L (sr) at film points ``(h, 0)``, counted on an n x n grid of direction cosines.

    Parameters
    ----------
    p : Prescription
    par : ParaxialData or None
        The stop opening and focus (None: wide open at infinity).
    heights_mm : array of shape (K,)
        Film radii.
    n : int
        Grid points per axis over the box of directions that reach the rear element.

    Returns
    -------
    ndarray of shape (K,)
    """
    par = paraxial_analysis(p) if par is None else par
    g = lens_geometry(p, par)
    cap = _rear_element_points(g)
    toward_scene = np.sign(g.vertex_z_mm[-1] - par.image_plane_z_mm)
    out = []
    for h in np.atleast_1d(np.asarray(heights_mm, dtype=float)):
        film = np.array([h, 0.0, par.image_plane_z_mm])
        to_cap = cap - film
        to_cap /= np.linalg.norm(to_cap, axis=-1, keepdims=True)
        lo, hi = to_cap[:, :2].min(axis=0), to_cap[:, :2].max(axis=0)
        pad = 0.03 * (hi - lo)
        # a coarse pass over the whole rear element finds where the live rays are
        # (a small stop passes a small part of it), a fine pass counts them there
        alive, step, ll, mm = _count(g, par, film, lo - pad, hi + pad, 200, toward_scene)
        if not alive.any():
            out.append(0.0)
            continue
        lo = np.array([ll[alive].min(), mm[alive].min()]) - 2 * step
        hi = np.array([ll[alive].max(), mm[alive].max()]) + 2 * step
        alive, step, _, _ = _count(g, par, film, lo, hi, n, toward_scene)
        # the box must hold every ray that gets out: none may touch its border
        if alive[0].any() | alive[-1].any() | alive[:, 0].any() | alive[:, -1].any():
            raise AssertionError(f"the direction box at h = {h} mm cuts live rays")
        out.append(alive.sum() * step[0] * step[1])
    return np.array(out)


def _count(g, par, film, lo, hi, n, toward_scene):
    """Live rays on an n x n grid of direction cosines over the box [lo, hi]."""
    step = (hi - lo) / n
    ll, mm = np.meshgrid(
        lo[0] + (np.arange(n) + 0.5) * step[0], lo[1] + (np.arange(n) + 0.5) * step[1]
    )
    s2 = ll**2 + mm**2
    inside = s2 < 1.0
    d = np.stack([ll, mm, toward_scene * np.sqrt(np.where(inside, 1.0 - s2, 0.0))], -1)
    o = np.broadcast_to(film, d.shape)
    alive = trace_rays_fused(g, o, d, wavelength_nm=par.wavelength_nm, toward="scene").alive
    return alive & inside, step, ll, mm
