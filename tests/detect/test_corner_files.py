"""Corners found elsewhere: mrgingham / mrcal corners.vnl and camval's detections JSON.

The real files are mrgingham's detections of the LifeCam set and the same with
``mrcal-cull-corners --cull-left-of 150`` applied (tests/data/corners/README.md).
The reading is checked against mrcal's own (``mrcal.compute_chessboard_corners``,
Debian's python3-mrcal, where present; ``CAMVAL_REQUIRE_MRCAL`` makes it required).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from camval.calibrate.robust import calibrate_robust
from camval.cli import main
from camval.detect.checkerboard import Detection
from camval.detect.corner_files import CornerFileError, read_corners, write_detections
from camval.targets.definitions import Checkerboard
from tests.conftest import DATA, system_mrcal

CORNERS = DATA / "corners"
VNL = CORNERS / "lifecam_mrgingham.vnl"
CULLED = CORNERS / "lifecam_mrgingham_culled.vnl"
BOARD = Checkerboard(name="lifecam_10x10", inner_corners=(10, 10), square_size_mm=25.4)
SIZE = (640, 480)
NO_BOARD = {"img5.png", "img6.png", "img8.png", "img9.png", "img10.png"}


def _rows(path: Path) -> dict[str, list[list[str]]]:
    """The file's rows by image, read plainly (independent of the reader)."""
    out: dict[str, list[list[str]]] = {}
    for line in path.read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        name, *rest = line.split()
        out.setdefault(name, []).append(rest)
    return out


def test_mrgingham_corners_are_read_in_the_boards_order():
    dets, size = read_corners(VNL, BOARD, SIZE)
    assert size == SIZE and len(dets) == 14
    assert {d.image for d in dets if not d.found} == NO_BOARD
    rows = _rows(VNL)
    for d in dets:
        if d.found:
            assert np.array_equal(d.ids, np.arange(100))
            expected = np.array([[float(x), float(y)] for x, y, _ in rows[d.image]])
            assert np.array_equal(d.corners_px, expected)
            assert 15 < d.square_px < 50  # the board spans 9 squares in a 640 px image
    # culled points (level '-') are left out, nothing else
    culled, _ = read_corners(CULLED, BOARD, SIZE)
    for a, b in zip(dets, culled, strict=True):
        if a.found:
            keep = a.corners_px[:, 0] >= 150
            assert np.array_equal(b.ids, a.ids[keep]) and np.array_equal(
                b.corners_px, a.corners_px[keep]
            )
    assert sum(len(a.ids) - len(b.ids) for a, b in zip(dets, culled, strict=True)) == 136


def test_the_reading_is_mrcals():
    """mrcal's parser of the same file: its observations (x, y, weight) against ours."""
    script = (
        "import mrcal, json, sys; "
        f"obs, _, files = mrcal.compute_chessboard_corners(10, 10, globs_per_camera=('*.png',), "
        f"corners_cache_vnl={str(CULLED)!r}); "
        "print(json.dumps({'files': list(files), 'obs': obs.tolist()}))"
    )
    stdout = system_mrcal(script)
    theirs = json.loads(stdout)
    ours = {d.image: d for d in read_corners(CULLED, BOARD, SIZE)[0] if d.found}
    assert sorted(Path(f).name for f in theirs["files"]) == sorted(ours)
    for f, frame in zip(theirs["files"], theirs["obs"], strict=True):
        obs = np.asarray(frame).reshape(-1, 3)  # (H, W, 3) row-major: id = row * W + col
        d = ours[Path(f).name]
        used = np.flatnonzero(obs[:, 2] > 0)
        assert np.array_equal(d.ids, used)
        assert np.allclose(d.corners_px, obs[used, :2], atol=1e-9)


def test_a_detections_file_round_trips(tmp_path):
    dets, size = read_corners(CULLED, BOARD, SIZE)
    path = write_detections(tmp_path / "detections.json", dets, BOARD, size)
    back, size_back = read_corners(path, BOARD)
    assert size_back == size
    for a, b in zip(dets, back, strict=True):
        assert (a.image, a.found, a.reason) == (b.image, b.found, b.reason)
        assert np.array_equal(a.ids, b.ids) and np.array_equal(a.corners_px, b.corners_px)
    # the same calibration from either
    one = calibrate_robust(dets, BOARD.corners_mm, size)
    two = calibrate_robust(back, BOARD.corners_mm, size_back)
    assert np.array_equal(one.K, two.K) and np.array_equal(one.dist, two.dist)


