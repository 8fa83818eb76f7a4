"""Find calibration boards in images (OpenCV), with per-image results, never exceptions.

A board that is not found is a :class:`Detection` with ``found=False`` and a
reason; the caller goes on with the other images. Images of any bit depth are
scaled to 8 bits for OpenCV's finders (robustly, by percentiles), and the corners
are returned in OpenCV's pixel convention (pixel centres at integers).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from camval.errors import CamvalError

__all__ = [
    "Detection",
    "DetectionError",
    "canonical_order",
    "detect_charuco",
    "detect_checkerboard",
    "load_image",
    "refine_corners",
    "to_uint8",
]


SUBPIX_HALF_WINDOW_PX = (7, 7)
"""Half size of ``cornerSubPix``'s search window (the window is 15 x 15 px)."""


class DetectionError(CamvalError, ValueError):
    """An image that cannot be read at all (missing file, unknown format)."""


@dataclass(frozen=True)
class Detection:
    """The board found (or not) in one image.

    Attributes
    ----------
    image : str
        Image name (file name, or a label).
    found : bool
    corners_px : ndarray of shape (N, 2)
        Detected corners (empty when not found), OpenCV's order for the board.
    ids : ndarray of int, shape (N,)
        Index of each corner in the board's corner list (all of them for a
        checkerboard, the visible ones for ChArUco).
    reason : str
        Why the board was not found ("" when found).
    image_size : tuple of int
        (width, height).
    """

    image: str
    found: bool
    corners_px: np.ndarray = field(repr=False)
    ids: np.ndarray = field(repr=False)
    reason: str
    image_size: tuple[int, int]


def _not_found(name: str, reason: str, size: tuple[int, int]) -> Detection:
    return Detection(name, False, np.zeros((0, 2)), np.zeros(0, int), reason, size)


