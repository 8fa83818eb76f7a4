"""The fidelity ladder: time against error of every rung, for the shipped lenses.

Usage::

    python benchmarks/ladder.py [--lenses dgauss.50mm wide.22mm telephoto.250mm fisheye.10mm]
        [--size 640x480] [--pixel-um 40] [--poses 4] [--validate | --validate-only | --auto-only]
        [--models RUNG ...] [--out benchmarks/results]

For each lens: a calibration-like scene (board views at the default distance, f/8,
focus on the boards; the 60 mm board for a lens that needs an angle-based model)
and a flat field. The reference is the geometric model at 256 samples per pixel.
For each rung of the ladder, each sample count and each backend:

* ``render_s``: film irradiance of the board views (model built beforehand;
  ``setup_s`` is the build: bounds and mapping tables); on the fused path the best
  of three runs;
* ``corner_max_px`` / ``corner_rms_px``: detected corners (``cornerSubPix``)
  against those in the reference images;
* ``ri_max_pct``: the flat field's measured radial profile against the reference's,
  max |difference| in per cent of the centre signal.

``--validate`` (or ``--validate-only``, which keeps the renders of an existing
``ladder.json``) also runs the full validate pipeline with each rung (10 views, 16
spp, the same sensor) and records the calibrated fx error and the distortion
mapping difference against the prescription, and the time.

Then ``--model auto`` is asked for 0.5, 1 and 2 px at 16 and 64 samples per pixel:
the rung and samples it chose (its sampling noise piloted), its render checked
against the spectral trace at 256 samples (the chooser's truth is the
polychromatic image) and the monochrome one, the chooser's own time, and the
speed-up over the geometric rung. ``--auto-only`` redoes just that part and keeps
the rest of an existing ``ladder.json``.

``--models RUNG...`` re-measures only those rungs (and the auto choices) and
replaces their rows in an existing ``ladder.json``.

Writes ``ladder.json``, ``ladder.md`` (tables) and ``ladder_pareto.png`` into
``--out`` and prints the tables.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from camval.calibrate.vignetting import fit_vignetting
from camval.detect.checkerboard import detect_checkerboard
from camval.errors import CamvalError
from camval.models import LADDER, make_model
from camval.optics import load_lens, paraxial_analysis
from camval.render.renderer import film_irradiance
from camval.scene.auto import choose_model
from camval.scene.views import board_poses, default_distance_mm, focus_for_distance
from camval.sensor.exposure import ExposureSettings, expose
from camval.sensor.spec import SensorModel
from camval.targets.definitions import load_target
from camval.trace.mapping import lens_truth, needs_angle_model
from camval.trace.system import from_paraxial

REFERENCE_SPP = 256
SAMPLE_COUNTS = (4, 16, 64)


def _scene(name: str, sensor: SensorModel, count: int):
    p = load_lens(name)
    par0 = paraxial_analysis(p, f_number=8.0)
    wide, _ = needs_angle_model(lens_truth(from_paraxial(p, par0), sensor), sensor)
    board = load_target("checkerboard_9x6_60mm" if wide else "checkerboard_9x6_20mm")
    distance = default_distance_mm(board, par0.f_eq_mm, sensor) * (3.0 if wide else 1.0)
    par = paraxial_analysis(p, f_number=8.0, focus_mm=focus_for_distance(p, distance, f_number=8.0))
    poses = board_poses(
        from_paraxial(p, par), board, sensor, count=count, distance_mm=distance, seed=11
    )
    return p, par, board, poses


def _render(model, par, target, poses, sensor, spp, repeats=1, **kw):
    """Return irradiance images and the seconds they took (the best of ``repeats``)."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        images = [
            film_irradiance(model, par, target, pose, sensor, spp=spp, seed=100 + k, **kw)
            for k, pose in enumerate(poses)
        ]
        best = min(best, time.perf_counter() - t0)
    return images, best


def _corners(images, board, sensor) -> list[np.ndarray | None]:
    """Detected corners of noiseless exposures (one exposure for the set)."""
    exposure = ExposureSettings().resolve_auto(images[0], sensor, tau=1.0, wavelength_nm=587.6)
    out = []
    for e in images:
        dn, _ = expose(e, sensor, exposure, tau=1.0, wavelength_nm=587.6, rng=None)
        d = detect_checkerboard(dn, board.inner_corners, method="subpix")
        out.append(d.corners_px if d.found else None)
    return out


