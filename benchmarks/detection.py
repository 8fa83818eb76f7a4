"""Checkerboard corner detectors compared: on images with truth, and on real photographs.

Usage: python benchmarks/detection.py [--quick] [--out benchmarks/results/detection]

Three kinds of image set:

* ``brown-960x720``: boards imaged by a known pinhole + Brown camera, made here
  with OpenCV's own projection (not camval's renderer): every pixel supersampled
  3 x 3 through ``undistortPointsIter`` onto the board plane, a Gaussian blur of
  0.7 px and 8-bit noise. Truth: ``projectPoints`` of the corners.
* ``camval-dgauss``: camval's geometric render of the 50 mm double-Gauss (1280 x
  960, 16 spp, sensor noise); truth: ``truth.json``'s PSF-centroid corners.
* real photographs in ``tests/data/real-captures/`` (no truth: reprojection RMS).

For each detector: boards found, corner error against truth (RMS, max), the
calibration that follows (plain ``calibrateCamera``, 5 coefficients: RMS, fx,
cx, cy and their errors where the camera is known) and the time per image.
Prints Markdown tables and writes them with the raw numbers as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from camval.detect.checkerboard import detect_checkerboard, to_uint8
from camval.detect.images import default_workers, map_in_threads

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from tests.outside_camera import brown_set  # noqa: E402

REAL = ROOT / "tests" / "data" / "real-captures"


# --------------------------------------------------------------------- image sets
def camval_set(count: int, seed: int = 3):
    """camval's own geometric render of the double-Gauss, with truth."""
    from camval.optics import load_lens
    from camval.scene.views import render_views
    from camval.targets.definitions import load_target

    board = load_target("checkerboard_9x6_20mm")
    rs = render_views(load_lens("dgauss.50mm"), board, model="geometric", n_poses=count, seed=seed)
    return {
        "name": "camval-dgauss-1280x960",
        "images": [v.dn for v in rs.views],
        "names": [f"view_{k:02d}" for k in range(count)],
        "pattern": board.inner_corners,
        "obj": board.corners_mm,
        "truth": [v.corners_px for v in rs.views],
        "K": None,
        "size": (rs.views[0].dn.shape[1], rs.views[0].dn.shape[0]),
    }


def real_set():
    folder = REAL / "lifecam-checkerboard-640x480"
    paths = sorted(folder.glob("*.png"), key=lambda q: int(q.stem[3:]))
    images = [cv2.imread(str(q), cv2.IMREAD_GRAYSCALE) for q in paths]
    cols, rows, sq = 10, 10, 25.4
    obj = np.array([[i * sq, j * sq, 0.0] for j in range(rows) for i in range(cols)])
    return {
        "name": "lifecam-checkerboard-640x480 (real)",
        "images": images,
        "names": [q.name for q in paths],
        "pattern": (cols, rows),
        "obj": obj,
        "truth": None,
        "K": None,
        "size": (640, 480),
    }


# ---------------------------------------------------------------------- detectors
def _order_like(found: np.ndarray, truth: np.ndarray | None) -> np.ndarray:
    if truth is None:
        return found
    fwd = np.linalg.norm(found - truth, axis=1).mean()
    rev = np.linalg.norm(found[::-1] - truth, axis=1).mean()
    return found if fwd <= rev else found[::-1].copy()


def _square_px(c: np.ndarray, pattern) -> float:
    g = c.reshape(pattern[1], pattern[0], 2)
    dx = np.linalg.norm(np.diff(g, axis=1), axis=-1)
    dy = np.linalg.norm(np.diff(g, axis=0), axis=-1)
    return float(min(np.median(dx), np.median(dy)))


def _subpix_on(img: np.ndarray, c: np.ndarray, pattern) -> np.ndarray:
    """cornerSubPix on the image itself (float32, linear), window from the square size."""
    half = int(np.clip(round(0.4 * _square_px(c, pattern)), 2, 15))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    f = img.astype(np.float32)
    out = cv2.cornerSubPix(f, c.astype(np.float32).reshape(-1, 1, 2), (half, half), (-1, -1), crit)
    return out.reshape(-1, 2).astype(np.float64)


def det_camval(img, pattern):
    d = detect_checkerboard(img, pattern, method="sb")
    return d.corners_px if d.found else None


def det_sb(flags):
    def run(img, pattern):
        ok, c = cv2.findChessboardCornersSB(to_uint8(img), pattern, flags=flags)
        return c.reshape(-1, 2).astype(np.float64) if ok else None

    return run


def det_classic_subpix(img, pattern):
    g = to_uint8(img)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, c = cv2.findChessboardCorners(g, pattern, flags=flags)
    if not ok:
        return None
    return _subpix_on(img, c.reshape(-1, 2).astype(np.float64), pattern)


def det_sb_then_subpix(img, pattern):
    c = det_sb(cv2.CALIB_CB_ACCURACY)(img, pattern)
    return None if c is None else _subpix_on(img, c, pattern)


THREADED = "camval default, images on threads (detect_in_images, validate)"

DETECTORS = {
    "camval default (locate, SB accuracy in the board's region)": det_camval,
    THREADED: det_camval,
    "SB ACCURACY|NORMALIZE|EXHAUSTIVE (camval before issue 13)": det_sb(
        cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE
    ),
    "plain OpenCV: SB ACCURACY": det_sb(cv2.CALIB_CB_ACCURACY),
    "SB ACCURACY|EXHAUSTIVE": det_sb(cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_EXHAUSTIVE),
    "SB plain": det_sb(0),
    "classic + cornerSubPix (window 0.4 sq)": det_classic_subpix,
    "SB ACCURACY + cornerSubPix (0.4 sq)": det_sb_then_subpix,
}


