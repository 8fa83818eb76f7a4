"""Import pbrt "realistic camera" lens tables (``.dat``).

pbrt-v4 reads four whitespace-separated columns per interface, object side first:
``radius thickness n aperture`` in mm, where ``thickness`` is the distance *to the
next* interface, ``n`` the index after the interface (0 on the stop row, treated as
air), ``aperture`` the clear **diameter**, and radius 0 marks the aperture stop.
That is the convention of the ``*.NNmm.dat`` files.

The unscaled files of the same collection (``dgauss.dat``, ``wide.dat``, ...) write
the separation *before* each interface in the second column (first row 0, column
header ``axpos``). Read as pbrt reads them they give wrong lenses. They are
recognised by their signature, a first-row separation of 0 with a non-zero last
row, and refused unless ``convention="separation-before"`` is asked for, which
shifts the column by one row. The column header alone is not a safe signature:
``dgauss.50mm.dat`` also says ``axpos`` but follows pbrt's convention.

pbrt gives one index per glass and no dispersion; ``abbe="nearest"`` fills in the
Abbe number of the catalog glass nearest by n_d and notes which it was.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

from camval.errors import LensFileError
from camval.optics.glass import AIR, Material, nearest_glass
from camval.optics.prescription import Prescription, Surface

__all__ = ["DatConvention", "read_pbrt_dat"]

DatConvention = Literal["auto", "separation-after", "separation-before"]


def read_pbrt_dat(
    path: str | Path,
    *,
    convention: DatConvention = "auto",
    abbe: Literal["none", "nearest"] = "none",
    name: str | None = None,
) -> Prescription:
    """Read a pbrt lens table.

    Parameters
    ----------
    path : str or Path
        The ``.dat`` file.
    convention : {"auto", "separation-after", "separation-before"}
        ``"auto"`` reads pbrt's convention and refuses a file that carries the
        separation-before signature. ``"separation-before"`` converts such a file.
    abbe : {"none", "nearest"}
        ``"nearest"`` assigns each glass the Abbe number of the nearest catalog
        glass by n_d (keeping the file's n_d) and records it in the material note.
    name : str, optional
        Lens name; default the file name without ``.dat``.

    Returns
    -------
    Prescription

    Raises
    ------
    LensFileError
        Unreadable numbers, a row that is not four columns, the separation-before
        signature under ``"auto"``.
    PrescriptionError
        An unphysical lens.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise LensFileError(path, f"cannot read the file ({exc.strerror})") from None
    rows, comments = _table_rows(text, path)
    separations = _separations_after(rows, convention, path)
    surfaces = [
        _surface(lineno, values, thickness, abbe, path)
        for (lineno, values), thickness in zip(rows, separations, strict=True)
    ]
    stem = path.name[: -len(".dat")] if path.name.endswith(".dat") else path.stem
    source = {"via": f"pbrt lens table {path.name}"}
    if comments:
        source["notes"] = " / ".join(comments)
    return Prescription(
        name=name or stem,
        surfaces=tuple(surfaces),
        title=comments[0] if comments else "",
        source=source,
        path=path,
        source_format="pbrt-dat",
    )


def _table_rows(text: str, path: Path) -> tuple[list[tuple[int, list[float]]], list[str]]:
    """Return the table's rows ``(line, [radius, thickness, n, aperture])`` and its comments.

    Only the comments before the first row are kept (the first is the title).

    Raises
    ------
    LensFileError
        A value that is not a number, a row that is not four columns, fewer than two rows.
    """
    rows: list[tuple[int, list[float]]] = []
    comments: list[str] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        body, _, comment = raw.partition("#")
        if comment.strip() and not rows:
            comments.append(comment.strip().strip('"').strip())
        fields = body.split()
        if not fields:
            continue
        try:
            values = [float(f) for f in fields]
        except ValueError:
            bad = next(f for f in fields if not _is_float(f))
            raise LensFileError(path, f"{bad!r} is not a number", lineno) from None
        if len(values) != 4:
            raise LensFileError(
                path,
                f"{len(values)} values on this row; pbrt rows are: radius thickness n aperture",
                lineno,
            )
        rows.append((lineno, values))
    if len(rows) < 2:
        raise LensFileError(path, "fewer than two lens rows")
    return rows, comments


def _separations_after(
    rows: list[tuple[int, list[float]]], convention: DatConvention, path: Path
) -> list[float]:
    """Return each row's distance to the next interface, mm, under ``convention``.

    Raises
    ------
    LensFileError
        The separation-before signature under ``"auto"``, or a table that does not
        look like ``"separation-before"`` when that is asked for.
    """
    signature = rows[0][1][1] == 0.0 and rows[-1][1][1] != 0.0
    if convention == "auto" and signature:
        raise LensFileError(
            path,
            "this table writes the separation BEFORE each surface (first row 0, last row "
            f"{rows[-1][1][1]:g}), as the unscaled pbrt files with an 'axpos' column do; "
            "pbrt would misread it. Convert it with convention 'separation-before' "
            "(camval lens convert --dat-convention separation-before)",
            rows[0][0],
        )
    if convention == "separation-before":
        if rows[0][1][1] != 0.0:
            raise LensFileError(
                path,
                f"first row's separation is {rows[0][1][1]:g}, not 0: this file does not "
                "look like the separation-before convention",
                rows[0][0],
            )
        return [r[1][1] for r in rows[1:]] + [0.0]
    return [r[1][1] for r in rows]


def _surface(lineno: int, values: list[float], thickness: float, abbe: str, path: Path) -> Surface:
    """Return the Surface of one row (radius 0: the stop, in air).

    Raises
    ------
    LensFileError
        A stop row with a glass index.
    """
    radius, _, n, aperture = values
    is_stop = radius == 0.0
    if is_stop and n not in (0.0, 1.0):
        raise LensFileError(
            path,
            f"the stop row (radius 0) has index {n:g}; pbrt's stop sits in air (n 0 or 1)",
            lineno,
        )
    material = AIR if n in (0.0, 1.0) else _glass(n, abbe)
    return Surface(
        radius_mm=math.inf if is_stop else radius,
        thickness_mm=thickness,
        material=material,
        semi_diameter_mm=aperture / 2.0,
        is_stop=is_stop,
        line=lineno,
    )


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _glass(n_d: float, abbe: str) -> Material:
    if abbe == "none":
        return Material(n_d=n_d)
    g = nearest_glass(n_d)
    return Material(
        n_d=n_d,
        V_d=g.V_d,
        note=(
            f"n_d as in the source; V_d of {g.name} (n_d {g.n_d:.5f}), the nearest catalog "
            "glass by n_d: the source names no glass"
        ),
    )
