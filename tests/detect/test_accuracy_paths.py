"""Which step placed the detected corners (``Detection.accuracy_path``), and that each is right.

The board is drawn here in closed form, not by camval: a 9 x 6 checkerboard under a
known homography, each pixel the area average of 4 x 4 samples, then blurred
(σ = 1.5 px) and given noise, so every corner's true position is known exactly.
Each path is forced by making OpenCV's SB finder fail the calls the paths before it
make (a wrapper around ``cv2.findChessboardCornersSB``), and the corners it gives are
held to the true corners.
"""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest

from camval.detect.checkerboard import ACCURACY_PATHS, detect_charuco, detect_checkerboard
from camval.targets.definitions import load_target

INNER = (9, 6)
SIZE = (640, 480)
SQUARE_PX = 40.0
REAL_SB = cv2.findChessboardCornersSB


def _homography(size=SIZE, square_px=SQUARE_PX) -> np.ndarray:
    """Board squares (first inner corner at (1, 1)) to pixels: 5° turn, a little tilt."""
    cols, rows = INNER
    w, h = size
    a = np.deg2rad(5.0)
    to_centre = np.array([[1, 0, -(cols + 1) / 2], [0, 1, -(rows + 1) / 2], [0, 0, 1.0]])
    scale = np.diag([square_px, square_px, 1.0])
    turn = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    tilt = np.array([[1, 0, 0], [0, 1, 0], [8e-3 / square_px, -4e-3 / square_px, 1]])
    place = np.array([[1, 0, (w - 1) / 2 + 7.3], [0, 1, (h - 1) / 2 - 4.6], [0, 0, 1]])
    return place @ tilt @ turn @ scale @ to_centre


def draw_board(
    size=SIZE, square_px=SQUARE_PX, samples: int = 4, blur_px: float = 1.5
) -> tuple[np.ndarray, np.ndarray]:
    """Return a linear image of the board (float, 15-900) and its true inner corners (54, 2).

    Pixel centres at integers (OpenCV's convention); the square before corner (1, 1)
    is black, a white border one square wide, a grey background.
    """
    cols, rows = INNER
    w, h = size
    H = _homography(size, square_px)
    inv = np.linalg.inv(H)
    ys, xs = np.mgrid[0:h, 0:w].astype(float)
    acc = np.zeros((h, w))
    offsets = (np.arange(samples) + 0.5) / samples - 0.5
    for dy in offsets:
        for dx in offsets:
            p = np.stack([xs + dx, ys + dy, np.ones_like(xs)], -1) @ inv.T
            u, v = p[..., 0] / p[..., 2], p[..., 1] / p[..., 2]
            squares = (u >= 0) & (u < cols + 1) & (v >= 0) & (v < rows + 1)
            border = (u >= -1) & (u < cols + 2) & (v >= -1) & (v < rows + 2)
            black = squares & ((np.floor(u) + np.floor(v)) % 2 == 0)
            acc += np.where(black, 0.05, np.where(border, 0.9, 0.3))
    img = 1000.0 * acc / samples**2
    img = cv2.GaussianBlur(img, (0, 0), blur_px) + np.random.default_rng(0).normal(0, 10, img.shape)
    i, j = np.meshgrid(np.arange(1, cols + 1), np.arange(1, rows + 1))
    q = np.stack([i.ravel(), j.ravel(), np.ones(i.size)], -1) @ H.T
    return img, q[:, :2] / q[:, 2:]


@pytest.fixture(scope="module")
def board():
    return draw_board()


def error_px(corners: np.ndarray, truth: np.ndarray) -> float:
    """Largest distance to the true corners, in the order found or reversed."""
    return min(float(np.max(np.linalg.norm(c - truth, axis=1))) for c in (corners, corners[::-1]))


ACC, EXH = cv2.CALIB_CB_ACCURACY, cv2.CALIB_CB_EXHAUSTIVE


class SBCalls:
    """``cv2.findChessboardCornersSB`` that fails the calls ``fails(flags, is_region)`` names.

    Records every call as ``(flags, is_region, succeeded)``; ``move`` may shift the
    corners that a succeeding call returns.
    """

    def __init__(self, fails, move=None):
        self.fails, self.move, self.calls = fails, move, []

    def __call__(self, image, pattern, flags=0, **kw):
        region = image.shape[:2] != (SIZE[1], SIZE[0])
        if self.fails(flags, region):
            self.calls.append((flags, region, False))
            return False, None
        ok, corners = REAL_SB(image, pattern, flags=flags, **kw)
        if ok and self.move is not None:
            corners = self.move(flags, region, corners.reshape(-1, 2)).reshape(-1, 1, 2)
            corners = corners.astype(np.float32)
        self.calls.append((flags, region, bool(ok)))
        return ok, corners


def detect_with(monkeypatch, image, calls: SBCalls, **kw):
    monkeypatch.setattr(cv2, "findChessboardCornersSB", calls)
    return detect_checkerboard(image, INNER, **kw)


