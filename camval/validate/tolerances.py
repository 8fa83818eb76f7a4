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

__all__ = ["CHECK_MODEL_TOLERANCES", "DEFAULT_TOLERANCES", "TolerancesError", "load_tolerances"]

# name: (tolerance, unit, what it bounds). Each default is at most three times the
# floor that camval validate measures at its defaults (15 views, 1280 x 960 px of
# 20 um, f/8, 16 spp, seed 0) on the shipped double-Gauss, wide-angle and fisheye,
# with camval's corner detector; the worst of the three is given with each. A
# tolerance is never raised: a calibrated comparison whose σ (``Comparison.sigma``)
# exceeds a third of its tolerance is inconclusive, not passed (camval.verdicts).
DEFAULT_TOLERANCES: dict[str, tuple[float, str, str]] = {
    "focal_length_pct": (
        0.5,  # floor 0.187 (fisheye); double-Gauss 0.010, wide 0.045
        "%",
        "|fx / (f_eq / pitch) - 1| and the same for fy",
    ),
    "principal_point_px": (
        1.2,  # floor 0.47 (wide); double-Gauss 0.43, fisheye 0.40
        "px",
        "distance of (cx, cy) from the optical axis on the sensor",
    ),
    "distortion_mapping_max_px": (
        3.0,  # floor 1.83 (fisheye); double-Gauss 1.26, wide 0.31
        "px",
        "largest radial mapping difference, model vs real chief ray, over the sensor",
    ),
    # floor 0.73 (fisheye); double-Gauss 0.31, wide 0.15
    "distortion_mapping_rms_px": (1.0, "px", "RMS of that difference"),
    "projection_difference_max_px": (
        3.0,  # floor 1.84 (fisheye); double-Gauss 1.46, wide 0.45
        "px",
        "largest pixel difference over a grid, after the best small rotation",
    ),
    # floor 0.84 (fisheye); double-Gauss 0.23, wide 0.20
    "projection_difference_rms_px": (1.0, "px", "RMS of that difference"),
    "falloff_max_abs": (
        0.01,  # floor 0.0037 (wide); fisheye 0.0029, double-Gauss 0.0021
        "",
        "largest |fitted falloff - relative illumination| (1 = centre signal)",
    ),
    # floor 0.146 (wide); fisheye 0.121, double-Gauss 0.096
    "reprojection_rms_px": (0.4, "px", "calibration reprojection RMS"),
    "non_centrality_px": (
        1.0,  # floor 0.65 (fisheye; boards are placed to keep it under 0.8 of this)
        "px",
        "image shift of the widest field between the nearest and farthest boards from the entrance pupil's movement",
    ),
}


# check-model renders and calibrates nothing: its comparisons carry no calibration
# noise, only the claimed model's own departure from the prescription (a pinhole5 fit
# to the double-Gauss's traced mapping departs from it by under 1e-3 px). A claimed
# model whose focal length is 0.2 % off (1.6 px at the corner of a 1280 x 960 frame)
# or whose mapping is 1 px off at the sensor corner fails these.
CHECK_MODEL_TOLERANCES: dict[str, tuple[float, str, str]] = {
    "focal_length_pct": (0.1, "%", DEFAULT_TOLERANCES["focal_length_pct"][2]),
    "principal_point_px": (2.0, "px", DEFAULT_TOLERANCES["principal_point_px"][2]),
    "distortion_mapping_max_px": (0.5, "px", DEFAULT_TOLERANCES["distortion_mapping_max_px"][2]),
    "distortion_mapping_rms_px": (0.2, "px", "RMS of that difference"),
    "projection_difference_max_px": (
        0.5,
        "px",
        DEFAULT_TOLERANCES["projection_difference_max_px"][2],
    ),
    "projection_difference_rms_px": (0.2, "px", "RMS of that difference"),
}


class TolerancesError(CamvalError, ValueError):
    """A tolerances file that cannot be read or names unknown comparisons."""


def load_tolerances(
    path: str | Path | None,
    lens_name: str,
    defaults: dict[str, tuple[float, str, str]] | None = None,
) -> dict[str, float]:
    """Return the tolerances for one lens.

    Defaults (``DEFAULT_TOLERANCES``, with ``defaults`` over them), then the
    file's ``[tolerances]``, then its ``[lens."NAME"]`` table.
    """
    tol = {k: v[0] for k, v in {**DEFAULT_TOLERANCES, **(defaults or {})}.items()}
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
