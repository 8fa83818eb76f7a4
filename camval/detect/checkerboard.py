"""Find calibration boards in images (OpenCV), with per-image results, never exceptions.

A board that is not found is a :class:`Detection` with ``found=False`` and a
reason (no board, a board partly outside the frame, a board of another size, a
blurred image); the caller goes on with the other images. Images of any bit depth
are scaled linearly to 8 bits for OpenCV's finders (between robust percentiles),
and the corners are returned in OpenCV's pixel convention (pixel centres at
integers).

Corners are localised on the linear image: no histogram equalisation or other
nonlinear remap moves a corner. ``findChessboardCornersSB`` with
``CALIB_CB_NORMALIZE_IMAGE`` places corners 0.3-1 px off on real photographs and
on boards imaged outside camval (``benchmarks/detection.py``); equalising may
still help to *find* a board, and its corners are then refined on the original.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from camval.errors import CamvalError

__all__ = [
    "ACCURACY_PATHS",
    "Detection",
    "DetectionError",
    "canonical_order",
    "detect_charuco",
    "detect_checkerboard",
    "grid_square_px",
    "load_image",
    "refine_corners",
    "to_uint8",
]


SUBPIX_HALF_WINDOW_PX = (7, 7)
"""Half size of ``cornerSubPix``'s search window (the window is 15 x 15 px)."""


