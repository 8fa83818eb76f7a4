"""Write a fitted camera model in other tools' file formats, and read those files back.

Formats and the conventions they follow (each checked against the tool's own
documentation; no tool's code is used or copied):

``opencv``
    OpenCV FileStorage YAML: ``camera_matrix``, ``distortion_coefficients``,
    ``image_width``, ``image_height``, plus camval's ``camera_model`` and
    ``pixel_pitch_mm`` (and ``xi`` for Mei's model) so that ``camval check-model
    --claimed`` reads it back. The double sphere, EUCM and splined models are
    written the same way, their terms as the ``distortion_coefficients``
    (:mod:`camval.calibrate.central_models`); OpenCV itself cannot project them. Pixel centres at integers: the principal point of a
    centred sensor is ((W-1)/2, (H-1)/2), camval's own convention.
``colmap``
    COLMAP ``cameras.txt`` (https://colmap.github.io/format.html, models as listed
    at https://colmap.github.io/cameras.html): ``CAMERA_ID MODEL WIDTH HEIGHT
    PARAMS...`` with ``SIMPLE_RADIAL`` (f cx cy k), ``RADIAL`` (f cx cy k1 k2),
    ``OPENCV`` (fx fy cx cy k1 k2 p1 p2), ``FULL_OPENCV`` (fx fy cx cy k1 k2 p1 p2
    k3 k4 k5 k6) and ``OPENCV_FISHEYE`` (fx fy cx cy k1 k2 k3 k4). COLMAP puts the
    centre of the upper-left pixel at (0.5, 0.5) (its feature detection works on
    pixel areas), so its principal point is OpenCV's plus 0.5 px on each axis.
``mrcal``
    mrcal ``.cameramodel`` (http://mrcal.secretsauce.net/cameramodels.html and
    lensmodels.html): a Python-literal dict with ``lensmodel``, ``intrinsics``
    (fx fy cx cy, then the distortion in OpenCV's order), ``extrinsics`` (rt, six
    zeros here) and ``imagersize`` [W, H]. ``LENSMODEL_OPENCV4/5/8/12`` are OpenCV's
    Brown-Conrady models term for term, with the same pixel-centre convention: mrcal's
    own ``mrcal-from-ros`` converts an OpenCV/ROS model "with no changes to the
    content" (manual page, mrcal 2.4). ``LENSMODEL_SPLINED_STEREOGRAPHIC_order=O_Nx=X_
    Ny=Y_fov_x_deg=F`` is camval's ``splined_...`` model value for value (fx fy cx
    cy, then the spline's values in mrcal's order; tested against mrcal's own
    ``project``).
``kalibr``
    Kalibr camchain YAML (https://github.com/ethz-asl/kalibr/wiki/yaml-formats and
    the wiki's "supported models" page): ``cam0`` with ``camera_model`` (pinhole /
    omni / ds / eucm), ``intrinsics`` (pinhole: fu fv pu pv; omni: xi fu fv pu pv;
    ds: xi alpha fu fv pu pv; eucm: alpha beta fu fv pu pv, with distortion
    ``none``),
    ``distortion_model`` (radtan: k1 k2 p1 p2; equidistant: k1 k2 k3 k4, OpenCV's
    fisheye) and ``resolution`` [W, H]. Same pixel-centre convention as OpenCV
    (``mrcal-to-kalibr`` and ``mrcal-from-kalibr`` copy the numbers unchanged).

Every file is written to a temporary file in the target folder, then renamed over
the target, so a failed export leaves no partial file.
"""

from __future__ import annotations

import ast
import contextlib
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from camval.calibrate.central_models import is_central_model
from camval.calibrate.opencv import CameraIntrinsics
from camval.calibrate.results import n_dist
from camval.errors import CamvalError
from camval.fileio import file_path_problem, temporary_name
from camval.models.camchain_text import parse_camchain
from camval.models.camera_fit import FittedCameraModel

__all__ = [
    "EXPORT_FORMATS",
    "CameraExportError",
    "CameraFile",
    "export_camera",
    "read_camera",
]