def _profile(image: np.ndarray, radii: np.ndarray) -> np.ndarray:
    return fit_vignetting([image], auto_dark=False).measured_falloff(radii)


def _corner_error(got, ref) -> tuple[float, float, int]:
    diffs = [
        np.hypot(*(g - r).T)
        for g, r in zip(got, ref, strict=True)
        if g is not None and r is not None
    ]
    if not diffs:
        return math.nan, math.nan, 0
    d = np.concatenate(diffs)
    return float(d.max()), float(np.sqrt(np.mean(d**2))), len(diffs)


def _backends(spp: int) -> list[dict]:
    out = [{"backend": "fused-numba", "dtype": "float64", "kw": {}}]
    if spp == 16:
        out.append({"backend": "numpy", "dtype": "float64", "kw": {"fused": False}})
        try:
            import torch

            out.append({"backend": "torch-cpu", "dtype": "float64", "kw": {"device": "cpu"}})
            out.append(
                {
                    "backend": "torch-cpu",
                    "dtype": "float32",
                    "kw": {"device": "cpu", "dtype": "float32"},
                }
            )
            if torch.cuda.is_available():
                for dt in ("float64", "float32"):
                    out.append(
                        {"backend": "cuda", "dtype": dt, "kw": {"device": "cuda", "dtype": dt}}
                    )
        except ImportError:
            pass
    return out


def ladder(
    name: str, sensor: SensorModel, count: int, rungs: tuple[str, ...] = LADDER
) -> tuple[list[dict], dict]:
    p, par, board, poses = _scene(name, sensor, count)
    flat = load_target("flat_field")
    radius = sensor.half_diagonal_mm * 1.001
    ref_model = make_model(
        "geometric", p, focus_mm=par.focus_mm, f_number=8.0, max_film_radius_mm=radius
    )
    print(f"{name}: reference (geometric, {REFERENCE_SPP} spp) ...", file=sys.stderr, flush=True)
    ref_images, ref_s = _render(ref_model, par, board, poses, sensor, REFERENCE_SPP)
    ref_corners = _corners(ref_images, board, sensor)
    top = min(
        sensor.half_diagonal_mm / sensor.pixel_pitch_mm,
        lens_truth(from_paraxial(p, par), sensor).height_px[-1],
    )
    radii = np.linspace(0, 0.98 * top, 40)
    ref_flat = film_irradiance(ref_model, par, flat, None, sensor, spp=REFERENCE_SPP, seed=7)
    ref_profile = _profile(ref_flat, radii)
    rows = []
    for rung in rungs:
        t0 = time.perf_counter()
        m = make_model(rung, p, focus_mm=par.focus_mm, f_number=8.0, max_film_radius_mm=radius)
        setup = time.perf_counter() - t0
        # warm the compiled kernels
        film_irradiance(
            m, par, board, poses[0], SensorModel(width_px=16, height_px=12), spp=1, seed=0
        )
        for spp in SAMPLE_COUNTS:
            for b in _backends(spp):
                # the fused path's sub-second renders vary by up to 2x from run to run
                # on this shared machine: the best of three
                repeats = 3 if b["backend"] == "fused-numba" else 1
                images, sec = _render(m, par, board, poses, sensor, spp, repeats, **b["kw"])
                got = _corners(images, board, sensor)
                cmax, crms, n = _corner_error(got, ref_corners)
                fl = film_irradiance(m, par, flat, None, sensor, spp=spp, seed=7, **b["kw"])
                ri = float(np.nanmax(np.abs(_profile(fl, radii) - ref_profile))) * 100
                row = {
                    "lens": name,
                    "model": rung,
                    "spp": spp,
                    "backend": b["backend"],
                    "dtype": b["dtype"],
                    "views": len(poses),
                    "setup_s": setup,
                    "render_s": sec,
                    "corner_max_px": cmax,
                    "corner_rms_px": crms,
                    "views_compared": n,
                    "ri_max_pct": ri,
                }
                rows.append(row)
                print(
                    f"  {rung:12s} {spp:3d} spp {b['backend']:11s} {b['dtype']:7s} "
                    f"{sec:7.2f} s  corners max {cmax:6.3f} rms {crms:6.3f} px  RI {ri:6.3f} %",
                    file=sys.stderr,
                    flush=True,
                )
    return rows, {"lens": name, "reference_render_s": ref_s}


