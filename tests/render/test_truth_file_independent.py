"""truth.json against what is in the images beside it, read without camval.

``test_render.py`` reads truth.json back for its keys and shapes; the corners and
poses in it were compared with nothing. Here the PNG is read by OpenCV, the board
found by OpenCV's own finder (not camval's), and the file parsed by ``json``: the
corners truth.json gives for each view must be where OpenCV sees them, and its
board-to-camera pose must carry the board's corners to the camera-frame corners it
lists.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from camval.optics import load_lens
from camval.scene.views import render_views
from camval.sensor.spec import SensorModel
from camval.targets.definitions import load_target

BOARD = load_target("checkerboard_9x6_20mm")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("truth")
    sensor = SensorModel(width_px=640, height_px=480, pixel_pitch_um=40.0)
    render_views(
        load_lens("dgauss.50mm"),
        BOARD,
        sensor=sensor,
        n_poses=2,
        spp=8,
        f_number=5.6,
        seed=2,
        out_dir=out,
    )
    return out, json.loads((out / "truth.json").read_text())


def test_the_truth_files_corners_are_where_opencv_finds_them_in_each_image(rendered):
    out, truth = rendered
    assert len(truth["views"]) == 2
    for view in truth["views"]:
        img = cv2.imread(str(out / view["image"]), cv2.IMREAD_UNCHANGED)
        assert img.shape == (480, 640) and img.dtype == np.uint16
        gray = cv2.normalize(img.astype(np.float64), None, 0, 255, cv2.NORM_MINMAX)
        ok, seen = cv2.findChessboardCornersSB(
            gray.astype(np.uint8), BOARD.inner_corners, flags=cv2.CALIB_CB_ACCURACY
        )
        assert ok
        seen = seen.reshape(-1, 2).astype(np.float64)
        listed = np.array(view["corners_px"], dtype=np.float64)
        # OpenCV may list the board from the other end
        if (
            np.linalg.norm(seen - listed, axis=1).max()
            > np.linalg.norm(seen[::-1] - listed, axis=1).max()
        ):
            seen = seen[::-1]
        err = seen - listed
        # measured 0.27 and 0.22 px at most, means (0.03, 0.01) and (-0.01, 0.02) px: a
        # half-pixel convention slip in the file moves the mean by 0.5 px
        assert np.linalg.norm(err, axis=1).max() < 0.4
        assert np.abs(err.mean(axis=0)).max() < 0.1
        # the chief-ray corners are the same points to a twentieth of a pixel (0.04-0.06)
        chief = np.array(view["corners_chief_px"], dtype=np.float64)
        assert np.linalg.norm(chief - listed, axis=1).max() < 0.1


def test_the_truth_files_pose_carries_the_board_to_its_camera_corners(rendered):
    _, truth = rendered
    board_mm = np.array(BOARD.corners_mm, dtype=np.float64)
    for view in truth["views"]:
        T = np.array(view["T_cam_board"], dtype=np.float64)
        assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        p_cam = board_mm @ T[:3, :3].T + T[:3, 3]
        np.testing.assert_allclose(p_cam, view["corners_cam_mm"], rtol=0, atol=1e-9)
        # in front of the camera, and imaged about where a pinhole of f_eq puts them
        assert np.all(p_cam[:, 2] > 0)
        f_px = truth["f_eq_mm"] / truth["pixel_pitch_mm"]
        cx, cy = truth["principal_point_px"]
        pinhole = np.stack(
            [cx + f_px * p_cam[:, 0] / p_cam[:, 2], cy + f_px * p_cam[:, 1] / p_cam[:, 2]], -1
        )
        # the double-Gauss's distortion (-1.4 % at full field) keeps them within a pixel or
        # two of the pinhole's (measured 0.25 and 1.2 px)
        assert np.linalg.norm(pinhole - np.array(view["corners_px"]), axis=1).max() < 2.0
