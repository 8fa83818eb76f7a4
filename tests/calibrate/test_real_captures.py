"""Real photographs and images made outside camval: at least as good as plain OpenCV (issue 13)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from camval.calibrate.robust import calibrate_robust
from camval.cli import main
from camval.detect.checkerboard import Detection, DetectionError, detect_checkerboard
from camval.detect.images import detect_in_images
from camval.targets.definitions import load_target
from tests.conftest import REAL_CAPTURES
from tests.outside_camera import brown_set

SQUARE_MM = 25.4


def real_dir(name: str) -> Path:
    d = REAL_CAPTURES / name
    assert d.is_dir(), d
    return d


@pytest.fixture(scope="module")
def checker_toml(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("t") / "lifecam_10x10.toml"
    path.write_text(
        'schema = "camval.target/1"\nkind = "checkerboard"\n'
        f"inner_corners = [10, 10]\nsquare_size_mm = {SQUARE_MM}\n"
    )
    return path


@pytest.fixture(scope="module")
def checker_target(checker_toml):
    return load_target(str(checker_toml))


@pytest.fixture(scope="module")
def charuco_target(tmp_path_factory):
    path = tmp_path_factory.mktemp("t") / "lifecam_charuco.toml"
    path.write_text(
        'schema = "camval.target/1"\nkind = "charuco"\nsquares = [8, 8]\n'
        f'square_size_mm = {SQUARE_MM}\nmarker_size_mm = 19.05\ndictionary = "DICT_4X4_1000"\n'
    )
    return load_target(str(path))


def plain_checkerboard(paths):
    """A few lines of plain OpenCV: SB with its accuracy flag, calibrateCamera."""
    obj = np.zeros((100, 3), np.float32)
    obj[:, :2] = np.mgrid[0:10, 0:10].T.reshape(-1, 2) * SQUARE_MM
    found = []
    for p in paths:
        ok, c = cv2.findChessboardCornersSB(
            cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), (10, 10), flags=cv2.CALIB_CB_ACCURACY
        )
        if ok:
            found.append(c)
    rms, K, *_ = cv2.calibrateCamera([obj] * len(found), found, (640, 480), None, None)
    return len(found), rms, K


def plain_charuco(paths):
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_1000)
    board = cv2.aruco.CharucoBoard((8, 8), SQUARE_MM, 19.05, d)
    detector = cv2.aruco.CharucoDetector(board)
    obj, img = [], []
    for p in paths:
        corners, ids, _, _ = detector.detectBoard(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE))
        if ids is not None and len(ids) >= 6:
            o, i = board.matchImagePoints(corners, ids)
            obj.append(o)
            img.append(i)
    rms, K, *_ = cv2.calibrateCamera(obj, img, (1280, 720), None, None)
    return len(obj), rms, K


@pytest.mark.parametrize("kind", ["checkerboard", "charuco"])
def test_real_sets_calibrate_at_least_as_well_as_plain_opencv(kind, checker_target, charuco_target):
    if kind == "checkerboard":
        paths = sorted(real_dir("lifecam-checkerboard-640x480").glob("*.png"))
        target, (n_plain, rms_plain, K_plain) = checker_target, plain_checkerboard(paths)
    else:
        paths = sorted(real_dir("lifecam-charuco-1280x720").glob("*.jpg"))
        target, (n_plain, rms_plain, K_plain) = charuco_target, plain_charuco(paths)
    dets, size = detect_in_images(paths, target)
    cv_fit = calibrate_robust(dets, target.corners_mm, size, solver="opencv")
    torch_fit = calibrate_robust(dets, target.corners_mm, size, solver="torch")
    found = sum(d.found for d in dets)
    # measured: checkerboard 14 of 14, RMS 0.208 (plain 0.220), fx 708.1 (709.3);
    # ChArUco 16 of 16, RMS 0.250 (0.250), fx 1127.5 (1127.5)
    assert found >= n_plain
    assert cv_fit.rms_px <= rms_plain + 1e-6
    assert abs(cv_fit.fx / K_plain[0, 0] - 1) < 0.01 and abs(cv_fit.fy / K_plain[1, 1] - 1) < 0.01
    # both solvers accept the same set and agree
    assert torch_fit.fx == pytest.approx(cv_fit.fx, rel=1e-6)
    assert torch_fit.cy == pytest.approx(cv_fit.cy, abs=1e-4)
    assert torch_fit.rms_px == pytest.approx(cv_fit.rms_px, rel=1e-6)
    assert torch_fit.notes == cv_fit.notes
    if kind == "checkerboard":
        # per image: the imaged square and an edge width (the webcam is soft: 2-7 px)
        assert all(15 < d.square_px < 45 and 2 < d.sharpness_px < 8 for d in dets), [
            (d.square_px, d.sharpness_px) for d in dets
        ]


@pytest.mark.slow
def test_images_of_a_known_camera_made_outside_camval():
    # OpenCV's own pinhole + Brown model renders the boards (tests/outside_camera.py)
    d = brown_set(8, seed=2)
    dets = [
        detect_checkerboard(im, (9, 6), name=n)
        for im, n in zip(d["images"], d["names"], strict=True)
    ]
    assert all(x.found for x in dets)
    errs = np.concatenate(
        [np.linalg.norm(x.corners_px - t, axis=1) for x, t in zip(dets, d["truth"], strict=True)]
    )
    # corners against the projection truth: RMS 0.04 px (the previous finder: 0.33)
    assert np.sqrt(np.mean(errs**2)) < 0.06
    r = calibrate_robust(dets, d["obj"], d["size"])
    K = d["K"]
    # issue 13's figures: fx within 0.1 %, principal point within 1 px (measured
    # +0.033 %, (-0.09, -0.01) px)
    assert abs(r.fx / K[0, 0] - 1) < 1e-3 and abs(r.fy / K[1, 1] - 1) < 1e-3
    assert np.hypot(r.cx - K[0, 2], r.cy - K[1, 2]) < 1.0


def test_images_without_a_usable_board_say_why(checker_target):
    img = cv2.imread(
        str(real_dir("lifecam-checkerboard-640x480") / "img0.png"), cv2.IMREAD_GRAYSCALE
    )
    pattern = checker_target.inner_corners
    sharp = detect_checkerboard(img, pattern, name="img0.png")
    assert sharp.found and "accuracy pass" in sharp.method
    blurred = detect_checkerboard(cv2.GaussianBlur(img, (0, 0), 14), pattern, name="blurred")
    assert not blurred.found and "too blurred" in blurred.reason, blurred.reason
    assert blurred.sharpness_px > 3 * sharp.sharpness_px
    partial = detect_checkerboard(np.ascontiguousarray(img[:, :330]), pattern, name="partial")
    assert not partial.found and "partly outside the frame" in partial.reason, partial.reason
    rng = np.random.default_rng(0)
    boardless = np.clip(cv2.GaussianBlur(rng.normal(128, 40, img.shape), (0, 0), 2), 0, 255)
    none = detect_checkerboard(boardless.astype(np.uint8), pattern, name="boardless")
    assert not none.found and none.reason == "no 10x10 checkerboard found in the image"


def synthetic_views(K, dist, *, fisheye, seed=1, noise=0.05):
    """Projected corners with noise (test_opencv's generator), named view_NN.png."""
    from tests.calibrate.test_opencv import BOARD, fisheye_poses, synthetic

    poses = fisheye_poses()[:12] if fisheye else None
    dets = synthetic(K, dist, n=12, noise=noise, seed=seed, fisheye=fisheye, poses=poses)
    return BOARD, [
        Detection(f"view_{k:02d}.png", True, d.corners_px, d.ids, "", (1280, 960))
        for k, d in enumerate(dets)
    ]


@pytest.mark.parametrize("solver", ["opencv", pytest.param("torch", marks=pytest.mark.slow)])
def test_a_degenerate_fisheye_view_is_named_and_dropped(solver):
    K = np.array([[500.0, 0, 639.5], [0, 500.0, 479.5], [0, 0, 1]])
    board, dets = synthetic_views(K, np.array([0.05, -0.01, 0.002, -0.0005]), fisheye=True)
    # a view whose corners collapse onto one spot (before: OpenCV's assertion text)
    collapsed = np.full((54, 2), [400.0, 300.0]) + np.random.default_rng(1).normal(0, 0.01, (54, 2))
    dets.insert(3, Detection("collapsed.png", True, collapsed, np.arange(54), "", (1280, 960)))
    r = calibrate_robust(dets, board.corners_mm, (1280, 960), camera_model="fisheye", solver=solver)
    assert r.notes[0].startswith("collapsed.png: degenerate view dropped")
    assert r.views[3].rms_px is None and "degenerate" in r.views[3].reason
    assert r.rms_px < 0.1 and abs(r.fx / 500 - 1) < 2e-3


def test_outlier_corners_are_dropped_and_named_and_a_misfit_is_not():
    K = np.array([[2600.0, 0, 640.2], [0, 2600.0, 479.6], [0, 0, 1]])
    board, dets = synthetic_views(K, np.array([-0.1, 0.05, 0, 0, 0]), fisheye=False)
    moved = dets[4].corners_px.copy()
    moved[17] += (2.0, -1.5)  # a reflection moved one corner by 2.5 px
    dets[4] = Detection(dets[4].image, True, moved, dets[4].ids, "", dets[4].image_size)
    r = calibrate_robust(dets, board.corners_mm, (1280, 960))
    (note,) = r.notes
    assert note.startswith("view_04.png: corner(s) 17 (") and "dropped, beyond 8 sigma" in note
    assert 2.2 < float(note.split("17 (")[1].split(" px")[0]) < 2.6  # the 2.5 px, less the fit
    assert r.views[4].dropped_corners == (17,)
    assert r.rms_px == pytest.approx(0.05 * np.sqrt(2), rel=0.1)
    # a pinhole fitted to a strongly distorted set: many corners beyond 8 sigma is a
    # model that does not fit, and nothing is dropped
    _, bent = synthetic_views(K, np.array([0.8, 0.0, 0, 0, 0]), fisheye=False)
    rf = calibrate_robust(bent, board.corners_mm, (1280, 960), camera_model="pinhole5")
    assert not any(v.dropped_corners for v in rf.views)


def test_cli_calibrate_names_what_it_dropped(tmp_path, capsys, checker_toml):
    target = checker_toml
    images = sorted(real_dir("lifecam-checkerboard-640x480").glob("*.png"))[:6]
    code = main(
        ["calibrate", *map(str, images), "--target", str(target), "-o", str(tmp_path / "o")]
    )
    out = capsys.readouterr().out
    assert code == 0 and "6/6 views" in out
    assert "img0.png: corner(s) 64" in out


@pytest.mark.slow
def test_cross_validation_measures_the_model_not_the_fit(tmp_path):
    from camval.calibrate.crossval import cross_validate

    K = np.array([[2600.0, 0, 640.2], [0, 2600.0, 479.6], [0, 0, 1]])
    ratios = []
    for s in range(6):
        board, dets = synthetic_views(
            K, np.array([-0.1, 0.05, 0, 0, 0]), fisheye=False, seed=10 + s
        )
        cv = cross_validate(dets, board.corners_mm, (1280, 960), seed=s)
        assert sorted(cv.views_a + cv.views_b) == sorted(d.image for d in dets)
        assert not set(cv.views_a) & set(cv.views_b) and len(cv.views_a) == 6
        ratios.append((cv.rms_px, cv.predicted_rms_px))
    measured, predicted = np.array(ratios).T
    # the right model: the halves differ by what their covariances predict (the RMS over
    # seeds of a difference whose expected square is predicted^2; measured 0.88)
    assert 0.6 < np.sqrt(np.mean(measured**2)) / np.sqrt(np.mean(predicted**2)) < 1.5
    # same seed, same split and numbers; another seed, another split
    board, dets = synthetic_views(K, np.array([-0.1, 0.05, 0, 0, 0]), fisheye=False, seed=3)
    a = cross_validate(dets, board.corners_mm, (1280, 960), seed=1)
    b = cross_validate(dets, board.corners_mm, (1280, 960), seed=1)
    c = cross_validate(dets, board.corners_mm, (1280, 960), seed=2)
    assert a == b and c.views_a != a.views_a


def test_cli_cross_validate_writes_its_json_key(tmp_path, capsys, checker_toml):
    import json

    target = checker_toml
    images = sorted(real_dir("lifecam-checkerboard-640x480").glob("*.png"))
    args = ["calibrate", *map(str, images), "--target", str(target), "-o", str(tmp_path / "o")]
    assert main([*args, "--cross-validate", "--seed", "3"]) == 0
    assert "cross-validation (7 + 7 views, seed 3)" in capsys.readouterr().out
    doc = json.loads((tmp_path / "o" / "calibration.json").read_text())
    cv = doc["cross_validation"]
    assert set(cv) >= {"rms_px", "max_px", "predicted_rms_px", "views_a", "views_b"}
    # the webcam's two halves of 7 views (seed 3): 16.3 px RMS apart over the frame,
    # 13.4 inside the boards' coverage, where their covariances predict 0.92 and 0.66:
    # the covariance is far too confident for this set (boards shown on a phone screen)
    assert np.isfinite([cv[k] for k in cv if k.endswith("_px")]).all()
    assert cv["rms_px"] >= cv["covered_rms_px"] > 0 and 0 < cv["predicted_rms_px"] < 5
    # too few views to split: a clear error, no files
    few = ["calibrate", *map(str, images[:5]), "--target", str(target), "-o", str(tmp_path / "f")]
    assert main([*few, "--cross-validate"]) == 2
    assert "at least 6 views" in capsys.readouterr().err
    assert not (tmp_path / "f").exists()


def test_a_view_the_solver_fails_on_is_found_named_and_dropped(monkeypatch):
    # OpenCV 5.1's fisheye solver survives the degenerate views we can make; the
    # search for the view it fails on is tested with a solver that fails on one view
    import camval.calibrate.opencv as ocv

    K = np.array([[500.0, 0, 639.5], [0, 500.0, 479.5], [0, 0, 1]])
    board, dets = synthetic_views(K, np.array([0.05, -0.01, 0.002, -0.0005]), fisheye=True)
    poison = dets[5].corners_px
    real_solve = ocv._solve

    def solve(camera_model, obj, img, image_size, fix_aspect, guess=None):
        if any(np.array_equal(p, poison) for p in img):
            raise ocv._SolverFailure("0 <= _rowRange.start && _rowRange.start <= _rowRange.end")
        return real_solve(camera_model, obj, img, image_size, fix_aspect, guess)

    monkeypatch.setattr(ocv, "_solve", solve)
    r = calibrate_robust(dets, board.corners_mm, (1280, 960), camera_model="fisheye")
    assert r.views[5].rms_px is None and "ill-conditioned view dropped" in r.views[5].reason
    assert r.notes == (f"{dets[5].image}: {r.views[5].reason}",)
    assert "_rowRange" not in " ".join(r.notes)
    # a failure no single view explains: a clear error naming the views, no OpenCV text
    monkeypatch.setattr(
        ocv, "_solve", lambda *a: (_ for _ in ()).throw(ocv._SolverFailure("assertion"))
    )
    with pytest.raises(ocv.CalibrationError, match="no single view is to blame") as exc:
        calibrate_robust(dets, board.corners_mm, (1280, 960), camera_model="fisheye")
    assert "assertion" not in str(exc.value) and "view_00.png" in str(exc.value)


def test_images_found_on_threads_are_the_images_found_one_by_one(checker_target, tmp_path):
    """detect_in_images works on threads; its detections do not depend on how many."""
    from camval.detect.images import map_in_threads

    paths = sorted(real_dir("lifecam-checkerboard-640x480").glob("*.png"))[:6]
    one, size1 = detect_in_images(paths, checker_target, workers=1)
    four, size4 = detect_in_images(paths, checker_target, workers=4)
    assert size1 == size4 == (640, 480)
    assert [d.image for d in four] == [p.name for p in paths]
    for a, b in zip(one, four, strict=True):
        assert a.found == b.found and a.method == b.method
        np.testing.assert_array_equal(a.corners_px, b.corners_px)
    # an unreadable image among them is named, as from the loop
    bad = tmp_path / "not_an_image.png"
    bad.write_text("no pixels here")
    with pytest.raises(DetectionError, match=r"not_an_image\.png"):
        detect_in_images([*paths[:2], bad, *paths[2:4]], checker_target, workers=4)
    assert map_in_threads(lambda x: x * x, list(range(7)), 3) == [x * x for x in range(7)]
