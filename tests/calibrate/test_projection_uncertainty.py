"""Projection uncertainty over the image (camval.calibrate.projection_uncertainty).

Held to what it claims to be, by means of its own: the mean-frames projection is
written out again here (rotation matrices, an average, OpenCV's projection) and
differentiated by central differences; the predicted σ is held to the scatter of
that projection over calibrations of fresh noise draws of the same views.
"""

from __future__ import annotations

import functools
import json
import math

import cv2
import numpy as np
import pytest
from scipy.stats import chi2

from camval.calibrate.covariance import numerical_jacobian
from camval.calibrate.opencv import CalibrationError, calibrate_opencv, project_points
from camval.calibrate.projection_uncertainty import (
    CORNER_NAMES,
    mean_frames_jacobian,
    projection_uncertainty,
    uncertainty_data,
    unproject,
)
from camval.calibrate.uncertainty import parameter_covariance
from camval.detect.checkerboard import Detection
from camval.targets.definitions import load_target
from camval.targets.poses import generate_poses
from tests.calibrate import zscore_sets as zs
from tests.calibrate.test_opencv import FISHEYE_DIST, FISHEYE_K, fisheye_poses

BOARD = load_target("checkerboard_9x6_20mm")
SIZE = (960, 720)
PITCH_MM = 0.02
K_TRUE = np.array([[800.0, 0.0, 479.3], [0.0, 801.0, 359.6], [0.0, 0.0, 1.0]])
DIST_TRUE = np.array([-0.1, 0.03, 0.0, 0.0, 0.0])
NOISE_PX = 0.2
CENTRE = ((SIZE[0] - 1) / 2, (SIZE[1] - 1) / 2)
FISHEYE_SIZE = (1280, 960)

# Monte Carlo: N_SEEDS calibrations of fresh noise on the same views. Along the
# predicted worst direction the projection's error over its σ is N(0, 1), so the
# mean of N squares is chi²_N / N; over both axes (Mahalanobis) chi²_2N / 2N. The
# windows are the two-sided 99.9 % bounds of those, for the σ ratio (their square
# roots): N = 100 gives [0.77, 1.24] and [0.84, 1.17], N = 400 [0.89, 1.12] and
# [0.92, 1.08].
N_SEEDS = 100
N_SEEDS_SLOW = 400


def chi_window(dof: int) -> tuple[float, float]:
    return (
        math.sqrt(chi2.ppf(0.0005, dof) / dof),
        math.sqrt(chi2.ppf(0.9995, dof) / dof),
    )


def pose_vectors(poses):
    return [cv2.Rodrigues(p.R)[0].ravel() for p in poses], [np.array(p.t_mm) for p in poses]


@functools.cache
def pinhole_poses(count: int = 60):
    """Seeded poses for the 960 x 720 camera (20 µm pixels, boards at 300 mm)."""
    return generate_poses(
        BOARD,
        count=count,
        distance_mm=300.0,
        f_eq_mm=K_TRUE[0, 0] * PITCH_MM,
        sensor_size_mm=(SIZE[0] * PITCH_MM, SIZE[1] * PITCH_MM),
        seed=3,
    )


def detections(model, K, dist, rvecs, tvecs, seed, *, size=SIZE, copies=1, xi=None):
    """Every view's corners, projected by OpenCV, with iid Gaussian noise of NOISE_PX."""
    rng = np.random.default_rng(seed)
    out = []
    for c in range(copies):
        for k, (r, t) in enumerate(zip(rvecs, tvecs, strict=True)):
            px = project_points(model, BOARD.corners_mm, r, t, K, dist, xi)
            noisy = px + rng.normal(0.0, NOISE_PX, px.shape)
            out.append(Detection(f"v{c}_{k:02d}", True, noisy, np.arange(len(px)), "", size))
    return out


def mean_frames(model, q, base, solved, distance_mm=None):
    """The mean-frames projection written out: base's point of q, seen by solved.

    ``base`` and ``solved`` are ``(K, dist, rvecs, tvecs, xi)``. The point is
    unprojected by base's intrinsics, put in each board's frame by base's pose,
    mapped back by solved's pose, averaged, and projected by solved's intrinsics.
    """
    K0, d0, rv0, tv0, xi0 = base
    K1, d1, rv1, tv1, xi1 = solved
    ray = unproject(model, q, K0, d0, xi0)
    p = ray if distance_mm is None else ray * distance_mm
    acc = np.zeros_like(p)
    for r0, t0, r1, t1 in zip(rv0, tv0, rv1, tv1, strict=True):
        R0 = cv2.Rodrigues(np.asarray(r0, float))[0]
        R1 = cv2.Rodrigues(np.asarray(r1, float))[0]
        if distance_mm is None:
            acc += p @ R0 @ R1.T
        else:
            acc += ((p - t0) @ R0) @ R1.T + t1
    return project_points(model, acc / len(rv0), np.zeros(3), np.zeros(3), K1, d1, xi1)