def auto_choices(name: str, sensor: SensorModel, count: int, rows: list[dict]) -> list[dict]:
    """Ask ``--model auto`` for 0.5, 1 and 2 px at 16 and 64 samples; render and check its choice.

    The chooser's truth is the polychromatic image, so each choice (rung and the
    samples per pixel it settled on) is rendered and its detected corners compared
    with those of the spectral trace at 256 samples (and, for reference, of the
    monochrome geometric trace at 256). The speed-up is the geometric rung's
    render at the requested samples over the choice's render (a lower bound where
    the chooser raised the samples: the geometric rung would need at least as
    many), and the same with the chooser's own time added.
    """
    p, par, board, poses = _scene(name, sensor, count)
    radius = sensor.half_diagonal_mm * 1.001
    pts = np.concatenate([q.to_cam(board.corners_mm) for q in poses])
    refs = {}
    for rung in ("spectral", "geometric"):
        print(f"{name}: {rung} reference ({REFERENCE_SPP} spp) ...", file=sys.stderr, flush=True)
        m = make_model(rung, p, focus_mm=par.focus_mm, f_number=8.0, max_film_radius_mm=radius)
        refs[rung] = _corners(
            _render(m, par, board, poses, sensor, REFERENCE_SPP)[0], board, sensor
        )
    renders: dict[tuple[str, int], tuple[list, float]] = {}
    out = []
    for spp in (16, 64):
        for tol in (0.5, 1.0, 2.0):
            t0 = time.perf_counter()
            try:
                choice = choose_model(
                    from_paraxial(p, par),
                    sensor,
                    pts,
                    tolerance_px=tol,
                    target=board,
                    poses=poses,
                    spp=spp,
                )
            except CamvalError as e:
                print(f"  auto {tol:g} px at {spp} spp: {e}", file=sys.stderr, flush=True)
                out.append({"lens": name, "tolerance_px": tol, "spp": spp, "error": str(e)})
                continue
            choose_s = time.perf_counter() - t0
            key = (choice.model, choice.spp)
            if key not in renders:
                m = make_model(
                    choice.model, p, focus_mm=par.focus_mm, f_number=8.0, max_film_radius_mm=radius
                )
                # warm the compiled kernels before timing
                film_irradiance(
                    m, par, board, poses[0], SensorModel(width_px=16, height_px=12), spp=1, seed=0
                )
                images, sec = _render(m, par, board, poses, sensor, choice.spp, repeats=1)
                if sec < 5.0:
                    # sub-second renders vary by up to 2x on this machine: best of three
                    sec = min(sec, _render(m, par, board, poses, sensor, choice.spp, repeats=2)[1])
                renders[key] = (_corners(images, board, sensor), sec)
            got, sec = renders[key]
            vs_spectral, _, n = _corner_error(got, refs["spectral"])
            vs_geometric, _, _ = _corner_error(got, refs["geometric"])
            picked = next(q for q in choice.predictions if q.model == choice.model)
            geo = _row(rows, name, "geometric", spp)["render_s"]
            row = {
                "lens": name,
                "tolerance_px": tol,
                "spp": spp,
                "model": choice.model,
                "chosen_spp": choice.spp,
                "reason": choice.reason,
                "predicted_px": picked.error_px,
                "predicted_noise_px": picked.noise_px,
                "measured_corner_max_px": vs_spectral,
                "measured_vs_geometric_max_px": vs_geometric,
                "meets": bool(vs_spectral <= tol),
                "views_compared": f"{n}/{len(poses)}",
                "render_s": sec,
                "choose_s": choose_s,
                "speedup_vs_geometric": geo / sec,
                "speedup_with_choice": geo / (sec + choose_s),
            }
            out.append(row)
            print(
                f"  auto {tol:g} px at {spp} spp: {choice.model} at {choice.spp} spp, predicted "
                f"{picked.error_px:.3f}, measured {vs_spectral:.3f} px (vs geometric "
                f"{vs_geometric:.3f}); render {sec:.2f} s, choice {choose_s:.1f} s",
                file=sys.stderr,
                flush=True,
            )
    return out