# ---------------------------------------------------------------------- measuring
def measure(data, name, detect):
    """One detector on one set; the time per image of the whole set (threads for THREADED)."""
    workers = default_workers() if name == THREADED else 1
    t0 = time.perf_counter()
    found = map_in_threads(lambda img: detect(img, data["pattern"]), data["images"], workers)
    per_image_s = (time.perf_counter() - t0) / len(found)
    row = {"set": data["name"], "detector": name, "s_per_image": per_image_s}
    row["found"] = sum(c is not None for c in found)
    row["images"] = len(found)
    errs = []
    obj, img = [], []
    for k, c in enumerate(found):
        if c is None:
            continue
        truth = None if data["truth"] is None else data["truth"][k]
        c = _order_like(c, truth)
        if truth is not None:
            errs.append(np.linalg.norm(c - truth, axis=1))
        obj.append(data["obj"].astype(np.float32))
        img.append(c.astype(np.float32))
    if errs:
        e = np.concatenate(errs)
        row["corner_rms_px"] = float(np.sqrt(np.mean(e**2)))
        row["corner_max_px"] = float(e.max())
    if len(obj) >= 3:
        rms, K, _, _, _ = cv2.calibrateCamera(
            [o.astype(np.float64) for o in obj],
            [p.astype(np.float64) for p in img],
            data["size"],
            None,
            None,
        )
        row.update(rms_px=float(rms), fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2])
        if data["K"] is not None:
            row["fx_err_pct"] = 100 * (K[0, 0] / data["K"][0, 0] - 1)
            row["cx_err_px"] = K[0, 2] - data["K"][0, 2]
            row["cy_err_px"] = K[1, 2] - data["K"][1, 2]
    return row


def table(rows):
    cols = [
        ("set", "{}"),
        ("detector", "{}"),
        ("found", "{}"),
        ("corner_rms_px", "{:.3f}"),
        ("corner_max_px", "{:.3f}"),
        ("rms_px", "{:.3f}"),
        ("fx", "{:.2f}"),
        ("fx_err_pct", "{:+.3f}"),
        ("cx_err_px", "{:+.2f}"),
        ("cy_err_px", "{:+.2f}"),
        ("s_per_image", "{:.3f}"),
    ]
    out = ["| " + " | ".join(c for c, _ in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = []
        for c, f in cols:
            v = r.get(c)
            cells.append("-" if v is None else f.format(v))
        cells[2] = f"{r['found']}/{r['images']}"
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def pipelines() -> list[dict]:
    """Plain OpenCV against camval's whole calibration on every real set."""
    from camval.calibrate.robust import calibrate_robust
    from camval.detect.images import detect_in_images
    from camval.targets.definitions import Checkerboard
    from tests.real_sets import real_sets

    rows = []
    sets = real_sets()
    for folder, pattern, target in sets:
        paths = sorted((REAL / folder).glob(pattern))
        gray = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]
        obj, img = [], []
        if isinstance(target, Checkerboard):
            for g in gray:
                ok, c = cv2.findChessboardCornersSB(g, (10, 10), flags=cv2.CALIB_CB_ACCURACY)
                if ok:
                    obj.append(target.corners_mm.astype(np.float32))
                    img.append(c)
        else:
            d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_1000)
            board = cv2.aruco.CharucoBoard((8, 8), 25.4, 19.05, d)
            det = cv2.aruco.CharucoDetector(board)
            for g in gray:
                c, ids, _, _ = det.detectBoard(g)
                if ids is not None and len(ids) >= 6:
                    o, i = board.matchImagePoints(c, ids)
                    obj.append(o)
                    img.append(i)
        size = (gray[0].shape[1], gray[0].shape[0])
        rms, K, *_ = cv2.calibrateCamera(obj, img, size, None, None)
        rows.append(
            {
                "set": folder,
                "pipeline": "plain OpenCV",
                "found": len(obj),
                "images": len(paths),
                "rms_px": rms,
                "fx": K[0, 0],
                "fy": K[1, 1],
                "cx": K[0, 2],
                "cy": K[1, 2],
            }
        )
        dets, size = detect_in_images(paths, target)
        for solver in ("opencv", "torch"):
            r = calibrate_robust(dets, target.corners_mm, size, solver=solver)
            rows.append(
                {
                    "set": folder,
                    "pipeline": f"camval ({solver} solver)",
                    "found": sum(d.found for d in dets),
                    "images": len(paths),
                    "rms_px": r.rms_px,
                    "fx": r.fx,
                    "fy": r.fy,
                    "cx": r.cx,
                    "cy": r.cy,
                    "notes": list(r.notes),
                }
            )
    return rows


def pipeline_table(rows) -> str:
    out = [
        "| set | pipeline | found | RMS px | fx | fy | cx | cy |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['set']} | {r['pipeline']} | {r['found']}/{r['images']} | {r['rms_px']:.3f} | "
            f"{r['fx']:.2f} | {r['fy']:.2f} | {r['cx']:.2f} | {r['cy']:.2f} |"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer synthetic views")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "detection"))
    args = ap.parse_args()
    n = 6 if args.quick else 14
    sets = [
        brown_set(n),
        brown_set(n, size=(1280, 960)),
        camval_set(4 if args.quick else 8),
        real_set(),
    ]
    rows = [measure(d, name, fn) for d in sets for name, fn in DETECTORS.items()]
    whole = pipelines()
    md = table(rows) + "\n\nWhole calibration on the real sets:\n\n" + pipeline_table(whole)
    print(md)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".md").write_text(md + "\n")
    doc = {
        "detectors": rows,
        "pipelines": whole,
        "cpu_count": os.cpu_count(),
        "threads": default_workers(),
    }
    out.with_suffix(".json").write_text(json.dumps(doc, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
