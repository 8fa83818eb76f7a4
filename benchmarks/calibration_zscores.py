"""z-scores of the calibration's reported σ, per camera family, over seeded synthetic sets.

Usage: python benchmarks/calibration_zscores.py [--seeds 50] [--families pinhole5 ...]
       [--outside-seeds 0] [--out benchmarks/results/calibration_zscores]

For each family a known camera (``tests/calibrate/zscore_sets.py``: 1280 x 960,
distortion of the size such lenses have, 14 board poses, Gaussian corner noise of
0.2 px, projected with the family's own OpenCV projection), one calibration per
seed (new poses and noise) and the z-scores ``(recovered - true) / σ`` of every
intrinsic. With a right σ they are N(0, 1): their RMS over S seeds is 1 within
about ``1 / sqrt(2 S)`` (0.10 for 50). Reported: the RMS of each intrinsic's
z-scores, and over fx, fy, cx, cy, for camval's σ (``CalibrationResult.std``,
:mod:`camval.calibrate.uncertainty`) and for OpenCV's ``stdDeviations``
(``calibrateCameraExtended``, the Brown-Conrady families; OpenCV reports none for
the fisheye and omnidirectional models). For omnidir also the paraxial focal
length ``fx / (1 + xi)``, σ from the full covariance.

``--outside-seeds N`` adds the detected-corner case: N sets of 14 boards imaged
by a known pinhole + Brown camera outside camval (``tests/outside_camera.py``,
70 s each to make), camval's default detector, and the z-scores of the reported σ
against those of the σ under the error model measured from the set's truth
(:mod:`camval.calibrate.corner_errors`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from camval.calibrate.opencv import calibrate_opencv
from camval.calibrate.uncertainty import parameter_covariance

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from tests.calibrate import zscore_sets as zs  # noqa: E402

CENTRE = ("fx", "fy", "cx", "cy")


def paraxial_focal_z(result, dets) -> float:
    """z-score of ``fx / (1 + xi)`` of an omnidirectional fit, σ from its covariance."""
    used = [d for d, v in zip(dets, result.views, strict=True) if v.rms_px is not None]
    cov = parameter_covariance(
        "omnidir",
        [zs.BOARD.corners_mm[d.ids] for d in used],
        [d.corners_px for d in used],
        result.K,
        result.dist,
        result.rvecs,
        result.tvecs,
        result.xi,
    ).intrinsic_covariance
    grad = np.zeros(len(cov))
    grad[0], grad[-1] = 1 / (1 + result.xi), -result.fx / (1 + result.xi) ** 2
    truth = zs.CAMERAS["omnidir"].truth
    value, true = result.fx / (1 + result.xi), truth["fx"] / (1 + truth["xi"])
    return float((value - true) / math.sqrt(grad @ cov @ grad))


def family_zscores(family: str, seeds: range) -> dict:
    """Every seed's z-scores of camval's σ (and OpenCV's where it has one)."""
    camval_z, opencv_z, extra = [], [], []
    t0 = time.perf_counter()
    for seed in seeds:
        dets = zs.views(zs.CAMERAS[family], seed)
        r = calibrate_opencv(dets, zs.BOARD.corners_mm, zs.SIZE, camera_model=family)
        camval_z.append(zs.z_scores(r))
        if family in zs.OPENCV_FLAGS:
            opencv_z.append(zs.z_scores(r, zs.opencv_std(r, dets)))
        if family == "omnidir":
            extra.append(paraxial_focal_z(r, dets))
    return {
        "family": family,
        "seeds": len(seeds),
        "seconds_per_fit": (time.perf_counter() - t0) / len(seeds),
        "camval": camval_z,
        "opencv": opencv_z,
        "paraxial_focal": extra,
    }


def rms_of(zlist: list[dict[str, float]], names) -> float:
    """RMS of the finite z-scores of ``names`` (a σ of 0 or NaN gives none)."""
    z = np.array([zz[n] for zz in zlist for n in names], dtype=float)
    return float(np.sqrt(np.mean(z[np.isfinite(z)] ** 2)))


def robust_scale(zlist: list[dict[str, float]], names) -> float:
    """Scale of the z-scores from their median |z| (1 for N(0, 1)), blind to a few outliers."""
    z = np.abs(np.array([zz[n] for zz in zlist for n in names], dtype=float))
    return float(np.median(np.where(np.isfinite(z), z, np.inf)) / 0.6745)


def _row(res: dict, source: str) -> str:
    zl = res[source]
    names = list(zl[0])
    each = {n: rms_of(zl, [n]) for n in names}
    dist = ", ".join(f"{n} {each[n]:.2f}" for n in names if n not in CENTRE)
    bad = sum(not np.isfinite(z[n]) for z in zl for n in names)
    label = "camval (Jacobian, intrinsics + poses)" if source == "camval" else "OpenCV"
    if bad:
        label += f" ({bad} z not finite)"
    cells = " | ".join(f"{each[n]:.2f}" for n in CENTRE)
    return (
        f"| {res['family']} | {label} | {cells} | {rms_of(zl, CENTRE):.2f} | "
        f"{robust_scale(zl, CENTRE):.2f} | {dist} | {res['seconds_per_fit']:.2f} |"
    )


def table(results: list[dict]) -> str:
    """One row per family and σ: z RMS of fx, fy, cx, cy, pooled, median-based, the rest."""
    out = [
        "| family | σ from | fx | fy | cx | cy | fx-cy | fx-cy median-based | "
        "distortion (z RMS each) | s/fit |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for res in results:
        out += [_row(res, source) for source in ("camval", "opencv") if res[source]]
        if res["paraxial_focal"]:
            z = np.array(res["paraxial_focal"])
            out.append(
                f"| omnidir | camval: fx / (1 + xi) | {np.sqrt(np.mean(z**2)):.2f} | | | | | "
                f"{np.median(np.abs(z)) / 0.6745:.2f} | | |"
            )
    return "\n".join(out)


def outside_zscores(count: int) -> list[dict]:
    """The detected-corner case: reported σ and σ under the measured error model."""
    from camval.calibrate.corner_errors import (
        estimate_corner_error_model,
        field_intrinsic_covariance,
    )
    from camval.detect.checkerboard import detect_checkerboard
    from tests.outside_camera import brown_set

    rows = []
    for seed in range(count):
        d = brown_set(14, seed=seed)
        pairs = zip(d["images"], d["names"], strict=True)
        dets = [detect_checkerboard(im, (9, 6), name=n) for im, n in pairs]
        r = calibrate_opencv(dets, d["obj"], d["size"])
        K = d["K"]
        err = np.array([r.fx - K[0, 0], r.fy - K[1, 1], r.cx - K[0, 2], r.cy - K[1, 2]])
        model = estimate_corner_error_model(
            [x.corners_px - t for x, t in zip(dets, d["truth"], strict=True)], d["truth"]
        )
        obj = [d["obj"][x.ids] for x in dets]
        cov = field_intrinsic_covariance(
            "pinhole5",
            obj,
            [x.corners_px for x in dets],
            r.K,
            r.dist,
            r.rvecs,
            r.tvecs,
            None,
            model,
        )
        rows.append(
            {
                "seed": seed,
                "error_px": err.tolist(),
                "reported_std": [r.std[n] for n in CENTRE],
                "model_std": np.sqrt(np.diag(cov))[:4].tolist(),
                "model": model.__dict__,
                "residual_sigma_px": r.rms_px / math.sqrt(2),
            }
        )
        print(f"outside seed {seed}: z reported {err / rows[-1]['reported_std']}", flush=True)
    return rows


def outside_table(rows: list[dict]) -> str:
    err = np.array([r["error_px"] for r in rows])
    out = ["| σ | fx | fy | cx | cy | fx-cy |", "|---|---|---|---|---|---|"]
    for key, label in (("reported_std", "reported (residuals)"), ("model_std", "error model")):
        z = err / np.array([r[key] for r in rows])
        each = np.sqrt(np.mean(z**2, axis=0))
        out.append(
            f"| {label} | "
            + " | ".join(f"{v:.2f}" for v in each)
            + f" | {np.sqrt(np.mean(z**2)):.2f} |"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--families", nargs="*", default=list(zs.FAMILIES))
    ap.add_argument("--outside-seeds", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "calibration_zscores"))
    args = ap.parse_args()
    t0 = time.perf_counter()
    results = []
    for family in args.families:
        results.append(family_zscores(family, range(args.seeds)))
        print(f"{family}: {results[-1]['seconds_per_fit']:.2f} s per fit", flush=True)
    md = f"z-score RMS over {args.seeds} seeds per family (1 is right):\n\n" + table(results)
    outside = outside_zscores(args.outside_seeds) if args.outside_seeds else []
    if outside:
        md += f"\n\nDetected corners, {len(outside)} sets of `tests/outside_camera.py`:\n\n"
        md += outside_table(outside)
    md += f"\n\n{time.perf_counter() - t0:.0f} s in all, {os.cpu_count()} CPUs\n"
    print(md)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".md").write_text(md)
    doc = {"families": results, "outside": outside, "cpu_count": os.cpu_count()}
    out.with_suffix(".json").write_text(json.dumps(doc, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
