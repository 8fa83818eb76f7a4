"""Which board a set of images shows: a checkerboard target of another size is refused.

A target of the wrong size (9 x 6 given, a 10 x 10 board photographed) is not always
"not found": OpenCV's SB finder also finds a smaller grid inside a larger board, and a
calibration from such sub-grids writes a focal length fifty times too long. Each image
is therefore asked which board it shows, cheaply where the target was found:

* a board found: do its corners go on beyond a side (an X-corner one square further
  out, where a board's own border has none)? Only then is the image searched for the
  larger grid;
* no board found: the image is searched for the largest grid it holds.

:func:`check_board` refuses the set when more than half of its images show one other
size (:class:`WrongBoardError`); a few such images keep today's behaviour (named and
skipped, or calibrated).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np

from camval.detect.checkerboard import Detection, to_uint8
from camval.errors import CamvalError

__all__ = ["WrongBoardError", "board_shown", "check_board"]


class WrongBoardError(CamvalError, ValueError):
    """Most images show a checkerboard of another size than the target's."""


EXTENDS_CONTRAST_FRACTION = 0.5
"""A side of a found grid goes on when the X-corner contrast one square beyond it is at
least this fraction of the contrast at the side's own corners. An X-corner there has the
same contrast (fraction about 1); a board's border has none (its two outer samples lie
on the same margin or in the same longer border square: about 0)."""

PROBE_MAX_SIDE_PX = 1280
"""Images larger than this on their longer side are searched for a grid on a copy
scaled down to it (the search only counts corners)."""


def board_shown(
    image: np.ndarray, inner_corners: tuple[int, int], detection: Detection
) -> tuple[int, int] | None:
    """Return the inner corners ``(cols, rows)`` of the board an image shows, if another size.

    Parameters
    ----------
    image : ndarray of shape (H, W)
        The image the detection was made on (any bit depth).
    inner_corners : (cols, rows)
        The target's inner corners.
    detection : Detection
        The target's detection in this image.

    Returns
    -------
    (cols, rows) or None
        The grid found where it is not the target's size (in either orientation);
        None where the image shows the target's board, or no grid that says otherwise.
    """
    gray = to_uint8(image)
    if detection.found and not _grid_goes_on(gray, detection.corners_px, inner_corners):
        return None
    size = _largest_grid(gray, inner_corners)
    if size is None or sorted(size) == sorted(inner_corners):
        return None
    return size


def check_board(
    shown: Sequence[tuple[int, int] | None], target: object, names: Sequence[str]
) -> None:
    """Refuse a set where more than half of the images show one other board size.

    Parameters
    ----------
    shown : sequence of (cols, rows) or None
        :func:`board_shown` of each image.
    target : Checkerboard
    names : sequence of str
        The images' names, in the order of ``shown``.

    Raises
    ------
    WrongBoardError
        Naming how many images show which size, a few of them, and the target.
    """
    cols, rows = target.inner_corners  # type: ignore[attr-defined]
    keys = [None if s is None else _oriented(s, (cols, rows)) for s in shown]
    counts = Counter(k for k in keys if k is not None)
    if not counts:
        return
    (got_cols, got_rows), n = counts.most_common(1)[0]
    if 2 * n <= len(shown):
        return
    which = [name for name, k in zip(names, keys, strict=True) if k == (got_cols, got_rows)]
    listed = ", ".join(which[:3]) + (f" and {len(which) - 3} more" if len(which) > 3 else "")
    name = getattr(target, "name", "target")
    raise WrongBoardError(
        f"{n} of {len(shown)} images ({listed}) show a checkerboard of {got_cols}x{got_rows} "
        f"inner corners; the target {name} is {cols}x{rows}: give the target of the board "
        f"photographed (a target .toml with inner_corners = [{got_cols}, {got_rows}])"
    )


def _oriented(size: tuple[int, int], like: tuple[int, int]) -> tuple[int, int]:
    """``size`` turned to the orientation of ``like`` (the longer side first if it has it)."""
    small, large = sorted(size)
    return (large, small) if like[0] >= like[1] else (small, large)


def _largest_grid(gray: np.ndarray, pattern: tuple[int, int]) -> tuple[int, int] | None:
    """Return the largest checkerboard grid in an 8-bit image, ``(cols, rows)``, or None.

    SB grows a grid from the target's own pattern first (a board at least the target's
    size); else from a 3 x 3 seed, plainly and by exhaustive search, the larger of the
    two. A grid grown from the seed that reaches the image edge may be part of a board,
    and says nothing.
    """
    import cv2

    h, w = gray.shape
    if max(h, w) > PROBE_MAX_SIDE_PX:
        scale = PROBE_MAX_SIDE_PX / max(h, w)
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        gray = cv2.resize(gray, size, interpolation=cv2.INTER_AREA)
    larger = cv2.CALIB_CB_LARGER
    found = _grid(gray, pattern, larger)
    if found is not None:
        return found[0]
    grids = [_grid(gray, (3, 3), flags) for flags in (larger, larger | cv2.CALIB_CB_EXHAUSTIVE)]
    grids = [g for g in grids if g is not None and not _reaches_edge(gray, g[1])]
    if not grids:
        return None
    return max(grids, key=lambda g: g[0][0] * g[0][1])[0]


