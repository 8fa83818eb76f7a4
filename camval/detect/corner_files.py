"""Corners found elsewhere, read as detections; camval's own detections written.

Two formats:

- **mrgingham / mrcal ``corners.vnl``**: a vnlog with the header
  ``# filename x y level`` (a fourth column named ``weight`` instead is read the
  same way), one row per corner of a board in each image, in the board's order
  (row-major, x fastest: row ``k`` is inner corner ``(k % cols, k // cols)``, which
  is camval's checkerboard order too); an image whose board was not found has one
  row with ``-`` for x, y and level. A corner whose level is ``-`` or negative is
  left out (``mrcal-cull-corners`` marks culled points so). The file holds no
  image size: it is given (``--size WxH``).
- **camval's detections JSON** (schema ``camval.detections/1``), which ``camval
  calibrate`` writes beside its calibration (``detections.json``): the target's
  name and inner corners, the image size, and per image its name, whether the
  board was found (and why not), the corners' pixels and their indices in the
  target's corner list.

Either is checked against the target before anything is solved: the corner
count of each image, every index within the board, every pixel finite and inside
the image. A mistake is one :class:`CornerFileError` naming the file, the line
or image, and what to change.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from camval.detect.checkerboard import Detection, grid_square_px
from camval.errors import CamvalError
from camval.fileio import write_json

__all__ = [
    "DETECTIONS_NAME",
    "DETECTIONS_SCHEMA",
    "CornerFileError",
    "read_corners",
    "write_detections",
]

DETECTIONS_SCHEMA = "camval.detections/1"
"""Schema name of camval's detections JSON."""

DETECTIONS_NAME = "detections.json"
"""The file ``camval calibrate`` writes its detections to, in its output folder."""

_METHOD = "read from a corners file"


class CornerFileError(CamvalError, ValueError):
    """A corners file that cannot be read as detections of the target."""


def write_detections(
    path: str | Path,
    detections: list[Detection],
    target: Any,
    image_size: tuple[int, int],
) -> Path:
    """Write detections as camval's detections JSON (atomically); return the path.

    Parameters
    ----------
    path : path
    detections : list of Detection
        One per image, found or not.
    target : Checkerboard or CharucoBoard
        The board they were found with (its name and corner count are recorded).
    image_size : (width, height)
    """
    doc = {
        "schema": DETECTIONS_SCHEMA,
        "target": target.name,
        "corners": len(target.corners_mm),
        "image_size": [int(image_size[0]), int(image_size[1])],
        "images": [
            {
                "image": d.image,
                "found": bool(d.found),
                "reason": d.reason,
                "corners_px": np.asarray(d.corners_px, dtype=float).tolist(),
                "ids": np.asarray(d.ids, dtype=int).tolist(),
            }
            for d in detections
        ],
    }
    write_json(Path(path), doc)
    return Path(path)


def read_corners(
    path: str | Path, target: Any, image_size: tuple[int, int] | None = None
) -> tuple[list[Detection], tuple[int, int]]:
    """Read a corners file (``corners.vnl`` or camval's detections JSON) as detections.

    Parameters
    ----------
    path : path
    target : Checkerboard or CharucoBoard
        The board the corners were found on (a ``corners.vnl`` needs a checkerboard).
    image_size : (width, height), optional
        Required for ``corners.vnl``; for a detections JSON, if given, it must be
        the file's.

    Returns
    -------
    detections : list of Detection
        One per image, in the file's order, named by file name.
    image_size : (width, height)

    Raises
    ------
    CornerFileError
        The file is missing, is neither format, or does not fit the target or the
        image size (the message names the file, the line or image, and the fix).
    """
    p = Path(path)
    if p.is_dir():
        raise CornerFileError(
            f"{p}: a folder; give a corners file (corners.vnl or detections.json)"
        )
    if not p.is_file():
        raise CornerFileError(f"{p}: no such corners file")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise CornerFileError(
            f"{p}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at {exc.start}); "
            "give a corners.vnl or a camval detections JSON"
        ) from None
    if text.lstrip().startswith("{"):
        dets, size = _read_json(p, text, target)
        if image_size is not None and tuple(image_size) != size:
            raise CornerFileError(
                f"{p}: its detections are of {size[0]} x {size[1]} images, not the "
                f"{image_size[0]} x {image_size[1]} given: leave --size out or fix it"
            )
        return dets, size
    if image_size is None:
        raise CornerFileError(f"{p}: a corners.vnl holds no image size: give --size WxH")
    return _read_vnl(p, text, target, (int(image_size[0]), int(image_size[1]))), (
        int(image_size[0]),
        int(image_size[1]),
    )


