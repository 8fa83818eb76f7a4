"""Tolerances of the validation comparisons: documented defaults, overridden by a file.

A tolerances file is TOML::

    [tolerances]              # for every lens
    focal_length_pct = 0.5

    [lens."fisheye.10mm"]     # for one lens (by name)
    projection_difference_rms_px = 0.5
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from camval.errors import CamvalError

__all__ = ["DEFAULT_TOLERANCES", "TolerancesError", "load_tolerances"]

# name: (tolerance, unit, what it bounds)
DEFAULT_TOLERANCES: dict[str, tuple[float, str, str]] = {
    "focal_length_pct": (
        0.5,
        "%",
        "|fx / (f_eq / pitch) - 1| and the same for fy (or 3 std, if larger)",
    ),
    "principal_point_px": (
        5.0,
        "px",
        "distance of (cx, cy) from the optical axis on the sensor (or 3 std)",
    ),
    "distortion_mapping_max_px": (
        3.0,
        "px",
        "largest radial mapping difference, model vs real chief ray, over the sensor",
    ),
    "distortion_mapping_rms_px": (0.75, "px", "RMS of that difference"),
    "projection_difference_max_px": (
        3.0,
        "px",
        "largest pixel difference over a grid, after the best small rotation",
    ),
    "projection_difference_rms_px": (0.75, "px", "RMS of that difference"),
    "falloff_max_abs": (
        0.02,
        "",
        "largest |fitted falloff - relative illumination| (1 = centre signal)",
    ),
    "reprojection_rms_px": (0.5, "px", "calibration reprojection RMS"),
    "non_centrality_px": (
        1.0,
        "px",
        "image shift of the widest field between the nearest and farthest boards from the entrance pupil's movement",
    ),
}


class TolerancesError(CamvalError, ValueError):
    """A tolerances file that cannot be read or names unknown comparisons."""


def load_tolerances(path: str | Path | None, lens_name: str) -> dict[str, float]:
    """Return the tolerances for one lens.

    Defaults, then the file's ``[tolerances]``, then its ``[lens."NAME"]`` table.
    """
    tol = {k: v[0] for k, v in DEFAULT_TOLERANCES.items()}
    if path is None:
        return tol
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise TolerancesError(f"{p}: cannot read tolerances ({exc})") from None
    for table in (doc.get("tolerances", {}), doc.get("lens", {}).get(lens_name, {})):
        for key, value in table.items():
            if key not in tol:
                raise TolerancesError(
                    f"{p}: unknown tolerance {key!r}; known: {', '.join(sorted(tol))}"
                )
            if not isinstance(value, int | float) or value < 0:
                raise TolerancesError(f"{p}: tolerance {key} must be a number >= 0, got {value!r}")
            tol[key] = float(value)
    return tol
