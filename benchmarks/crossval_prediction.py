"""Cross-validation: the halves' measured difference against their covariances' prediction.

For synthetic sets where the model is right (pinhole5 and fisheye cameras,
``tests/calibrate/crossval_sets.py``), a wrong one (a wide fisheye calibrated as
pinhole5), corner errors with fields over each view, and corners detected on
camval's renders, the ratio measured / predicted RMS inside the boards'
coverage over seeds: median, RMS, 5-95 %, the mean p-value (0.5 for a right
prediction) and the verdicts; then the real LifeCam sets, seed by seed, with
the causes the residuals show. Prints Markdown tables (BENCHMARKS.md,
"Cross-validation: measured against predicted")::

    python benchmarks/crossval_prediction.py [--seeds 20] [--rendered 3] [--real-seeds 5]
        [--only synthetic,rendered,real]

About 2.5 minutes with the defaults on a 2-core box (BENCHMARKS.md's table: --seeds 30,
4 minutes).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from camval.calibrate.corner_errors import estimate_corner_error_model  # noqa: E402
from camval.calibrate.crossval import cross_validate  # noqa: E402
from tests.calibrate import crossval_sets as cs  # noqa: E402

REAL = ROOT / "tests" / "data" / "real-captures"


def summary(name: str, runs: list, seconds: float) -> str:
    """One Markdown row of a set of cross-validations."""
    r = np.array([x.ratio for x in runs], dtype=float)
    full = np.array([x.rms_px / x.predicted_rms_px for x in runs])
    p = np.mean([x.p_value for x in runs])
    verdicts = [x.verdict for x in runs]
    counts = "/".join(str(verdicts.count(v)) for v in ("pass", "inconclusive", "fail"))
    lo, hi = np.percentile(r, [5, 95])
    return (
        f"| {name} | {len(runs)} | {np.median(r):.2f} | {np.sqrt(np.mean(r**2)):.2f} | "
        f"{lo:.2f}-{hi:.2f} | {p:.2f} | {counts} | {np.median(full):.2f} | "
        f"{seconds / len(runs):.2f} |"
    )


HEADER = (
    "| set | splits | ratio median | ratio RMS | 5-95 % | mean p | pass/inconcl./fail "
    "| full-image ratio median | s / split |\n|---|---|---|---|---|---|---|---|---|"
)


def synthetic(seeds: int) -> list[str]:
    rows = []
    cases = [
        ("pinhole5, right model (0.2 px)", lambda s: cs.right_model("pinhole5", s), {}),
        (
            "fisheye, right model (0.2 px)",
            lambda s: cs.right_model("fisheye", s),
            {"camera_model": "fisheye"},
        ),
        ("wide fisheye as pinhole5 (wrong, 0.1 px)", cs.wrong_model, {}),
        ("wide fisheye as fisheye (right, 0.1 px)", cs.wrong_model, {"camera_model": "fisheye"}),
        (
            "view fields 0.15 px + 0.1 px iid, independent",
            lambda s: cs.with_errors(s, cs.VIEW_FIELD),
            {},
        ),
        (
            "view fields 0.15 px + 0.1 px iid, field model",
            lambda s: cs.with_errors(s, cs.VIEW_FIELD),
            {"corner_errors": cs.VIEW_FIELD},
        ),
    ]
    for name, make, kw in cases:
        t = time.perf_counter()
        runs = [
            cross_validate(make(s), cs.BOARD.corners_mm, cs.SIZE, seed=s, **kw)
            for s in range(seeds)
        ]
        rows.append(summary(name, runs, time.perf_counter() - t))
        print(rows[-1], flush=True)
    return rows


def rendered(sets: int, splits: int = 3) -> list[str]:
    independent, field, models = [], [], []
    t = time.perf_counter()
    for seed in range(sets):
        dets, truth, size = cs.rendered_set(seed)
        errors = [d.corners_px - tr for d, tr in zip(dets, truth, strict=True)]
        model = estimate_corner_error_model(errors, truth)
        models.append(model)
        for split in range(splits):
            independent.append(cross_validate(dets, cs.BOARD.corners_mm, size, seed=split))
            field.append(
                cross_validate(dets, cs.BOARD.corners_mm, size, seed=split, corner_errors=model)
            )
    seconds = time.perf_counter() - t
    for m in models:
        print(
            f"  error model: iid {m.iid_px:.3f} px, view field {m.view_px:.3f} px "
            f"({m.view_length_px:g} px), shared {m.shared_px:.3f} px ({m.shared_length_px:g} px)"
        )
    name = f"camval renders, dgauss 640x480 4 spp ({sets} sets x {splits} splits)"
    rows = [
        summary(f"{name}, independent", independent, seconds / 2),
        summary(f"{name}, field model", field, seconds / 2),
    ]
    for r in rows:
        print(r, flush=True)
    return rows


def _p(p: float) -> str:
    return f"{p:.2g}" if p >= 1e-12 else "<1e-12"


def real(seeds: int) -> list[str]:
    from camval.detect.images import detect_in_images
    from tests.real_sets import real_sets

    sets = real_sets()
    rows = [
        "| set | seed | measured px | predicted px | ratio | p | verdict | causes seen "
        "| full-image measured / predicted px |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    print("\n".join(rows), flush=True)
    for folder, pattern, target in sets:
        paths = [str(p) for p in sorted((REAL / folder).glob(pattern))]
        dets, size = detect_in_images(paths, target, progress=False)
        for seed in range(seeds):
            cv = cross_validate(dets, target.corners_mm, size, seed=seed)
            causes = "; ".join(c.text for c in cv.residual_checks.ranked()) or "none"
            rows.append(
                f"| {folder} | {seed} | {cv.covered_rms_px:.3f} | "
                f"{cv.covered_predicted_rms_px:.3f} | {cv.ratio:.2f} | {_p(cv.p_value)} | "
                f"{cv.verdict} | {causes} | {cv.rms_px:.2f} / {cv.predicted_rms_px:.2f} |"
            )
            print(rows[-1], flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="synthetic seeds per case")
    ap.add_argument("--rendered", type=int, default=3, help="rendered sets (3 splits each)")
    ap.add_argument("--real-seeds", type=int, default=5, help="split seeds per real set")
    ap.add_argument("--only", default="synthetic,rendered,real")
    args = ap.parse_args()
    parts = set(args.only.split(","))
    t = time.perf_counter()
    if parts & {"synthetic", "rendered"}:
        print(HEADER)
    if "synthetic" in parts:
        synthetic(args.seeds)
    if "rendered" in parts:
        rendered(args.rendered)
    if "real" in parts:
        print()
        real(args.real_seeds)
    print(f"\n{time.perf_counter() - t:.0f} s")


if __name__ == "__main__":
    main()