ACCURACY_PATHS = {
    "sb-accuracy-region": "SB accuracy pass in the board's region",
    "sb-exhaustive-accuracy-region": "SB exhaustive accuracy pass there",
    "sb-exhaustive-accuracy-image": "SB exhaustive accuracy pass on the whole image",
    "cornersubpix-after-sb": "cornerSubPix on the linear image",
    "cornersubpix-after-classic": "classic finder; cornerSubPix on the linear image",
    "charuco": "ChArUco detector (corners interpolated from the markers)",
}
"""Every value of :attr:`Detection.accuracy_path`: the step that placed the corners."""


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
    square_px : float or None
        The smallest median spacing of neighbouring corners along a board axis, px.
    sharpness_px : float or None
        Mean width of the black-to-white transition across the board's edges
        (10-90 %, ``estimateChessboardSharpness``), px: about 1-2 for a sharp
        image, above ~3 blurred. For a board not found, an estimate over the
        whole image (edge contrast over the steepest gradients).
    method : str
        How the corners were found and refined (a sentence).
    accuracy_path : str
        The step that placed the returned corners, one key of
        :data:`ACCURACY_PATHS` ("" when not found): SB's accuracy pass in the
        board's region (``"sb-accuracy-region"``), its exhaustive form there or on
        the whole image, ``cornerSubPix`` where every SB accuracy pass failed
        (``"cornersubpix-after-sb"``) or after the classic finder, or the ChArUco
        detector.
    """

    image: str
    found: bool
    corners_px: np.ndarray = field(repr=False)
    ids: np.ndarray = field(repr=False)
    reason: str
    image_size: tuple[int, int]
    square_px: float | None = None
    sharpness_px: float | None = None
    method: str = ""
    accuracy_path: str = ""


def _not_found(
    name: str, reason: str, size: tuple[int, int], sharpness_px: float | None = None
) -> Detection:
    return Detection(
        name, False, np.zeros((0, 2)), np.zeros(0, int), reason, size, sharpness_px=sharpness_px
    )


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
    a = np.asarray(img)
    # the percentiles of a large image from every other row and column (the same
    # to a fraction of a grey level, a quarter of the cost)
    sample = a[::2, ::2] if a.ndim == 2 and a.size > 250_000 else a
    lo, hi = (float(v) for v in np.percentile(sample, [0.5, 99.5]))
    if hi <= lo:
        return np.zeros(a.shape, np.uint8)
    return np.clip(np.rint(255 * (a.astype(np.float64) - lo) / (hi - lo)), 0, 255).astype(np.uint8)


LOCATE_HALF_MIN_PX = 800
"""Images at least this large on both sides are searched at half resolution first."""

ROI_MARGIN_SQUARES = 1.1
"""Margin of the region the accurate finder works in, in imaged squares beyond the outer
inner corners (the board's own border square and a tenth more). The accuracy pass costs
in proportion to the region's pixels: 1.1 instead of 1.5 squares is 13 % faster on the
double-Gauss renders (0.155 against 0.182 s an image), with the same corners to 0.001 px
RMS there, on the 1280 x 960 Brown set and on the LifeCam set (14/14 found, RMS
0.2156 against 0.2148 px)."""


def _sb(gray: np.ndarray, pattern: tuple[int, int], flags: int) -> np.ndarray | None:
    import cv2

    ok, corners = cv2.findChessboardCornersSB(gray, pattern, flags=flags)
    n = pattern[0] * pattern[1]
    if not ok or corners is None or len(corners) != n:
        return None
    return corners.reshape(-1, 2).astype(np.float64)


def grid_square_px(corners: np.ndarray, pattern: tuple[int, int]) -> float:
    """Return the smaller median spacing of neighbouring corners along a board axis, px.

    ``corners`` (cols x rows, 2) in OpenCV's order; a corner not seen is NaN and
    the spacings it would bound are left out (NaN where no spacing remains).
    """
    grid = corners.reshape(pattern[1], pattern[0], 2)
    along_x = np.linalg.norm(np.diff(grid, axis=1), axis=-1)
    along_y = np.linalg.norm(np.diff(grid, axis=0), axis=-1)
    medians = [np.median(a[np.isfinite(a)]) for a in (along_x, along_y) if np.isfinite(a).any()]
    return float(min(medians)) if medians else math.nan


def _locate(gray: np.ndarray, pattern: tuple[int, int]) -> tuple[np.ndarray | None, str]:
    """Where the board is: SB without its (costly) accuracy pass, coarse to fine."""
    import cv2

    h, w = gray.shape
    if min(h, w) >= LOCATE_HALF_MIN_PX:
        half = cv2.resize(gray, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        c = _sb(half, pattern, 0)
        if c is not None:
            # pixel centres at integers: full = 2 half + 0.5
            return 2.0 * c + 0.5, "located at half resolution"
    c = _sb(gray, pattern, 0)
    if c is not None:
        return c, "located"
    c = _sb(gray, pattern, cv2.CALIB_CB_EXHAUSTIVE)
    if c is not None:
        return c, "located by exhaustive search"
    c = _sb(gray, pattern, cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_EXHAUSTIVE)
    if c is not None:
        return c, "located by exhaustive search at double resolution"
    # equalising the histogram may find a board that the linear image hides; the
    # corners it gives are only a start, refined on the linear image below
    flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    c = _sb(gray, pattern, flags)
    if c is not None:
        return c, "located on the equalised image"
    return None, ""


def _same_grid(c: np.ndarray, located: np.ndarray, square_px: float) -> np.ndarray | None:
    """``c`` in the located order if it is the located grid (within 0.35 square), else None."""
    for candidate in (c, c[::-1]):
        if np.max(np.linalg.norm(candidate - located, axis=1)) < 0.35 * square_px:
            return candidate
    return None


def _accurate_sb(
    image: np.ndarray,
    gray: np.ndarray,
    pattern: tuple[int, int],
    located: np.ndarray,
    exhaustive: bool,
) -> tuple[np.ndarray | None, str]:
    """SB's accuracy pass in a region about the located board (a quarter of the cost).

    Returns the corners and the key of :data:`ACCURACY_PATHS` naming the pass that
    gave them, or ``(None, "")``. ``image`` is the linear image, ``gray`` its 8-bit
    scaling; after an exhaustive search located the board, only the exhaustive pass
    is tried.

    A result that is not the located grid (SB can latch on a grid shifted by a
    square where a board's edge meets a dark background) is refused.
    """
    import cv2

    h, w = gray.shape
    square = grid_square_px(located, pattern)
    margin = ROI_MARGIN_SQUARES * square
    x0, y0 = (int(max(0.0, math.floor(v - margin))) for v in located.min(axis=0))
    x1 = int(min(w, math.ceil(located[:, 0].max() + margin)))
    y1 = int(min(h, math.ceil(located[:, 1].max() + margin)))
    # the region scaled linearly to 8 bits by its own range: a board in a dark corner
    # of a wide or vignetted frame keeps its grey levels (the whole frame's range
    # would leave it a few dozen)
    roi = to_uint8(np.ascontiguousarray(image[y0:y1, x0:x1]))
    passes = [] if exhaustive else [(cv2.CALIB_CB_ACCURACY, "sb-accuracy-region")]
    passes.append(
        (cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_EXHAUSTIVE, "sb-exhaustive-accuracy-region")
    )
    for flags, path in passes:
        c = _sb(roi, pattern, flags)
        if c is not None:
            c = _same_grid(c + np.array([x0, y0], dtype=np.float64), located, square)
            if c is not None:
                return c, path
    c = _sb(gray, pattern, cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_EXHAUSTIVE)
    if c is not None and (c := _same_grid(c, located, square)) is not None:
        return c, "sb-exhaustive-accuracy-image"
    return None, ""


def detect_checkerboard(
    image: np.ndarray,
    inner_corners: tuple[int, int],
    *,
    name: str = "",
    method: Literal["sb", "subpix"] = "sb",
) -> Detection:
    """Find a checkerboard's inner corners, localised on the linear image.

    Parameters
    ----------
    image : ndarray of shape (H, W)
        Any bit depth, linear (a tone curve moves no corner of a sharp board, but
        it does shift those of a blurred one).
    inner_corners : (cols, rows)
    method : {"sb", "subpix"}
        ``"sb"`` (default): find the board with ``findChessboardCornersSB``
        (coarse to fine, exhaustive search and then an equalised image only where
        the plain search fails), then localise the corners with SB's accuracy
        pass in the board's region of the linear image; where that pass fails,
        ``cornerSubPix`` on the linear image. ``"subpix"``: the classic
        ``findChessboardCorners`` refined by ``cornerSubPix`` (15 x 15 px) on the
        linear image.

    Returns
    -------
    Detection
        With the reason when not found, the square size in px and an edge
        width (sharpness) figure.
    """
    import cv2

    g = to_uint8(image)
    size = (g.shape[1], g.shape[0])
    n = inner_corners[0] * inner_corners[1]
    if method == "sb":
        corners, how, path = _sb_corners(image, g, inner_corners)
    elif method == "subpix":
        corners, how, path = _classic_corners(image, g, inner_corners)
    else:
        raise CamvalError(f"unknown detection method {method!r}; use 'sb' or 'subpix'")
    if corners is None:
        return _not_found(name, _why_not_found(g, inner_corners), size, _edge_width_px(g))
    c = canonical_order(g, corners, inner_corners)
    sharp = float(cv2.estimateChessboardSharpness(g, inner_corners, c.astype(np.float32))[0][0])
    square = grid_square_px(c, inner_corners)
    if sharp > BLURRED_SQUARE_FRACTION * square:
        return _not_found(
            name,
            f"board too blurred to localise its corners: edges {sharp:.1f} px wide, over "
            f"{BLURRED_SQUARE_FRACTION:g} of its {square:.0f} px squares",
            size,
            sharp,
        )
    return Detection(
        name,
        True,
        c,
        np.arange(n),
        "",
        size,
        square_px=square,
        sharpness_px=sharp,
        method=how,
        accuracy_path=path,
    )


def _sb_corners(
    image: np.ndarray, gray: np.ndarray, pattern: tuple[int, int]
) -> tuple[np.ndarray | None, str, str]:
    """Locate the board with SB, then place its corners (SB's accuracy pass, else cornerSubPix).

    Parameters
    ----------
    image : ndarray of shape (H, W)
        The linear image.
    gray : ndarray of uint8, shape (H, W)
        Its 8-bit scaling.
    pattern : (cols, rows)
        Inner corners.

    Returns
    -------
    corners : ndarray of shape (N, 2) or None
        None when no board was located.
    how : str
        How the board was located and its corners placed (a sentence).
    path : str
        The key of :data:`ACCURACY_PATHS` of the step that placed them.
    """
    located, found_how = _locate(gray, pattern)
    if located is None:
        return None, "", ""
    corners, path = _accurate_sb(image, gray, pattern, located, "exhaustive" in found_how)
    how = ACCURACY_PATHS.get(path, "")
    if corners is None:
        half = _window_from_squares(located, pattern)
        corners = refine_corners(image, located, half_window_px=half)
        path = "cornersubpix-after-sb"
        how = f"{ACCURACY_PATHS[path]} ({2 * half + 1} px window)"
    return corners, f"{found_how}; {how}", path


def _classic_corners(
    image: np.ndarray, gray: np.ndarray, pattern: tuple[int, int]
) -> tuple[np.ndarray | None, str, str]:
    """Find the board with the classic finder and refine its corners with cornerSubPix.

    Parameters and returns are those of :func:`_sb_corners`.
    """
    import cv2

    n = pattern[0] * pattern[1]
    ok, c = cv2.findChessboardCorners(
        gray, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )
    if not (ok and c is not None and len(c) == n):
        return None, "", ""
    path = "cornersubpix-after-classic"
    return refine_corners(image, c.reshape(-1, 2)), ACCURACY_PATHS[path], path


def _edge_width_px(gray: np.ndarray) -> float:
    """Width (10-90 %) of the image's sharpest edges, px, from contrast over gradient.

    A step of contrast C blurred by a Gaussian of σ has a steepest gradient of
    C / (σ √(2π)) and a 10-90 % width of 2.56 σ, so width ≈ 1.02 C / gradient.
    """
    import cv2

    f = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), 0.7)
    gx = cv2.Sobel(f, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(f, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    steepest = float(np.percentile(np.hypot(gx, gy), 99.9))
    lo, hi = np.percentile(f, [1.0, 99.0])
    if steepest <= 0 or hi <= lo:
        return math.inf
    return float(1.02 * (hi - lo) / steepest)


BLURRED_SQUARE_FRACTION = 0.4
"""A board whose edges are wider than this fraction of its squares is refused as blurred
(the LifeCam webcam's soft images: 0.06-0.16)."""

BLURRED_EDGE_PX = 6.0
"""An image whose sharpest edges are wider than this (10-90 %, px) is called blurred."""


def _why_not_found(gray: np.ndarray, pattern: tuple[int, int]) -> str:
    """Say why no board of ``pattern`` was found: partial, another size, blur, none."""
    import cv2

    cols, rows = pattern
    want = f"{cols}x{rows}"
    ok, corners, meta = cv2.findChessboardCornersSBWithMeta(
        gray, (3, 3), cv2.CALIB_CB_LARGER | cv2.CALIB_CB_EXHAUSTIVE
    )
    if ok and corners is not None and meta is not None:
        c = corners.reshape(-1, 2)
        got_rows, got_cols = meta.shape
        got = f"{got_cols}x{got_rows}"
        h, w = gray.shape
        spacing = float(np.median(np.linalg.norm(np.diff(c, axis=0), axis=-1)))
        near_edge = (
            c[:, 0].min() < 1.5 * spacing
            or c[:, 1].min() < 1.5 * spacing
            or c[:, 0].max() > w - 1 - 1.5 * spacing
            or c[:, 1].max() > h - 1 - 1.5 * spacing
        )
        if near_edge and got_cols * got_rows < cols * rows:
            return (
                f"board partly outside the frame, or not a {want} board: a {got} grid of "
                "inner corners found, reaching the image edge"
            )
        if {got_cols, got_rows} != {cols, rows}:
            return (
                f"a checkerboard with {got} inner corners found, not {want}: check the "
                "target's inner-corner count (or the board is partly hidden)"
            )
        return f"no {want} checkerboard found (a grid of its size is seen but not recognised)"
    width = _edge_width_px(gray)
    if width > BLURRED_EDGE_PX:
        return (
            f"no {want} checkerboard found: the image is blurred (edges about {width:.0f} px wide)"
        )
    return f"no {want} checkerboard found in the image"


def refine_corners(
    image: np.ndarray, corners_px: np.ndarray, *, half_window_px: int | None = None
) -> np.ndarray:
    """Refine corner estimates to subpixel positions with ``cornerSubPix`` on the image itself.

    Parameters
    ----------
    image : ndarray of shape (H, W)
        Any depth; refined in float32, without any remap.
    corners_px : ndarray of shape (N, 2)
        Starting points, pixel centres at integers.
    half_window_px : int, optional
        Half size of the search window; default 7 (a 15 x 15 px window).

    Returns
    -------
    ndarray of float64, shape (N, 2)
    """
    import cv2

    half = SUBPIX_HALF_WINDOW_PX if half_window_px is None else (half_window_px, half_window_px)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    start = np.ascontiguousarray(corners_px, dtype=np.float32).reshape(-1, 1, 2)
    f = np.ascontiguousarray(image, dtype=np.float32)
    out = cv2.cornerSubPix(f, start, half, (-1, -1), criteria)
    return out.reshape(-1, 2).astype(np.float64)


def _window_from_squares(corners_px: np.ndarray, pattern: tuple[int, int]) -> int:
    """Half window of 0.2 of the imaged square, 2 to 15 px (curved edges stay out)."""
    return int(np.clip(round(0.2 * grid_square_px(corners_px, pattern)), 2, 15))


def canonical_order(
    gray: np.ndarray, corners: np.ndarray, inner_corners: tuple[int, int]
) -> np.ndarray:
    """Order detected corners as camval's boards are defined.

    The square diagonally before the first corner is black, and so is the square
    diagonally after it (the one between corners 0, 1, cols and cols + 1), whose
    centre is always inside the image.

    OpenCV's two finders can return the same board in opposite orders. A board with
    one odd and one even corner count has a black square at one end of the diagonal
    and a white one at the other, which fixes the order; on a board with both
    counts odd or both even the order stays as found.
    """
    cols, rows = inner_corners
    c = corners
    if cols < 2 or rows < 2:
        return c

    def square(i0: int, step_x: int, step_y: int) -> float:
        p = (c[i0] + c[i0 + step_x] + c[i0 + step_y] + c[i0 + step_x + step_y]) / 4
        # a patch of a third of the square about its centre
        r = max(1, int(0.15 * np.linalg.norm(c[i0 + step_x] - c[i0])))
        x, y = round(p[0]), round(p[1])
        h, w = gray.shape
        if not (r <= x < w - r and r <= y < h - r):
            return np.nan
        return float(gray[y - r : y + r + 1, x - r : x + r + 1].mean())

    start = square(0, 1, cols)
    end = square(len(c) - 1, -1, -cols)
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
        name,
        True,
        corners.reshape(-1, 2).astype(np.float64),
        ids.ravel().astype(int),
        "",
        size,
        accuracy_path="charuco",
    )
