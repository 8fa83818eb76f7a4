"""Independent paraxial reference for the shipped pbrt lenses, computed with Optiland.

Optiland is an established open-source optical design engine, not a camval
dependency. Run this script in a separate environment that has it::

    python3 -m venv /tmp/refvenv && /tmp/refvenv/bin/pip install optiland==0.6.3
    /tmp/refvenv/bin/python benchmarks/reference_paraxial.py

It reads the pbrt tables in tests/data/reference-lenses with its own minimal parser
(no camval code), builds each lens in Optiland with the indices as given, the stop
floating at its full diameter, and writes tests/data/reference_paraxial.json, the
golden values that tests/optics/test_reference_lenses.py compares camval with.
"""

from __future__ import annotations

import json
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np
from optiland import optic
from optiland.materials import IdealMaterial
from optiland.physical_apertures import RadialAperture

ROOT = Path(__file__).resolve().parents[1]
LENSES = ROOT / "tests" / "data" / "reference-lenses"
OUT = ROOT / "tests" / "data" / "reference_paraxial.json"
NAMES = ["dgauss.50mm", "telephoto.250mm", "wide.22mm", "fisheye.10mm"]


def rows(path: Path) -> list[list[float]]:
    out = []
    for line in path.read_text().splitlines():
        body = line.split("#")[0].split()
        if body:
            out.append([float(v) for v in body])
    return out


def build(table: list[list[float]]) -> optic.Optic:
    lens = optic.Optic()
    lens.surfaces.add(index=0, radius=np.inf, thickness=np.inf)
    stop_diameter = None
    for i, (radius, thickness, n, aperture) in enumerate(table, start=1):
        is_stop = radius == 0
        if is_stop:
            stop_diameter = aperture
        material = "air" if n in (0, 1) else IdealMaterial(n=n, k=0)
        lens.surfaces.add(
            index=i,
            radius=np.inf if is_stop else radius,
            thickness=thickness if i < len(table) else 0.0,
            material=material,
            is_stop=is_stop,
            **({"aperture": RadialAperture(r_max=aperture / 2)} if is_stop else {}),
        )
    lens.surfaces.add(index=len(table) + 1)
    lens.set_aperture(aperture_type="float_by_stop_size", value=stop_diameter)
    lens.fields.set_type("angle")
    lens.fields.add(y=0)
    lens.wavelengths.add(value=0.5875618, is_primary=True)
    return lens


def scalar(x: object) -> float:
    return float(np.ravel(np.asarray(x))[0])


def main() -> int:
    result = {
        "engine": f"optiland {version('optiland')}",
        "wavelength_nm": 587.5618,
        "note": "indices as given in the pbrt tables; stop floating at its full diameter",
        "lenses": {},
    }
    for name in NAMES:
        lens = build(rows(LENSES / f"{name}.dat"))
        par = lens.paraxial
        # Back focal length: marginal ray height and slope at the last lens surface
        y, u = par.marginal_ray()
        y, u = np.ravel(y), np.ravel(u)
        result["lenses"][name] = {
            "efl_mm": scalar(par.f2()),
            "bfl_mm": float(-y[-2] / u[-2]),
            "entrance_pupil_z_mm": scalar(par.EPL()),
            "entrance_pupil_diameter_mm": scalar(par.EPD()),
            "f_number": scalar(par.FNO()),
        }
        print(name, result["lenses"][name])
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
