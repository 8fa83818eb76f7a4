"""Real photo sets three ways: plain OpenCV, camval (board deformation, outlier rejection), mrcal.

Usage: python benchmarks/real_sets_three_ways.py [--seed K] [--ablation]

For each set in ``tests/data/real-captures`` the corners are detected once by camval
and given to every method, so the methods differ only in the solve:

* **OpenCV**: ``cv2.calibrateCameraExtended`` (5 coefficients), σ from OpenCV's
  ``stdDeviationsIntrinsics``; every corner kept.
* **camval**: ``calibrate_robust(solver="torch", board_deformation=True,
  reject_outliers=True)``; ``--ablation`` adds a row for each option alone
  (without cross-validation; about a minute more).
* **mrcal**: ``mrcal-calibrate-cameras`` (Debian's mrcal 2.2, system Python) on the
  same corners written as ``corners.vnl`` (missing ChArUco corners as ``-``),
  ``LENSMODEL_OPENCV5`` (the same model as OpenCV's 5 coefficients), its defaults
  otherwise: board warp solved, outlier rejection, regularisation. σ of its
  intrinsics from the solve's own Jacobian, ``σ² (JᵀJ)⁻¹`` with σ² the inlier
  residuals' sum of squares over their degrees of freedom.

Reprojection RMS is camval's: per corner, ``sqrt(mean(dx² + dy²))`` over the
corners each solve kept. Cross-validation: the usable views are split as
:func:`camval.calibrate.crossval.cross_validate` splits them (a ``seed``
permutation, first half A), each half is calibrated by the same method, and the two
models are compared by ``mrcal.projection_diff`` (33 x 25 grid, at infinity, the
rotation between the halves fitted over the whole image, no uncertainty weighting):
the RMS of the difference, px. For the OpenCV row camval's own ``cross_validate``
(OpenCV, its robust drops) is printed beside it. Prints Markdown tables.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from dataclasses import replace as dc_replace
from pathlib import Path

import numpy as np

from camval.calibrate.crossval import cross_validate
from camval.calibrate.opencv import CameraIntrinsics, usable_views
from camval.calibrate.robust import calibrate_robust
from camval.detect.checkerboard import Detection
from camval.detect.images import detect_in_images
from camval.models.camera_export import export_camera
from camval.targets.definitions import load_target

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT / "tests" / "data" / "real-captures"
SYSTEM_PYTHON = "/usr/bin/python3"
SETS = {
    "lifecam-checkerboard-640x480": (
        "*.png",
        'schema = "camval.target/1"\nkind = "checkerboard"\n'
        "inner_corners = [10, 10]\nsquare_size_mm = 25.4\n",
    ),
    "lifecam-charuco-1280x720": (
        "*.jpg",
        'schema = "camval.target/1"\nkind = "charuco"\nsquares = [8, 8]\n'
        'square_size_mm = 25.4\nmarker_size_mm = 19.05\ndictionary = "DICT_4X4_1000"\n',
    ),
}
GRID = (33, 25)


@dataclass
class Row:
    """One method on one set (values None where the method gives none)."""

    method: str
    rms_px: float | None = None
    intrinsics: dict[str, tuple[float, float | None]] = field(default_factory=dict)
    warp_mm: tuple[float, float] | None = None
    warp_std_mm: tuple[float, float] | None = None
    rejected: str = "0"
    cv_rms_px: float | None = None
    note: str = ""
    seconds: float = 0.0


# mrcal's side, run by the system Python: one JSON request on argv, one JSON answer
_MRCAL = r"""
import json, sys
import numpy as np
import mrcal
req = json.loads(sys.argv[1])
if req["what"] == "diff":
    out = []
    for a, b in req["pairs"]:
        ma, mb = mrcal.cameramodel(a), mrcal.cameramodel(b)
        W, H = ma.imagersize()
        difflen = mrcal.projection_diff(
            [ma, mb], gridn_width=req["grid"][0], gridn_height=req["grid"][1],
            distance=None, use_uncertainties=False, focus_radius=100.0 * max(W, H))[0]
        d = difflen[np.isfinite(difflen)]
        out.append(float(np.sqrt(np.mean(d ** 2))))
    print(json.dumps(out))
