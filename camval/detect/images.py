"""Read a set of board images and find the board in each (one result per image)."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TypeVar

from camval.detect.board_check import WrongBoardError, board_shown, check_board
from camval.detect.checkerboard import Detection, detect_charuco, detect_checkerboard, load_image
from camval.errors import CamvalError
from camval.progress import progress_bar

__all__ = ["WrongBoardError", "default_workers", "detect_in_images", "map_in_threads"]

T = TypeVar("T")
R = TypeVar("R")


def default_workers() -> int:
    """Threads for per-image work: the cores this process may use, at most 4."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(4, cores))


def map_in_threads(fn: Callable[[T], R], items: Sequence[T], workers: int | None = None) -> list[R]:
    """``[fn(x) for x in items]``, on a few threads, in order.

    OpenCV's board finders and image readers release the GIL, so images are found
    side by side (``findChessboardCornersSB`` itself keeps only part of a second
    core busy). The results do not depend on the number of threads (tested).
    An exception from ``fn`` propagates as from the loop (the first in order).
    """
    n = default_workers() if workers is None else max(1, int(workers))
    if n == 1 or len(items) < 2:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(max_workers=min(n, len(items))) as pool:
        return list(pool.map(fn, items))


def detect_in_images(
    paths: Sequence[str | Path],
    target: object,
    *,
    method: str = "sb",
    workers: int | None = None,
    progress: bool = False,
) -> tuple[list[Detection], tuple[int, int]]:
    """Find a checkerboard or ChArUco board in every image of a set.

    Parameters
    ----------
    paths : sequence of path
        Images of one camera (PNG, TIFF, JPEG, .npy or RAW), all the same size.
    target : Checkerboard or CharucoBoard
    method : {"sb", "subpix"}
        Checkerboard finder (see :func:`camval.detect.checkerboard.detect_checkerboard`).
    workers : int, optional
        Threads (default :func:`default_workers`); the detections do not depend on it.
    progress : bool
        Show a bar of the images on stderr (on a terminal only).

    Returns
    -------
    detections : list of Detection
        One per image, in order, named by file name.
    image_size : (width, height)

    Raises
    ------
    CamvalError
        No images, an image that cannot be read, or images of different sizes
        (the message names the file).
    WrongBoardError
        A checkerboard target, and more than half of the images show a checkerboard
        of another size (:func:`camval.detect.board_check.check_board`).
    """
    from camval.targets.definitions import CharucoBoard, Checkerboard

    if not isinstance(target, Checkerboard | CharucoBoard):
        kind = getattr(target, "kind", type(target).__name__)
        raise CamvalError(
            f"{getattr(target, 'name', 'target')}: calibration needs a checkerboard or ChArUco "
            f"target, not {kind}"
        )
    if not paths:
        raise CamvalError("no images given")

    def one(path: str | Path) -> tuple[Detection, tuple[int, int], tuple[int, int] | None]:
        img = load_image(path)
        name = Path(path).name
        shown = None
        if isinstance(target, CharucoBoard):
            det = detect_charuco(img, target, name=name)
        else:
            det = detect_checkerboard(img, target.inner_corners, name=name, method=method)  # type: ignore[arg-type]
            shown = board_shown(img, target.inner_corners, det)  # type: ignore[arg-type]
        bar.update(1)
        return det, (img.shape[1], img.shape[0]), shown

    with progress_bar(len(paths), "finding boards", enabled=progress, unit="image") as bar:
        found = map_in_threads(one, list(paths), workers)
    detections = [d for d, _, _ in found]
    size = found[0][1]
    for path, (_, this, _) in zip(paths, found, strict=True):
        if this != size:
            raise CamvalError(f"{path}: image size {this} differs from the first image's {size}")
    if isinstance(target, Checkerboard):
        check_board([s for _, _, s in found], target, [d.image for d in detections])
    return detections, size