def load_image(path: str | Path) -> np.ndarray:
    """Read an image as a 2-D array (grey; colour is converted), any bit depth.

    RAW files (.dng, .cr2, .nef, .arw, ...) are read through rawpy and demosaiced
    linearly at full resolution, without brightening, then averaged to grey (for
    corner finding; the vignetting fit reads the raw mosaic itself).
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise DetectionError(f"{path}: no such image")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        img = np.load(path)
    elif suffix in {".dng", ".cr2", ".cr3", ".nef", ".arw", ".orf", ".rw2", ".raf", ".pef"}:
        import rawpy

        with rawpy.imread(str(path)) as raw:
            # linear demosaic at full resolution, no brightening, for corner finding
            rgb = raw.postprocess(
                gamma=(1, 1), no_auto_bright=True, output_bps=16, use_camera_wb=True, user_flip=0
            )
        img = rgb.astype(np.float64).mean(axis=2)
    else:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise DetectionError(
                f"{path}: OpenCV cannot read this image; use PNG, TIFF, JPEG, .npy or a RAW file"
            )
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    return img


def to_uint8(img: np.ndarray) -> np.ndarray:
    """Scale an image of any depth to uint8 between its 0.5 and 99.5 percentiles."""
    if img.dtype == np.uint8:
        return img
    a = img.astype(np.float64)
    lo, hi = np.percentile(a, [0.5, 99.5])
    if hi <= lo:
        return np.zeros(a.shape, np.uint8)
    return np.clip(np.rint(255 * (a - lo) / (hi - lo)), 0, 255).astype(np.uint8)


def detect_checkerboard(
    image: np.ndarray,
    inner_corners: tuple[int, int],
    *,
    name: str = "",
    method: Literal["sb", "subpix"] = "sb",
) -> Detection:
    """Find a checkerboard's inner corners.

    Parameters
    ----------
    image : ndarray of shape (H, W)
        Any bit depth.
    inner_corners : (cols, rows)
    method : {"sb", "subpix"}
        ``"sb"``: ``findChessboardCornersSB`` with its accuracy flag;
        ``"subpix"``: ``findChessboardCorners`` refined by ``cornerSubPix``.
    """
    import cv2

    g = to_uint8(image)
    size = (g.shape[1], g.shape[0])
    n = inner_corners[0] * inner_corners[1]
    if method == "sb":
        ok, corners = cv2.findChessboardCornersSB(
            g,
            inner_corners,
            flags=cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE,
        )
    elif method == "subpix":
        ok, corners = cv2.findChessboardCorners(
            g, inner_corners, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if ok:
            corners = refine_corners(g, corners.reshape(-1, 2))
    else:
        raise CamvalError(f"unknown detection method {method!r}; use 'sb' or 'subpix'")
    if not ok or corners is None or len(corners) != n:
        return _not_found(
            name, f"no {inner_corners[0]}x{inner_corners[1]} checkerboard found", size
        )
    c = canonical_order(g, corners.reshape(-1, 2).astype(np.float64), inner_corners)
    return Detection(name, True, c, np.arange(n), "", size)


def refine_corners(gray: np.ndarray, corners_px: np.ndarray) -> np.ndarray:
    """Refine corner estimates to subpixel positions (``cornerSubPix``, 15 x 15 px window).

    Parameters
    ----------
    gray : ndarray of uint8, shape (H, W)
    corners_px : ndarray of shape (N, 2)
        Starting points, pixel centres at integers.

    Returns
    -------
    ndarray of float64, shape (N, 2)
    """
    import cv2

    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    start = np.ascontiguousarray(corners_px, dtype=np.float32).reshape(-1, 1, 2)
    out = cv2.cornerSubPix(gray, start, SUBPIX_HALF_WINDOW_PX, (-1, -1), criteria)
    return out.reshape(-1, 2).astype(np.float64)


def canonical_order(
    gray: np.ndarray, corners: np.ndarray, inner_corners: tuple[int, int]
) -> np.ndarray:
    """Order detected corners as camval's boards are defined.

    The square diagonally before the first corner is black.

    OpenCV's two finders can return the same board in opposite orders. A board with
    one odd and one even corner count has a black square at one end of the diagonal
    and a white one at the other, which fixes the order; on a board with both
    counts odd or both even the order stays as found.
    """
    cols, _ = inner_corners
    c = corners

    def outer(i0: int, step_x: int, step_y: int) -> float:
        p = c[i0] - 0.5 * (c[i0 + step_x] - c[i0]) - 0.5 * (c[i0 + step_y] - c[i0])
        x, y = round(p[0]), round(p[1])
        h, w = gray.shape
        if not (1 <= x < w - 1 and 1 <= y < h - 1):
            return np.nan
        return float(gray[y - 1 : y + 2, x - 1 : x + 2].mean())

    start = outer(0, 1, cols)
    end = outer(len(c) - 1, -1, -cols)
    if np.isfinite(start) and np.isfinite(end) and start > end:
        return c[::-1].copy()
    return c


def detect_charuco(
    image: np.ndarray, board: object, *, name: str = "", min_corners: int = 6
) -> Detection:
    """Find a ChArUco board's visible corners (partial views allowed).

    Parameters
    ----------
    board : camval.targets.CharucoBoard
    min_corners : int
        Fewer visible corners count as not found.
    """
    import cv2

    g = to_uint8(image)
    size = (g.shape[1], g.shape[0])
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, board.dictionary))
    cvb = cv2.aruco.CharucoBoard(
        tuple(board.squares), board.square_size_mm, board.marker_size_mm, d
    )
    detector = cv2.aruco.CharucoDetector(cvb)
    corners, ids, _, _ = detector.detectBoard(g)
    if ids is None or len(ids) < min_corners:
        count = 0 if ids is None else len(ids)
        return _not_found(name, f"{count} ChArUco corners found, need {min_corners}", size)
    return Detection(
        name, True, corners.reshape(-1, 2).astype(np.float64), ids.ravel().astype(int), "", size
    )