def theta_of(result):
    xi = [result.xi] if result.camera_model == "omnidir" else []
    poses = [np.r_[r, t] for r, t in zip(result.rvecs, result.tvecs, strict=True)]
    return np.concatenate([[result.fx, result.fy, result.cx, result.cy], result.dist, xi, *poses])


def unpack(theta, result):
    nd, nv = len(result.dist), len(result.rvecs)
    K = np.array([[theta[0], 0.0, theta[2]], [0.0, theta[1], theta[3]], [0.0, 0.0, 1.0]])
    xi = theta[4 + nd] if result.camera_model == "omnidir" else None
    poses = theta[len(theta) - 6 * nv :].reshape(nv, 6)
    return K, theta[4 : 4 + nd], list(poses[:, :3]), list(poses[:, 3:]), xi


def base_of(result):
    return result.K, result.dist, result.rvecs, result.tvecs, result.xi


def point_covariance(result, dets, q, distance_mm=None):
    """``J Σ Jᵀ`` (N, 2, 2) from the module's Jacobian and the calibration's covariance."""
    obj = [BOARD.corners_mm[d.ids] for d in dets]
    img = [d.corners_px for d in dets]
    cov = parameter_covariance(result.camera_model, obj, img, *base_of(result)[:4], result.xi)
    J = mean_frames_jacobian(
        result.camera_model, q, *base_of(result)[:4], result.xi, distance_mm=distance_mm
    )
    return np.einsum("nap,pq,nbq->nab", J, cov.covariance, J), cov.sigma_px


@functools.cache
def pinhole_case():
    rv, tv = pose_vectors(pinhole_poses()[:10])
    dets = detections("pinhole5", K_TRUE, DIST_TRUE, rv, tv, 0)
    return rv, tv, dets, calibrate_opencv(dets, BOARD.corners_mm, SIZE)


@functools.cache
def fisheye_case():
    rv, tv = pose_vectors(fisheye_poses())
    dets = detections("fisheye", FISHEYE_K, FISHEYE_DIST, rv, tv, 0, size=FISHEYE_SIZE)
    return (
        rv,
        tv,
        dets,
        calibrate_opencv(dets, BOARD.corners_mm, FISHEYE_SIZE, camera_model="fisheye"),
    )


@functools.cache
def omnidir_case():
    dets = zs.views(zs.CAMERAS["omnidir"], 0)
    return dets, calibrate_opencv(dets, BOARD.corners_mm, zs.SIZE, camera_model="omnidir")


@functools.cache
def rational_case():
    _, _, dets, _ = pinhole_case()
    return calibrate_opencv(dets, BOARD.corners_mm, SIZE, camera_model="rational8")


@pytest.mark.parametrize("family", ["pinhole5", "rational8", "fisheye", "omnidir"])
@pytest.mark.parametrize("distance_mm", [None, 500.0])
def test_jacobian_is_the_derivative_of_the_mean_frames_projection(family, distance_mm):
    # analytic (OpenCV's derivatives, 1/V per pose) against central differences of the
    # projection written out above, in every intrinsic and every pose (measured: under
    # 3e-7 of the largest entry for every family)
    if family == "omnidir":
        _, r = omnidir_case()
    elif family == "rational8":
        r = rational_case()
    else:
        *_, r = pinhole_case() if family == "pinhole5" else fisheye_case()
    w, h = r.image_size
    q = np.array([[(w - 1) / 2, (h - 1) / 2], [0.3 * w, 0.2 * h], [0.8 * w, 0.7 * h]])
    J = mean_frames_jacobian(
        family, q, r.K, r.dist, r.rvecs, r.tvecs, r.xi, distance_mm=distance_mm
    )
    base = base_of(r)
    theta = theta_of(r)

    def fn(t):
        return mean_frames(family, q, base, unpack(t, r), distance_mm)

    Jn = numerical_jacobian(fn, theta)
    assert J.shape == (3, 2, len(theta))
    assert np.abs(J.reshape(6, -1) - Jn).max() < 1e-5 * np.abs(Jn).max()
    if distance_mm is None:  # directions do not move with a translation
        nv = len(r.rvecs)
        assert not J.reshape(6, -1)[:, -6 * nv :].reshape(6, nv, 6)[:, :, 3:].any()


