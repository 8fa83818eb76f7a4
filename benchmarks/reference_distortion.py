"""Independent real-chief-ray distortion of the double-Gauss, computed with Optiland.

Run outside camval's environment (see reference_paraxial.py); writes
tests/data/reference_distortion.json. Optiland's distortion analysis traces the
chief ray of each field (f-tan reference, film at paraxial focus, d line).
"""

from __future__ import annotations

import json
import sys
from importlib.metadata import version

import numpy as np
from optiland.analysis import Distortion
from reference_paraxial import LENSES, ROOT, build, rows

OUT = ROOT / "tests" / "data" / "reference_distortion.json"


def distortion_pct(mode: str) -> tuple[np.ndarray, np.ndarray]:
    lens = build(rows(LENSES / "dgauss.50mm.dat"))
    lens.fields.add(y=22.0)  # maximum field, deg; fields are sampled from 0 to 22
    lens.updater.image_solve()  # film at the paraxial focus
    lens.updater.update()
    lens.ray_tracer.set_aiming(mode, max_iter=50, tol=1e-12)
    analysis = Distortion(lens, wavelengths=[0.5875618], num_points=23)
    return np.linspace(0.0, 22.0, 23), np.ravel(np.asarray(analysis.data[0]))


def main() -> int:
    result = {
        "engine": f"optiland {version('optiland')}",
        "lens": "dgauss.50mm",
        "wavelength_nm": 587.5618,
        "reference": "f-tan, film at paraxial focus",
        "field_deg": None,
        "distortion_pct": {},
    }
    for mode in ("paraxial", "iterative"):
        field, pct = distortion_pct(mode)
        result["field_deg"] = field.tolist()
        result["distortion_pct"][mode] = pct.tolist()
        print(mode, "20 deg:", pct[20])
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
