"""Import Zemax sequential lens files (``.zmx``), STANDARD surfaces only.

Read: ``UNIT`` (lens units), ``SURF n`` blocks with ``TYPE STANDARD``, ``CURV``
(curvature, 1/length), ``DISZ`` (thickness to the next surface), ``GLAS`` (a
catalog name, or a model glass ``___BLANK`` with n_d and V_d), ``DIAM``
(semi-diameter) and ``STOP``. Surface 0 (the object) and the image surface are
dropped. Anything that would change the optics but is not read (conics, other
surface types, mirrors, decentres) is refused with the surface named, never
silently ignored. Files in UTF-16 (as Zemax writes them) or UTF-8 are accepted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from camval.errors import GlassError, LensFileError, UnitError
from camval.optics.glass import AIR, CATALOG, Material
from camval.optics.prescription import Prescription, Surface

__all__ = ["read_zemax_zmx"]

_UNITS = {"MM": 1.0, "CM": 10.0, "METER": 1000.0, "M": 1000.0, "IN": 25.4}
_IGNORED = {
    "COMM",
    "HIDE",
    "SLAB",
    "POPS",
    "FLAP",
    "MAZH",
    "COAT",
    "PARM",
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
    "CONI": "a conic constant",
    "MIRR": "a mirror",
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
    thickness: float = 0.0
    glass: tuple[str, list[str]] | None = None
    semi_diameter: float | None = None
    stop: bool = False
    comment: str = ""
    extra: dict[str, str] = field(default_factory=dict)


def _decode(data: bytes) -> str:
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        return data.decode("utf-16")
    if len(data) > 1 and data[1:2] == b"\x00":
        return data.decode("utf-16-le")
    return data.decode("utf-8-sig", errors="replace")


def read_zemax_zmx(path: str | Path, name: str | None = None) -> Prescription:
    """Read a Zemax ``.zmx`` sequential file of STANDARD spherical surfaces.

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
        text = _decode(path.read_bytes())
    except OSError as exc:
        raise LensFileError(path, f"cannot read the file ({exc.strerror})") from None
    scale: float | None = None
    title = ""
    raw: list[_RawSurface] = []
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
            scale = _UNITS[args[0].upper()]
        elif key == "NAME" and not raw:
            title = " ".join(args)
        elif key == "SURF":
            raw.append(_RawSurface(number=int(_num(args[:1], path, lineno, "SURF")), line=lineno))
        elif not raw:
            continue
        else:
            s = raw[-1]
            if key == "TYPE":
                s.kind = args[0].upper() if args else ""
            elif key == "CURV":
                s.curvature = _num(args[:1], path, lineno, "CURV")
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
                        "reads spherical STANDARD surfaces only",
                        lineno,
                    )
    if scale is None:
        raise UnitError(path, "missing UNIT line: the lens units are unknown (add 'UNIT MM')")
    if len(raw) < 4:
        raise LensFileError(path, "fewer than two lens surfaces between object and image")
    lens = raw[1:-1]  # drop the object and image surfaces
    surfaces = []
    for s in lens:
        if s.kind != "STANDARD":
            raise LensFileError(
                path,
                f"surface {s.number} is of TYPE {s.kind}; camval reads STANDARD surfaces only",
                s.line,
            )
        if s.semi_diameter is None or s.semi_diameter <= 0:
            raise LensFileError(
                path, f"surface {s.number} has no DIAM (semi-diameter); add one", s.line
            )
        radius = math.inf if s.curvature == 0 else 1.0 / s.curvature
        surfaces.append(
            Surface(
                radius_mm=radius * scale,
                thickness_mm=s.thickness * scale,
                material=_material(s, path),
                semi_diameter_mm=s.semi_diameter * scale,
                is_stop=s.stop,
                line=s.line,
            )
        )
    return Prescription(
        name=name or path.stem,
        surfaces=tuple(surfaces),
        title=title,
        source={"via": f"Zemax file {path.name}"},
        path=path,
        source_format="zemax-zmx",
    )


def _num(args: list[str], path: Path, line: int, key: str) -> float:
    try:
        return float(args[0])
    except (IndexError, ValueError):
        raise LensFileError(path, f"{key} needs a number, got {' '.join(args)!r}", line) from None


def _material(s: _RawSurface, path: Path) -> Material:
    if s.glass is None:
        return AIR
    name, rest = s.glass
    if name.upper() in ("", "AIR"):
        return AIR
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
    if name.upper() in CATALOG:
        return Material.from_catalog(name)
    if model is not None:
        return Material(
            n_d=model[0],
            V_d=model[1],
            note=f"{name}: not in camval's catalog; n_d and V_d from the file",
        )
    raise GlassError(
        path,
        f"surface {s.number}: unknown glass {name!r} and no n_d/V_d in the GLAS line; "
        "replace it with a model glass (GLAS ___BLANK 1 0 n_d V_d)",
        s.line,
    )