#: format -> the models it can hold (named in errors)
EXPORT_FORMATS: dict[str, tuple[str, ...]] = {
    "opencv": ("pinhole5", "rational8", "thinprism12", "fisheye", "omnidir"),
    "colmap": ("SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV", "OPENCV_FISHEYE"),
    "mrcal": (
        "LENSMODEL_OPENCV4",
        "LENSMODEL_OPENCV5",
        "LENSMODEL_OPENCV8",
        "LENSMODEL_OPENCV12",
        "LENSMODEL_SPLINED_STEREOGRAPHIC",
    ),
    "kalibr": ("pinhole-radtan", "pinhole-equi", "omni-radtan", "ds-none", "eucm-none"),
}
_SUFFIX = {"opencv": ".yaml", "colmap": ".txt", "mrcal": ".cameramodel", "kalibr": ".yaml"}
_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4")
_FISHEYE_NAMES = ("k1", "k2", "k3", "k4")
# COLMAP's pixel centres sit at +0.5 against OpenCV's (see the module docstring)
COLMAP_PIXEL_OFFSET = 0.5


class CameraExportError(CamvalError, ValueError):
    """A camera model a format cannot hold, an unknown format, or a file that cannot be written or read."""


@dataclass(frozen=True)
class CameraFile:
    """A camera model as written to, or read from, one tool's file.

    Attributes
    ----------
    camera : CameraIntrinsics
        The model in camval's (OpenCV's) conventions: pixel centres at integers,
        distortion in OpenCV's order for ``camera.camera_model``.
    fmt : str
        ``opencv``, ``colmap``, ``mrcal`` or ``kalibr``.
    native_model : str
        The tool's own name of the model (``FULL_OPENCV``, ``LENSMODEL_OPENCV8``,
        ``pinhole-radtan``, ...; for OpenCV, camval's family).
    path : Path
    pixel_pitch_mm : float or None
        Pixel pitch, mm (only the OpenCV YAML carries it).
    """

    camera: CameraIntrinsics
    fmt: str
    native_model: str
    path: Path
    pixel_pitch_mm: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON summary (the ``camval lens export-camera --json`` keys)."""
        c = self.camera
        return {
            "path": str(self.path),
            "format": self.fmt,
            "native_model": self.native_model,
            "camera_model": c.camera_model,
            "image_size": list(c.image_size),
            "camera_matrix": np.asarray(c.K, float).tolist(),
            "dist": np.asarray(c.dist, float).tolist(),
            "xi": c.xi,
            "pixel_pitch_mm": self.pixel_pitch_mm,
        }


def _as_intrinsics(
    model: FittedCameraModel | CameraIntrinsics, image_size: tuple[int, int]
) -> CameraIntrinsics:
    if isinstance(model, FittedCameraModel):
        if not model.usable or model.K is None or model.dist is None:
            raise CameraExportError(
                f"the {model.name} model is not usable for this lens and sensor; "
                f"pick another with --model"
            )
        return CameraIntrinsics(
            model.camera_model,
            np.asarray(model.K, float),
            np.asarray(model.dist, float).ravel(),
            image_size,
            model.xi,
        )
    if isinstance(model, CameraIntrinsics):
        return CameraIntrinsics(
            model.camera_model,
            np.asarray(model.K, float),
            np.asarray(model.dist, float).ravel(),
            image_size,
            model.xi,
        )
    raise CameraExportError(f"cannot export a {type(model).__name__}; need a fitted camera model")


def _brown(dist: np.ndarray) -> dict[str, float]:
    """Brown-Conrady terms by name (missing ones zero)."""
    d = np.zeros(12)
    d[: min(12, len(dist))] = dist[:12]
    if len(dist) > 12 and np.any(dist[12:] != 0):
        raise CameraExportError("tilted-sensor terms (τx, τy) cannot be exported")
    return dict(zip(_NAMES, (float(v) for v in d), strict=True))


def _cannot(fmt: str, what: str) -> CameraExportError:
    return CameraExportError(
        f"{fmt} cannot hold {what}; its models are {', '.join(EXPORT_FORMATS[fmt])}"
    )


def _unread(p: Path, fmt: str, model: str) -> CameraExportError:
    return CameraExportError(
        f"{p}: camval does not read the {fmt} model {model!r}; it reads "
        f"{', '.join(EXPORT_FORMATS[fmt])}"
    )


def _nonzero(terms: dict[str, float], names: tuple[str, ...]) -> list[str]:
    return [f"{n} = {terms[n]:.6g}" for n in names if terms[n] != 0.0]


def _check_square(fmt: str, K: np.ndarray) -> None:
    if K[0, 1] != 0.0:
        raise _cannot(fmt, f"a skewed camera matrix (K[0,1] = {K[0, 1]:.6g})")


def _num(v: float) -> str:
    """Shortest text that reads back as the same double.

    The mantissa always has a dot (``4.0e-05``, not ``4e-05``): YAML 1.1 readers
    such as PyYAML, which Kalibr uses, read ``4e-05`` as a string.
    """
    v = float(v)
    if not math.isfinite(v):
        raise CameraExportError(f"cannot export a non-finite parameter ({v})")
    s = repr(v)
    mantissa, e, exponent = s.partition("e")
    if e and "." not in mantissa:
        s = f"{mantissa}.0e{exponent}"
    return s


def _atomic_write(path: Path, writer: Callable[[Path], None], suffix: str) -> None:
    """Write through a temporary file in the same folder, then rename over ``path``."""
    problem = file_path_problem(path)
    if problem is not None:
        raise CameraExportError(problem)
    tmp_path = temporary_name(path, suffix)
    try:
        open(tmp_path, "x").close()  # made here, with the umask, so that its failure is said
    except OSError as exc:
        raise CameraExportError(f"{path}: cannot write there ({exc.strerror})") from None
    try:
        writer(tmp_path)
        os.replace(tmp_path, path)
    except OSError as exc:
        raise CameraExportError(f"{path}: cannot write ({exc.strerror or exc})") from None
    finally:
        with contextlib.suppress(OSError):  # a name too long to make is not there
            tmp_path.unlink(missing_ok=True)


def _write_text(text: str) -> Callable[[Path], None]:
    def write(p: Path) -> None:
        p.write_text(text, encoding="utf-8")

    return write


def export_camera(
    fitted_or_intrinsics: FittedCameraModel | CameraIntrinsics,
    image_size: tuple[int, int],
    fmt: str,
    path: str | Path,
    pixel_pitch_mm: float | None = None,
) -> CameraFile:
    """Write a camera model in one tool's own file format and conventions.

    Parameters
    ----------
    fitted_or_intrinsics : FittedCameraModel or CameraIntrinsics
        The model, in camval's (OpenCV's) conventions.
    image_size : (width, height), px
    fmt : {"opencv", "colmap", "mrcal", "kalibr"}
    path : str or Path
        Output file; replaced atomically.
    pixel_pitch_mm : float, optional
        Pixel pitch, mm; written into the OpenCV YAML (ignored by the other formats,
        which have no field for it).

    Returns
    -------
    CameraFile
        What was written (the tool's model name included).

    Raises
    ------
    CameraExportError
        An unknown format, a model the format cannot hold (the message names the
        format's models), or a path that cannot be written. No file is left behind.
    """
    if fmt not in EXPORT_FORMATS:
        raise CameraExportError(
            f"unknown camera format {fmt!r}; use one of {', '.join(EXPORT_FORMATS)}"
        )
    w, h = (int(v) for v in image_size)
    if w <= 0 or h <= 0:
        raise CameraExportError(f"image size must be positive, got {w} x {h}")
    cam = _as_intrinsics(fitted_or_intrinsics, (w, h))
    if pixel_pitch_mm is not None and not (pixel_pitch_mm > 0 and math.isfinite(pixel_pitch_mm)):
        raise CameraExportError(f"pixel pitch must be > 0 mm, got {pixel_pitch_mm}")
    out = Path(path)
    native, writer = {
        "opencv": _opencv,
        "colmap": _colmap,
        "mrcal": _mrcal,
        "kalibr": _kalibr,
    }[fmt](cam, pixel_pitch_mm)
    _atomic_write(out, writer, _SUFFIX[fmt])
    return CameraFile(cam, fmt, native, out, pixel_pitch_mm if fmt == "opencv" else None)


# --- OpenCV FileStorage -------------------------------------------------------------


def _opencv(cam: CameraIntrinsics, pitch_mm: float | None) -> tuple[str, Callable[[Path], None]]:
    if cam.camera_model not in EXPORT_FORMATS["opencv"] and not is_central_model(cam.camera_model):
        raise _cannot("opencv", f"the {cam.camera_model!r} model")

    def write(p: Path) -> None:
        import cv2

        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
        if not fs.isOpened():
            raise OSError(f"OpenCV cannot open {p} for writing")
        try:
            fs.write("image_width", int(cam.image_size[0]))
            fs.write("image_height", int(cam.image_size[1]))
            fs.write("camera_model", cam.camera_model)
            fs.write("camera_matrix", np.asarray(cam.K, np.float64))
            fs.write("distortion_coefficients", np.asarray(cam.dist, np.float64).reshape(1, -1))
            if cam.xi is not None:
                fs.write("xi", float(cam.xi))
            if pitch_mm is not None:
                fs.write("pixel_pitch_mm", float(pitch_mm))
        finally:
            fs.release()

    return cam.camera_model, write


def _read_opencv(p: Path) -> CameraFile:
    import cv2

    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise CameraExportError(f"{p}: OpenCV cannot read this file as FileStorage YAML")
    try:
        K = fs.getNode("camera_matrix").mat()
        dist = fs.getNode("distortion_coefficients").mat()
        w, h = fs.getNode("image_width").real(), fs.getNode("image_height").real()
        name = fs.getNode("camera_model")
        xi = fs.getNode("xi")
        pitch = fs.getNode("pixel_pitch_mm")
        family = None if name.empty() else name.string()
        xi_v = None if xi.empty() else float(xi.real())
        pitch_v = None if pitch.empty() else float(pitch.real())
    finally:
        fs.release()
    if K is None or dist is None or not w or not h:
        raise CameraExportError(
            f"{p}: needs camera_matrix, distortion_coefficients, image_width and image_height"
        )
    dist = np.asarray(dist, float).ravel()
    if family is not None and is_central_model(family):
        if len(dist) != n_dist(family):
            raise CameraExportError(
                f"{p}: a {family} model has {n_dist(family)} distortion_coefficients, "
                f"got {len(dist)}"
            )
    elif family not in EXPORT_FORMATS["opencv"]:
        family = {8: "rational8", 12: "thinprism12", 14: "thinprism12"}.get(len(dist), "pinhole5")
    cam = CameraIntrinsics(family, np.asarray(K, float), dist, (int(w), int(h)), xi_v)
    return CameraFile(cam, "opencv", family, p, pitch_v)


# --- COLMAP cameras.txt -------------------------------------------------------------


def _colmap(cam: CameraIntrinsics, _pitch: float | None) -> tuple[str, Callable[[Path], None]]:
    K = cam.K
    _check_square("colmap", K)
    fx, fy = float(K[0, 0]), float(K[1, 1])
    cx, cy = float(K[0, 2]) + COLMAP_PIXEL_OFFSET, float(K[1, 2]) + COLMAP_PIXEL_OFFSET
    if cam.camera_model == "fisheye":
        model = "OPENCV_FISHEYE"
        params = [fx, fy, cx, cy, *(float(v) for v in cam.dist[:4])]
    elif cam.camera_model in ("pinhole5", "rational8", "thinprism12"):
        t = _brown(cam.dist)
        prism = _nonzero(t, ("s1", "s2", "s3", "s4"))
        if prism:
            raise _cannot("colmap", f"thin-prism terms ({', '.join(prism)})")
        radial_only = not _nonzero(t, ("p1", "p2", "k3", "k4", "k5", "k6"))
        if fx == fy and radial_only and t["k2"] == 0.0:
            model, params = "SIMPLE_RADIAL", [fx, cx, cy, t["k1"]]
        elif fx == fy and radial_only:
            model, params = "RADIAL", [fx, cx, cy, t["k1"], t["k2"]]
        elif not _nonzero(t, ("k3", "k4", "k5", "k6")):
            model, params = "OPENCV", [fx, fy, cx, cy, t["k1"], t["k2"], t["p1"], t["p2"]]
        else:
            model = "FULL_OPENCV"
            params = [fx, fy, cx, cy, *(t[n] for n in _NAMES[:8])]
    else:
        raise _cannot("colmap", f"the {cam.camera_model!r} model (Mei's ξ)")
    w, h = cam.image_size
    text = (
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        "# Number of cameras: 1\n"
        "# written by camval; principal point in COLMAP's convention "
        "(pixel centres at +0.5)\n"
        f"1 {model} {w} {h} {' '.join(_num(v) for v in params)}\n"
    )
    return model, _write_text(text)


def _read_colmap(p: Path) -> CameraFile:
    lines = [s.split() for s in p.read_text().splitlines() if s.strip() and not s.startswith("#")]
    if not lines:
        raise CameraExportError(f"{p}: no camera line in this COLMAP cameras.txt")
    row = lines[0]
    try:
        model, w, h = row[1], int(row[2]), int(row[3])
        v = [float(x) for x in row[4:]]
    except (IndexError, ValueError):
        raise CameraExportError(f"{p}: not a COLMAP cameras.txt line: {' '.join(row)}") from None
    n = {"SIMPLE_RADIAL": 4, "RADIAL": 5, "OPENCV": 8, "FULL_OPENCV": 12, "OPENCV_FISHEYE": 8}
    if model not in n:
        raise _unread(p, "colmap", model)
    if len(v) != n[model]:
        raise CameraExportError(f"{p}: {model} needs {n[model]} parameters, got {len(v)}")
    if model in ("SIMPLE_RADIAL", "RADIAL"):
        fx = fy = v[0]
        cx, cy = v[1], v[2]
        rest = v[3:]
    else:
        fx, fy, cx, cy = v[:4]
        rest = v[4:]
    K = np.array(
        [
            [fx, 0.0, cx - COLMAP_PIXEL_OFFSET],
            [0.0, fy, cy - COLMAP_PIXEL_OFFSET],
            [0.0, 0.0, 1.0],
        ]
    )
    if model == "OPENCV_FISHEYE":
        return CameraFile(
            CameraIntrinsics("fisheye", K, np.array(rest), (w, h)), "colmap", model, p
        )
    d = np.zeros(8)
    if model == "SIMPLE_RADIAL":
        d[0] = rest[0]
    elif model == "RADIAL":
        d[:2] = rest
    else:
        d[: len(rest)] = rest
    family = "rational8" if np.any(d[5:8] != 0) else "pinhole5"
    dist = d if family == "rational8" else d[:5]
    return CameraFile(CameraIntrinsics(family, K, dist, (w, h)), "colmap", model, p)


# --- mrcal .cameramodel -------------------------------------------------------------


def _mrcal(cam: CameraIntrinsics, _pitch: float | None) -> tuple[str, Callable[[Path], None]]:
    splined = cam.camera_model.startswith("splined_")
    if cam.camera_model not in ("pinhole5", "rational8", "thinprism12") and not splined:
        raise _cannot("mrcal", f"the {cam.camera_model!r} model")
    _check_square("mrcal", cam.K)
    t = _brown(cam.dist) if not splined else {}
    if splined:
        model = "LENSMODEL_SPLINED_STEREOGRAPHIC_" + cam.camera_model[len("splined_") :]
        n = len(cam.dist)
    elif _nonzero(t, ("s1", "s2", "s3", "s4")):
        model, n = "LENSMODEL_OPENCV12", 12
    elif _nonzero(t, ("k4", "k5", "k6")):
        model, n = "LENSMODEL_OPENCV8", 8
    elif t["k3"] != 0.0:
        model, n = "LENSMODEL_OPENCV5", 5
    else:
        model, n = "LENSMODEL_OPENCV4", 4
    K = cam.K
    terms = list(cam.dist) if splined else [t[k] for k in _NAMES[:n]]
    intr = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *terms]
    w, h = cam.image_size
    text = (
        "# mrcal camera model written by camval (intrinsics only; extrinsics are identity)\n"
        "{\n"
        f"    'lensmodel':  '{model}',\n"
        "    # intrinsics are fx,fy,cx,cy,distortion...\n"
        f"    'intrinsics': [ {', '.join(_num(v) for v in intr)} ],\n"
        "    # extrinsics are rt_fromref\n"
        "    'extrinsics': [ 0.0, 0.0, 0.0, 0.0, 0.0, 0.0 ],\n"
        f"    'imagersize': [ {w}, {h} ],\n"
        "}\n"
    )
    return model, _write_text(text)


def _read_mrcal(p: Path) -> CameraFile:
    try:
        doc = ast.literal_eval(p.read_text())
        model = doc["lensmodel"]
        intr = [float(v) for v in doc["intrinsics"]]
        w, h = (int(v) for v in doc["imagersize"])
    except (SyntaxError, ValueError, KeyError, TypeError):
        raise CameraExportError(
            f"{p}: not an mrcal .cameramodel (a dict with lensmodel, intrinsics, imagersize)"
        ) from None
    if isinstance(model, str) and model.startswith("LENSMODEL_SPLINED_STEREOGRAPHIC_"):
        return _read_mrcal_splined(p, model, intr, (w, h))
    n = {"LENSMODEL_OPENCV4": 4, "LENSMODEL_OPENCV5": 5, "LENSMODEL_OPENCV8": 8}
    n["LENSMODEL_OPENCV12"] = 12
    if model not in n:
        raise _unread(p, "mrcal", model)
    if len(intr) != 4 + n[model]:
        raise CameraExportError(f"{p}: {model} needs {4 + n[model]} intrinsics, got {len(intr)}")
    fx, fy, cx, cy = intr[:4]
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    rest = np.array(intr[4:])
    if n[model] <= 5:
        family, dist = "pinhole5", np.concatenate([rest, np.zeros(5 - len(rest))])
    else:
        family, dist = ("rational8" if n[model] == 8 else "thinprism12"), rest
    return CameraFile(CameraIntrinsics(family, K, dist, (w, h)), "mrcal", model, p)


def _read_mrcal_splined(
    p: Path, model: str, intr: list[float], size: tuple[int, int]
) -> CameraFile:
    from camval.calibrate.splined import SplinedModelError, parse_lensmodel

    try:
        config = parse_lensmodel(model)
    except SplinedModelError as exc:
        raise CameraExportError(f"{p}: {exc}") from None
    if len(intr) != 4 + config.n_values:
        raise CameraExportError(
            f"{p}: {model} needs {4 + config.n_values} intrinsics, got {len(intr)}"
        )
    fx, fy, cx, cy = intr[:4]
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    name = "splined_" + model[len("LENSMODEL_SPLINED_STEREOGRAPHIC_") :]
    return CameraFile(CameraIntrinsics(name, K, np.array(intr[4:]), size), "mrcal", model, p)


# --- Kalibr camchain ----------------------------------------------------------------


def _kalibr(cam: CameraIntrinsics, _pitch: float | None) -> tuple[str, Callable[[Path], None]]:
    K = cam.K
    _check_square("kalibr", K)
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    if cam.camera_model == "fisheye":
        proj, distm, intr = "pinhole", "equidistant", [fx, fy, cx, cy]
        coeffs = [float(v) for v in cam.dist[:4]]
        native = "pinhole-equi"
    elif cam.camera_model == "omnidir":
        proj, distm, intr = "omni", "radtan", [float(cam.xi or 0.0), fx, fy, cx, cy]
        coeffs = [float(v) for v in cam.dist[:4]]
        native = "omni-radtan"
    elif cam.camera_model in ("ds", "eucm"):
        # Kalibr's ds: [xi alpha fu fv pu pv]; eucm: [alpha beta fu fv pu pv]; camval's order
        proj, distm, coeffs = cam.camera_model, "none", []
        intr = [*(float(v) for v in cam.dist[:2]), fx, fy, cx, cy]
        native = f"{proj}-none"
    elif cam.camera_model in ("pinhole5", "rational8", "thinprism12"):
        t = _brown(cam.dist)
        dropped = _nonzero(t, _NAMES[4:])
        if dropped:
            raise _cannot(
                "kalibr",
                f"{', '.join(dropped)} (pinhole-radtan holds k1 k2 p1 p2 only; export would drop "
                f"them: fit a model without them, e.g. --model pinhole_k1k2)",
            )
        proj, distm, intr = "pinhole", "radtan", [fx, fy, cx, cy]
        coeffs = [t["k1"], t["k2"], t["p1"], t["p2"]]
        native = "pinhole-radtan"
    else:
        raise _cannot("kalibr", f"the {cam.camera_model!r} model")
    w, h = cam.image_size
    text = (
        "# Kalibr camchain written by camval (one camera, intrinsics only)\n"
        "cam0:\n"
        f"  camera_model: {proj}\n"
        f"  intrinsics: [{', '.join(_num(v) for v in intr)}]\n"
        f"  distortion_model: {distm}\n"
        f"  distortion_coeffs: [{', '.join(_num(v) for v in coeffs)}]\n"
        f"  resolution: [{w}, {h}]\n"
    )
    return native, _write_text(text)


def _read_kalibr(p: Path) -> CameraFile:
    try:
        c = parse_camchain(p.read_text())["cam0"]
        proj, distm = c["camera_model"], c["distortion_model"]
        intr = [float(v) for v in c["intrinsics"]]
        coeffs = np.array([float(v) for v in c["distortion_coeffs"]])
        w, h = (int(v) for v in c["resolution"])
    except (KeyError, TypeError, ValueError):
        raise CameraExportError(
            f"{p}: not a Kalibr camchain (cam0 with camera_model, intrinsics, "
            f"distortion_model, distortion_coeffs, resolution)"
        ) from None
    native = f"{proj}-{'equi' if distm == 'equidistant' else distm}"
    if native not in EXPORT_FORMATS["kalibr"]:
        raise _unread(p, "kalibr", native)
    if proj in ("ds", "eucm"):
        if len(intr) != 6 or len(coeffs) != 0:
            raise CameraExportError(f"{p}: {native} needs 6 intrinsics and no distortion_coeffs")
        K = np.array([[intr[2], 0.0, intr[4]], [0.0, intr[3], intr[5]], [0.0, 0.0, 1.0]])
        cam = CameraIntrinsics(proj, K, np.array(intr[:2]), (w, h))
        return CameraFile(cam, "kalibr", native, p)
    xi = None
    if proj == "omni":
        xi, intr = intr[0], intr[1:]
    if len(intr) != 4 or len(coeffs) != 4:
        raise CameraExportError(f"{p}: {native} needs 4 intrinsics (+ξ) and 4 coefficients")
    fx, fy, cx, cy = intr
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    if native == "pinhole-equi":
        cam = CameraIntrinsics("fisheye", K, coeffs, (w, h))
    elif native == "omni-radtan":
        cam = CameraIntrinsics("omnidir", K, coeffs, (w, h), xi)
    else:
        cam = CameraIntrinsics("pinhole5", K, np.concatenate([coeffs, [0.0]]), (w, h))
    return CameraFile(cam, "kalibr", native, p)


def _guess_format(p: Path) -> str:
    suffix = p.suffix.lower()
    if suffix == ".cameramodel":
        return "mrcal"
    if suffix == ".txt":
        return "colmap"
    if suffix == ".xml":
        return "opencv"  # FileStorage XML; Kalibr and the others write no XML
    if suffix in (".yaml", ".yml"):
        head = p.read_text(errors="replace")[:200]
        # a FileStorage YAML starts with its %YAML directive; a Kalibr camchain has cam0
        return "opencv" if head.startswith("%YAML") or "camera_matrix" in head else "kalibr"
    raise CameraExportError(
        f"{p}: cannot tell the format from the name; give one of {', '.join(EXPORT_FORMATS)}"
    )


def read_camera(path: str | Path, fmt: str | None = None) -> CameraFile:
    """Read a camera file written by :func:`export_camera` (or by the tool itself).

    Parameters
    ----------
    path : str or Path
    fmt : {"opencv", "colmap", "mrcal", "kalibr"}, optional
        Default: from the name (``.cameramodel`` mrcal, ``.txt`` COLMAP, ``.xml`` or a
        YAML with a ``%YAML`` header or a ``camera_matrix`` OpenCV, other YAML Kalibr).

    Returns
    -------
    CameraFile
        The model converted to camval's (OpenCV's) conventions: COLMAP's principal
        point is moved back by 0.5 px.

    Raises
    ------
    CameraExportError
        A missing or unreadable file, or a model camval does not read.
    """
    p = Path(path)
    if not p.is_file():
        raise CameraExportError(f"{p}: no such file")
    f = _guess_format(p) if fmt is None else fmt
    readers = {
        "opencv": _read_opencv,
        "colmap": _read_colmap,
        "mrcal": _read_mrcal,
        "kalibr": _read_kalibr,
    }
    if f not in readers:
        raise CameraExportError(
            f"unknown camera format {f!r}; use one of {', '.join(EXPORT_FORMATS)}"
        )
    return readers[f](p)
