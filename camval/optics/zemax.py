"""Import Zemax OpticStudio sequential lens files (``.zmx``).

Read: ``UNIT`` (lens units), ``GCAT`` (the glass catalogs the file's glass names
come from), ``SURF n`` blocks with ``TYPE STANDARD`` (sphere or conic) or
``TYPE EVENASPH`` (even asphere), ``CURV`` (curvature, 1/length), ``CONI`` (conic
constant), ``PARM 1..8`` of an even asphere (coefficients of r², r⁴, ..., r¹⁶),
``DISZ`` (thickness to the next surface), ``GLAS`` (a catalog name, or a model
glass ``___BLANK`` with n_d and V_d), ``DIAM`` (semi-diameter) and ``STOP``.
Surface 0 (the object) and the image surface are dropped.

``MIRR`` is OpticStudio's mirror-substrate setting, written on every surface of
every file (``MIRR 2 0``); it does not make a surface a mirror and is ignored. A
mirror is ``GLAS MIRROR``, and is refused. Anything else that would change the
optics but is not read (other surface types, decentres, tilts, obscurations) is
refused with the surface named, never silently ignored. Files in UTF-16 (as
OpticStudio writes them, little-endian with a byte-order mark) or UTF-8 are
accepted.

Glass names are resolved through the file's ``GCAT`` catalogs (all of camval's
makers' catalogs when the line is absent) with the catalog's own dispersion data
(:func:`camval.optics.glass.find_maker_glass`); only a name that none of them has
falls back to the n_d and V_d written on the ``GLAS`` line, with a note on the
material saying so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from camval.errors import GlassError, LensFileError, UnitError
from camval.optics.glass import AIR, MAKER_CATALOGS, Material, find_maker_glass
from camval.optics.prescription import Prescription, Surface

__all__ = ["read_zemax_zmx"]

_UNITS = {"MM": 1.0, "CM": 10.0, "METER": 1000.0, "M": 1000.0, "IN": 25.4}
_SURFACE_TYPES = ("STANDARD", "EVENASPH")
_EVENASPH_TERMS = 8  # PARM 1..8: coefficients of r^2, r^4, ..., r^16
_IGNORED = {
    "COMM",
    "HIDE",
    "SLAB",
    "POPS",
    "FLAP",
    "MAZH",
    "COAT",
    "MIRR",  # mirror-substrate setting (on every surface); a mirror is GLAS MIRROR
    "XDAT",
    "VDSZ",
    "MEMA",
    "OEMA",
    "CLAP",
    "FIMP",
    "MOD",
    "BLNK",
    "FLAG",
}
_REFUSED = {
    "DECX": "a decentre",
    "DECY": "a decentre",
    "TILTX": "a tilt",
    "TILTY": "a tilt",
    "COBS": "a central obscuration",
}


@dataclass
class _RawSurface:
    number: int
    line: int
    kind: str = "STANDARD"
    curvature: float = 0.0
    conic: float = 0.0
    parms: dict[int, tuple[float, int]] = field(default_factory=dict)
    thickness: float = 0.0
    glass: tuple[str, list[str]] | None = None
    semi_diameter: float | None = None
    stop: bool = False
    comment: str = ""
    extra: dict[str, str] = field(default_factory=dict)


@dataclass
class _ZmxFile:
    """The records of a .zmx file that camval reads, before any check across surfaces.

    Attributes
    ----------
    scale : float or None
        Length of the file's lens unit in mm (None: no ``UNIT`` line).
    catalogs : list of str or None
        The ``GCAT`` catalogs, upper case (None: no ``GCAT`` line).
    title : str
        The ``NAME`` line.
    surfaces : list of _RawSurface
        Every ``SURF`` block, the object and image surfaces included.
    """

    scale: float | None = None
    catalogs: list[str] | None = None
    title: str = ""
    surfaces: list[_RawSurface] = field(default_factory=list)


def _decode(data: bytes, path: Path) -> str:
    """Return the text of a .zmx file.

    UTF-16 with a byte-order mark (OpticStudio's default), BOM-less UTF-16 LE or BE
    (recognised by the zero bytes of ASCII text), or UTF-8 with or without a BOM.
    """
    try:
        if data.startswith((b"\xff\xfe", b"\xfe\xff")):
            return data.decode("utf-16")
        if len(data) > 1 and data[1:2] == b"\x00":
            return data.decode("utf-16-le")
        if len(data) > 1 and data[0:1] == b"\x00":
            return data.decode("utf-16-be")
    except UnicodeDecodeError as exc:
        raise LensFileError(path, f"not valid UTF-16 text ({exc.reason})") from None
    return data.decode("utf-8-sig", errors="replace")


def read_zemax_zmx(path: str | Path, name: str | None = None) -> Prescription:
    """Read a Zemax OpticStudio ``.zmx`` sequential file (STANDARD, EVENASPH surfaces).

    Lengths are converted from the file's ``UNIT`` to mm: radii, thicknesses and
    semi-diameters by the unit's length ``s`` in mm, the even-asphere coefficient
    of r^(2i) by ``s^(1 - 2i)`` (so the sag in mm is unchanged); the conic is
    dimensionless.

    Parameters
    ----------
    path : str or Path
        The ``.zmx`` file.
    name : str, optional
        Lens name; default the file stem.

    Returns
    -------
    Prescription

    Raises
    ------
    LensFileError, UnitError, GlassError, PrescriptionError
        With the file, line and surface named.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise LensFileError(path, f"cannot read the file ({exc.strerror})") from None
    parsed = _parse_zmx(_decode(data, path), path)
    if parsed.scale is None:
        raise UnitError(path, "missing UNIT line: the lens units are unknown (add 'UNIT MM')")
    if len(parsed.surfaces) < 4:
        raise LensFileError(path, "fewer than two lens surfaces between object and image")
    lens = parsed.surfaces[1:-1]  # drop the object and image surfaces
    surfaces = [_lens_surface(s, path, parsed.scale, parsed.catalogs) for s in lens]
    return Prescription(
        name=name or path.stem,
        surfaces=tuple(surfaces),
        title=parsed.title,
        source={"via": f"Zemax file {path.name}"},
        path=path,
        source_format="zemax-zmx",
    )


def _parse_zmx(text: str, path: Path) -> _ZmxFile:
    """Read the file-level records and the ``SURF`` blocks of a .zmx file's text.

    Raises
    ------
    UnitError
        An unknown ``UNIT``.
    LensFileError
        A record without its number, or a decentre, tilt or obscuration.
    """
    parsed = _ZmxFile()
    raw = parsed.surfaces
    for lineno, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens:
            continue
        key, args = tokens[0].upper(), tokens[1:]
        if key == "UNIT":
            if not args or args[0].upper() not in _UNITS:
                raise UnitError(
                    path, f"unknown lens units {args[:1]}; expected MM, CM, IN or METER", lineno
                )
            parsed.scale = _UNITS[args[0].upper()]
        elif key == "NAME" and not raw:
            parsed.title = " ".join(args)
        elif key == "GCAT" and not raw:
            parsed.catalogs = [a.upper() for a in args]
        elif key == "SURF":
            raw.append(_RawSurface(number=int(_num(args[:1], path, lineno, "SURF")), line=lineno))
        elif raw:
            _surface_record(raw[-1], key, args, path, lineno)
    return parsed


def _surface_record(s: _RawSurface, key: str, args: list[str], path: Path, lineno: int) -> None:
    """Store one record of a ``SURF`` block in ``s``; records camval does not read are ignored.

    Raises
    ------
    LensFileError
        A record without its number, or a non-zero decentre, tilt or obscuration.
    """
    if key == "TYPE":
        s.kind = args[0].upper() if args else ""
    elif key == "CURV":
        s.curvature = _num(args[:1], path, lineno, "CURV")
    elif key == "CONI":
        s.conic = _num(args[:1], path, lineno, "CONI")
    elif key == "PARM":
        number = _num(args[:1], path, lineno, "PARM")
        s.parms[int(number)] = (_num(args[1:2], path, lineno, "PARM n"), lineno)
    elif key == "DISZ":
        s.thickness = _num(args[:1], path, lineno, "DISZ")
    elif key == "GLAS":
        s.glass = (args[0] if args else "", args[1:])
    elif key == "DIAM":
        s.semi_diameter = _num(args[:1], path, lineno, "DIAM")
    elif key == "STOP":
        s.stop = True
    elif key == "COMM":
        s.comment = " ".join(args)
    elif key in _REFUSED:
        value = _num(args[:1], path, lineno, key) if args else 1.0
        if value != 0.0:
            raise LensFileError(
                path,
                f"surface {s.number} has {_REFUSED[key]} ({key} {value:g}); camval "
                "reads centred STANDARD and EVENASPH surfaces only",
                lineno,
            )


def _lens_surface(s: _RawSurface, path: Path, scale: float, catalogs: list[str] | None) -> Surface:
    """Check a lens surface's type and semi-diameter and convert it to a Surface in mm.

    Raises
    ------
    LensFileError, GlassError
        An unread surface type, a missing DIAM, a mirror, an unknown glass or PARM.
    """
    if s.kind not in _SURFACE_TYPES:
        raise LensFileError(
            path,
            f"surface {s.number} is of TYPE {s.kind}; camval reads STANDARD (sphere, "
            "conic) and EVENASPH (even asphere) surfaces only",
            s.line,
        )
    if s.semi_diameter is None or s.semi_diameter <= 0:
        raise LensFileError(
            path, f"surface {s.number} has no DIAM (semi-diameter); add one", s.line
        )
    radius = math.inf if s.curvature == 0 else 1.0 / s.curvature
    asphere_r2, asphere = _even_asphere(s, path, scale)
    return Surface(
        radius_mm=radius * scale,
        thickness_mm=s.thickness * scale,
        material=_material(s, path, catalogs),
        semi_diameter_mm=s.semi_diameter * scale,
        is_stop=s.stop,
        line=s.line,
        conic=s.conic,
        asphere=asphere,
        asphere_r2=asphere_r2,
    )


def _num(args: list[str], path: Path, line: int, key: str) -> float:
    try:
        return float(args[0])
    except (IndexError, ValueError):
        raise LensFileError(path, f"{key} needs a number, got {' '.join(args)!r}", line) from None


def _even_asphere(s: _RawSurface, path: Path, scale: float) -> tuple[float, tuple[float, ...]]:
    """Return ``(A2, (A4, ..., A16))`` in mm units from an EVENASPH surface's PARMs.

    ``PARM i`` is the coefficient of r^(2i) in lens units, unit^(1 - 2i); in mm it
    is multiplied by ``scale^(1 - 2i)``. Trailing zero terms are dropped. A
    STANDARD surface carries no polynomial (OpticStudio writes zero PARMs on it,
    which mean nothing there).
    """
    if s.kind != "EVENASPH":
        return 0.0, ()
    coeffs = [0.0] * (_EVENASPH_TERMS + 1)  # index i: coefficient of r^(2i)
    for i, (value, line) in sorted(s.parms.items()):
        if not 1 <= i <= _EVENASPH_TERMS:
            if value != 0.0:
                raise LensFileError(
                    path,
                    f"surface {s.number}: EVENASPH has PARM 1 to {_EVENASPH_TERMS} "
                    f"(r^2 to r^16), got PARM {i} = {value:g}",
                    line,
                )
            continue
        coeffs[i] = value * scale ** (1 - 2 * i)
    higher = coeffs[2:]
    while higher and higher[-1] == 0.0:
        higher.pop()
    return coeffs[1], tuple(higher)


def _material(s: _RawSurface, path: Path, catalogs: list[str] | None) -> Material:
    if s.glass is None:
        return AIR
    name, rest = s.glass
    if name.upper() in ("", "AIR"):
        return AIR
    if name.upper() == "MIRROR":
        raise LensFileError(
            path,
            f"surface {s.number} is a mirror (GLAS MIRROR); camval traces refracting lenses only",
            s.line,
        )
    model = None
    if len(rest) >= 4:
        try:
            n_d, v_d = float(rest[2]), float(rest[3])
            if n_d > 0:
                model = (n_d, v_d if v_d > 0 else math.inf)
        except ValueError:
            model = None
    if name.upper() == "___BLANK":
        if model is None:
            raise GlassError(path, f"surface {s.number}: model glass without n_d", s.line)
        return Material(n_d=model[0], V_d=model[1], note="Zemax model glass")
    # Search the file's catalogs that camval has (all of them without a GCAT line)
    listed = list(MAKER_CATALOGS) if catalogs is None else catalogs
    known = tuple(c for c in listed if c in MAKER_CATALOGS)
    missing = [c for c in listed if c not in MAKER_CATALOGS]
    if known:
        try:
            glass = find_maker_glass(name, known)
        except GlassError:
            pass
        else:
            note = ""
            if model is not None and abs(model[0] - glass.n_d) > 5e-5:
                note = (
                    f"the file gives n_d {model[0]:g}; the {glass.catalog} catalog "
                    f"{glass.n_d:g} (used)"
                )
            return glass.material(note)
    searched = "/".join(known) if known else "no"
    unavailable = f"; camval lacks {'/'.join(missing)}" if missing else ""
    if model is not None:
        return Material(
            n_d=model[0],
            V_d=model[1],
            note=(
                f"{name}: not in the {searched} catalogs{unavailable}; n_d and V_d from "
                "the file (index from the Abbe model)"
            ),
        )
    raise GlassError(
        path,
        f"surface {s.number}: unknown glass {name!r} (not in the {searched} catalogs"
        f"{unavailable}) and no n_d/V_d in the GLAS line; replace it with a model glass "
        "(GLAS ___BLANK 1 0 n_d V_d)",
        s.line,
    )
