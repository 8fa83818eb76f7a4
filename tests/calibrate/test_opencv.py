"""Detection and OpenCV calibration."""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
import pytest

from camval.calibrate.opencv import CalibrationError, calibrate_opencv
from camval.detect.checkerboard import Detection, detect_checkerboard
from camval.optics import load_lens
from camval.scene.views import render_views
from camval.sensor.spec import SensorModel
from camval.targets.definitions import load_target
from camval.targets.poses import Pose, generate_poses
from tests.calibrate import least_squares as lsq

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
TRUE_INTRINSICS = {"fx": 2600.0, "fy": 2600.0, "cx": 640.2, "cy": 479.6}
DIST5 = np.array([-0.12, 0.05, 0.0003, -0.0002, 0.01])
PINHOLE5_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
FISHEYE_K = np.array([[500.0, 0, 639.5], [0, 500.0, 479.5], [0, 0, 1]])
FISHEYE_DIST = np.array([0.05, -0.01, 0.002, -0.0005])
FISHEYE_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")
NOISE_PX = 0.1

# A std is held to the scatter of its estimate over seeds, not to one draw. With a right
# std each z-score is N(0, 1) and the RMS of N of them is sqrt(chi2_N / N), within about
# 1 / sqrt(2 N) of 1. The rational8 and thinprism12 pins below use 20 seeds (per-seed
# poses) and the window [0.6, 1.6], enough to show their stds several times off.
N_SEEDS = 20
Z_WINDOW = (0.6, 1.6)

# The sharp test: one view set under N_SCATTER fresh noise draws, each fitted by least
# squares (lsq.refit), and every intrinsic pooled once whitened (lsq.whitened_z_rms):
# N = 900 independent values for pinhole5 (P = 9), 800 for the fisheye (P = 8), so the
# RMS is 1 within 0.024 (0.025), and a covariance scaled by 1.46 moves it to 0.828, by
# 1 / 1.46 to 1.208. The window's edges are 3.6-4.0 standard errors from 1 and 3.7-4.2
# from either mutant (their own standard errors 0.020 and 0.030).
N_SCATTER = 100
POOLED_WINDOW = (0.91, 1.095)
# each parameter alone, plain z-scores over the 100 fits (standard error 0.07): a
# sanity bound 4 and 5.6 standard errors from 1 for a std that is badly off on its own
PARAM_WINDOW = (0.7, 1.4)


def z_rms(z):
    return float(np.sqrt(np.mean(np.square(z))))


def z_scale(z):
    """Scale of z-scores from their median |z| (1 for N(0, 1)), blind to a few outliers."""
    return float(np.median(np.abs(z)) / 0.6745)


def in_window(x):
    return Z_WINDOW[0] < x < Z_WINDOW[1]


def fisheye_poses():
    return generate_poses(
        BOARD, count=15, distance_mm=300, f_eq_mm=10, sensor_size_mm=(25.6, 19.2), seed=1
    )


def pinhole_poses():
    """The view set ``synthetic`` draws for seed 0."""
    return generate_poses(
        BOARD, count=15, distance_mm=700, f_eq_mm=52, sensor_size_mm=(25.6, 19.2), seed=0
    )


def pose_vectors(poses):
    return [cv2.Rodrigues(p.R)[0].ravel() for p in poses], [np.asarray(p.t_mm) for p in poses]


def true_case(fisheye):
    """(K, dist, intrinsic vector, poses) of the pinhole5 or the fisheye view set."""
    K, dist, poses = (
        (FISHEYE_K, FISHEYE_DIST, fisheye_poses()) if fisheye else (K_TRUE, DIST5, pinhole_poses())
    )
    truth = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], dist])
    return K, dist, truth, poses


@functools.cache
def scatter_case(fisheye):
    """The view set's covariance at the truth (sigma 0.1 px) and its fits' errors.

    Returns ``(cov (P, P), errors (N_SCATTER, P), sse (N_SCATTER,), m, n)``: noise
    seeds 1-100 (seed 0 is the one every single-fit test calibrates).
    """
    K, dist, truth, poses = true_case(fisheye)
    rv, tv = pose_vectors(poses)
    clean = lsq.noisy_views(fisheye, BOARD.corners_mm, K, dist, rv, tv, 0.0, 0)
    cov, _ = lsq.covariance(fisheye, BOARD.corners_mm, clean, truth, rv, tv, sigma=NOISE_PX)
    errors, sse, m, n = lsq.scatter(
        fisheye, BOARD.corners_mm, K, dist, rv, tv, range(1, N_SCATTER + 1), NOISE_PX
    )
    return cov, errors, sse, m, n


