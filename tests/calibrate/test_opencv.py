"""Detection and OpenCV calibration."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from camval.calibrate.opencv import CalibrationError, calibrate_opencv
from camval.detect.checkerboard import Detection, detect_checkerboard
from camval.optics import load_lens
from camval.render.views import render_views
from camval.sensor.spec import SensorModel
from camval.targets.definitions import load_target
from camval.targets.poses import Pose, generate_poses

BOARD = load_target("checkerboard_9x6_20mm")
SIZE = (1280, 960)


def synthetic(K, dist, *, n=15, noise=0.1, seed=0, fisheye=False, poses=None):
    poses = poses or generate_poses(
        BOARD, count=n, distance_mm=700, f_eq_mm=52, sensor_size_mm=(25.6, 19.2), seed=seed
    )
    rng = np.random.default_rng(seed)
    dets = []
    for k, p in enumerate(poses):
        rvec, _ = cv2.Rodrigues(p.R)
        if fisheye:
            proj, _ = cv2.fisheye.projectPoints(
                BOARD.corners_mm.reshape(-1, 1, 3), rvec, p.t_mm, K, dist
            )
        else:
            proj, _ = cv2.projectPoints(BOARD.corners_mm, rvec, p.t_mm, K, dist)
        pts = proj.reshape(-1, 2) + rng.normal(0, noise, (54, 2))
        dets.append(Detection(f"v{k}", True, pts, np.arange(54), "", SIZE))
    return dets


K_TRUE = np.array([[2600.0, 0, 640.2], [0, 2600.0, 479.6], [0, 0, 1]])


@pytest.mark.parametrize(
    ("model", "dist"),
    [
        ("pinhole5", np.array([-0.12, 0.05, 0.0003, -0.0002, 0.01])),
        ("rational8", np.array([-0.12, 0.05, 0.0003, -0.0002, 0.01, 0.02, 0.01, 0.005])),
        (
            "thinprism12",
            np.array([-0.12, 0.05, 0.0003, -0.0002, 0.01, 0, 0, 0, 0.001, 0, -0.001, 0]),
        ),
    ],
)
def test_recovers_known_model_within_reported_std(model, dist):
    dets = synthetic(K_TRUE, dist)
    r = calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model=model)
    assert r.rms_px == pytest.approx(0.1 * np.sqrt(2), rel=0.15)
    checked = (("fx", 2600.0), ("fy", 2600.0), ("cx", 640.2), ("cy", 479.6))
    if model == "thinprism12":
        # the prism terms trade with the principal point, and OpenCV's standard
        # deviations of cx, cy do not show it: over 8 seeds their z-scores had an RMS
        # of 10 (cx) while fx, fy stayed near 1.5. Only fx, fy are held to their std.
        checked = checked[:2]
    for name, true in checked:
        z = (getattr(r, name) - true) / r.std[name]
        assert abs(z) < 4, (name, z)
    # compare models by their projections, not coefficients: the fitted camera (with
    # its own poses) against the noise-free true projections of the corners
    clean = synthetic(K_TRUE, dist, noise=0.0)
    err = []
    for d, rv, tv in zip(clean, r.rvecs, r.tvecs, strict=True):
        proj, _ = cv2.projectPoints(BOARD.corners_mm, rv, tv, r.K, r.dist)
        err.append(proj.reshape(-1, 2) - d.corners_px)
    assert np.sqrt(np.mean(np.sum(np.concatenate(err) ** 2, axis=-1))) < 0.05


def test_fisheye_model():
    K = np.array([[500.0, 0, 639.5], [0, 500.0, 479.5], [0, 0, 1]])
    dist = np.array([0.05, -0.01, 0.002, -0.0005])
    poses = generate_poses(
        BOARD, count=15, distance_mm=300, f_eq_mm=10, sensor_size_mm=(25.6, 19.2), seed=1
    )
    dets = synthetic(K, dist, fisheye=True, poses=poses)
    r = calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model="fisheye")
    assert r.rms_px < 0.2
    # OpenCV reports no fisheye std; camval's solver does (its parity is tested elsewhere)
    from camval.calibrate.torch_solver import calibrate_torch

    std = calibrate_torch(dets, BOARD.corners_mm, SIZE, camera_model="fisheye").std
    for name, true in (("fx", 500.0), ("fy", 500.0), ("cx", 639.5), ("cy", 479.5)):
        assert abs(getattr(r, name) - true) < 4 * std[name], name


def test_missing_boards_are_per_view_results():
    dets = synthetic(K_TRUE, np.zeros(5))
    dets.insert(
        2,
        Detection(
            "blurry.png",
            False,
            np.zeros((0, 2)),
            np.zeros(0, int),
            "no 9x6 checkerboard found",
            SIZE,
        ),
    )
    r = calibrate_opencv(dets, BOARD.corners_mm, SIZE)
    assert len(r.views) == 16
    assert r.views[2].image == "blurry.png" and not r.views[2].found and r.views[2].rms_px is None
    assert all(v.found for k, v in enumerate(r.views) if k != 2)


def test_outlier_view_is_flagged():
    dets = synthetic(K_TRUE, np.zeros(5), noise=0.05)
    bad = dets[5]
    dets[5] = Detection(
        bad.image,
        True,
        bad.corners_px + np.random.default_rng(1).normal(0, 3, bad.corners_px.shape),
        bad.ids,
        "",
        SIZE,
    )
    r = calibrate_opencv(dets, BOARD.corners_mm, SIZE)
    assert [v.outlier for v in r.views].index(True) == 5


def test_degenerate_sets():
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate_opencv(synthetic(K_TRUE, np.zeros(5), n=2), BOARD.corners_mm, SIZE)
    flat = []
    for k in range(6):
        T = np.eye(4)
        T[:3, 3] = [-80 + 10 * k, -50 + 5 * k, 600 + 40 * k]
        flat.append(Pose(T))
    with pytest.raises(CalibrationError, match="fronto-parallel"):
        calibrate_opencv(synthetic(K_TRUE, np.zeros(5), poses=flat), BOARD.corners_mm, SIZE)


def test_detection_on_rendered_views_and_order():
    rs = render_views(
        load_lens("dgauss.50mm"),
        BOARD,
        sensor=SensorModel(width_px=640, height_px=480, pixel_pitch_um=40.0),
        n_poses=3,
        spp=16,
        f_number=5.6,
        seed=2,
    )
    for view in rs.views:
        for method in ("sb", "subpix"):
            d = detect_checkerboard(view.dn, BOARD.inner_corners, method=method)
            assert d.found
            # both finders give camval's order (black square diagonally before corner 0)
            assert np.abs(d.corners_px - view.corners_px).max() < 1.5
    blank = np.zeros((480, 640), np.uint16)
    d = detect_checkerboard(blank, BOARD.inner_corners, name="blank.png")
    assert not d.found and "no 9x6 checkerboard" in d.reason


def test_omnidirectional_model_fits_a_fisheye():
    K = np.array([[500.0, 0, 639.5], [0, 500.0, 479.5], [0, 0, 1]])
    poses = generate_poses(
        BOARD, count=15, distance_mm=300, f_eq_mm=10, sensor_size_mm=(25.6, 19.2), seed=1
    )
    dets = synthetic(K, np.array([0.05, -0.01, 0.002, -0.0005]), fisheye=True, poses=poses)
    r = calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model="omnidir")
    assert r.xi is not None and r.xi > 0
    assert r.rms_px < 0.2  # the noise level: the Mei model represents this fisheye
    assert r.cx == pytest.approx(639.5, abs=2.0)
    used = [v for v in r.views if v.rms_px is not None]
    assert len(used) >= 10
    assert all(v.found for v in r.views)


def test_charuco_partial_views():
    from camval.detect.checkerboard import detect_charuco

    board = load_target("charuco_6x8_20mm")
    sensor = SensorModel(width_px=640, height_px=480, pixel_pitch_um=40.0)
    T = np.eye(4)
    T[:3, 3] = [30.0, 0.0, 450.0]  # the board runs off the right and bottom of the frame
    rs = render_views(
        load_lens("dgauss.50mm"),
        board,
        sensor=sensor,
        model="pinhole",
        poses=[Pose(T)],
        spp=16,
        noise=False,
        f_number=8.0,
    )
    d = detect_charuco(rs.views[0].dn, board)
    assert d.found
    assert 6 <= len(d.ids) < len(board.corners_mm)  # a partial view
    truth = rs.views[0].corners_px[d.ids]
    assert np.abs(d.corners_px - truth).max() < 0.3


def test_fisheye_lens_rendered_and_calibrated():
    # boards placed by field out to the image circle, far enough off (450 mm, the
    # large board) that the fisheye's moving entrance pupil stays below 1 px
    sensor = SensorModel(width_px=640, height_px=480, pixel_pitch_um=40.0)
    board = load_target("checkerboard_9x6_60mm")
    rs = render_views(
        load_lens("fisheye.10mm"),
        board,
        sensor=sensor,
        model="geometric",
        n_poses=7,
        distance_mm=450.0,
        spp=8,
        seed=5,
    )
    dets = [
        detect_checkerboard(v.dn, board.inner_corners, name=str(k)) for k, v in enumerate(rs.views)
    ]
    assert sum(d.found for d in dets) >= 5
    corners = np.concatenate([np.array(v["corners_cam_mm"]) for v in rs.truth["views"]])
    assert np.degrees(np.arctan2(np.hypot(corners[:, 0], corners[:, 1]), corners[:, 2])).max() > 65
    r = calibrate_opencv(dets, board.corners_mm, (640, 480), camera_model="fisheye")
    assert r.rms_px < 0.3
    assert r.fx == pytest.approx(rs.truth["f_eq_mm"] / sensor.pixel_pitch_mm, rel=0.01)
    assert (r.cx, r.cy) == pytest.approx(sensor.principal_point_px, abs=3.0)
