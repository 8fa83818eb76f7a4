"""Read and write camval's native lens files (TOML, schema ``camval.lens/1``).

The format is commented, human-editable TOML. A minimal file::

    schema = "camval.lens/1"
    name = "singlet"
    units = "mm"

    [[surface]]
    radius = 50.0
    thickness = 5.0
    material = "N-BK7"          # or { n_d = 1.5168, V_d = 64.17 } or "air"
    semi_diameter = 10.0

    [[surface]]
    radius = inf
    thickness = 2.0
    semi_diameter = 8.0
    stop = true

A conic or even asphere adds ``conic = k``, ``asphere = [A4, A6, ...]`` (the
coefficients of r⁴, r⁶, ... up to r²⁰, at most 9) and ``asphere_r2 = A2`` (of r²):
``z = c r² / (1 + sqrt(1 - (1 + k) c² r²)) + A2 r² + A4 r⁴ + ...`` with r and z in
the file's ``units`` (A_2i is converted to mm^(1-2i)).

Every error names the file and, where it can, the line.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Any

from camval.errors import GlassError, LensFileError, UnitError
from camval.optics.glass import AIR, Material
from camval.optics.prescription import MAX_ASPHERE_ORDER, Prescription, SensorSpec, Surface

__all__ = ["SCHEMA", "UNITS_TO_MM", "dumps_lens", "loads_lens", "read_lens_toml", "write_lens_toml"]

SCHEMA = "camval.lens/1"
UNITS_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}
_SURFACE_KEYS = {
    "radius",
    "thickness",
    "material",
    "semi_diameter",
    "stop",
    "comment",
    "conic",
    "asphere",
    "asphere_r2",
}
_MAX_ASPHERE_TERMS = (MAX_ASPHERE_ORDER - 2) // 2  # A4 ... A20
_TOP_KEYS = {
    "schema",
    "name",
    "title",
    "units",
    "reference_wavelength_nm",
    "source",
    "defaults",
    "estimates",
    "surface",
}
_ESTIMATE_KEYS = {"semi_diameter_rel_sigma", "reason"}


def read_lens_toml(path: str | Path) -> Prescription:
    """Read a native lens file.

    Parameters
    ----------
    path : str or Path
        A ``.toml`` lens file.

    Returns
    -------
    Prescription
        The validated lens, lengths converted to mm.

    Raises
    ------
    LensFileError
        Syntax errors, missing keys, values of the wrong kind (file and line named).
    PrescriptionError
        An unphysical lens (no stop, crossing surfaces, ...).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise LensFileError(path, f"cannot read the file ({exc.strerror})") from None
    return loads_lens(text, path=path)


def loads_lens(text: str, path: str | Path | None = None) -> Prescription:
    """Parse native lens-file text (see :func:`read_lens_toml`)."""
    path = None if path is None else Path(path)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        line = getattr(exc, "lineno", None)
        msg = getattr(exc, "msg", str(exc))
        m = re.search(r"line (\d+)", str(exc))
        if line is None and m:
            line = int(m.group(1))
        raise LensFileError(
            path, f"not valid TOML: {msg} (numbers must be plain, e.g. 12.5 or inf)", line
        ) from None
    surface_lines = _surface_header_lines(text)
    return _from_document(doc, path, surface_lines)


def _surface_header_lines(text: str) -> list[int]:
    return [
        i + 1 for i, line in enumerate(text.splitlines()) if line.strip().startswith("[[surface]]")
    ]