def at_true_noise(std, names, rms_px, m, n):
    """A fit's stds at the noise drawn (0.1 px) rather than at the fit's estimate of it.

    The stds scale with ``σ̂ = sqrt(SSE / (m - n))`` of the one fit they come from,
    itself off by ~1/sqrt(2 (m - n)) = 1.8 % (seed 0: 0.988 of the truth); held to
    fits under other noise, that common factor would move every z-score alike.
    """
    sigma_hat = rms_px * math.sqrt(m / 2 / (m - n))  # rms_px² is SSE / (m / 2)
    return np.array([std[k] for k in names]) * NOISE_PX / sigma_hat


def std_against_scatter(std, fisheye):
    """(whitened pooled z RMS, plain z RMS of each parameter) of stds at 0.1 px noise."""
    cov, errors, _, _, _ = scatter_case(fisheye)
    return lsq.whitened_z_rms(errors, std, cov), np.sqrt(np.mean((errors / std) ** 2, axis=0))


def assert_std_describes_the_scatter(std, fisheye):
    pooled, each = std_against_scatter(std, fisheye)
    report = f"pooled {pooled:.4f}, each {np.round(each, 3)}"
    assert POOLED_WINDOW[0] < pooled < POOLED_WINDOW[1], report
    assert np.all((PARAM_WINDOW[0] < each) & (each < PARAM_WINDOW[1])), report
    return pooled, each


@functools.cache
def pinhole5_fit():
    dets = synthetic(K_TRUE, DIST5)
    return dets, calibrate_opencv(dets, BOARD.corners_mm, SIZE)


def test_pinhole5_std_describes_the_scatter_over_noise_seeds():
    # OpenCV's std (calibrateCameraExtended) of one fit against the scatter of the
    # least-squares fits under 100 other noise draws of the same views; measured:
    # pooled 1.0067 (x1.46 covariance: 0.833, / 1.46: 1.216), each parameter 0.84-1.02
    dets, r = pinhole5_fit()
    _, _, m, n = scatter_case(False)[1:]
    std = at_true_noise(r.std, PINHOLE5_NAMES, r.rms_px, m, n)
    assert_std_describes_the_scatter(std, fisheye=False)
    # the refit (from the truth) finds OpenCV's optimum on OpenCV's detections
    _, _, truth, poses = true_case(False)
    th, _, _ = lsq.refit(
        False, BOARD.corners_mm, [d.corners_px for d in dets], truth, *pose_vectors(poses)
    )
    fitted = np.array([r.fx, r.fy, r.cx, r.cy, *r.dist])
    assert np.abs((th - fitted) / std).max() < 1e-3  # measured 1.5e-5


def test_pinhole5_std_is_sigma2_inverse_jtj_of_its_fit():
    # deterministic: OpenCV's std is sqrt(diag(σ² (JᵀJ)⁻¹)) with σ² = SSE / (m - n), J
    # from OpenCV's analytic derivatives at the fit (measured agreement 3.9e-7), each
    # named parameter its own diagonal entry
    dets, r = pinhole5_fit()
    cov, sigma2 = lsq.covariance(
        False,
        BOARD.corners_mm,
        [d.corners_px for d in dets],
        np.array([r.fx, r.fy, r.cx, r.cy, *r.dist]),
        r.rvecs,
        r.tvecs,
    )
    assert list(r.std) == list(PINHOLE5_NAMES)
    ref = np.sqrt(np.diag(cov))
    assert np.array([r.std[k] for k in PINHOLE5_NAMES]) == pytest.approx(ref, rel=1e-5)
    assert sigma2 == pytest.approx(r.rms_px**2 * 810 / (1620 - 99), rel=1e-9)


