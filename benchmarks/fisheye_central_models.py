"""Central models calibrated from rendered fisheye images, held against the traced truth.

Usage: python benchmarks/fisheye_central_models.py [--poses N] [--seed K] [FAMILY ...]

Renders ``--poses`` views (default 24, seed 0) of the 60 mm-square 9 x 6 board
through the shipped ``fisheye.10mm`` prescription (``camval render``: the real-ray
model, its defaults; 1280 x 960 px of 20 µm), calibrates them with each family
(``camval calibrate``; default: fisheye, ds, eucm and splined with 10 x 8 knots),
and holds each calibration against the prescription's traced chief rays
(``camval check-model --claimed``): the radial mapping's difference and the
projection difference over the sensor, largest and RMS, px. Prints a Markdown
table; the steps run through camval's command line, as a user would run them.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
import time
from pathlib import Path

from camval.cli import main as camval

FAMILIES = ("fisheye", "ds", "eucm", "splined")
LENS, TARGET, SIZE, PIXEL_UM = "fisheye.10mm", "checkerboard_9x6_60mm", "1280x960", "20"


def _run(argv: list[str]) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = camval(argv)
    if code not in (0, 1, 3):
        raise SystemExit(f"camval {' '.join(argv)} exited {code}")
    return out.getvalue()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=24)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("families", nargs="*", default=list(FAMILIES))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        images = Path(tmp) / "images"
        t0 = time.perf_counter()
        render = ["render", LENS, "--target", TARGET, "--poses", str(args.poses)]
        _run(
            [
                *render,
                "--size",
                SIZE,
                "--pixel-um",
                PIXEL_UM,
                "--seed",
                str(args.seed),
                "-o",
                str(images),
                "--quiet",
            ]
        )
        shots = sorted(str(p) for p in images.glob("*.png"))
        print(
            f"{len(shots)} views of {TARGET} through {LENS}, rendered in {time.perf_counter() - t0:.0f} s"
        )
        print(
            "| family | calibration RMS px | mapping max px | mapping RMS px | projection max px | projection RMS px | fit s |"
        )
        print("|---|---|---|---|---|---|---|")
        for family in args.families:
            out = Path(tmp) / family
            t1 = time.perf_counter()
            extra = ["--spline-nx", "10", "--spline-ny", "8"] if family == "splined" else []
            _run(
                [
                    "calibrate",
                    *shots,
                    "--target",
                    TARGET,
                    "--camera-model",
                    family,
                    *extra,
                    "-o",
                    str(out),
                ]
            )
            seconds = time.perf_counter() - t1
            cal = json.loads((out / "calibration.json").read_text())
            doc = json.loads(
                _run(
                    [
                        "check-model",
                        LENS,
                        "--claimed",
                        str(out / "calibration.yaml"),
                        "--pixel-um",
                        PIXEL_UM,
                        "--json",
                    ]
                )
            )
            values = {c["name"]: c["value"] for c in doc["lenses"][0]["comparisons"]}
            print(
                f"| {cal['camera_model']} | {cal['rms_px']:.4f} | {values['distortion_mapping_max']:.4f} "
                f"| {values['distortion_mapping_rms']:.4f} | {values['projection_difference_max']:.4f} "
                f"| {values['projection_difference_rms']:.4f} | {seconds:.0f} |"
            )


if __name__ == "__main__":
    main()
