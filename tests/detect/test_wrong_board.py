"""A checkerboard target of another size than the board photographed is refused (issue 27, 7).

Before: ``camval calibrate`` on the LifeCam photographs (a 10 x 10 inner-corner board)
with the 9 x 6 target found 9 x 6 sub-grids in 4 of the 14 images and wrote fx 35651
(true about 708), exit code 0. Now the set is refused, in one line naming what the
images show and the target, before anything is written. The drawn boards here are in
closed form (no renderer): a 9 x 6 board under a homography, white border, grey
background, a little blur and noise.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from camval.cli import main
from camval.detect import board_check
from camval.detect.board_check import WrongBoardError, board_shown, check_board
from camval.detect.checkerboard import detect_checkerboard
from camval.detect.images import detect_in_images
from camval.targets.definitions import load_target
from tests.conftest import REAL_CAPTURES

LIFECAM = REAL_CAPTURES / "lifecam-checkerboard-640x480"
DRAWN = (9, 6)
# (turn in degrees, perspective) of each drawn view
POSES = ((5.0, (6e-3, -3e-3)), (-12.0, (-8e-3, 2e-3)), (25.0, (3e-3, 7e-3)))


def draw_board(
    inner=DRAWN, size=(400, 300), square_px=24.0, turn_deg=5.0, tilt=(6e-3, -3e-3), seed=0
) -> tuple[np.ndarray, np.ndarray]:
    """Return an 8-bit image of a board and its true inner corners, row by row."""
    cols, rows = inner
    w, h = size
    a = np.deg2rad(turn_deg)
    to_centre = np.array([[1, 0, -(cols + 1) / 2], [0, 1, -(rows + 1) / 2], [0, 0, 1.0]])
    scale = np.diag([square_px, square_px, 1.0])
    turn = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    persp = np.array([[1, 0, 0], [0, 1, 0], [tilt[0] / square_px, tilt[1] / square_px, 1]])
    place = np.array([[1, 0, (w - 1) / 2], [0, 1, (h - 1) / 2], [0, 0, 1]])
    H = place @ persp @ turn @ scale @ to_centre
    inv = np.linalg.inv(H)
    ys, xs = np.mgrid[0:h, 0:w].astype(float)
    acc = np.zeros((h, w))
    for dy in (-0.25, 0.25):
        for dx in (-0.25, 0.25):
            p = np.stack([xs + dx, ys + dy, np.ones_like(xs)], -1) @ inv.T
            u, v = p[..., 0] / p[..., 2], p[..., 1] / p[..., 2]
            squares = (u >= 0) & (u < cols + 1) & (v >= 0) & (v < rows + 1)
            border = (u >= -1) & (u < cols + 2) & (v >= -1) & (v < rows + 2)
            black = squares & ((np.floor(u) + np.floor(v)) % 2 == 0)
            acc += np.where(black, 0.05, np.where(border, 0.9, 0.3)) / 4
    noise = np.random.default_rng(seed).normal(0, 2, acc.shape)
    img = np.clip(np.rint(cv2.GaussianBlur(230 * acc, (0, 0), 0.8) + noise), 0, 255)
    i, j = np.meshgrid(np.arange(1, cols + 1), np.arange(1, rows + 1))
    q = np.stack([i.ravel(), j.ravel(), np.ones(i.size)], -1) @ H.T
    return img.astype(np.uint8), q[:, :2] / q[:, 2:]


def target_toml(path: Path, inner: tuple[int, int]) -> Path:
    path.write_text(
        'schema = "camval.target/1"\nkind = "checkerboard"\n'
        f"inner_corners = [{inner[0]}, {inner[1]}]\nsquare_size_mm = 25.4\n"
    )
    return path


@pytest.fixture(scope="module")
def drawn(tmp_path_factory) -> list[Path]:
    d = tmp_path_factory.mktemp("drawn")
    paths = []
    for k, (turn, tilt) in enumerate(POSES):
        paths.append(d / f"view{k}.png")
        cv2.imwrite(str(paths[-1]), draw_board(turn_deg=turn, tilt=tilt, seed=k)[0])
    return paths


def refused(capsys, argv: list[str], *words: str) -> str:
    """Run the CLI; assert exit code 2 and one line on stderr holding ``words``."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("camval: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err and all(w in err for w in words), err
    return err


