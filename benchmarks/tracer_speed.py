"""Ray-surface intersections per second through the 50 mm double-Gauss.

Usage: python benchmarks/tracer_speed.py [--rays N] [--repeat R] [--threads T]

The fused kernel is timed on one thread and on all of numba's threads
(``NUMBA_NUM_THREADS``, default: every core); ``--threads`` sets torch's.

Traces N parallel-ish rays from object space to the image plane (11 surfaces, the
stop included) with each backend and prints a table. One thread by default, as the
issue asks for per-core figures. Optiland's real-ray trace of the same lens runs
beside it when optiland is importable (it is not a camval dependency).
"""

from __future__ import annotations

import argparse
import contextlib
import time

import numpy as np

from camval.optics import load_lens, paraxial_analysis
from camval.trace.tracer import lens_geometry, trace_rays

LAM = 587.5618


def rays(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    # rays that mostly pass: the figure counts the intersections actually computed
    o = np.stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), np.full(n, -5.0)], -1)
    th = rng.uniform(-0.15, 0.15, (n, 2))
    d = np.stack([np.sin(th[:, 0]), np.sin(th[:, 1]), np.ones(n)], -1)
    return o, d / np.linalg.norm(d, axis=-1, keepdims=True)


MIN_SECONDS = 3.0  # keep repeating a fast backend until this much time has passed


def best_of(fn, repeat: int) -> float:
    """Best of at least ``repeat`` timed calls, repeated over at least MIN_SECONDS.

    This shared machine slows down by up to 30 % for seconds at a time; a fast
    backend's few repeats can fall in such a stretch while a slow one's span it,
    which skews their ratio. Repeating every backend over the same minimum time
    compares their best (quiet) figures.
    """
    fn()  # warm up (compilation, caches)
    times = []
    start = time.perf_counter()
    while len(times) < repeat or time.perf_counter() - start < MIN_SECONDS:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rays", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    p = load_lens("dgauss.50mm")
    par = paraxial_analysis(p)
    g = lens_geometry(p, par)
    surfaces = len(p.surfaces)
    o, d = rays(args.rays, np.random.default_rng(0))
    results = []
    ref = trace_rays(g, o, d, wavelength_nm=LAM)
    # intersections computed: every surface for live rays, up to the fatal one for dead rays
    work = int(np.where(ref.alive, surfaces, ref.surface.astype(int) + 1).sum())
    print(
        f"live rays {ref.alive.mean():.1%}, intersections {work} ({work / args.rays:.2f} per ray)"
    )

    def record(name: str, seconds: float) -> None:
        results.append((name, seconds, work / seconds / 1e6))

    record(
        "numpy float64",
        best_of(
            lambda: trace_rays(g, o, d, wavelength_nm=LAM, to_z_mm=par.image_plane_z_mm),
            args.repeat,
        ),
    )
    o32, d32 = o.astype(np.float32), d.astype(np.float32)
    record(
        "numpy float32",
        best_of(
            lambda: trace_rays(g, o32, d32, wavelength_nm=LAM, to_z_mm=par.image_plane_z_mm),
            args.repeat,
        ),
    )
    try:
        import torch

        torch.set_num_threads(args.threads)
        for dtype in (torch.float64, torch.float32):
            to, td = torch.from_numpy(o).to(dtype), torch.from_numpy(d).to(dtype)
            record(
                f"torch CPU {str(dtype)[6:]}",
                best_of(
                    lambda to=to, td=td: trace_rays(
                        g, to, td, wavelength_nm=LAM, to_z_mm=par.image_plane_z_mm
                    ),
                    args.repeat,
                ),
            )
    except ImportError:
        pass
    try:
        from camval.trace.fused import fused_available, trace_rays_fused

        if fused_available():
            import numba

            # one thread, then every thread numba has: the scaling over cores
            for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
                numba.set_num_threads(threads)
                record(
                    f"fused (numba) float64, {threads} thread{'s' if threads > 1 else ''}",
                    best_of(
                        lambda: trace_rays_fused(
                            g, o, d, wavelength_nm=LAM, to_z_mm=par.image_plane_z_mm
                        ),
                        args.repeat,
                    ),
                )
    except ImportError:
        pass
    with contextlib.suppress(ImportError):  # optiland is optional, outside camval
        results.append(optiland_row(args.rays, surfaces, args.repeat))
    print(
        f"{args.rays} rays x {surfaces} surfaces, best of {args.repeat}, {args.threads} thread(s)"
    )
    print(f"{'backend':28s} {'seconds':>9s} {'M ray-surfaces/s':>17s}")
    for name, sec, rate in results:
        print(f"{name:28s} {sec:9.4f} {rate:17.1f}")


def optiland_row(n: int, surfaces: int, repeat: int):
    import sys
    from importlib.metadata import version
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from reference_paraxial import LENSES, build, rows

    lens = build(rows(LENSES / "dgauss.50mm.dat"))
    lens.fields.add(y=10.0)
    lens.updater.image_solve()
    side = int(np.sqrt(n * 4 / np.pi))  # a square grid cut to the pupil circle

    def run():
        return lens.trace(Hx=0, Hy=0.5, wavelength=0.5875618, num_rays=side, distribution="uniform")

    count = np.asarray(run().x).size
    sec = best_of(run, repeat)
    return (f"optiland {version('optiland')} (numpy)", sec, count * surfaces / sec / 1e6)


if __name__ == "__main__":
    main()