def _read_json(p: Path, text: str, target: Any) -> tuple[list[Detection], tuple[int, int]]:
    """Read camval's detections JSON."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CornerFileError(f"{p}: line {exc.lineno}: not valid JSON ({exc.msg})") from None
    if not isinstance(doc, dict) or doc.get("schema") != DETECTIONS_SCHEMA:
        raise CornerFileError(
            f"{p}: not a camval detections file (schema {DETECTIONS_SCHEMA!r} expected); "
            "give the detections.json camval calibrate wrote, or a corners.vnl"
        )
    n = len(target.corners_mm)
    if doc.get("corners") != n:
        raise CornerFileError(
            f"{p}: its corners are of {doc.get('target')!r} ({doc.get('corners')} corners), not "
            f"of {target.name} ({n}): give the target they were found with"
        )
    size = _size_of(p, doc.get("image_size"))
    images = doc.get("images")
    if not isinstance(images, list) or not images:
        raise CornerFileError(f"{p}: no images in the file")
    out = []
    for k, entry in enumerate(images):
        where = f"{p}: images[{k}]"
        if not isinstance(entry, dict) or not isinstance(entry.get("image"), str):
            raise CornerFileError(
                f"{where}: each image needs 'image', 'found', 'corners_px', 'ids'"
            )
        name = entry["image"]
        if not entry.get("found"):
            reason = str(entry.get("reason") or "no board found")
            out.append(Detection(name, False, np.zeros((0, 2)), np.zeros(0, int), reason, size))
            continue
        try:
            px = np.asarray(entry["corners_px"], dtype=float).reshape(-1, 2)
            ids = np.asarray(entry["ids"], dtype=int).ravel()
        except (KeyError, TypeError, ValueError):
            raise CornerFileError(
                f"{where} ({name}): 'corners_px' must be [[x, y], ...] and 'ids' integers"
            ) from None
        if len(px) != len(ids):
            raise CornerFileError(
                f"{where} ({name}): {len(px)} corners but {len(ids)} ids: give one id per corner"
            )
        if len(ids) and (ids.min() < 0 or ids.max() >= n or len(np.unique(ids)) != len(ids)):
            raise CornerFileError(
                f"{where} ({name}): ids must be distinct, 0 to {n - 1} (the target's corners)"
            )
        _check_pixels(f"{where} ({name})", px, size)
        out.append(_found(name, px, ids, size, target))
    return out, size


def _size_of(p: Path, value: Any) -> tuple[int, int]:
    ok = isinstance(value, list) and len(value) == 2
    if ok and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value):
        return int(value[0]), int(value[1])
    raise CornerFileError(f"{p}: 'image_size' must be [width, height] in px, got {value!r}")


def _read_vnl(p: Path, text: str, target: Any, size: tuple[int, int]) -> list[Detection]:
    """Read a mrgingham / mrcal corners.vnl."""
    from camval.targets.definitions import Checkerboard

    if not isinstance(target, Checkerboard):
        raise CornerFileError(
            f"{p}: a corners.vnl holds checkerboard grid corners: give a checkerboard target, "
            f"not {target.name}"
        )
    n = len(target.corners_mm)
    columns = None
    rows: dict[str, list[tuple[int, str, str, str]]] = {}
    for lineno, line in enumerate(text.splitlines(), 1):
        words = line.split()
        if not words or line.startswith("##"):
            continue
        if words[0] == "#":
            columns = words[1:]
            if columns[:3] != ["filename", "x", "y"] or columns[3:4] not in (["level"], ["weight"]):
                raise CornerFileError(
                    f"{p}: line {lineno}: the header is {' '.join(columns)!r}; a corners.vnl "
                    "has '# filename x y level' (or weight)"
                )
            continue
        if line.startswith("#"):
            continue
        if columns is None:
            raise CornerFileError(
                f"{p}: line {lineno}: data before the '# filename x y level' header; not a "
                "corners.vnl (or a detections JSON)"
            )
        if len(words) not in (3, 4):
            raise CornerFileError(
                f"{p}: line {lineno}: {len(words)} fields; a row is 'filename x y level'"
            )
        level = words[3] if len(words) == 4 else "0"
        rows.setdefault(words[0], []).append((lineno, words[1], words[2], level))
    if not rows:
        raise CornerFileError(f"{p}: no corner rows")
    return [_vnl_image(p, name, entries, n, size, target) for name, entries in rows.items()]


def _vnl_image(
    p: Path,
    filename: str,
    entries: list[tuple[int, str, str, str]],
    n: int,
    size: tuple[int, int],
    target: Any,
) -> Detection:
    """One image's rows: no board (one row of '-'), or one row per corner of the board."""
    name = Path(filename).name
    if len(entries) == 1 and entries[0][1] == "-":
        return Detection(
            name, False, np.zeros((0, 2)), np.zeros(0, int), "no board in the corners file", size
        )
    if len(entries) != n:
        raise CornerFileError(
            f"{p}: line {entries[0][0]}: {name} has {len(entries)} corner rows; the target "
            f"{target.name} has {n} inner corners ({target.inner_corners[0]} x "
            f"{target.inner_corners[1]}): give the target the corners were found on"
        )
    px, ids = [], []
    for k, (lineno, x, y, level) in enumerate(entries):
        if level == "-" or x == "-" or y == "-":
            continue
        try:
            xy, lev = (float(x), float(y)), float(level)
        except ValueError:
            raise CornerFileError(
                f"{p}: line {lineno}: {name}: x, y and level must be numbers or '-', got "
                f"{x!r} {y!r} {level!r}"
            ) from None
        if lev < 0:
            continue
        px.append(xy)
        ids.append(k)
    arr = np.asarray(px, dtype=float).reshape(-1, 2)
    _check_pixels(f"{p}: {name}", arr, size)
    return _found(name, arr, np.asarray(ids, dtype=int), size, target)


