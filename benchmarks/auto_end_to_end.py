"""``camval validate`` end to end: the geometric rung against ``--model auto``, at the defaults.

Usage::

    python benchmarks/auto_end_to_end.py [--lenses dgauss.50mm wide.22mm]
        [--tolerances 1 2] [--out benchmarks/results]

For each lens, the validate run of the README's main job (1280 x 960 px of 20 µm,
15 views, 16 spp, the default board and poses) with the geometric rung, and with
``--model auto`` at each tolerance: wall time of the whole run (the chooser's
analysis and pilot included), the rung and samples chosen, the verdict and the
calibrated fx and distortion-mapping figures. Writes ``auto_end_to_end.json`` and
``auto_end_to_end.md`` into ``--out`` and prints the table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

from camval.validate.run import validate


def run(lens: str, model: str, tolerance_px: float | None) -> dict:
    """Validate one lens with one lens model; return the figures of the run."""
    t0 = time.perf_counter()
    r = validate(lens, model=model, tolerance_px=tolerance_px)
    sec = time.perf_counter() - t0
    value = {c.name: c.value for c in r.comparisons}
    choice = r.settings.get("model_choice") or {}
    return {
        "lens": lens,
        "asked": model if tolerance_px is None else f"auto {tolerance_px:g} px",
        "model": r.settings["model"],
        "spp": r.settings["spp"],
        "validate_s": sec,
        "passed": r.passed,
        "fx_error_pct": value["focal_length_fx"],
        "mapping_max_px": value["distortion_mapping_max"],
        "projection_rms_px": value["projection_difference_rms"],
        "reason": choice.get("reason", ""),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lenses", nargs="+", default=["dgauss.50mm", "wide.22mm"])
    ap.add_argument("--tolerances", nargs="+", type=float, default=[1.0, 2.0])
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args()
    rows = []
    for lens in args.lenses:
        for model, tol in [("geometric", None), *(("auto", t) for t in args.tolerances)]:
            print(f"{lens}: {model} {tol or ''} ...", file=sys.stderr, flush=True)
            rows.append(run(lens, model, tol))
    machine = (
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.system()}"
    )
    lines = [
        f"Machine: {machine}",
        "",
        "| lens | asked | rendered with | spp | validate s | speed-up | passed | fx error % "
        "| mapping max px | projection RMS px |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        geo = next(g for g in rows if g["lens"] == r["lens"] and g["asked"] == "geometric")
        lines.append(
            f"| {r['lens']} | {r['asked']} | {r['model']} | {r['spp']} | {r['validate_s']:.0f} | "
            f"{geo['validate_s'] / r['validate_s']:.1f}x | {'yes' if r['passed'] else 'no'} | "
            f"{r['fx_error_pct']:.3f} | {r['mapping_max_px']:.2f} | {r['projection_rms_px']:.2f} |"
        )
    md = "\n".join(lines) + "\n"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "auto_end_to_end.json").write_text(
        json.dumps({"machine": machine, "rows": rows}, indent=1), encoding="utf-8"
    )
    (out / "auto_end_to_end.md").write_text(md, encoding="utf-8")
    print(md)


if __name__ == "__main__":
    main()