def _number(value: Any, path: Path | None, what: str, line: int | None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise LensFileError(path, f"{what} must be a number, got {value!r}", line)
    return float(value)


def _from_document(doc: dict[str, Any], path: Path | None, lines: list[int]) -> Prescription:
    unknown = set(doc) - _TOP_KEYS
    if unknown:
        raise LensFileError(
            path, f"unknown top-level key(s) {sorted(unknown)}; allowed: {sorted(_TOP_KEYS)}"
        )
    schema = doc.get("schema")
    if schema is not None and schema != SCHEMA:
        raise LensFileError(
            path, f"schema {schema!r} is not supported; this camval reads {SCHEMA!r}"
        )
    if "units" not in doc:
        raise UnitError(path, 'missing units: add units = "mm" (or "cm", "m", "in") at the top')
    units = doc["units"]
    if units not in UNITS_TO_MM:
        raise UnitError(path, f"unknown units {units!r}; use one of {sorted(UNITS_TO_MM)}")
    scale = UNITS_TO_MM[units]
    raw_surfaces = doc.get("surface")
    if not isinstance(raw_surfaces, list) or not raw_surfaces:
        raise LensFileError(path, "no surfaces: add one [[surface]] table per surface")
    surfaces = []
    for i, raw in enumerate(raw_surfaces):
        line = lines[i] if i < len(lines) else None
        surfaces.append(_surface(raw, i, path, line, scale))
    defaults = doc.get("defaults", {})
    if not isinstance(defaults, dict):
        raise LensFileError(path, "[defaults] must be a table")
    f_number = defaults.get("f_number")
    if f_number is not None:
        f_number = _number(f_number, path, "defaults.f_number", None)
    focus_mm = _number(defaults.get("focus_mm", math.inf), path, "defaults.focus_mm", None)
    sensor = None
    if "sensor" in defaults:
        raw_sensor = defaults["sensor"]
        if not isinstance(raw_sensor, dict) or {"width_mm", "height_mm"} - set(raw_sensor):
            raise LensFileError(path, "defaults.sensor needs width_mm and height_mm")
        sensor = SensorSpec(
            _number(raw_sensor["width_mm"], path, "defaults.sensor.width_mm", None),
            _number(raw_sensor["height_mm"], path, "defaults.sensor.height_mm", None),
        )
    half_field = defaults.get("half_field_deg")
    if half_field is not None:
        half_field = _number(half_field, path, "defaults.half_field_deg", None)
    source = doc.get("source", {})
    if isinstance(source, str):
        source = {"citation": source}
    if not isinstance(source, dict):
        raise LensFileError(path, "source must be a table or a string")
    wavelength = _number(
        doc.get("reference_wavelength_nm", 587.5618), path, "reference_wavelength_nm", None
    )
    name = doc.get("name") or (path.stem if path is not None else "lens")
    rel_sigma, reason = _estimates(doc.get("estimates", {}), path)
    return Prescription(
        name=str(name),
        surfaces=tuple(surfaces),
        reference_wavelength_nm=wavelength,
        title=str(doc.get("title", "")),
        source={str(k): str(v) for k, v in source.items()},
        f_number=f_number,
        focus_mm=focus_mm,
        sensor=sensor,
        half_field_deg=half_field,
        path=path,
        source_format="camval-toml",
        semi_diameter_rel_sigma=rel_sigma,
        estimates_reason=reason,
    )


def _estimates(raw: Any, path: Path | None) -> tuple[float, str]:
    """Read ``[estimates]``: the clear apertures' relative 1σ and why they are estimates."""
    if not isinstance(raw, dict):
        raise LensFileError(path, "[estimates] must be a table")
    unknown = set(raw) - _ESTIMATE_KEYS
    if unknown:
        raise LensFileError(
            path,
            f"[estimates]: unknown key(s) {sorted(unknown)}; allowed: {sorted(_ESTIMATE_KEYS)}",
        )
    rel = _number(
        raw.get("semi_diameter_rel_sigma", 0.0), path, "estimates.semi_diameter_rel_sigma", None
    )
    if not 0.0 <= rel < 0.5:
        raise LensFileError(
            path,
            f"estimates.semi_diameter_rel_sigma must be in [0, 0.5) (a relative 1σ), got {rel:g}",
        )
    if rel > 0 and not str(raw.get("reason", "")).strip():
        raise LensFileError(path, "[estimates] needs a reason: say why the apertures are estimates")
    return rel, str(raw.get("reason", ""))


def _surface(raw: Any, i: int, path: Path | None, line: int | None, scale: float) -> Surface:
    where = f"surface {i + 1}"
    if not isinstance(raw, dict):
        raise LensFileError(path, f"{where} must be a table", line)
    unknown = set(raw) - _SURFACE_KEYS
    if unknown:
        raise LensFileError(
            path,
            f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(_SURFACE_KEYS)}",
            line,
        )
    for key in ("radius", "semi_diameter"):
        if key not in raw:
            raise LensFileError(path, f"{where}: missing {key}", line)
    radius = _number(raw["radius"], path, f"{where}: radius", line)
    thickness = _number(raw.get("thickness", 0.0), path, f"{where}: thickness", line)
    semi = _number(raw["semi_diameter"], path, f"{where}: semi_diameter", line)
    stop = raw.get("stop", False)
    if not isinstance(stop, bool):
        raise LensFileError(path, f"{where}: stop must be true or false, got {stop!r}", line)
    material = _material(raw.get("material", "air"), where, path, line)
    conic = _number(raw.get("conic", 0.0), path, f"{where}: conic", line)
    a2 = _number(raw.get("asphere_r2", 0.0), path, f"{where}: asphere_r2", line)
    terms = raw.get("asphere", [])
    if not isinstance(terms, list):
        raise LensFileError(
            path,
            f"{where}: asphere must be a list of numbers [A4, A6, ...], got {terms!r}",
            line,
        )
    if len(terms) > _MAX_ASPHERE_TERMS:
        raise LensFileError(
            path,
            f"{where}: asphere has {len(terms)} coefficients; at most {_MAX_ASPHERE_TERMS} "
            f"(r^4 ... r^{MAX_ASPHERE_ORDER}) are supported; drop the higher terms",
            line,
        )
    coefficients = tuple(
        _number(a, path, f"{where}: asphere[{j}] (coefficient of r^{2 * j + 4})", line)
        for j, a in enumerate(terms)
    )
    # z = A r^2i in file units: z_mm = scale z, r_mm = scale r, so A_mm = A scale^(1-2i)
    return Surface(
        radius_mm=radius * scale,
        thickness_mm=thickness * scale,
        material=material,
        semi_diameter_mm=semi * scale,
        is_stop=stop,
        line=line,
        conic=conic,
        asphere=tuple(a * scale ** (-3 - 2 * j) for j, a in enumerate(coefficients))
        if scale != 1.0
        else coefficients,
        asphere_r2=a2 / scale if scale != 1.0 else a2,
    )