def _row(rows: list[dict], lens: str, model: str, spp: int) -> dict:
    return next(
        r
        for r in rows
        if r["lens"] == lens
        and r["model"] == model
        and r["spp"] == spp
        and r["backend"] == "fused-numba"
    )


def validate_ladder(name: str, size: tuple[int, int], pixel_um: float) -> list[dict]:
    from camval.validate.run import validate

    out = []
    for rung in LADDER:
        t0 = time.perf_counter()
        r = validate(name, model=rung, size=size, pixel_um=pixel_um, poses=10, spp=16)
        sec = time.perf_counter() - t0
        v = {c.name: c.value for c in r.comparisons}
        fx = r.settings["calibration"]["fx"]
        out.append(
            {
                "lens": name,
                "model": rung,
                "target": r.settings["target"],
                "fx_px": fx,
                "f_eq_px": r.settings["f_eq_mm"] / r.settings["pixel_pitch_mm"],
                "validate_s": sec,
                "fx_error_pct": v["focal_length_fx"],
                "mapping_max_px": v["distortion_mapping_max"],
                "projection_rms_px": v["projection_difference_rms"],
                "passed": r.passed,
            }
        )
        print(
            f"  validate {name} {rung:12s} {sec:6.1f} s fx {v['focal_length_fx']:.3f} % "
            f"mapping max {v['distortion_mapping_max']:.3f} px",
            file=sys.stderr,
            flush=True,
        )
    return out


