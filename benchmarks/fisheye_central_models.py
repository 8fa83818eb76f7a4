"""Central models calibrated from rendered fisheye images, held against the traced truth.

Usage: python benchmarks/fisheye_central_models.py [--poses N] [--seed K] [FAMILY ...]

Renders ``--poses`` views (default 24, seed 0) of the 60 mm-square 9 x 6 board
through the shipped ``fisheye.10mm`` prescription (``camval render``: the real-ray
model, its defaults; 1280 x 960 px of 20 µm), calibrates them with each family
(``camval calibrate``; default: fisheye, ds, eucm and splined with 10 knots across
and its default rows), and holds each calibration against the prescription's traced
chief rays (``camval check-model --claimed``, at the focus the views were rendered
at): the radial mapping's difference and the projection difference over the
sensor, largest and RMS, px; and the difference
where the boards were (the cells of the calibration's residual map that 4 or more
views see, after the best rotation between the model's frame and the lens's).
Prints a Markdown table; the steps run through camval's command line, as a user
would run them.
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


def _covered_difference(cal: dict, focus_mm: float | None) -> tuple[float, float]:
    """Largest and RMS px difference from the truth over the cells the boards covered.

    The truth's ray of each pixel of a 4 px grid in the cells of ``residual_maps``
    seen by at least 4 views (the coverage the calibration had), projected through
    the calibrated model after the one rotation between the model's frame and the
    lens's that fits best (a calibration fixes its frame only up to that, as mrcal's
    ``projection_diff`` allows), against the pixel.
    """
    import numpy as np
    from scipy.optimize import least_squares

    from camval.calibrate.opencv import project_points
    from camval.optics import load_lens
    from camval.sensor.spec import SensorModel
    from camval.trace.mapping import lens_truth
    from camval.trace.system import system_of

    w, h = cal["image_size"]
    sensor = SensorModel(width_px=w, height_px=h, pixel_pitch_um=float(PIXEL_UM))
    truth = lens_truth(system_of(load_lens(LENS), focus_mm=focus_mm), sensor, samples=481)
    cells = cal["residual_maps"][0]
    gx, gy = cells["grid"]
    uu, vv = np.meshgrid(np.arange(0, w, 4.0), np.arange(0, h, 4.0))
    uv = np.stack([uu.ravel(), vv.ravel()], axis=-1)
    cell = np.minimum((uv[:, 1] * gy / h).astype(int), gy - 1) * gx + np.minimum(
        (uv[:, 0] * gx / w).astype(int), gx - 1
    )
    uv = uv[np.asarray(cells["views"])[cell] >= 4]
    rays = truth.rays_of_pixels(uv)
    ok = np.all(np.isfinite(rays), axis=1)
    uv, rays = uv[ok], rays[ok]
    K, dist = np.array(cal["camera_matrix"]), np.array(cal["dist"])
    model = cal["camera_model"]

    def diff(rvec: np.ndarray) -> np.ndarray:
        q = project_points(model, rays, rvec, np.zeros(3), K, dist, cal.get("xi"))
        return np.where(np.isfinite(q), q - uv, 1e3).ravel()

    rvec = least_squares(diff, np.zeros(3), x_scale=1e-3).x
    err = np.linalg.norm(diff(rvec).reshape(-1, 2), axis=1)
    return float(err.max()), float(np.sqrt(np.mean(err**2)))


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
        # the truth at the focus the views were rendered at (a 10 mm lens focused at
        # 0.6 m sits 0.17 mm farther out: its image 1.7 % larger than at infinity)
        focus = json.loads((images / "truth.json").read_text())["focus_mm"]
        at_focus = [] if focus is None else ["--focus-mm", f"{focus:.6f}"]
        print(
            f"{len(shots)} views of {TARGET} through {LENS}, rendered in {time.perf_counter() - t0:.0f} s"
        )
        print(
            "| family | calibration RMS px | mapping max px | mapping RMS px | projection max px "
            "| projection RMS px | covered max px | covered RMS px | fit s |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for family in args.families:
            out = Path(tmp) / family
            t1 = time.perf_counter()
            extra = ["--spline-nx", "10"] if family == "splined" else []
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
                        *at_focus,
                        "--json",
                    ]
                )
            )
            values = {c["name"]: c["value"] for c in doc["comparisons"]}
            covered = _covered_difference(cal, focus)
            print(
                f"| {cal['camera_model']} | {cal['rms_px']:.4f} | {values['distortion_mapping_max']:.4f} "
                f"| {values['distortion_mapping_rms']:.4f} | {values['projection_difference_max']:.4f} "
                f"| {values['projection_difference_rms']:.4f} | {covered[0]:.4f} | {covered[1]:.4f} "
                f"| {seconds:.0f} |"
            )


if __name__ == "__main__":
    main()
