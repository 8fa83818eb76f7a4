"""Fused tracer: the cost of an aspheric surface against a spherical one (issue 14).

Usage: python benchmarks/asphere_speed.py [--rays N] [--repeat R]

Each aspheric lens is traced whole (axial and oblique collimated rays over its
entrance pupil, numba kernel, best of R) as designed and with every aspheric term
removed (the same vertex radii, so the same surfaces and nearly the same rays). The
difference is the extra cost of its aspheric surfaces; the spherical version's time
per surface is the cost of a sphere. Prints a Markdown table: time per ray and
surface, and the aspheric surface's speed as a fraction of a sphere's (the issue asks
for at least 0.5). The two versions are traced alternately (best of each), so that
both see the same quiet stretches of a shared machine.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from camval.optics import load_lens, paraxial_analysis
from camval.optics.lensfile import read_lens_toml
from camval.trace.fused import trace_rays_fused
from camval.trace.tracer import lens_geometry

ROOT = Path(__file__).resolve().parents[1]
LENSES = ["canon.rf50mm.f1.8.stm", "canon.rf16mm.f2.8.stm", ROOT / "tests/data/asphere_phone.toml"]


def _rays(p, par, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Collimated rays at fields up to 60 % of the design field, over the entrance pupil."""
    rng = np.random.default_rng(seed)
    semi = 0.5 * par.entrance_pupil.diameter_mm
    r = semi * np.sqrt(rng.random(n))
    phi = 2 * math.pi * rng.random(n)
    field = math.radians(0.6 * (p.half_field_deg or 10.0)) * rng.random(n)
    d = np.stack([np.sin(field), np.zeros(n), np.cos(field)], axis=-1)
    z0 = -5.0
    x = r * np.cos(phi) + (z0 - par.entrance_pupil_z_mm) * np.tan(field)
    o = np.stack([x, r * np.sin(phi), np.full(n, z0)], axis=-1)
    return o, d


MIN_SECONDS = 3.0  # alternate the two traces for at least this long


def _best_pair(g_a, g_b, o, d, lam: float, repeat: int) -> tuple[float, float]:
    """Best times of tracing with ``g_a`` and with ``g_b``, the two alternated.

    Alternating, at least ``repeat`` times and over MIN_SECONDS, lets both see the
    same quiet stretches of this shared machine (it slows by up to 30 % at times).
    """
    for g in (g_a, g_b):
        trace_rays_fused(g, o[:1000], d[:1000], wavelength_nm=lam)  # compile / load
    best = [math.inf, math.inf]
    start, runs = time.perf_counter(), 0
    while runs < repeat or time.perf_counter() - start < MIN_SECONDS:
        for i, g in enumerate((g_a, g_b)):
            t0 = time.perf_counter()
            trace_rays_fused(g, o, d, wavelength_nm=lam)
            best[i] = min(best[i], time.perf_counter() - t0)
        runs += 1
    return best[0], best[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rays", type=int, default=300_000)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    print(
        "| lens | surfaces (aspheric) | as designed ms | spheres only ms | sphere ns/ray | asphere ns/ray | asphere speed / sphere |"
    )
    print("|---|---|---|---|---|---|---|")
    for name in LENSES:
        p = read_lens_toml(name) if isinstance(name, Path) else load_lens(name)
        plain = replace(
            p,
            surfaces=tuple(replace(s, conic=0.0, asphere=(), asphere_r2=0.0) for s in p.surfaces),
        )
        par = paraxial_analysis(p)
        o, d = _rays(p, par, args.rays)
        lam = par.wavelength_nm
        t_asph, t_sph = _best_pair(
            lens_geometry(p, par),
            lens_geometry(plain, paraxial_analysis(plain)),
            o,
            d,
            lam,
            args.repeat,
        )
        count = len(p.surfaces)
        n_asph = sum(s.is_aspheric for s in p.surfaces)
        sphere = t_sph / count
        asphere = sphere + (t_asph - t_sph) / n_asph
        print(
            f"| {p.name} | {count} ({n_asph}) | {1e3 * t_asph:.1f} | {1e3 * t_sph:.1f} | "
            f"{1e9 * sphere / args.rays:.1f} | {1e9 * asphere / args.rays:.1f} | {sphere / asphere:.2f} |"
        )


if __name__ == "__main__":
    main()
