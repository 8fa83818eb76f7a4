"""The real photograph sets in ``tests/data/real-captures`` and the boards they show.

See ``tests/data/real-captures/SOURCES.md`` for their provenance and licence.
Used by the benchmarks that run on real photographs.
"""

from __future__ import annotations

from pathlib import Path

from camval.targets.definitions import CharucoBoard, Checkerboard

REAL = Path(__file__).resolve().parent / "data" / "real-captures"
"""The folder of the real sets."""


def real_sets() -> list[tuple[str, str, Checkerboard | CharucoBoard]]:
    """Return each real set's folder name, its images' glob pattern and its board."""
    return [
        (
            "lifecam-checkerboard-640x480",
            "*.png",
            Checkerboard(name="lifecam_10x10", inner_corners=(10, 10), square_size_mm=25.4),
        ),
        (
            "lifecam-charuco-1280x720",
            "*.jpg",
            CharucoBoard(
                name="lifecam_charuco",
                squares=(8, 8),
                square_size_mm=25.4,
                marker_size_mm=19.05,
                dictionary="DICT_4X4_1000",
            ),
        ),
    ]