def test_sigma_is_the_worst_direction_of_the_point_covariance():
    _, _, dets, r = pinhole_case()
    pu = projection_uncertainty(r, dets, BOARD.corners_mm, grid=(16, 12))
    w, h = SIZE
    q = np.array([CENTRE, (0, 0), (w - 1, 0), (w - 1, h - 1), (0, h - 1)], float)
    S, _ = point_covariance(r, dets, q)
    worst = np.sqrt(np.linalg.eigvalsh(S)[:, 1])
    # an even grid leaves the centre between grid pixels: it is computed at the centre
    assert not np.isclose(pu.grid_u_px, CENTRE[0]).any()
    assert pu.centre_px == pytest.approx(worst[0], rel=1e-9)
    got = [pu.corners_px[k] for k in CORNER_NAMES]
    assert got == pytest.approx(worst[1:].tolist(), rel=1e-9)
    assert pu.sigma_px[0, 0] == pytest.approx(pu.corners_px["top_left"], rel=1e-12)
    assert pu.sigma_px[-1, -1] == pytest.approx(pu.corners_px["bottom_right"], rel=1e-12)
    # the RMS of the two axes lies between the minor and the worst direction
    minor = np.sqrt(np.linalg.eigvalsh(S)[:, 0])
    assert (pu.sigma_rms_px <= pu.sigma_px + 1e-12).all()
    assert np.sqrt((worst[0] ** 2 + minor[0] ** 2) / 2) == pytest.approx(
        float(np.sqrt(np.trace(S[0]) / 2)), rel=1e-12
    )


def monte_carlo(case, seeds, q):
    """Mean-frames projections of q's true points by each seed's calibration, less q: (S, N, 2)."""
    model, K, dist, rv, tv, size = case
    truth = (K, dist, rv, tv, None)
    out = []
    for s in seeds:
        dets = detections(model, K, dist, rv, tv, s, size=size)
        r = calibrate_opencv(dets, BOARD.corners_mm, size, camera_model=model)
        out.append(mean_frames(model, q, truth, base_of(r)) - q)
    return np.array(out)


def agreement(errors, S):
    """σ ratios (empirical / predicted) along the worst direction and over both axes."""
    vals, vecs = np.linalg.eigh(S)
    along = errors @ vecs[:, 1] / np.sqrt(vals[1])
    d2 = np.einsum("si,ij,sj->s", errors, np.linalg.inv(S), errors)
    return float(np.sqrt(np.mean(along**2))), float(np.sqrt(np.mean(d2) / 2))


def check_monte_carlo(case, result, dets, seeds, q):
    S, sigma_hat = point_covariance(result, dets, q)
    # at the noise drawn, not the one fit's estimate of it (σ̂ / 0.2 = 0.99 here)
    S = S * (NOISE_PX / sigma_hat) ** 2
    errors = monte_carlo(case, seeds, q)
    lo1, hi1 = chi_window(len(seeds))
    lo2, hi2 = chi_window(2 * len(seeds))
    ratios = []
    for k in range(len(q)):
        worst, both = agreement(errors[:, k], S[k])
        ratios.append((worst, both))
        assert lo1 < worst < hi1, (k, worst)
        assert lo2 < both < hi2, (k, both)
    return ratios


def test_predicted_sigma_matches_the_scatter_over_noise_seeds():
    # 100 calibrations of fresh noise (seeds 1-100; seed 0 is the one that predicts) of
    # the same 10 views, each applied by the same mean-frames projection to the true
    # points of the centre and of the top-left corner (no board within 100 px of it).
    # Measured σ ratio (empirical / predicted), worst direction and both axes:
    # centre 1.02, 0.97; corner 1.10, 1.07.
    rv, tv, dets, r = pinhole_case()
    case = ("pinhole5", K_TRUE, DIST_TRUE, rv, tv, SIZE)
    q = np.array([CENTRE, (0.0, 0.0)])
    check_monte_carlo(case, r, dets, range(1, N_SEEDS + 1), q)
    # and the reported numbers are these σ
    pu = projection_uncertainty(r, dets, BOARD.corners_mm)
    S, _ = point_covariance(r, dets, q)
    assert pu.centre_px == pytest.approx(float(np.sqrt(np.linalg.eigvalsh(S[0])[1])), rel=1e-9)