def _material(raw: Any, where: str, path: Path | None, line: int | None) -> Material:
    if isinstance(raw, str):
        if raw.strip().lower() == "air":
            return AIR
        try:
            return Material.from_catalog(raw)
        except GlassError as exc:
            raise GlassError(path, f"{where}: {exc.detail}", line) from None
    if isinstance(raw, dict):
        note = str(raw.get("note", ""))
        if "glass" in raw:
            catalog = raw.get("catalog")
            try:
                return Material.from_catalog(
                    str(raw["glass"]), note=note, catalog=None if catalog is None else str(catalog)
                )
            except GlassError as exc:
                raise GlassError(path, f"{where}: {exc.detail}", line) from None
        if "n_d" not in raw:
            raise LensFileError(path, f"{where}: material needs n_d (and V_d) or glass", line)
        n_d = _number(raw["n_d"], path, f"{where}: n_d", line)
        v_d = _number(raw.get("V_d", math.inf), path, f"{where}: V_d", line)
        return Material(n_d=n_d, V_d=v_d, note=note)
    raise LensFileError(
        path, f'{where}: material must be "air", a glass name or {{ n_d = ..., V_d = ... }}', line
    )


# -- writing ---------------------------------------------------------------------------

_HEADER = """\
# camval lens file (schema camval.lens/1). Lengths in `units`; surfaces from the
# object side to the image side.
# radius: signed radius of curvature; > 0 when the centre of curvature lies on the
#   image side of the vertex; inf = flat.
# thickness: axial distance to the next vertex (the image plane is placed by focusing,
#   so the last surface has none).
# material: the medium after the surface: "air", a catalog glass name, or
#   { n_d = ..., V_d = ... }.
# semi_diameter: clear aperture radius. stop = true marks the aperture stop (its
#   semi_diameter is the wide-open stop radius).
"""