def test_a_plain_board_takes_sbs_accuracy_pass_in_its_region(board, monkeypatch):
    img, truth = board
    calls = SBCalls(lambda flags, region: False)
    d = detect_with(monkeypatch, img, calls)
    assert d.found and d.accuracy_path == "sb-accuracy-region"
    assert ACCURACY_PATHS[d.accuracy_path] in d.method
    # located at full resolution (640 px < 800), then one accuracy pass in the region
    assert calls.calls == [(0, False, True), (ACC, True, True)]
    # measured 0.035 px from the true corners
    assert error_px(d.corners_px, truth) < 0.06


@pytest.mark.parametrize(
    ("fails", "path", "bound_px"),
    [
        # the region's plain pass fails: its exhaustive pass (measured 0.035 px)
        (lambda flags, region: flags == ACC, "sb-exhaustive-accuracy-region", 0.06),
        # both passes in the region fail: the exhaustive pass on the whole image (0.040 px)
        (lambda flags, region: region and flags & ACC, "sb-exhaustive-accuracy-image", 0.06),
        # every accuracy pass fails: cornerSubPix about the located corners (0.077 px)
        (lambda flags, region: flags & ACC, "cornersubpix-after-sb", 0.1),
    ],
    ids=["region-exhaustive", "whole-image", "cornersubpix"],
)
def test_each_fallback_is_taken_where_the_pass_before_it_fails(
    board, monkeypatch, fails, path, bound_px
):
    img, truth = board
    d = detect_with(monkeypatch, img, SBCalls(fails))
    assert d.found and d.accuracy_path == path
    assert ACCURACY_PATHS[path] in d.method
    assert error_px(d.corners_px, truth) < bound_px


def test_the_cornersubpix_fallback_refines_what_sb_located(board, monkeypatch):
    img, truth = board
    # SB's locating pass answers 0.4 px off (alternating in x and y); no accuracy pass works
    shift = np.where(np.arange(54)[:, None] % 2 == 0, 0.4, -0.4) * np.array([1.0, -1.0])

    def move(flags, region, corners):
        return corners + shift if flags == 0 else corners

    d = detect_with(monkeypatch, img, SBCalls(lambda flags, region: flags & ACC, move))
    assert d.accuracy_path == "cornersubpix-after-sb"
    window = int(re.search(r"\((\d+) px window\)", d.method).group(1))
    assert window == 2 * round(0.2 * SQUARE_PX) + 1  # 17 px: a fifth of the square each side
    # cornerSubPix brings the corners back to the truth (measured 0.077 px; unrefined 0.59)
    assert error_px(d.corners_px, truth) < 0.1


def test_a_board_found_by_exhaustive_search_gets_only_the_exhaustive_pass(board, monkeypatch):
    img, truth = board
    calls = SBCalls(lambda flags, region: flags == 0)  # the plain locating pass fails
    d = detect_with(monkeypatch, img, calls)
    assert d.method.startswith("located by exhaustive search;")
    assert d.accuracy_path == "sb-exhaustive-accuracy-region"
    assert [c for c in calls.calls if c[1]] == [(ACC | EXH, True, True)]
    assert error_px(d.corners_px, truth) < 0.06


def test_a_region_result_a_square_off_the_located_grid_is_refused(board, monkeypatch):
    img, truth = board
    step = _homography()[:2, 0]  # about one square along the board's x (42 px)

    def move(flags, region, corners):
        return corners + step if region else corners

    d = detect_with(monkeypatch, img, SBCalls(lambda flags, region: False, move))
    # both region passes answer a grid one square over: refused, the whole image's is taken
    assert d.accuracy_path == "sb-exhaustive-accuracy-image"
    assert error_px(d.corners_px, truth) < 0.06


def test_the_classic_finder_refines_its_corners(board):
    img, truth = board
    d = detect_checkerboard(img, INNER, method="subpix")
    assert d.found and d.accuracy_path == "cornersubpix-after-classic"
    assert d.method == ACCURACY_PATHS["cornersubpix-after-classic"]
    # measured 0.083 px; the classic finder's own corners are 0.40 px off on this blur
    assert error_px(d.corners_px, truth) < 0.12


def test_no_board_no_path_and_charuco_names_its_own():
    blank = np.full((SIZE[1], SIZE[0]), 500.0)
    d = detect_checkerboard(blank, INNER)
    assert not d.found and d.accuracy_path == "" and d.method == ""
    target = load_target("charuco_6x8_20mm")
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, target.dictionary))
    cvb = cv2.aruco.CharucoBoard(
        tuple(target.squares), target.square_size_mm, target.marker_size_mm, dictionary
    )
    img = cvb.generateImage((480, 640), marginSize=40)
    d = detect_charuco(img, target)
    assert d.found and d.accuracy_path == "charuco"