def _check_pixels(where: str, px: np.ndarray, size: tuple[int, int]) -> None:
    if not np.isfinite(px).all():
        raise CornerFileError(f"{where}: a corner is not a finite number (nan or inf)")
    w, h = size
    outside = (px[:, 0] < -0.5) | (px[:, 0] > w - 0.5) | (px[:, 1] < -0.5) | (px[:, 1] > h - 0.5)
    if outside.any():
        x, y = px[np.argmax(outside)]
        raise CornerFileError(
            f"{where}: corner ({x:.1f}, {y:.1f}) lies outside the {w} x {h} image: give the "
            "image size the corners were found in (--size WxH)"
        )


def _found(
    name: str, px: np.ndarray, ids: np.ndarray, size: tuple[int, int], target: Any
) -> Detection:
    """Return a found board's detection, its square size in the image measured from the grid."""
    if len(ids) < 4:
        return Detection(
            name, False, np.zeros((0, 2)), np.zeros(0, int), f"{len(ids)} corners in the file", size
        )
    return Detection(
        name, True, px, ids, "", size, square_px=_square_px(px, ids, target), method=_METHOD
    )


def _square_px(px: np.ndarray, ids: np.ndarray, target: Any) -> float | None:
    """Return :func:`grid_square_px` of the corners placed in the board's grid (None: no grid)."""
    pattern = getattr(target, "inner_corners", None)
    if pattern is None:
        return None
    grid = np.full((int(pattern[0]) * int(pattern[1]), 2), np.nan)
    grid[ids] = px
    square = grid_square_px(grid, (int(pattern[0]), int(pattern[1])))
    return square if math.isfinite(square) else None