def test_the_noise_estimate_counts_the_fitted_parameters():
    # σ² = SSE / (m - n) against the noise drawn: over the 100 fits its mean is 1 within
    # sqrt(2 / (m - n) / 100) = 0.0036 of 0.1² px² (measured 0.9918 pinhole5, 0.9919
    # fisheye; seeds 101-500: 1.0013), while SSE / m would say 0.931 (n / m = 6.1 %)
    for fisheye in (False, True):
        _, _, sse, m, n = scatter_case(fisheye)
        assert (m, n) == (1620, (8 if fisheye else 9) + 90)
        ratio = float(np.mean(sse / (m - n))) / NOISE_PX**2
        assert 0.98 < ratio < 1.02, (fisheye, ratio)
        assert float(np.mean(sse / m)) / NOISE_PX**2 < 0.95


@pytest.mark.slow
def test_pinhole5_std_over_seeds_each_with_its_own_views():
    # per-seed poses and OpenCV fits, each fit's std whitened by its own Jacobian's
    # correlation: 150 x 9 = 1350 values, standard error 0.019; window 3.6 of them
    # from 1 and 6 from either mutant (0.828, 1.208). Measured 1.0016 (seeds 100-249)
    values = []
    for s in range(100, 250):
        dets = synthetic(K_TRUE, DIST5, seed=s)
        r = calibrate_opencv(dets, BOARD.corners_mm, SIZE)
        theta = np.array([r.fx, r.fy, r.cx, r.cy, *r.dist])
        px = [d.corners_px for d in dets]
        cov, _ = lsq.covariance(False, BOARD.corners_mm, px, theta, r.rvecs, r.tvecs)
        std = np.array([r.std[k] for k in PINHOLE5_NAMES])
        truth = np.concatenate([[2600.0, 2600.0, 640.2, 479.6], DIST5])
        values.append(lsq.whitened_z_rms((theta - truth)[None], std, cov) ** 2)
    pooled = math.sqrt(float(np.mean(values)))
    assert 0.93 < pooled < 1.07, pooled


@pytest.mark.parametrize(
    ("model", "dist"),
    [
        ("pinhole5", DIST5),
        ("rational8", np.array([-0.12, 0.05, 0.0003, -0.0002, 0.01, 0.02, 0.01, 0.005])),
        (
            "thinprism12",
            np.array([-0.12, 0.05, 0.0003, -0.0002, 0.01, 0, 0, 0, 0.001, 0, -0.001, 0]),
        ),
    ],
)
def test_recovers_known_model_within_reported_std(model, dist):
    # each seed draws its own poses and noise (projected points, not renders); pinhole5's
    # std is held to the scatter by the sharper tests above, one fit suffices here
    seeds = range(1) if model == "pinhole5" else range(N_SEEDS)
    fits = [
        calibrate_opencv(
            synthetic(K_TRUE, dist, seed=s), BOARD.corners_mm, SIZE, camera_model=model
        )
        for s in seeds
    ]
    r = fits[0]
    assert r.rms_px == pytest.approx(0.1 * np.sqrt(2), rel=0.15)
    # compare models by their projections, not coefficients: the fitted camera (with
    # its own poses) against the noise-free true projections of the corners
    clean = synthetic(K_TRUE, dist, noise=0.0)
    err = []
    for d, rv, tv in zip(clean, r.rvecs, r.tvecs, strict=True):
        proj, _ = cv2.projectPoints(BOARD.corners_mm, rv, tv, r.K, r.dist)
        err.append(proj.reshape(-1, 2) - d.corners_px)
    assert np.sqrt(np.mean(np.sum(np.concatenate(err) ** 2, axis=-1))) < 0.05

    if model == "pinhole5":
        return
    z = {
        name: np.array([(getattr(f, name) - true) / f.std[name] for f in fits])
        for name, true in TRUE_INTRINSICS.items()
    }
    rms = {name: z_rms(v) for name, v in z.items()}
    scale = {name: z_scale(v) for name, v in z.items()}
    report = f"{model}: z RMS {rms}, median-based scale {scale}"
    if model == "rational8":
        # k4-k6 are not identifiable from these views (fits put them at +-1e3). On most
        # seeds the std is right (median-based scale 1.15 1.28 1.08 1.20), but on some
        # it collapses: OpenCV's std is the SVD pseudo-inverse of the unscaled JtJ, whose
        # condition number at such fits is 1e20-1e23, and the pseudo-inverse drops the
        # weak directions (seed 64: fx 0.12 px where an SVD of the column-scaled J gives
        # 1.43); cx, cy are also stiff in the linearisation at those k4-k6 (seed 11: 0.05,
        # 0.03 px reported, 0.25, 0.34 exact, 2.9, 2.0 px at the truth; z -15, -36).
        # Over 100 seeds 6 % collapse in cx, cy and 3 % in fx, fy, so whether the RMS of
        # 20 seeds lands in the window is luck (fx: 63 %, cx: 20 % of 20-seed sets):
        # hold the median-based scale, which a few collapsed seeds do not move
        assert all(in_window(v) for v in scale.values()), report
        # The collapse was OpenCV's stdDeviations (seeds 0-19: RMS cx 3.97, cy 8.09);
        # the std is now camval's (camval.calibrate.uncertainty, column-scaled SVD):
        # RMS fx 1.14 fy 1.11 cx 1.68 cy 1.12. What is left is the linearisation at
        # k4-k6 of +-1e3 (seed 7: cx z 4.7; seed 11: cy -3.2), not the inverse
        assert all(in_window(rms[n]) for n in ("fx", "fy", "cy")), report
        assert rms["cx"] < 2.0, report
    else:
        # Known defect, pinned: with s1-s4 the principal point is all but unidentifiable
        # (at the truth its Cramer-Rao bound is ~230 px in cx and ~200 px in cy, against
        # 3 and 2 px without the prism terms), and OpenCV's std, linearised at each fit
        # (and pseudo-inverted as for rational8), says 10-50 px, under 1 px on some
        # seeds, for errors of 10-160 px. Seeds 0-19: z RMS cx 13.6, cy 16.4, and even
        # the median-based scale is 3.0, 2.5; over 100 seeds the RMS is 133, 115. With
        # camval's std (no pseudo-inverse collapse) still cx 10.1, cy 14.8, scale 2.9,
        # 2.4: the fit's linearisation, not its inverse (at the truth the bound is
        # ~230 px). These assertions fail once it is fixed.
        assert rms["cx"] > 2 * Z_WINDOW[1] and rms["cy"] > 2 * Z_WINDOW[1], report
        assert scale["cx"] > Z_WINDOW[1] and scale["cy"] > Z_WINDOW[1], report
        # fx, fy are understated by ~1.5x here (over 100 seeds: RMS 1.7, median-based
        # scale 1.4, 1.5), so 20 seeds land on either side of 1.6: held to the order of
        # magnitude only (seeds 0-19: scale 0.97, 0.89)
        assert all(0.6 < scale[n] < 2.5 for n in ("fx", "fy")), report