def _markdown(rows, autos, vals, machine) -> str:
    lines = [f"Machine: {machine}", ""]
    lines.append(
        "| lens | model | spp | backend | dtype | render s | views compared | corners max px "
        "| corners RMS px | RI max % |"
    )
    lines.append("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        lines.append(
            f"| {r['lens']} | {r['model']} | {r['spp']} | {r['backend']} | {r['dtype']} | "
            f"{r['render_s']:.3f} | {r['views_compared']}/{r['views']} | {r['corner_max_px']:.3f} | "
            f"{r['corner_rms_px']:.3f} | {r['ri_max_pct']:.3f} |"
        )
    lines += [
        "",
        "| lens | tolerance px | spp asked | auto chose | at spp | predicted px (noise) "
        "| measured max px vs spectral ref | vs geometric ref | meets | render s | choice s "
        "| speed-up vs geometric | with the choice's time |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for q in autos:
        if "error" in q:
            lines.append(
                f"| {q['lens']} | {q['tolerance_px']:g} | {q['spp']} | none: {q['error']} "
                "| | | | | | | | | |"
            )
            continue
        lines.append(
            f"| {q['lens']} | {q['tolerance_px']:g} | {q['spp']} | {q['model']} | "
            f"{q['chosen_spp']} | {q['predicted_px']:.3f} ({q['predicted_noise_px']:.3f}) | "
            f"{q['measured_corner_max_px']:.3f} | {q['measured_vs_geometric_max_px']:.3f} | "
            f"{'yes' if q['meets'] else 'NO'} | {q['render_s']:.2f} | {q['choose_s']:.1f} | "
            f"{q['speedup_vs_geometric']:.1f}x | {q['speedup_with_choice']:.1f}x |"
        )
    if vals:
        lines += [
            "",
            "| lens | model | target | validate s | fx error % | fx vs geometric rung % "
            "| mapping max px | projection RMS px | passed |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for v in vals:
            geo = next(
                (g for g in vals if g["lens"] == v["lens"] and g["model"] == "geometric"), None
            )
            rel = (
                100 * (v["fx_px"] - geo["fx_px"]) / v["f_eq_px"]
                if geo is not None and "fx_px" in v
                else math.nan
            )
            lines.append(
                f"| {v['lens']} | {v['model']} | {v.get('target', '')} | {v['validate_s']:.1f} | "
                f"{v['fx_error_pct']:.3f} | {rel:+.3f} | {v['mapping_max_px']:.3f} | "
                f"{v['projection_rms_px']:.3f} | {v['passed']} |"
            )
    return "\n".join(lines) + "\n"


def _pareto_plot(rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lenses = sorted({r["lens"] for r in rows})
    fig, axes = plt.subplots(1, len(lenses), figsize=(4.2 * len(lenses), 4), squeeze=False)
    for ax, lens in zip(axes[0], lenses, strict=True):
        # a rung that loses boards (a pinhole sends a fisheye's wide boards out of
        # the frame) has no comparable corner error: left out of the plot
        sel = [
            r
            for r in rows
            if r["lens"] == lens
            and r["backend"] == "fused-numba"
            and r["views_compared"] == r["views"]
        ]
        for k, rung in enumerate(LADDER):
            pts = [
                (r["render_s"], max(r["corner_max_px"], 1e-3)) for r in sel if r["model"] == rung
            ]
            if pts:
                x, y = zip(*pts, strict=True)
                # one colour per rung in every panel (rungs that lost boards are absent)
                ax.plot(x, y, "o-", ms=4, color=f"C{k}", label=rung)
        # the Pareto front: no other point both faster and more accurate
        cand = sorted(
            (r["render_s"], r["corner_max_px"]) for r in sel if math.isfinite(r["corner_max_px"])
        )
        front, best = [], math.inf
        for t, e in cand:
            if e < best:
                front.append((t, max(e, 1e-3)))
                best = e
        if front:
            fx, fy = zip(*front, strict=True)
            ax.step(fx, fy, "k--", where="post", lw=1, label="Pareto front")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(lens)
        ax.set_xlabel("render time of the views, s")
        ax.set_ylabel("corner error against reference, max px")
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[0]:
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "--lenses",
        nargs="+",
        default=["dgauss.50mm", "wide.22mm", "telephoto.250mm", "fisheye.10mm"],
    )
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--pixel-um", type=float, default=40.0)
    ap.add_argument("--poses", type=int, default=4)
    ap.add_argument("--validate", action="store_true")
    ap.add_argument(
        "--validate-only",
        action="store_true",
        help="keep the renders of an existing ladder.json; redo the auto choices and the validate runs",
    )
    ap.add_argument(
        "--auto-only",
        action="store_true",
        help="keep the rows and validate runs of an existing ladder.json; redo the auto choices",
    )
    ap.add_argument(
        "--models",
        nargs="+",
        choices=LADDER,
        default=None,
        help="re-measure only these rungs and replace their rows in an existing ladder.json",
    )
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    sensor = SensorModel(width_px=w, height_px=h, pixel_pitch_um=args.pixel_um)
    machine = (
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.system()}"
    )
    out = Path(args.out)
    rows, refs, autos, vals = [], [], [], []
    if args.validate_only or args.models or args.auto_only:
        doc = json.loads((out / "ladder.json").read_text(encoding="utf-8"))
        rows, refs, vals = doc["rows"], doc.get("reference", []), doc.get("validate", [])
        # the auto choices of the lenses not re-run stay as they were
        autos = [a for a in doc.get("auto", []) if a["lens"] not in args.lenses]
        for name in args.lenses:
            if args.models:
                new, _ = ladder(name, sensor, args.poses, tuple(args.models))
                rows = [
                    r for r in rows if not (r["lens"] == name and r["model"] in args.models)
                ] + new
            autos += auto_choices(name, sensor, args.poses, rows)
        if args.validate_only:
            vals = [v for v in vals if v["lens"] not in args.lenses]
            for name in args.lenses:
                vals += validate_ladder(name, (w, h), args.pixel_um)
    else:
        for name in args.lenses:
            r, ref = ladder(name, sensor, args.poses)
            rows += r
            refs.append(ref)
            autos += auto_choices(name, sensor, args.poses, rows)
            if args.validate:
                vals += validate_ladder(name, (w, h), args.pixel_um)
    out.mkdir(parents=True, exist_ok=True)
    doc = {
        "machine": machine,
        "size": [w, h],
        "pixel_um": args.pixel_um,
        "reference_spp": REFERENCE_SPP,
        "rows": rows,
        "reference": refs,
        "auto": autos,
        "validate": vals,
    }
    (out / "ladder.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
    md = _markdown(rows, autos, vals, machine)
    (out / "ladder.md").write_text(md, encoding="utf-8")
    _pareto_plot(rows, out / "ladder_pareto.png")
    print(md)


if __name__ == "__main__":
    main()