_ASPHERE_HEADER = """\
# conic, asphere, asphere_r2 (aspheric surfaces only): sag z(r) = c r^2 / (1 +
#   sqrt(1 - (1 + conic) c^2 r^2)) + asphere_r2 r^2 + A4 r^4 + A6 r^6 + ..., c = 1/radius,
#   asphere = [A4, A6, ...] (at most 9, up to r^20).
"""


def _fmt(x: float) -> str:
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(float(x))


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def dumps_lens(p: Prescription) -> str:
    """Serialise a prescription as native TOML text (lengths in mm)."""
    header = _HEADER
    if any(s.is_aspheric for s in p.surfaces):
        header += _ASPHERE_HEADER
    out = [header, f'schema = "{SCHEMA}"', f"name = {_toml_str(p.name)}"]
    if p.title:
        out.append(f"title = {_toml_str(p.title)}")
    out += ['units = "mm"', f"reference_wavelength_nm = {_fmt(p.reference_wavelength_nm)}", ""]
    if p.source:
        out.append("[source]")
        out += [f"{k} = {_toml_str(v)}" for k, v in p.source.items()]
        out.append("")
    if p.semi_diameter_rel_sigma > 0:
        out.append("[estimates]")
        out.append(f"semi_diameter_rel_sigma = {_fmt(p.semi_diameter_rel_sigma)}")
        out.append(f"reason = {_toml_str(p.estimates_reason)}")
        out.append("")
    defaults = []
    if p.f_number is not None:
        defaults.append(f"f_number = {_fmt(p.f_number)}")
    if not math.isinf(p.focus_mm):
        defaults.append(f"focus_mm = {_fmt(p.focus_mm)}")
    if p.sensor is not None:
        defaults.append(
            f"sensor = {{ width_mm = {_fmt(p.sensor.width_mm)}, height_mm = {_fmt(p.sensor.height_mm)} }}"
        )
    if p.half_field_deg is not None:
        defaults.append(f"half_field_deg = {_fmt(p.half_field_deg)}")
    if defaults:
        out += ["[defaults]", *defaults, ""]
    last = len(p.surfaces) - 1
    for i, s in enumerate(p.surfaces):
        out.append(f"[[surface]]  # {i + 1}{' (aperture stop)' if s.is_stop else ''}")
        out.append(f"radius = {_fmt(s.radius_mm)}")
        if i < last:
            out.append(f"thickness = {_fmt(s.thickness_mm)}")
        out.append(f"material = {_material_toml(s.material)}")
        out.append(f"semi_diameter = {_fmt(s.semi_diameter_mm)}")
        if s.is_aspheric:
            out.append(f"conic = {_fmt(s.conic)}")
            if s.asphere_r2 != 0.0:
                out.append(f"asphere_r2 = {_fmt(s.asphere_r2)}")
            if s.asphere:
                out.append(f"asphere = [{', '.join(_fmt(a) for a in s.asphere)}]")
        if s.is_stop:
            out.append("stop = true")
        out.append("")
    return "\n".join(out)


def _material_toml(m: Material) -> str:
    if m.is_air:
        return '"air"'
    note = f", note = {_toml_str(m.note)}" if m.note else ""
    if m.glass is not None:
        catalog = f", catalog = {_toml_str(m.catalog)}" if getattr(m, "catalog", None) else ""
        return f"{{ glass = {_toml_str(m.glass)}{catalog}{note} }}"
    vd = "" if math.isinf(m.V_d) else f", V_d = {_fmt(m.V_d)}"
    return f"{{ n_d = {_fmt(m.n_d)}{vd}{note} }}"


def write_lens_toml(p: Prescription, path: str | Path) -> Path:
    """Write ``p`` to ``path`` atomically (temporary file, then rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(dumps_lens(p), encoding="utf-8")
    tmp.replace(path)
    return path