else:
    m = mrcal.cameramodel(req["model"])
    oi = m.optimization_inputs()
    _, intr = m.intrinsics()
    res = mrcal.residuals_chessboard(oi)
    w = oi["observations_board"][..., 2]
    b, x, J, _ = mrcal.optimizer_callback(**oi, no_factorization=True)
    J = J.toarray()
    nb = int(np.sum(w > 0))
    sigma2 = float(np.sum(res ** 2)) / max(2 * nb - J.shape[1], 1)
    scale = np.ones(J.shape[1])
    mrcal.unpack_state(scale, **oi)
    # columns to unit norm, then the SVD of J itself (the torch solver's recipe)
    cn = np.linalg.norm(J, axis=0)
    cn[cn == 0] = 1.0
    _, s, vt = np.linalg.svd(J / cn, full_matrices=False)
    keep = s > s[0] * 1e-12
    cov = sigma2 * ((vt[keep].T / s[keep] ** 2) @ vt[keep]) / np.outer(cn, cn)
    std = np.sqrt(np.diag(cov)) * scale
    i0 = mrcal.state_index_intrinsics(0, **oi)
    iw = mrcal.state_index_calobject_warp(**oi)
    warp = oi.get("calobject_warp")
    print(json.dumps({
        "intrinsics": [float(v) for v in intr[:4]],
        "intrinsics_std": [float(v) for v in std[i0:i0 + 4]],
        "warp": None if warp is None else [float(v) for v in warp],
        "warp_std": None if iw is None or iw < 0 else [float(v) for v in std[iw:iw + 2]],
        "rms_px": float(np.sqrt(np.mean(np.sum(res ** 2, axis=1)))),
        "outliers_and_missing": int(np.sum(w < 0)),
        "points": int(w.size),
    }))