def _grid(
    gray: np.ndarray, pattern: tuple[int, int], flags: int
) -> tuple[tuple[int, int], np.ndarray] | None:
    """Run ``findChessboardCornersSBWithMeta``: the grid's ``(cols, rows)`` and corners, or None."""
    import cv2

    ok, corners, meta = cv2.findChessboardCornersSBWithMeta(gray, pattern, flags)
    if not ok or corners is None or meta is None:
        return None
    rows, cols = meta.shape[:2]
    return (int(cols), int(rows)), corners.reshape(-1, 2)


def _reaches_edge(gray: np.ndarray, corners_px: np.ndarray) -> bool:
    """Whether a grid's corners come within one spacing of the image edge.

    Farther in, a row of corners beyond the grid would lie inside the image, where SB
    would have grown the grid: the board ends there. Nearer, it may go on outside
    the frame, and the grid is not counted (whole boards of the LifeCam set, framed
    tightly, come 0.76 to 4.5 spacings near the edge: a few of them are not counted).
    """
    h, w = gray.shape
    spacing = float(np.median(np.linalg.norm(np.diff(corners_px, axis=0), axis=-1)))
    lo = corners_px.min(axis=0)
    hi = corners_px.max(axis=0)
    return bool(
        lo[0] < spacing or lo[1] < spacing or hi[0] > w - 1 - spacing or hi[1] > h - 1 - spacing
    )


def _grid_goes_on(gray: np.ndarray, corners_px: np.ndarray, pattern: tuple[int, int]) -> bool:
    """Whether a found grid has X-corners one square beyond any of its four sides.

    Parameters
    ----------
    gray : ndarray of uint8, shape (H, W)
    corners_px : ndarray of shape (cols * rows, 2)
        The found corners, row by row.
    pattern : (cols, rows)

    Returns
    -------
    bool
        True where a side's corners, extended by one square, land on corners of the
        same contrast as the side's own (see :data:`EXTENDS_CONTRAST_FRACTION`); a side
        whose extension leaves the image for the most part says nothing.
    """
    cols, rows = pattern
    if cols < 2 or rows < 2:
        return False
    grid = corners_px.reshape(rows, cols, 2)
    sides = (
        (grid[0], grid[1]),
        (grid[-1], grid[-2]),
        (grid[:, 0], grid[:, 1]),
        (grid[:, -1], grid[:, -2]),
    )
    for edge, inner in sides:
        out = edge - inner  # one square outwards, at each corner of the side
        along = np.gradient(edge, axis=0)  # one square along the side
        radius = max(1, int(0.15 * float(np.median(np.linalg.norm(out, axis=1)))))
        own = _x_contrast(gray, edge, along, out, radius)
        beyond = _x_contrast(gray, edge + out, along, out, radius)
        own, beyond = own[np.isfinite(own)], beyond[np.isfinite(beyond)]
        if 2 * len(beyond) < len(edge) or not len(own) or not np.median(own) > 0:
            continue
        if np.median(beyond) >= EXTENDS_CONTRAST_FRACTION * np.median(own):
            return True
    return False


def _x_contrast(
    gray: np.ndarray, points: np.ndarray, along: np.ndarray, out: np.ndarray, radius: int
) -> np.ndarray:
    """Return the X-corner contrast at each point: the least step between its four squares.

    The four squares about a point (centres half a square along and out) alternate
    dark and light at an X-corner: each step between neighbours is the board's
    contrast. Where two of them are the same margin or border square, one step is 0.
    NaN where a square lies outside the image.
    """
    h, w = gray.shape
    offsets = ((1, 1), (1, -1), (-1, -1), (-1, 1))  # around the point, in turn
    means = np.full((len(points), 4), np.nan)
    for k, (sa, so) in enumerate(offsets):
        centres = points + 0.5 * sa * along + 0.5 * so * out
        for i, (x, y) in enumerate(np.rint(centres).astype(int)):
            if radius <= x < w - radius and radius <= y < h - radius:
                patch = gray[y - radius : y + radius + 1, x - radius : x + radius + 1]
                means[i, k] = float(patch.mean())
    steps = np.abs(means - np.roll(means, -1, axis=1))
    return steps.min(axis=1)
