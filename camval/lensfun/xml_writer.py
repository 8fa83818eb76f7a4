"""The lensfun database text of a fitted profile, and its atomic, validated write.

What lensfun 0.3.4 (the liblensfun that lensfunpy bundles) accepts, checked against
it: database ``version="1"`` (it rejects 2); ``distortion`` and ``tca`` entries per
focal length only (no distance), so one distortion fit is written per focal (the
joint fit or the fit at one distance, :mod:`camval.lensfun.distortion_fit`); no
``real-focal`` attribute on ``<distortion>`` (0.3.4 rejects the whole file), but a
``<real-focal-length focal= real-focal=/>`` element, which it accepts and which does
not change its distortion correction: written with the paraxial EFL; a ``<mount>`` is
required (default ``Generic``); vignetting distances in metres, infinity written as
1000 as lensfun's database does.
"""

from __future__ import annotations

import contextlib
import math
import os
import secrets
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import TYPE_CHECKING

from camval.fileio import file_path_problem
from camval.lensfun.profile import LensfunError

if TYPE_CHECKING:
    from camval.lensfun.export import LensfunExport

__all__ = [
    "INFINITY_DISTANCE_M",
    "check_writable",
    "distance_text",
    "lensfun_xml",
    "write_lensfun_xml",
]

INFINITY_DISTANCE_M = 1000.0
"""How lensfun's database writes a focus at infinity (metres)."""


def distance_text(distance_m: float) -> str:
    """Write a focus distance as the profile's comment and the export's messages do."""
    return "infinity" if math.isinf(distance_m) else f"{distance_m:g} m"


def lensfun_xml(export: LensfunExport) -> str:
    """Return the lensfun database (version 1) text of a fitted profile."""
    root = ET.Element("lensdatabase", version="1")
    lens = ET.SubElement(root, "lens")
    _add_description(lens, export)
    cal = ET.SubElement(lens, "calibration")
    cal.append(ET.Comment(_calibration_comment(export)))
    for f in export.focals_mm:
        _add_focal_entries(cal, export, f)
    ET.indent(root, space="    ")
    text = ET.tostring(root, encoding="unicode").replace("real_focal=", "real-focal=")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + text + "\n"


def _add_description(lens: ET.Element, export: LensfunExport) -> None:
    """Add the lens's names, sensor, focal lengths, apertures and type to ``<lens>``."""
    for tag, text in (("maker", export.maker), ("model", export.model), ("mount", export.mount)):
        ET.SubElement(lens, tag).text = text
    ET.SubElement(lens, "cropfactor").text = _num(export.crop_factor)
    ET.SubElement(lens, "aspect-ratio").text = _aspect(export.aspect_ratio)
    if len(export.focals_mm) == 1:
        ET.SubElement(lens, "focal", value=_num(export.focals_mm[0]))
    else:
        ET.SubElement(
            lens, "focal", min=_num(min(export.focals_mm)), max=_num(max(export.focals_mm))
        )
    top = max([export.f_number_wide_open, *(v.f_number for v in export.vignetting)])
    ET.SubElement(lens, "aperture", min=_num(export.f_number_wide_open), max=_num(top))
    ET.SubElement(lens, "type").text = "rectilinear"


def _calibration_comment(export: LensfunExport) -> str:
    """Return the ``<calibration>`` comment: how the terms were fitted, and their residuals."""
    d = export.written_distortion
    fit = (
        "joint (minimax) fit over "
        + ", ".join(distance_text(r.distance_m) for r in export.distortion_residuals)
        if export.distortion_fit == "joint"
        else f"fit at {distance_text(d.distance_m)}"
    )
    per = "; ".join(
        f"{distance_text(r.distance_m)}: max {r.max_mm * 1000:.2f} um, RMS "
        f"{r.rms_mm * 1000:.2f} um"
        + ("" if r.max_px is None else f" ({r.max_px:.3f} / {r.rms_px:.3f} px)")
        + f", pinhole focal {r.pinhole_focal_mm:.4f} mm"
        for r in export.distortion_residuals
    )
    text = (
        f" camval export of {export.lens_name}: EFL {export.efl_mm:.4f} mm; distortion "
        f"{fit} (f_eq {d.f_eq_mm:.4f} mm at {distance_text(d.distance_m)}; poly3 k1 "
        f"{d.poly3_k1:.6g}); distortion residual per distance: {per}; max residual "
        f"{export.max_distortion_residual_mm * 1000:.2f} um over all distances; TCA C/F "
        f"lines against {export.tca.green_nm:g} nm at {distance_text(export.tca.distance_m)}; "
        f"vignetting max residual {export.max_vignetting_residual:.4f} "
    )
    # an XML comment may hold no "--" (a lens file's name might)
    while "--" in text:
        text = text.replace("--", "- -")
    return text


