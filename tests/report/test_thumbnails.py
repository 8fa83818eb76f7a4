"""The report's thumbnails, pixel by pixel (no browser): scaled, with markers on the corners.

A thumbnail is the image scaled to at most 480 px wide; the corners it marks must
sit where the corners are in the scaled image. The markers are found in the decoded
PNG as red blobs (their centres weighted by how red each pixel is) and held to the
corners by OpenCV's pixel convention, and on a drawn checkerboard to the corners
OpenCV finds in the thumbnail itself.
"""

from __future__ import annotations

import base64

import cv2
import numpy as np
import pytest

from camval.detect.checkerboard import detect_checkerboard
from camval.report.thumbnails import MAX_WIDTH_PX, thumbnail
from tests.detect.test_accuracy_paths import INNER, draw_board, error_px


def decode(thumb: dict[str, str]) -> np.ndarray:
    """The thumbnail's PNG as a BGR array."""
    png = np.frombuffer(base64.b64decode(thumb["png"]), np.uint8)
    return cv2.imdecode(png, cv2.IMREAD_COLOR)


def marker_centres(bgr: np.ndarray) -> np.ndarray:
    """Centres (x, y) of the red blobs, each pixel weighted by red over green."""
    redness = bgr[..., 2].astype(float) - bgr[..., 1].astype(float)
    count, labels = cv2.connectedComponents((redness > 0).astype(np.uint8))
    ys, xs = np.mgrid[0 : bgr.shape[0], 0 : bgr.shape[1]]
    lab, w = labels.ravel(), np.clip(redness, 0, None).ravel()
    total = np.bincount(lab, w, count)
    x = np.bincount(lab, w * xs.ravel(), count) / np.where(total > 0, total, 1)
    y = np.bincount(lab, w * ys.ravel(), count) / np.where(total > 0, total, 1)
    return np.stack([x, y], -1)[1:]


def nearest(points: np.ndarray, to: np.ndarray) -> np.ndarray:
    """For each of ``to``, the nearest of ``points``."""
    d = np.linalg.norm(points[None, :, :] - to[:, None, :], axis=-1)
    return points[np.argmin(d, axis=1)]


@pytest.mark.parametrize(("width", "height"), [(1600, 1200), (1280, 960), (4000, 600)])
def test_markers_sit_on_the_corners_scaled_into_the_thumbnail(width, height):
    rng = np.random.default_rng(width)
    scale = MAX_WIDTH_PX / width
    step = 14 / scale  # markers 14 thumbnail pixels apart, at random sub-pixel phases
    gx, gy = np.meshgrid(np.arange(step, width - step, step), np.arange(step, height - step, step))
    corners = np.stack([gx.ravel(), gy.ravel()], -1) + rng.uniform(0, 4 / scale, (gx.size, 2))
    bgr = decode(thumbnail(np.full((height, width), 100.0), "t", corners_px=corners))
    assert bgr.shape == (round(height * scale), MAX_WIDTH_PX, 3)
    # OpenCV's pixel centres at integers in both images: x_thumb = (x + 0.5) s - 0.5
    expected = (corners + 0.5) * scale - 0.5
    found = marker_centres(bgr)
    assert len(found) == len(corners)
    err = nearest(found, expected) - expected
    # each marker is drawn at the nearest whole pixel: at most 0.5 px off in x and in y
    # (measured 0.504-0.512), and no bias (measured 0.005-0.018 px; without the half
    # pixel the bias is 0.5 - s/2: 0.35 px at 1600 px wide, 0.31 at 1280, 0.44 at 4000)
    assert np.abs(err).max() < 0.53
    assert np.abs(err.mean(axis=0)).max() < 0.06


def test_a_small_image_is_not_enlarged_and_its_markers_are_where_the_corners_are():
    corners = np.array([[20.3, 30.6], [100.7, 40.2], [250.7, 200.1], [300.0, 10.0]])
    bgr = decode(thumbnail(np.full((240, 320), 5.0), "t", corners_px=corners))
    assert bgr.shape == (240, 320, 3)
    found = nearest(marker_centres(bgr), corners)
    # drawn at the rounded corner (measured 0.014 px from it)
    np.testing.assert_allclose(found, np.round(corners), atol=0.03)


def test_markers_sit_on_the_board_corners_opencv_finds_in_the_thumbnail():
    img, truth = draw_board(size=(1200, 900), square_px=75.0, samples=2, blur_px=2.0)
    d = detect_checkerboard(img, INNER)
    assert d.found and error_px(d.corners_px, truth) < 0.1  # measured 0.04 px
    plain = decode(thumbnail(img, "view"))
    marked = decode(thumbnail(img, "corners", corners_px=d.corners_px))
    scale = MAX_WIDTH_PX / 1200
    assert plain.shape == marked.shape == (360, 480, 3)
    # OpenCV finds the board in the scaled picture where the corners scale to
    # (measured 0.06 px; the corners times the scale alone, 0.55 px off)
    ok, seen = cv2.findChessboardCornersSB(
        cv2.cvtColor(plain, cv2.COLOR_BGR2GRAY), INNER, flags=cv2.CALIB_CB_ACCURACY
    )
    assert ok
    seen = seen.reshape(-1, 2).astype(float)
    assert error_px(seen, (d.corners_px + 0.5) * scale - 0.5) < 0.15
    # and a marker on each of them: at most half a pixel off in x and y (rounding;
    # measured 0.51), no bias (measured 0.05 px)
    found = marker_centres(marked)
    assert len(found) == len(seen) == 54
    err = nearest(found, seen) - seen
    assert np.abs(err).max() < 0.6 and np.abs(err.mean(axis=0)).max() < 0.12
    # the thumbnail without markers has no red pixel to mistake for one
    assert len(marker_centres(plain)) == 0


def test_the_thumbnail_is_the_area_mean_of_the_display_values():
    # 1440 px wide to 480: each thumbnail pixel is the mean of a 3 x 3 block of the
    # display values (OpenCV's INTER_AREA), to the rounding of an 8-bit result
    rng = np.random.default_rng(3)
    img = rng.uniform(0.0, 1.0, (960, 1440))
    img.flat[rng.choice(img.size, img.size // 100, replace=False)] = 1.0  # 99.5th percentile 1
    display = np.round(255 * img ** (1 / 2.2))
    blocks = display.reshape(320, 3, 480, 3).mean(axis=(1, 3))
    grey = decode(thumbnail(img, "t"))[..., 0].astype(float)
    assert grey.shape == blocks.shape
    assert np.abs(grey - blocks).max() <= 0.5  # measured 0.44


def test_fine_stripes_are_averaged_over_the_area_not_picked():
    # one-pixel stripes, 1600 px to 480 (10/3 pixels a thumbnail pixel): each thumbnail
    # pixel covers 4/3 to 2 bright pixels, so it lies between 0.4 and 0.6 of white;
    # a point sampler would show the stripes at full contrast (0 and 255)
    stripes = np.zeros((1200, 1600))
    stripes[:, ::2] = 1.0
    grey = decode(thumbnail(stripes, "t"))[..., 0].astype(float)
    assert grey.shape == (360, 480)
    assert grey.min() >= np.floor(0.4 * 255) and grey.max() <= np.ceil(0.6 * 255)
    assert abs(grey.mean() - 127.5) < 0.5