def test_only_a_majority_of_one_other_size_is_refused():
    target = load_target("checkerboard_9x6_20mm")
    names = [f"img{k}.png" for k in range(14)]
    with pytest.raises(WrongBoardError) as exc:
        check_board([(10, 10)] * 13 + [None], target, names)
    assert str(exc.value).startswith(
        "13 of 14 images (img0.png, img1.png, img2.png and 10 more) show a checkerboard of "
        "10x10 inner corners; the target checkerboard_9x6_20mm is 9x6"
    )
    # half, or a majority split between sizes, or none: today's behaviour (no error)
    check_board([(10, 10)] * 7 + [None] * 7, target, names)
    check_board([(10, 10)] * 5 + [(8, 5)] * 5 + [None] * 4, target, names)
    check_board([None] * 14, target, names)
    # one size in either orientation, named in the target's
    with pytest.raises(WrongBoardError, match=r"2 of 3 images \(a, c\) show .* 8x5 inner"):
        check_board([(5, 8), None, (8, 5)], target, ["a", "b", "c"])


def test_each_drawn_image_says_which_board_it_shows():
    img, truth = draw_board()
    # the target's board, in either orientation: nothing to say
    for pattern in (DRAWN, DRAWN[::-1]):
        assert board_shown(img, pattern, detect_checkerboard(img, pattern)) is None
    # a target larger than the board: not found, and the board's grid is named
    larger = (11, 8)
    det = detect_checkerboard(img, larger)
    assert not det.found and sorted(board_shown(img, larger, det)) == [6, 9]
    # a sub-grid taken for a smaller target: its corners go on beyond a side (an
    # X-corner one square out), and the image is searched for the whole board
    grid = truth.reshape(6, 9, 2)
    assert not board_check._grid_goes_on(img, truth, DRAWN)
    for rows, cols in ((slice(0, 5), slice(0, 7)), (slice(1, 6), slice(2, 9))):
        sub = np.ascontiguousarray(grid[rows, cols].reshape(-1, 2))
        assert board_check._grid_goes_on(img, sub, (7, 5))


def test_cli_refuses_drawn_boards_of_another_size_and_writes_nothing(drawn, tmp_path, capsys):
    # two of three images show the 9 x 6 board (a third shows none): most of them
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((300, 400), 70, np.uint8))
    images = [str(drawn[0]), str(blank), str(drawn[2])]
    target = target_toml(tmp_path / "board_11x8.toml", (11, 8))
    out = tmp_path / "out"
    argv = ["calibrate", *images, "--target", str(target), "-o", str(out), "--json"]
    refused(capsys, argv, "2 of 3 images (view0.png, view2.png)", "9x6", "board_11x8", "11x8")
    assert not out.exists()
    # the right target finds every drawn board and refuses nothing
    dets, size = detect_in_images(drawn, load_target("checkerboard_9x6_20mm"), workers=1)
    assert size == (400, 300) and all(d.found for d in dets)


def test_cli_calibrate_refuses_the_lifecam_photos_with_the_9x6_target(tmp_path, capsys):
    # the photo whose 9 x 6 sub-grid is found fastest, one of the four found before (the
    # ten others, where no 9 x 6 is found, take seconds each: all 14 give "14 of 14")
    out = tmp_path / "out"
    argv = ["calibrate", str(LIFECAM / "img7.png"), "--target", "checkerboard_9x6_20mm"]
    argv += ["-o", str(out)]
    words = ("1 of 1 images (img7.png)", "10x10 inner corners", "checkerboard_9x6_20mm is 9x6")
    refused(capsys, argv, *words)
    assert not out.exists()


def test_cli_calibrate_with_the_right_target_still_calibrates(tmp_path, capsys):
    images = [str(LIFECAM / n) for n in ("img2.png", "img4.png", "img7.png")]
    target = target_toml(tmp_path / "lifecam_10x10.toml", (10, 10))
    out = tmp_path / "out"
    assert main(["calibrate", *images, "--target", str(target), "-o", str(out)]) == 0
    assert "3/3 views" in capsys.readouterr().out
    assert (out / "calibration.yaml").is_file() and (out / "calibration.json").is_file()


def test_cli_compare_real_refuses_the_wrong_board_and_writes_no_report(tmp_path, capsys):
    folder = tmp_path / "images"
    folder.mkdir()
    shutil.copy(LIFECAM / "img7.png", folder / "img7.png")
    out = tmp_path / "rep"
    argv = ["compare-real", "dgauss.50mm", "--images", str(folder), "--pixel-um", "71"]
    argv += ["--target", "checkerboard_9x6_20mm", "-o", str(out)]
    refused(capsys, argv, "1 of 1 images (img7.png)", "10x10", "checkerboard_9x6_20mm is 9x6")
    assert not out.exists()
