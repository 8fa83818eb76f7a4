"""Synthetic targets: checkerboard, ChArUco, circle grid and flat field.

Definitions live in ``synthetic_targets/*.toml`` (schema ``camval.target/1``).
Every target is a plane in its board frame: origin at the first inner corner (the
first circle centre for circle grids), x along increasing columns, y along
increasing rows, z = x × y into the board, mm. Its radiance at board points is
exact for the pattern (a point lookup; anti-aliasing comes from the renderer's
samples). Radiance is ``reflectance x white_radiance_W_m2_sr`` (Lambertian).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from camval.backend import get_ops
from camval.errors import CamvalError
from camval.resources import data_dir

__all__ = [
    "CharucoBoard",
    "Checkerboard",
    "CircleGrid",
    "FlatField",
    "Target",
    "TargetFileError",
    "list_targets",
    "load_target",
]


class TargetFileError(CamvalError, ValueError):
    """A target definition that cannot be read or is not physical."""


@dataclass(frozen=True, kw_only=True)
class _PrintedBoard:
    """What every printed board has: a white border, two reflectances, the lighting.

    Attributes
    ----------
    margin_mm : float
        White border around the pattern.
    reflectance_black, reflectance_white : float
    white_radiance_W_m2_sr : float
        Radiance of a reflectance-1 patch.
    background_reflectance : float
        Beyond the board.
    """

    margin_mm: float = 10.0
    reflectance_black: float = 0.05
    reflectance_white: float = 0.9
    white_radiance_W_m2_sr: float = 100.0
    background_reflectance: float = 0.2

    def reflectance(self, x_mm: Any, y_mm: Any) -> Any:
        """Reflectance at board points (numpy or torch), shape of the inputs."""
        raise NotImplementedError

    def radiance(self, x_mm: Any, y_mm: Any) -> Any:
        """Radiance (W m⁻² sr⁻¹) at board points."""
        return self.white_radiance_W_m2_sr * self.reflectance(x_mm, y_mm)


@dataclass(frozen=True)
class Checkerboard(_PrintedBoard):
    """Chessboard of ``(cols + 1) x (rows + 1)`` squares; the top-left square is black.

    Attributes
    ----------
    name : str
    inner_corners : tuple of int
        ``(cols, rows)`` inner corners (OpenCV's pattern size).
    square_size_mm : float
    (and the printed-board attributes of ``_PrintedBoard``)
    """

    name: str
    inner_corners: tuple[int, int]
    square_size_mm: float
    kind: str = "checkerboard"

    @property
    def corners_mm(self) -> np.ndarray:
        """Inner corners in the board frame, shape (rows * cols, 3), OpenCV's order."""
        cols, rows = self.inner_corners
        j, i = np.mgrid[0:rows, 0:cols]
        s = self.square_size_mm
        return np.stack([i.ravel() * s, j.ravel() * s, np.zeros(rows * cols)], axis=-1)

    @property
    def extent_mm(self) -> tuple[float, float, float, float]:
        """Board outline ``(x0, x1, y0, y1)`` in the board frame, margin included."""
        cols, rows = self.inner_corners
        s, m = self.square_size_mm, self.margin_mm
        return (-s - m, cols * s + m, -s - m, rows * s + m)

    def reflectance(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Reflectance at board points, shape of the inputs."""
        ops = get_ops(x_mm, y_mm)
        cols, rows = self.inner_corners
        s = self.square_size_mm
        i = ops.xp.floor(x_mm / s)
        j = ops.xp.floor(y_mm / s)
        in_squares = (i >= -1) & (i <= cols - 1) & (j >= -1) & (j <= rows - 1)
        black = ((i + j) % 2 == 0) & in_squares
        x0, x1, y0, y1 = self.extent_mm
        on_board = (x_mm >= x0) & (x_mm <= x1) & (y_mm >= y0) & (y_mm <= y1)
        out = ops.where(black, self.reflectance_black, self.reflectance_white)
        return ops.where(on_board, out, self.background_reflectance)


@dataclass(frozen=True)
class CharucoBoard(_PrintedBoard):
    """ChArUco board: a chessboard of ``squares`` with ArUco markers in the white squares.

    The layout is OpenCV's ``cv2.aruco.CharucoBoard`` (top-left square black,
    marker ids in order), shifted so the first inner corner is the origin.
    """

    name: str
    squares: tuple[int, int]
    square_size_mm: float
    marker_size_mm: float
    dictionary: str = "DICT_4X4_50"
    kind: str = "charuco"

    @property
    def inner_corners(self) -> tuple[int, int]:
        """``(cols, rows)`` of the chessboard corners."""
        return (self.squares[0] - 1, self.squares[1] - 1)

    @property
    def corners_mm(self) -> np.ndarray:
        """ChArUco corners in the board frame (OpenCV's id order), shape (N, 3)."""
        cols, rows = self.inner_corners
        j, i = np.mgrid[0:rows, 0:cols]
        s = self.square_size_mm
        return np.stack([i.ravel() * s, j.ravel() * s, np.zeros(rows * cols)], axis=-1)

    def _bits(self) -> tuple[np.ndarray, int]:
        import cv2

        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        n_markers = (self.squares[0] * self.squares[1]) // 2
        if n_markers > d.bytesList.shape[0]:
            raise TargetFileError(
                f"{self.name}: {self.dictionary} has {d.bytesList.shape[0]} markers, the board needs {n_markers}"
            )
        cells = d.markerSize + 2
        bits = np.stack([d.generateImageMarker(k, cells) > 127 for k in range(n_markers)])
        return bits, cells

    def reflectance(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Reflectance at board points."""
        ops = get_ops(x_mm, y_mm)
        bits, cells = self._bits()
        if ops.name == "torch":
            bits = ops.xp.as_tensor(bits, device=x_mm.device)
        cx, cy = self.squares
        s, ms = self.square_size_mm, self.marker_size_mm
        # board coordinates from the top-left of the squares
        bx, by = x_mm + s, y_mm + s
        i = ops.floor_int(bx / s)
        j = ops.floor_int(by / s)
        inside = (i >= 0) & (i < cx) & (j >= 0) & (j < cy)
        black_sq = ((i + j) % 2 == 0) & inside
        out = ops.where(black_sq, self.reflectance_black, self.reflectance_white)
        # markers in the white squares, numbered row by row
        white_index = (j * cx + i) // 2
        lx = bx - i * s - (s - ms) / 2
        ly = by - j * s - (s - ms) / 2
        in_marker = inside & ~black_sq & (lx >= 0) & (lx < ms) & (ly >= 0) & (ly < ms)
        ci = ops.clip(ops.floor_int(lx / ms * cells), 0, cells - 1)
        cj = ops.clip(ops.floor_int(ly / ms * cells), 0, cells - 1)
        k = ops.clip(white_index, 0, len(bits) - 1)
        white_bit = bits[k, cj, ci]
        out = ops.where(
            in_marker, ops.where(white_bit, self.reflectance_white, self.reflectance_black), out
        )
        m = self.margin_mm
        on_board = (bx >= -m) & (bx <= cx * s + m) & (by >= -m) & (by <= cy * s + m)
        return ops.where(on_board, out, self.background_reflectance)


@dataclass(frozen=True)
class CircleGrid(_PrintedBoard):
    """Grid of dark circles on white (symmetric, or OpenCV's asymmetric layout)."""

    name: str
    grid: tuple[int, int]
    spacing_mm: float
    diameter_mm: float
    asymmetric: bool = False
    kind: str = "circle_grid"

    @property
    def corners_mm(self) -> np.ndarray:
        """Circle centres in OpenCV's order, shape (N, 3)."""
        cols, rows = self.grid
        s = self.spacing_mm
        pts = []
        for j in range(rows):
            for i in range(cols):
                x = (2 * i + j % 2) * s if self.asymmetric else i * s
                pts.append((x, j * s, 0.0))
        return np.array(pts)

    def reflectance(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Reflectance at board points."""
        ops = get_ops(x_mm, y_mm)
        centres = self.corners_mm
        r2 = (self.diameter_mm / 2) ** 2
        inside = x_mm != x_mm  # all False, same library and device
        for cx, cy, _ in centres:
            inside = inside | ((x_mm - cx) ** 2 + (y_mm - cy) ** 2 <= r2)
        x0, y0 = centres[:, 0].min(), centres[:, 1].min()
        x1, y1 = centres[:, 0].max(), centres[:, 1].max()
        m = self.margin_mm + self.diameter_mm
        on_board = (x_mm >= x0 - m) & (x_mm <= x1 + m) & (y_mm >= y0 - m) & (y_mm <= y1 + m)
        out = ops.where(inside, self.reflectance_black, self.reflectance_white)
        return ops.where(on_board, out, self.background_reflectance)


@dataclass(frozen=True)
class FlatField:
    """Uniform Lambertian radiance filling the field (an integrating sphere).

    Attributes
    ----------
    radiance_W_m2_sr : float
    black_patch_deg : float or None
        Angular radius of a black patch on the axis (radiance 0), so that
        veiling flare can be measured; None for none.
    """

    name: str
    radiance_W_m2_sr: float = 100.0
    black_patch_deg: float | None = None
    kind: str = "flat_field"


Target = Checkerboard | CharucoBoard | CircleGrid | FlatField

_KINDS: dict[str, Any] = {
    "checkerboard": Checkerboard,
    "charuco": CharucoBoard,
    "circle_grid": CircleGrid,
    "flat_field": FlatField,
}
_TUPLES = {"inner_corners", "squares", "grid"}


def list_targets() -> list[Path]:
    """Return the shipped target definitions."""
    return sorted(
        p for p in data_dir("synthetic_targets").glob("*.toml") if not p.name.startswith("poses")
    )


def load_target(target: str | Path) -> Target:
    """Load a target by shipped name (``"checkerboard_9x6_20mm"``) or path.

    Raises
    ------
    TargetFileError
        A missing file, a syntax error, an unknown kind or key, or values that
        are not physical (non-positive sizes, reflectance outside [0, 1]).
    """
    path = Path(target)
    if not path.is_file():
        shipped = data_dir("synthetic_targets") / f"{target}.toml"
        if not shipped.is_file():
            names = ", ".join(p.stem for p in list_targets())
            raise TargetFileError(
                f"{target}: no such file, and not a shipped target; shipped: {names}"
            )
        path = shipped
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise TargetFileError(f"{path}: not valid TOML: {exc}") from None
    kind = doc.pop("kind", None)
    doc.pop("schema", None)
    doc.pop("description", None)
    if kind not in _KINDS:
        raise TargetFileError(f"{path}: kind must be one of {sorted(_KINDS)}, got {kind!r}")
    cls = _KINDS[kind]
    fields = set(cls.__dataclass_fields__) - {"kind"}
    doc.setdefault("name", path.stem)
    unknown = set(doc) - fields
    if unknown:
        raise TargetFileError(
            f"{path}: unknown key(s) {sorted(unknown)} for {kind}; allowed: {sorted(fields)}"
        )
    for key in _TUPLES & set(doc):
        value = doc[key]
        if not (
            isinstance(value, list)
            and len(value) == 2
            and all(isinstance(v, int) and v > 0 for v in value)
        ):
            raise TargetFileError(
                f"{path}: {key} must be two positive integers [cols, rows], got {value!r}"
            )
        doc[key] = tuple(value)
    try:
        t = cls(**doc)
    except TypeError as exc:
        raise TargetFileError(f"{path}: {exc}") from None
    _check(t, path)
    return t


def _check(t: Target, path: Path) -> None:
    for key in (
        "square_size_mm",
        "marker_size_mm",
        "spacing_mm",
        "diameter_mm",
        "radiance_W_m2_sr",
        "white_radiance_W_m2_sr",
    ):
        v = getattr(t, key, None)
        if v is not None and not (isinstance(v, int | float) and v > 0 and math.isfinite(v)):
            raise TargetFileError(f"{path}: {key} must be a positive number, got {v!r}")
    for key in ("reflectance_black", "reflectance_white", "background_reflectance"):
        v = getattr(t, key, None)
        if v is not None and not (0.0 <= v <= 1.0):
            raise TargetFileError(f"{path}: {key} must lie in [0, 1], got {v!r}")
    if isinstance(t, CharucoBoard) and t.marker_size_mm >= t.square_size_mm:
        raise TargetFileError(f"{path}: marker_size_mm must be smaller than square_size_mm")