def opencv_fisheye_std(r, dets):
    """sigma^2 (JtJ)^-1 of an OpenCV fisheye fit, J from OpenCV's own analytic Jacobian.

    OpenCV reports no fisheye std; this is the covariance camval's torch solver reports
    (sigma^2 = SSE / (m - n), as calibrateCameraExtended's), built without camval.
    """
    nv = len(r.rvecs)
    J = np.zeros((2 * 54 * nv, 8 + 6 * nv))
    res = []
    for k, (d, rv, tv) in enumerate(zip(dets, r.rvecs, r.tvecs, strict=True)):
        p, jac = cv2.fisheye.projectPoints(BOARD.corners_mm.reshape(-1, 1, 3), rv, tv, r.K, r.dist)
        res.append(p.reshape(-1, 2) - d.corners_px)
        # jac columns: fx fy, cx cy, k1-k4, rvec, tvec, skew (fixed)
        rows = slice(108 * k, 108 * (k + 1))
        J[rows, :8] = jac[:, :8]
        J[rows, 8 + 6 * k : 14 + 6 * k] = jac[:, 8:14]
    res = np.concatenate(res).ravel()
    cov = res @ res / (J.shape[0] - J.shape[1]) * np.linalg.inv(J.T @ J)
    names = ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")
    return dict(zip(names, np.sqrt(np.diag(cov))[:8], strict=True))


def test_fisheye_model():
    dets = synthetic(FISHEYE_K, FISHEYE_DIST, fisheye=True, poses=fisheye_poses())
    r = calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model="fisheye")
    assert r.rms_px < 0.2
    # the std camval's solver reports, from OpenCV's Jacobian (no torch fit here): equal
    # to camval's and held to the scatter over seeds in test_torch_solver.py
    std = opencv_fisheye_std(r, dets)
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