"""


def _mrcal(request: dict) -> object:
    """Run the system Python's mrcal on one request; its JSON answer."""
    run = subprocess.run(
        [SYSTEM_PYTHON, "-c", _MRCAL, json.dumps(request)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if run.returncode != 0:
        raise RuntimeError(run.stderr.strip().splitlines()[-1] if run.stderr else "mrcal failed")
    return json.loads(run.stdout)


def mrcal_available() -> str:
    """Return why mrcal cannot run here, or "" when it can."""
    if shutil.which("mrcal-calibrate-cameras") is None:
        return "mrcal-calibrate-cameras is not on PATH"
    run = subprocess.run([SYSTEM_PYTHON, "-c", "import mrcal"], capture_output=True, text=True)
    return "" if run.returncode == 0 else f"{SYSTEM_PYTHON} cannot import mrcal"


def detect(name: str, tmp: Path) -> tuple[list[Detection], tuple[int, int], object]:
    """Detect the set's corners with camval."""
    pattern, toml = SETS[name]
    path = tmp / f"{name}.toml"
    path.write_text(toml)
    target = load_target(str(path))
    images = sorted(str(p) for p in (REAL / name).glob(pattern))
    dets, size = detect_in_images(images, target, progress=False)
    return dets, tuple(size), target


def halves(dets: list[Detection], seed: int) -> list[list[Detection]]:
    """The two halves of ``cross_validate`` (other half's views marked not found)."""
    used, _ = usable_views(dets)
    order = np.random.default_rng(seed).permutation(len(used))
    in_a = {id(used[k]) for k in order[: len(used) // 2]}
    out = []
    for keep in (lambda d: id(d) in in_a, lambda d: id(d) not in in_a):
        out.append(
            [
                d if keep(d) or not d.found else dc_replace(d, found=False, reason="other half")
                for d in dets
            ]
        )
    return out


def opencv_plain(dets: list[Detection], corners_mm: np.ndarray, size: tuple[int, int]):
    """``cv2.calibrateCameraExtended``, 5 coefficients, every corner: (K, dist, rms, σ)."""
    import cv2

    used, _ = usable_views(dets)
    obj = [corners_mm[d.ids].astype(np.float32) for d in used]
    img = [d.corners_px.astype(np.float32) for d in used]
    rms, K, dist, _, _, std, _, _ = cv2.calibrateCameraExtended(obj, img, size, None, None)
    n = sum(len(o) for o in obj)
    # OpenCV's rms is per axis pair: sqrt(SSR / N), camval's definition already
    return K, dist.ravel()[:5], float(rms), std.ravel(), n


def _write_model(K, dist, size, path: Path) -> Path:
    """A pinhole5 model as an mrcal .cameramodel (camval's exporter)."""
    cam = CameraIntrinsics("pinhole5", np.asarray(K, float), np.asarray(dist, float), size)
    export_camera(cam, size, "mrcal", path)
    return path


def row_opencv(dets, target, size, seed, tmp: Path) -> tuple[Row, list[Path]]:
    t0 = time.perf_counter()
    K, _, rms, std, n = opencv_plain(dets, target.corners_mm, size)
    names = ("fx", "fy", "cx", "cy")
    vals = (K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    row = Row(
        "OpenCV (pinhole5)",
        rms,
        {k: (float(v), float(s)) for k, v, s in zip(names, vals, std, strict=False)},
    )
    row.rejected = f"0 of {n}"
    models = []
    for h, part in zip("ab", halves(dets, seed), strict=True):
        Kh, dh, *_ = opencv_plain(part, target.corners_mm, size)
        models.append(_write_model(Kh, dh, size, tmp / f"opencv-{h}.cameramodel"))
    cv = cross_validate(dets, target.corners_mm, size, seed=seed)
    row.note = f"camval cross_validate (OpenCV, robust drops): {cv.rms_px:.3f} px"
    row.seconds = time.perf_counter() - t0
    return row, models


def row_camval(dets, target, size, seed, tmp: Path, label: str, halves_too: bool, **opts):
    t0 = time.perf_counter()
    r = calibrate_robust(dets, target.corners_mm, size, solver="torch", **opts)
    row = Row(label, r.rms_px, {k: (getattr(r, k), r.std.get(k)) for k in ("fx", "fy", "cx", "cy")})
    row.warp_mm, row.warp_std_mm = r.board_warp_mm, r.board_warp_std_mm
    rej = r.outlier_rejection
    n_drop = sum(len(v.dropped_corners) for v in r.views)
    if rej is not None:
        row.rejected = f"{rej.rejected} of {rej.corners} (σ {rej.sigma_px:.3f} px)"
    else:
        row.rejected = f"{n_drop} (8σ cut)"
    models = []
    if halves_too:
        for h, part in zip("ab", halves(dets, seed), strict=True):
            rh = calibrate_robust(part, target.corners_mm, size, solver="torch", **opts)
            models.append(_write_model(rh.K, rh.dist, size, tmp / f"{label[:6]}-{h}.cameramodel"))
    row.seconds = time.perf_counter() - t0
    return row, models


def _corners_vnl(
    dets: list[Detection], corners_mm: np.ndarray, path: Path
) -> tuple[int, int, float]:
    """Write mrcal's corners.vnl (frame names, full grid, '-' for missing); (W, H, spacing mm)."""
    xy = corners_mm[:, :2]
    lo = xy.min(axis=0)
    spacing = float(np.min(np.diff(np.unique(np.round(xy[:, 0], 6)))))
    ij = np.round((xy - lo) / spacing).astype(int)
    W, H = int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1
    index = ij[:, 1] * W + ij[:, 0]
    lines = ["# filename x y level"]
    for k, d in enumerate(dets):
        name = f"frame{k:03d}.png"
        if not d.found or len(d.ids) == 0:
            lines.append(f"{name} - - -")
            continue
        grid = np.full((W * H, 2), np.nan)
        grid[index[d.ids]] = d.corners_px
        for x, y in grid:
            lines.append(f"{name} - - -" if np.isnan(x) else f"{name} {x:.6f} {y:.6f} 0")
    path.write_text("\n".join(lines) + "\n")
    return W, H, spacing


def _mrcal_solve(dets, corners_mm, size, focal_px: float, work: Path) -> Path:
    """Run mrcal-calibrate-cameras on the detections; the written model."""
    work.mkdir(parents=True, exist_ok=True)
    W, H, spacing_mm = _corners_vnl(dets, corners_mm, work / "corners.vnl")
    cmd = [
        "mrcal-calibrate-cameras",
        "--corners-cache", str(work / "corners.vnl"),
        "--lensmodel", "LENSMODEL_OPENCV5",
        "--focal", f"{focal_px:.1f}",
        "--imagersize", str(size[0]), str(size[1]),
        "--object-spacing", f"{spacing_mm / 1000.0:.6f}",
        "--object-width-n", str(W),
        "--object-height-n", str(H),
        "--outdir", str(work),
        "frame*.png",
    ]  # fmt: skip
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=work)
    model = work / "camera-0.cameramodel"
    if run.returncode != 0 or not model.exists():
        tail = (run.stderr or run.stdout).strip().splitlines()
        raise RuntimeError(tail[-1] if tail else "mrcal-calibrate-cameras failed")
    return model


def row_mrcal(dets, target, size, seed, tmp: Path, focal_px: float) -> tuple[Row, list[Path]]:
    t0 = time.perf_counter()
    row = Row("mrcal 2.2 (LENSMODEL_OPENCV5)")
    why = mrcal_available()
    if why:
        row.note = f"not run: {why}"
        return row, []
    try:
        model = _mrcal_solve(dets, target.corners_mm, size, focal_px, tmp / "mrcal-all")
        s = _mrcal({"what": "summary", "model": str(model)})
        models = [
            _mrcal_solve(part, target.corners_mm, size, focal_px, tmp / f"mrcal-{h}")
            for h, part in zip("ab", halves(dets, seed), strict=True)
        ]
    except (RuntimeError, subprocess.TimeoutExpired) as exc:
        row.note = f"not run: {exc}"
        return row, []
    missing = sum(len(target.corners_mm) - len(d.ids) for d in dets if d.found) + sum(
        len(target.corners_mm) for d in dets if not d.found
    )
    used = sum(len(d.ids) for d in dets if d.found)
    row.rms_px = s["rms_px"]
    names = ("fx", "fy", "cx", "cy")
    row.intrinsics = dict(
        zip(names, zip(s["intrinsics"], s["intrinsics_std"], strict=True), strict=True)
    )
    if s["warp"] is not None:
        row.warp_mm = tuple(1000.0 * v for v in s["warp"])
        row.warp_std_mm = (
            None if s["warp_std"] is None else tuple(1000.0 * v for v in s["warp_std"])
        )
    row.rejected = f"{s['outliers_and_missing'] - missing} of {used}"
    row.seconds = time.perf_counter() - t0
    return row, models


def _fmt(v: float | None, s: float | None, digits: int = 2) -> str:
    if v is None:
        return "—"
    return f"{v:.{digits}f}" if s is None else f"{v:.{digits}f} ± {s:.{digits}f}"


def table(name: str, rows: list[Row]) -> str:
    head = (
        f"**{name}**\n\n| method | RMS px | fx | fy | cx | cy | warp x mm | warp y mm | "
        "outliers rejected | cross-val RMS px | time s |\n|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        cells = [
            _fmt(*r.intrinsics[k]) if k in r.intrinsics else "—" for k in ("fx", "fy", "cx", "cy")
        ]
        wx = wy = "—"
        if r.warp_mm is not None:
            sx, sy = r.warp_std_mm or (None, None)
            wx, wy = _fmt(r.warp_mm[0], sx, 3), _fmt(r.warp_mm[1], sy, 3)
        rms = "—" if r.rms_px is None else f"{r.rms_px:.4f}"
        cv = "—" if r.cv_rms_px is None else f"{r.cv_rms_px:.3f}"
        lines.append(
            f"| {r.method} | {rms} | {' | '.join(cells)} | {wx} | {wy} | {r.rejected} | {cv} | "
            f"{r.seconds:.0f} |"
        )
    notes = [f"- {r.method}: {r.note}" for r in rows if r.note]
    return "\n".join([*lines, "", *notes])


def run_set(name: str, seed: int, ablation: bool, tmp: Path) -> list[Row]:
    dets, size, target = detect(name, tmp)
    work = tmp / name
    work.mkdir()
    rows, pairs = [], []
    r, m = row_opencv(dets, target, size, seed, work)
    rows.append(r)
    pairs.append(m)
    focal = r.intrinsics["fx"][0]
    variants = [
        (
            "camval torch + deformation + rejection",
            True,
            dict(board_deformation=True, reject_outliers=True),
        )
    ]
    if ablation:
        variants += [
            ("camval torch + deformation", False, dict(board_deformation=True)),
            ("camval torch + rejection", False, dict(reject_outliers=True)),
        ]
    for label, cv_too, opts in variants:
        r, m = row_camval(dets, target, size, seed, work, label, cv_too, **opts)
        rows.append(r)
        pairs.append(m)
    r, m = row_mrcal(dets, target, size, seed, work, focal)
    rows.append(r)
    pairs.append(m)
    todo = [(k, [str(p) for p in m]) for k, m in enumerate(pairs) if len(m) == 2]
    if todo and not mrcal_available():
        diffs = _mrcal({"what": "diff", "grid": list(GRID), "pairs": [p for _, p in todo]})
        for (k, _), d in zip(todo, diffs, strict=True):
            rows[k].cv_rms_px = d
    return rows


def _machine() -> str:
    """CPU model and core count (Linux), else the platform string."""
    import os

    try:
        text = Path("/proc/cpuinfo").read_text()
        cpu = next(ln.split(":", 1)[1].strip() for ln in text.splitlines() if "model name" in ln)
    except (OSError, StopIteration):
        cpu = platform.platform()
    return f"{cpu}, {os.cpu_count()} cores visible"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0, help="seed of the cross-validation split")
    ap.add_argument("--ablation", action="store_true", help="add a row for each option alone")
    args = ap.parse_args()
    print(f"machine: {_machine()}; python {platform.python_version()}; seed {args.seed}\n")
    with tempfile.TemporaryDirectory() as d:
        for name in SETS:
            rows = run_set(name, args.seed, args.ablation, Path(d))
            print(table(name, rows) + "\n")


if __name__ == "__main__":
    main()
