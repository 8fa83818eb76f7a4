"""Read a set of board images and find the board in each (one result per image)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from camval.detect.checkerboard import Detection, detect_charuco, detect_checkerboard, load_image
from camval.errors import CamvalError

__all__ = ["detect_in_images"]


def detect_in_images(
    paths: Sequence[str | Path], target: object, *, method: str = "sb"
) -> tuple[list[Detection], tuple[int, int]]:
    """Find a checkerboard or ChArUco board in every image of a set.

    Parameters
    ----------
    paths : sequence of path
        Images of one camera (PNG, TIFF, JPEG, .npy or RAW), all the same size.
    target : Checkerboard or CharucoBoard
    method : {"sb", "subpix"}
        Checkerboard finder (see :func:`camval.detect.checkerboard.detect_checkerboard`).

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
    detections: list[Detection] = []
    size: tuple[int, int] | None = None
    for path in paths:
        img = load_image(path)
        this = (img.shape[1], img.shape[0])
        if size is not None and this != size:
            raise CamvalError(f"{path}: image size {this} differs from the first image's {size}")
        size = this
        name = Path(path).name
        if isinstance(target, CharucoBoard):
            detections.append(detect_charuco(img, target, name=name))
        else:
            detections.append(
                detect_checkerboard(img, target.inner_corners, name=name, method=method)  # type: ignore[arg-type]
            )
    assert size is not None
    return detections, size
