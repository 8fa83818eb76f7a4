"""Regenerate lenses/README.md: python tools/make_lens_readme.py > lenses/README.md"""

from __future__ import annotations

import json
from pathlib import Path

from camval.optics import load_lens, paraxial_analysis
from camval.optics.library import library_table, list_lenses

ref = json.loads(Path("tests/data/reference_paraxial.json").read_text())
rows = [
    "| lens | EFL camval | EFL Optiland | BFL camval | BFL Optiland | f/# camval | f/# Optiland | max abs. diff. (mm) |",
    "|---|---|---|---|---|---|---|---|",
]
for name, r in ref["lenses"].items():
    d = paraxial_analysis(load_lens(name))
    diff = max(
        abs(d.efl_mm - r["efl_mm"]),
        abs(d.bfl_mm - r["bfl_mm"]),
        abs(d.entrance_pupil.z_mm - r["entrance_pupil_z_mm"]),
    )
    rows.append(
        f"| `{name}` | {d.efl_mm:.6f} | {r['efl_mm']:.6f} | {d.bfl_mm:.6f} | {r['bfl_mm']:.6f} | {d.f_number:.5f} | {r['f_number']:.5f} | {diff:.1e} |"
    )


def _short_via(via: str) -> str:
    """Repository and path of a transcription, without the commit."""
    return via.split(" @ ")[0]


patent_rows = [
    "| lens | patent, example | transcribed from | EFL mm | BFL mm | f/# | half field ° | elements / groups (maker) |",
    "|---|---|---|---|---|---|---|---|",
]
patent_notes = []
for path in list_lenses():
    p = load_lens(path)
    if "patent" not in p.source:
        continue
    d = paraxial_analysis(p)
    eg = (
        p.source.get("elements_groups", "")
        .split(" (")[0]
        .replace(" elements in ", " / ")
        .replace(" groups", "")
    )
    patent_rows.append(
        f"| `{p.name}` | {p.source['patent']}, {p.source['example']} | {_short_via(p.source['via'])} | "
        f"{d.efl_mm:.2f} | {d.bfl_mm:.2f} | {d.f_number_wide_open:.2f} | {p.half_field_deg:g} | {eg} |"
    )
    patent_notes.append(
        f"- `{p.name}`. Corrections: {p.source['corrections']} Unresolved: {p.source['unresolved']}"
    )

print(f"""# Lens library

Native camval lens files (`camval.lens/1` TOML). Load one by its name
(`camval lens info dgauss.50mm`, `camval.load_lens("dgauss.50mm")`) or by path.
Values below are camval's paraxial results at the d line (587.5618 nm), object at
infinity, stop wide open; `tests/optics/test_reference_lenses.py` keeps this table
equal to what camval computes.

{library_table()}

## The pbrt lenses

`dgauss.50mm`, `telephoto.250mm`, `wide.22mm` and `fisheye.10mm` are the pbrt-v4
lens tables of `tests/data/reference-lenses/` in the repository (provenance, commits and licence
situation in its SOURCES.md, repeated in each file's `[source]` table), converted
with

    camval lens convert tests/data/reference-lenses/NAME.dat lenses/NAME.toml --abbe-from-catalog

pbrt gives one index per glass and names no glass. The index is kept exactly as
pbrt gives it (so the d-line values above are the design's). Each glass gets the
Abbe number of the catalog glass nearest by n_d, and its `note` says which glass
that was; the dispersion is therefore an assumption, not the designer's glass. The
pbrt stop row (radius 0) is a flat surface with `stop = true`.

The unscaled pbrt files (`dgauss.dat`, ...) write the separation before each
surface (`axpos`); camval refuses them unless asked for
`--dat-convention separation-before`, and then reads each one as its scaled sibling
x (100 / f) (tested). Note that `dgauss.50mm.dat` also has an `axpos` column header
while following pbrt's convention: the header is not what camval goes by.

## Against an established optical design engine

Optiland {ref["engine"].split()[-1]} (`benchmarks/reference_paraxial.py`, run outside
camval's environment; golden values in `tests/data/reference_paraxial.json`), same
indices, stop floating at its full diameter. The issue's target: EFL and BFL within
1e-4 mm, f-number within 1e-3.

{chr(10).join(rows)}

## Patent lenses

Real camera lenses, each one numerical example of a patent, transcribed from a
public copy and checked as each file's `[source]` table says (`patent`, `example`,
`via`, `transcription_check`, `corrections`, `unresolved`, `semi_diameters`). The
patents themselves are not in the stored corpora; eight tables were checked
second-hand, against a public project's audit logs that state they read the patent
PDFs and quote their tables and stated values (corrections: Z 14-30 mm r1 and one
index, RF 16 mm r4 and L3's glass, the fisheye's stop gap from the patent's own f,
Bf and condition (1)); the EF 50 mm against a second transcription (L1 1.62280, L3
V_d 32.1, L4/L5 at five decimals, L6 V_d 50.2). Also checked: glass-map plausibility
of every (n_d, V_d) and the maker's published element/group count. Patents give no clear
apertures: the semi-diameters are derived (real rays at the nominal F-number and
half field, cut back where edges would collide), so vignetting is an estimate.
The EFL of a marketed "50 mm" is the design's (51.57 mm here). Values below are
camval's paraxial results (d line, infinity focus, stop wide open);
`tests/optics/test_patent_lenses.py` checks them.

{chr(10).join(patent_rows)}

{chr(10).join(patent_notes)}

## Closed-form lenses

`singlet.bk7` (biconvex N-BK7, stop 6 mm in front) and `achromat.100mm` (cemented
N-BK7/N-SF5 doublet) have catalog glasses with Sellmeier dispersion. Their EFL and
BFL are tested against the lensmaker's thick-lens equation and against the 2x2
matrix method; the achromat's F-to-C focus shift is tested to be under a tenth of
a singlet's.
""")
