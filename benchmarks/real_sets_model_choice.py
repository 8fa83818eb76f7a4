"""Every camera-model family on the real photo sets, and ``--camera-model auto``'s choice.

Usage: python benchmarks/real_sets_model_choice.py [--seed K]

For each set in ``tests/data/real-captures`` (provenance and licence in its
SOURCES.md) the corners are detected once by camval and every family of
:data:`camval.calibrate.model_choice.AUTO_FAMILIES` is fitted and tested as
``calibrate --camera-model auto`` does (OpenCV's solver for its families, the torch
solver for the double sphere and EUCM, the split of ``--seed``). Prints one
Markdown table per set and the choice with its reason.
"""

from __future__ import annotations

import argparse
import time

from camval.calibrate.model_choice import choose_photo_model
from camval.detect.images import detect_in_images
from tests.real_sets import REAL, real_sets


def _num(v: float | None, fmt: str = ".3g") -> str:
    return "n/a" if v is None else format(v, fmt)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for name, pattern, board in real_sets():
        images = sorted(str(p) for p in (REAL / name).glob(pattern))
        dets, size = detect_in_images(images, board)
        t0 = time.perf_counter()
        choice = choose_photo_model(dets, board.corners_mm, tuple(size), seed=args.seed)
        seconds = time.perf_counter() - t0
        print(f"\n{name}: {len(images)} images, {size[0]} x {size[1]} px ({seconds:.0f} s)\n")
        print(
            "| family | parameters | RMS px | cross-val px | predicted px | verdict "
            "| structure p | noise p | holds |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for f in choice.table:
            print(
                f"| {f.name} | {f.parameters} | {_num(f.rms_px, '.4f')} "
                f"| {_num(f.cross_validation_rms_px)} | {_num(f.predicted_rms_px)} "
                f"| {f.cross_validation_verdict} | {_num(f.structure_p_value, '.2g')} "
                f"| {_num(f.excess_residual_p_value, '.2g')} | {'yes' if f.holds else 'no'} |"
            )
        print(f"\nchosen: {choice.reason}")


if __name__ == "__main__":
    main()