@pytest.mark.slow
def test_predicted_sigma_matches_the_scatter_slow():
    # 400 seeds of the pinhole set and 100 of a fisheye set (15 views, 1280 x 960,
    # f 500 px) at its centre and at (1000, 700), 48° out. Measured: pinhole centre
    # 0.97, 0.97, corner 1.03, 1.00; fisheye centre 1.13, 1.11, off-axis 0.96, 1.03
    # (with 400 fisheye seeds: centre 1.01, 1.02, off-axis 0.92, 0.98).
    rv, tv, dets, r = pinhole_case()
    case = ("pinhole5", K_TRUE, DIST_TRUE, rv, tv, SIZE)
    check_monte_carlo(case, r, dets, range(1, N_SEEDS_SLOW + 1), np.array([CENTRE, (0.0, 0.0)]))
    rv, tv, dets, r = fisheye_case()
    case = ("fisheye", FISHEYE_K, FISHEYE_DIST, rv, tv, FISHEYE_SIZE)
    q = np.array([(639.5, 479.5), (1000.0, 700.0)])
    check_monte_carlo(case, r, dets, range(1, N_SEEDS + 1), q)


def test_grows_away_from_where_the_boards_were():
    # boards only in the left 60 % of the image: σ at the right edge, which no board
    # reached, is 3x that at the left edge (measured 1.09 against 0.36 px), the
    # smallest σ lies under the boards, and the right corners exceed the centre
    # (2.17 against 0.34 px) and the left corners at the same radius (1.69 px)
    w, h = SIZE
    left = []
    for p in pinhole_poses():
        r, t = pose_vectors([p])
        px = project_points("pinhole5", BOARD.corners_mm, r[0], t[0], K_TRUE, DIST_TRUE)
        if (px > 0).all() and (px[:, 1] < h - 1).all() and px[:, 0].max() < 0.6 * w:
            left.append((r[0], t[0]))
    rv, tv = [q[0] for q in left[:10]], [q[1] for q in left[:10]]
    assert len(rv) == 10
    dets = detections("pinhole5", K_TRUE, DIST_TRUE, rv, tv, 0)
    reached = np.concatenate([d.corners_px for d in dets])[:, 0].max()
    r = calibrate_opencv(dets, BOARD.corners_mm, SIZE)
    pu = projection_uncertainty(r, dets, BOARD.corners_mm)
    mid = len(pu.grid_v_px) // 2
    assert pu.sigma_px[mid, -1] > 2.0 * pu.sigma_px[mid, 0]
    _, j = np.unravel_index(np.nanargmin(pu.sigma_px), pu.sigma_px.shape)
    assert pu.grid_u_px[j] < reached
    for right, left_corner in (("top_right", "top_left"), ("bottom_right", "bottom_left")):
        assert pu.corners_px[right] > 3.0 * pu.centre_px
        assert pu.corners_px[right] > pu.corners_px[left_corner]


def test_every_view_given_twice_divides_sigma_by_sqrt2():
    # the same 10 views twice, with independent noise: the intrinsics' information and
    # the frames averaged both double. Normalised by each set's own noise estimate
    # (σ̂ differs by draw), the ratio is 1/√2 up to the two fits' different
    # linearisation points (measured over the grid: median 0.7074, 0.683-0.740).
    rv, tv, dets, r = pinhole_case()
    twice = detections("pinhole5", K_TRUE, DIST_TRUE, rv, tv, 100, copies=2)
    r2 = calibrate_opencv(twice, BOARD.corners_mm, SIZE)
    one = projection_uncertainty(r, dets, BOARD.corners_mm)
    two = projection_uncertainty(r2, twice, BOARD.corners_mm)
    assert two.views == 2 * one.views == 20
    ratio = (two.sigma_px / two.noise_px) / (one.sigma_px / one.noise_px)
    assert abs(float(np.median(ratio)) * math.sqrt(2) - 1) < 0.01
    assert np.abs(ratio * math.sqrt(2) - 1).max() < 0.08
    centre = (two.centre_px / two.noise_px) / (one.centre_px / one.noise_px)
    assert abs(centre * math.sqrt(2) - 1) < 0.02