def test_calibrate_from_corners_writes_what_it_writes_from_images(tmp_path, capsys):
    target = tmp_path / "board.toml"
    target.write_text(
        'schema = "camval.target/1"\nkind = "checkerboard"\n'
        "inner_corners = [10, 10]\nsquare_size_mm = 25.4\n"
    )
    out = tmp_path / "cal"
    args = ["calibrate", "--corners", str(VNL), "--size", "640x480", "--target", str(target)]
    assert main([*args, "--export", "mrcal", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "9/14 views" in text and "img5.png: no board in the corners file" in text
    doc = json.loads((out / "calibration.json").read_text())
    assert doc["corners_file"] == str(VNL) and doc["uncertainty"]
    assert (out / "calibration.cameramodel").is_file()
    # its detections, read back, give the same calibration
    again = tmp_path / "again"
    assert (
        main(
            [
                "calibrate",
                "--corners",
                str(out / "detections.json"),
                "--target",
                str(target),
                "-o",
                str(again),
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert json.loads((again / "calibration.json").read_text())["fx"] == doc["fx"]
    # images and corners, or neither, or a size without corners: refused before any work
    for bad, message in (
        ([*args, "img0.png"], "not both"),
        (["calibrate", "--target", str(target)], "give board images, or --corners FILE"),
        (["calibrate", "--corners", str(VNL), "--target", str(target)], "give --size WxH"),
        (
            ["calibrate", str(VNL), "--size", "640x480", "--target", str(target)],
            "--size is for --corners",
        ),
    ):
        assert main([*bad, "-o", str(tmp_path / "no")]) == 2, bad
        assert message in capsys.readouterr().err
    assert not (tmp_path / "no").exists()


def _vnl(tmp_path: Path, body: str, header: str = "# filename x y level\n") -> Path:
    path = tmp_path / f"c{len(list(tmp_path.glob('c*.vnl')))}.vnl"
    path.write_text(header + body)
    return path


def _grid_rows(name: str = "a.png", n: int = 100, x0: float = 10.0) -> str:
    return "".join(
        f"{name} {x0 + 20 * (k % 10):.3f} {10 + 20 * (k // 10):.3f} 0\n" for k in range(n)
    )


def test_a_bad_corners_file_is_one_clear_error(tmp_path):
    cases = [
        (
            _vnl(tmp_path, _grid_rows(n=54)),
            "a.png has 54 corner rows; the target lifecam_10x10 has 100",
        ),
        (_vnl(tmp_path, _grid_rows(), header=""), "data before the '# filename x y level' header"),
        (_vnl(tmp_path, _grid_rows(), header="# file u v\n"), "the header is 'file u v'"),
        (
            _vnl(tmp_path, _grid_rows().replace("10.000 10.000 0", "1O.0 10.0 0", 1)),
            "must be numbers",
        ),
        (
            _vnl(tmp_path, _grid_rows().replace("10.000 10.000 0", "nan 10.0 0", 1)),
            "not a finite number",
        ),
        (_vnl(tmp_path, _grid_rows(x0=500.0)), "lies outside the 640 x 480 image"),
        (_vnl(tmp_path, "a.png 1 2 3 4\n"), "5 fields"),
        (_vnl(tmp_path, ""), "no corner rows"),
        (tmp_path, "a folder"),
        (tmp_path / "none.vnl", "no such corners file"),
    ]
    for path, message in cases:
        with pytest.raises(CornerFileError, match=message):
            read_corners(path, BOARD, SIZE)
    bad_bytes = tmp_path / "latin1.vnl"
    bad_bytes.write_bytes(b"# filename x y level\n\xd6.png 1 2 0\n")
    with pytest.raises(CornerFileError, match=r"not UTF-8 text \(byte 0xd6"):
        read_corners(bad_bytes, BOARD, SIZE)


def test_a_bad_detections_file_is_one_clear_error(tmp_path):
    dets = [Detection("a.png", True, np.array([[10.0, 10.0]] * 4), np.arange(4), "", SIZE)]
    good = json.loads(write_detections(tmp_path / "d.json", dets, BOARD, SIZE).read_text())
    path = tmp_path / "bad.json"

    def fails(doc, message, **kw):
        path.write_text(json.dumps(doc) if not isinstance(doc, str) else doc)
        with pytest.raises(CornerFileError, match=message):
            read_corners(path, BOARD, **kw)

    fails({**good, "schema": "other"}, "not a camval detections file")
    fails({**good, "corners": 54}, r"not of lifecam_10x10 \(100\)")
    fails({**good, "image_size": [640]}, "'image_size' must be")
    fails({**good, "images": []}, "no images")
    fails(
        {**good, "images": [{**good["images"][0], "ids": [0, 1, 2, 200]}]},
        "ids must be distinct, 0 to 99",
    )
    fails({**good, "images": [{**good["images"][0], "ids": [0, 1]}]}, "4 corners but 2 ids")
    fails('{\n  "schema": ', "line 2: not valid JSON")
    fails(good, "not the 1280 x 960 given", image_size=(1280, 960))
    # a vnl needs a checkerboard
    from camval.targets.definitions import load_target

    with pytest.raises(CornerFileError, match="give a checkerboard target"):
        read_corners(VNL, load_target("charuco_6x8_20mm"), SIZE)