def _add_focal_entries(cal: ET.Element, export: LensfunExport, focal_mm: float) -> None:
    """Add one focal length's real focal length, distortion, TCA and vignetting entries."""
    f = focal_mm
    ET.SubElement(cal, "real-focal-length", focal=_num(f), real_focal=_num(export.efl_mm))
    a, b, c = export.written_distortion.ptlens
    ET.SubElement(cal, "distortion", model="ptlens", focal=_num(f), a=_num(a), b=_num(b), c=_num(c))
    (vr, cr, br), (vb, cb, bb) = export.tca.red, export.tca.blue
    ET.SubElement(
        cal,
        "tca",
        model="poly3",
        focal=_num(f),
        vr=_num(vr),
        vb=_num(vb),
        cr=_num(cr),
        cb=_num(cb),
        br=_num(br),
        bb=_num(bb),
    )
    for v in export.vignetting:
        k1, k2, k3 = v.k
        ET.SubElement(
            cal,
            "vignetting",
            model="pa",
            focal=_num(f),
            aperture=_num(v.f_number),
            distance=_num(_lensfun_distance(v.distance_m)),
            k1=_num(k1),
            k2=_num(k2),
            k3=_num(k3),
        )


def _num(x: float) -> str:
    return format(float(x), ".9g")


def _aspect(ratio: float) -> str:
    return "3:2" if abs(ratio - 1.5) < 1e-12 else _num(ratio)


def _lensfun_distance(distance_m: float) -> float:
    return INFINITY_DISTANCE_M if math.isinf(distance_m) else distance_m


def check_writable(path: str | Path) -> Path:
    """Raise LensfunError unless ``path`` can be written (its folder exists and is writable)."""
    out = Path(path)
    problem = file_path_problem(out, folder_hint="give a file name such as profile.xml")
    if problem is not None:
        raise LensfunError(problem)
    parent = out.parent
    if not os.access(parent, os.W_OK):
        raise LensfunError(f"{out}: the folder {parent} is not writable")
    return out


def write_lensfun_xml(export: LensfunExport, path: str | Path, *, validate: bool = True) -> Path:
    """Write the profile to ``path`` atomically (temporary file, then rename).

    Parameters
    ----------
    export : LensfunExport
    path : path
    validate : bool
        Load the temporary file with lensfunpy (when installed) before the rename;
        a file lensfun rejects is never left at ``path``.

    Raises
    ------
    LensfunError
        An unwritable path, or a file lensfun rejects (nothing is left behind).
    """
    out = check_writable(path)
    text = export.to_xml()
    # a name of its own in the same folder (so that the rename is atomic), created
    # with the user's umask (mkstemp would leave the profile at mode 0600)
    tmp = out.parent / f".{out.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp.xml"
    try:
        with open(tmp, "x", encoding="utf-8") as f:
            f.write(text)
        if validate:
            _validate(tmp, export)
        os.replace(tmp, out)
    except OSError as exc:
        _remove(tmp)
        raise LensfunError(f"{out}: cannot write ({exc.strerror})") from None
    except BaseException:
        _remove(tmp)
        raise
    return out


def _remove(tmp: Path) -> None:
    """Delete the temporary file if there is one (a name too long to create is no file)."""
    with contextlib.suppress(OSError):
        tmp.unlink(missing_ok=True)


def _validate(tmp: Path, export: LensfunExport) -> None:
    """Raise LensfunError unless lensfunpy (where installed) reads the profile at ``tmp``."""
    try:
        import lensfunpy
    except ImportError:
        return
    try:
        db = lensfunpy.Database(paths=[str(tmp)], load_common=False, load_bundled=False)
    except Exception as exc:  # lensfunpy raises its own XMLFormatError
        raise LensfunError(f"lensfun rejects the exported profile ({exc!r})") from None
    if not any(ln.model == export.model for ln in db.lenses):
        raise LensfunError(f"lensfun reads no lens {export.model!r} from the exported profile")
