"""Time to calibrate each camera-model family on 186 views of 100 corners.

Usage: python benchmarks/camera_model_fits.py [--views N] [FAMILY ...]

The views are synthetic (seed 0): a 10 x 10 board posed by ``generate_poses``
before a 150° EUCM fisheye (alpha 0.58, beta 1.05, f 330 px, 1280 x 960 px), every
corner in the frame, 0.1 px of noise per axis. Each family is fitted once by the
solver that fits it (OpenCV's for its own families, camval's torch solver for the
double sphere, EUCM and the splined model); the table gives the wall time, the
RMS and the solver. Families (default all): pinhole5 rational8 thinprism12
fisheye ds eucm splined8x6 splined16x12.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from camval.calibrate.central_models import splined_model_name
from camval.calibrate.opencv import CalibrationResult, calibrate_opencv, project_points
from camval.calibrate.torch_solver import calibrate_torch
from camval.detect.checkerboard import Detection
from camval.errors import CamvalError
from camval.targets.definitions import load_target
from camval.targets.poses import generate_poses

SIZE = (1280, 960)
K = np.array([[330.0, 0.0, 639.5], [0.0, 330.0, 479.5], [0.0, 0.0, 1.0]])
TRUTH = np.array([0.58, 1.05])
FAMILIES = (
    "pinhole5",
    "rational8",
    "thinprism12",
    "fisheye",
    "ds",
    "eucm",
    "splined8x6",
    "splined16x12",
)


def _views(count: int) -> tuple[list[Detection], np.ndarray]:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "board.toml"
        path.write_text(
            'schema = "camval.target/1"\nkind = "checkerboard"\n'
            "inner_corners = [10, 10]\nsquare_size_mm = 20.0\n"
        )
        board = load_target(str(path))
    rng = np.random.default_rng(0)
    dets: list[Detection] = []
    seed = 0
    while len(dets) < count:
        for pose in generate_poses(
            board, count=64, distance_mm=300, f_eq_mm=10, sensor_size_mm=(25.6, 19.2), seed=seed
        ):
            rvec, _ = cv2.Rodrigues(pose.R)
            px = project_points("eucm", board.corners_mm, rvec, pose.t_mm, K, TRUTH)
            inside = np.all(np.isfinite(px)) and np.all((px > 5) & (px < np.array(SIZE) - 5))
            if inside and len(dets) < count:
                px = px + rng.normal(0.0, 0.1, px.shape)
                dets.append(Detection(f"v{len(dets)}", True, px, np.arange(len(px)), None, SIZE))
        seed += 1
    return dets, board.corners_mm


def _fit(family: str, dets: list[Detection], corners_mm: np.ndarray) -> CalibrationResult:
    if family.startswith("splined"):
        nx, ny = (int(v) for v in family[len("splined") :].split("x"))
        model = splined_model_name(3, nx, ny, 160.0)
        return calibrate_torch(dets, corners_mm, SIZE, camera_model=model)
    if family in ("ds", "eucm"):
        return calibrate_torch(dets, corners_mm, SIZE, camera_model=family)
    return calibrate_opencv(dets, corners_mm, SIZE, camera_model=family)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=186)
    parser.add_argument("families", nargs="*", default=list(FAMILIES))
    args = parser.parse_args()
    dets, corners_mm = _views(args.views)
    print(f"{len(dets)} views x {len(corners_mm)} corners, 150° EUCM fisheye, 0.1 px noise")
    print("| family | solver | parameters | RMS px | fit s |")
    print("|---|---|---|---|---|")
    for family in args.families:
        t0 = time.perf_counter()
        try:
            result = _fit(family, dets, corners_mm)
        except (CamvalError, RuntimeError, MemoryError) as exc:  # a failure is a row
            print(f"| {family} | - | - | failed: {exc} | {time.perf_counter() - t0:.1f} |")
            continue
        seconds = time.perf_counter() - t0
        n = len(result.std)
        print(f"| {family} | {result.solver} | {n} | {result.rms_px:.4f} | {seconds:.1f} |")


if __name__ == "__main__":
    main()
