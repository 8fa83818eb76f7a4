"""Load a lens by shipped name or by path, and list the shipped lens library."""

from __future__ import annotations

from pathlib import Path

from camval.errors import LensFileError
from camval.optics.lensfile import read_lens_toml
from camval.optics.pbrt import DatConvention, read_pbrt_dat
from camval.optics.prescription import Prescription
from camval.optics.zemax import read_zemax_zmx
from camval.resources import data_dir

__all__ = ["library_table", "list_lenses", "load_lens", "read_lens", "resolve_lens_path"]

_SUFFIXES = (".toml", ".dat", ".zmx")


def list_lenses() -> list[Path]:
    """Paths of the shipped native lens files, sorted by name."""
    return sorted(data_dir("lenses").glob("*.toml"))


def resolve_lens_path(lens: str | Path) -> Path:
    """Turn a shipped lens name (``"dgauss.50mm"``) or a path into a file path.

    Raises
    ------
    LensFileError
        When ``lens`` is neither an existing file nor a shipped lens name.
    """
    p = Path(lens)
    if p.is_file():
        return p
    shipped = data_dir("lenses") / f"{lens}.toml"
    if shipped.is_file():
        return shipped
    names = ", ".join(q.stem for q in list_lenses())
    raise LensFileError(p, f"no such file, and not a shipped lens name; shipped lenses: {names}")


def read_lens(path: str | Path, *, dat_convention: DatConvention = "auto") -> Prescription:
    """Read a lens file, choosing the reader by its suffix (.toml, .dat, .zmx)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return read_lens_toml(path)
    if suffix == ".dat":
        return read_pbrt_dat(path, convention=dat_convention)
    if suffix == ".zmx":
        return read_zemax_zmx(path)
    raise LensFileError(
        path, f"unknown lens file type {suffix!r}; camval reads {', '.join(_SUFFIXES)}"
    )


def load_lens(lens: str | Path, *, dat_convention: DatConvention = "auto") -> Prescription:
    """Load a shipped lens by name or any lens file by path.

    Parameters
    ----------
    lens : str or Path
        A shipped lens name such as ``"dgauss.50mm"`` (see :func:`list_lenses`) or
        a path to a ``.toml``, pbrt ``.dat`` or Zemax ``.zmx`` file.
    dat_convention : {"auto", "separation-after", "separation-before"}
        How to read the thickness column of a pbrt table (see
        :func:`camval.optics.pbrt.read_pbrt_dat`).

    Returns
    -------
    Prescription
    """
    return read_lens(resolve_lens_path(lens), dat_convention=dat_convention)


def library_table() -> str:
    """Markdown table of the shipped lenses: name, source, EFL, BFL, f-number.

    ``lenses/README.md`` carries this table; a test keeps the two equal.
    """
    from camval.optics.paraxial import paraxial_analysis

    lines = [
        "| lens | title | source | EFL mm | BFL mm | f/# wide open |",
        "|---|---|---|---|---|---|",
    ]
    for path in list_lenses():
        p = read_lens(path)
        d = paraxial_analysis(p)
        source = p.source.get("citation", "")
        lines.append(
            f"| `{p.name}` | {p.title} | {source} | {d.efl_mm:.4f} | {d.bfl_mm:.4f} | "
            f"{d.f_number_wide_open:.3f} |"
        )
    return "\n".join(lines)