def test_fisheye_masks_what_it_cannot_invert():
    # f 500 px on 1280 x 960: the corners lie 1.6 rad out, past the 90° a Kannala-Brandt
    # model of OpenCV's images; they are masked (None in JSON), the rest is finite
    _, _, dets, r = fisheye_case()
    pu = projection_uncertainty(r, dets, BOARD.corners_mm)
    assert all(pu.corners_px[k] is None for k in CORNER_NAMES)
    assert np.isnan(pu.sigma_px[[0, 0, -1, -1], [0, -1, 0, -1]]).all()
    inner = pu.sigma_px[2:-2, 2:-2]
    assert np.isfinite(inner).all() and (inner > 0).all()
    doc = pu.as_dict()
    json.dumps(doc, allow_nan=False)
    assert doc["sigma_px"][0][0] is None
    assert doc["corners_px"] == dict.fromkeys(CORNER_NAMES)
    assert doc["centre_px"] == pytest.approx(pu.centre_px)
    # a point 500 mm away moves less than a direction at the centre (the poses' shifts
    # average over the frames, their rotations do not shrink with distance), both finite
    near = projection_uncertainty(r, dets, BOARD.corners_mm, distance_mm=500.0)
    assert near.distance_mm == 500.0 and near.as_dict()["distance_mm"] == 500.0
    assert 0 < near.centre_px < pu.centre_px


def test_omnidir_is_supported():
    dets, r = omnidir_case()
    pu = projection_uncertainty(r, dets, BOARD.corners_mm, grid=(9, 7))
    assert np.isfinite(pu.sigma_px).all() and (pu.sigma_px > 0).all()
    assert pu.corners_px["top_left"] > pu.centre_px
    q = np.array([CENTRE, (100.0, 80.0)])
    rays = unproject("omnidir", q, r.K, r.dist, r.xi)
    back = project_points("omnidir", rays, np.zeros(3), np.zeros(3), r.K, r.dist, r.xi)
    assert np.abs(back - q).max() < 1e-6


def test_as_dict_and_summary():
    _, _, dets, r = pinhole_case()
    pu = projection_uncertainty(r, dets, BOARD.corners_mm)
    doc = pu.as_dict()
    assert set(doc) == {
        "grid",
        "sigma_px",
        "centre_px",
        "corners_px",
        "distance_mm",
        "method",
        "max_px",
        "median_px",
        "noise_px",
        "views",
    }
    assert len(doc["grid"]["u_px"]) == 17 and len(doc["grid"]["v_px"]) == 13
    assert doc["grid"]["u_px"][0] == 0 and doc["grid"]["u_px"][-1] == SIZE[0] - 1
    assert np.shape(doc["sigma_px"]) == (13, 17)
    assert list(doc["corners_px"]) == list(CORNER_NAMES)
    assert doc["method"] == "mean-frames" and doc["distance_mm"] is None
    assert doc["max_px"] == pytest.approx(float(np.max(pu.sigma_px)))
    assert doc["median_px"] == pytest.approx(float(np.median(pu.sigma_px)))
    json.dumps(doc, allow_nan=False)
    line = pu.summary()
    assert line.startswith(f"projection σ: centre {pu.centre_px:.3f} px, corners ")
    assert line.endswith("px (mrcal mean-frames, at infinity)")
    assert line.count("/") == 3


def test_refuses_bad_arguments():
    _, _, dets, r = pinhole_case()
    with pytest.raises(CalibrationError, match="distance_mm"):
        projection_uncertainty(r, dets, BOARD.corners_mm, distance_mm=-1.0)
    with pytest.raises(CalibrationError, match="grid"):
        projection_uncertainty(r, dets, BOARD.corners_mm, grid=(1, 5))
    with pytest.raises(CalibrationError, match="views"):
        projection_uncertainty(r, dets[:-1], BOARD.corners_mm)
    assert uncertainty_data(r, dets, BOARD.corners_mm) == {
        "uncertainty": projection_uncertainty(r, dets, BOARD.corners_mm).as_dict()
    }


@pytest.mark.parametrize("as_json", [True, False])
def test_calibrate_cli_writes_and_prints_it(tmp_path, capsys, monkeypatch, as_json):
    # the detections stand in for images (the command's own detection is tested elsewhere)
    import camval.detect.images
    from camval.calibrate.robust import calibrate_robust
    from camval.cli import main

    _, _, dets, _ = pinhole_case()
    monkeypatch.setattr(camval.detect.images, "detect_in_images", lambda *a, **k: (dets, SIZE))
    args = ["calibrate", "a.png", "--target", "checkerboard_9x6_20mm", "-o", str(tmp_path)]
    assert main([*args, "--json"] if as_json else args) == 0
    out = capsys.readouterr().out
    expected = projection_uncertainty(
        calibrate_robust(dets, BOARD.corners_mm, SIZE), dets, BOARD.corners_mm
    )
    written = json.loads((tmp_path / "calibration.json").read_text())["uncertainty"]
    assert written == json.loads(json.dumps(expected.as_dict()))
    if as_json:
        assert json.loads(out)["uncertainty"] == written
    else:
        assert expected.summary() in out.splitlines()
        assert "projection σ: centre" in expected.summary()
