"""Render time of a 1280 x 960 checkerboard view at 16 samples per pixel.

Usage: python benchmarks/render_speed.py [--spp 16] [--size 1280x960] [--lens dgauss.50mm]
       [--numpy] [--vs-trace] [--repeat R]

Times the film irradiance (sampling, rays, trace, target lookup) of one tilted
checkerboard view for each lens model, fused (numba, all cores) and numpy, and
prints rays per second. Noise, exposure and file writing are excluded.

``--vs-trace`` also times tracing as many rays alone, in one call of the fused
tracer (film points over the sensor toward points of the rear vertex plane, out to
the scene; the kernel is branch-free, so its time does not depend on how many pass),
best of R beside the geometric view's best of R: the issue-18 figure "a geometric
view at most 1.3x tracing its rays".
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from camval.models import make_model
from camval.optics import load_lens, paraxial_analysis
from camval.render.renderer import film_irradiance
from camval.scene.views import default_distance_mm
from camval.sensor.spec import SensorModel
from camval.targets.definitions import load_target
from camval.targets.poses import generate_poses


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--size", default="1280x960")
    ap.add_argument("--lens", default="dgauss.50mm")
    ap.add_argument("--numpy", action="store_true", help="also time the numpy path (slow)")
    ap.add_argument("--vs-trace", action="store_true", help="also time tracing the rays alone")
    ap.add_argument("--repeat", type=int, default=1, help="best of R (each timing)")
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    sensor = SensorModel(width_px=w, height_px=h)
    lens = load_lens(args.lens)
    board = load_target("checkerboard_9x6_20mm")
    par0 = paraxial_analysis(lens)
    distance = default_distance_mm(board, par0.f_eq_mm, sensor)
    par = paraxial_analysis(
        lens, focus_mm=distance + par0.image_plane_z_mm - par0.entrance_pupil_z_mm
    )
    pose = generate_poses(
        board,
        count=2,
        distance_mm=distance,
        f_eq_mm=par.f_eq_mm,
        sensor_size_mm=sensor.size_mm,
        seed=0,
    )[1]
    rays = w * h * args.spp
    print(
        f"{args.lens}, {w}x{h}, {args.spp} spp = {rays / 1e6:.1f} M rays; {os.cpu_count()} CPU cores"
    )
    print(f"{'model':10s} {'path':7s} {'seconds':>8s} {'M rays/s':>9s}")
    for kind in ("pinhole", "thin", "thick", "geometric"):
        m = make_model(
            kind, lens, focus_mm=par.focus_mm, max_film_radius_mm=sensor.half_diagonal_mm * 1.001
        )
        paths = [True, False] if args.numpy else [True]
        for fused in paths:
            film_irradiance(
                m,
                par,
                board,
                pose,
                SensorModel(width_px=32, height_px=24),
                spp=2,
                seed=0,
                fused=fused,
            )
            sec = _best(
                lambda m=m, fused=fused: film_irradiance(
                    m, par, board, pose, sensor, spp=args.spp, seed=0, fused=fused
                ),
                args.repeat,
            )
            print(
                f"{kind:10s} {'fused' if fused else 'numpy':7s} {sec:8.2f} {rays / sec / 1e6:9.1f}"
            )
    if args.vs_trace:
        from camval.trace.fused import trace_rays_fused
        from camval.trace.tracer import lens_geometry

        m = make_model(
            "geometric",
            lens,
            focus_mm=par.focus_mm,
            max_film_radius_mm=sensor.half_diagonal_mm * 1.001,
        )
        g = lens_geometry(lens, par)
        o, d = _film_rays(g, par, sensor, rays)
        # alternated, so that both see the same quiet stretches of a shared machine
        best = [math.inf, math.inf]
        for _ in range(max(1, args.repeat)):
            for i, fn in enumerate(
                (
                    lambda: film_irradiance(
                        m, par, board, pose, sensor, spp=args.spp, seed=0, fused=True
                    ),
                    lambda: trace_rays_fused(
                        g, o, d, wavelength_nm=par.wavelength_nm, toward="scene"
                    ),
                )
            ):
                best[i] = min(best[i], _best(fn, 1))
        print(
            f"geometric view {best[0]:.2f} s, tracing its {rays / 1e6:.1f} M rays in one call "
            f"{best[1]:.2f} s: {best[0] / best[1]:.2f}x (alternated, best of {args.repeat})"
        )


def _best(fn, repeat: int) -> float:
    """Best wall time of ``repeat`` calls, in seconds."""
    best = math.inf
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _film_rays(g, par, sensor: SensorModel, count: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` rays from film points over the sensor toward the rear vertex plane (seeded)."""
    rng = np.random.default_rng(0)
    w_mm, h_mm = sensor.size_mm
    film = (rng.random((count, 2)) - 0.5) * np.array([w_mm, h_mm])
    r = g.semi_diameter_mm[-1] * np.sqrt(rng.random(count))
    phi = 2 * math.pi * rng.random(count)
    d = np.empty((count, 3))
    d[:, 0] = r * np.cos(phi) - film[:, 0]
    d[:, 1] = r * np.sin(phi) - film[:, 1]
    d[:, 2] = g.vertex_z_mm[-1] - par.image_plane_z_mm
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.empty((count, 3))
    o[:, :2] = film
    o[:, 2] = par.image_plane_z_mm
    return o, d


if __name__ == "__main__":
    main()
