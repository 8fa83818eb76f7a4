"""The σ a calibration reports, held to the scatter of its errors (camval.calibrate.uncertainty).

With a right σ the z-scores ``(recovered - true) / σ`` over seeds are N(0, 1), and
the RMS of S of them is 1 within about ``1 / sqrt(2 S)``; fx and fy are nearly
one value (correlation 0.99), so 20 seeds pooled over fx, fy, cx, cy count as
about 60: standard error 0.09. The window [0.7, 1.4] is 3.3 and 4.4 of them from
1, and misses a σ twice or half the right one (RMS 0.5 and 2). Synthetic sets:
``tests/calibrate/zscore_sets.py``.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from camval.calibrate.corner_errors import (
    CornerErrorModel,
    estimate_corner_error_model,
    field_intrinsic_covariance,
)
from camval.calibrate.opencv import calibrate_opencv
from camval.calibrate.uncertainty import parameter_covariance, reprojection_jacobian, scaled_inverse
from camval.detect.checkerboard import Detection
from tests.calibrate import zscore_sets as zs

SEEDS = range(20)
WINDOW = (0.7, 1.4)
CENTRE = ("fx", "fy", "cx", "cy")


def pooled_rms(zlist, names=CENTRE) -> float:
    return float(np.sqrt(np.mean([z[n] ** 2 for z in zlist for n in names])))


@functools.cache
def fits(family: str):
    return tuple(zs.fit(family, s) for s in SEEDS)


def arrays(result, dets):
    used = [d for d, v in zip(dets, result.views, strict=True) if v.rms_px is not None]
    return [zs.BOARD.corners_mm[d.ids] for d in used], [d.corners_px for d in used]


@pytest.mark.parametrize("family", ["pinhole5", "rational8"])
def test_std_describes_the_scatter_over_seeds(family):
    # measured over seeds 0-19, fx fy cx cy pooled: pinhole5 0.99, rational8 1.03 (its
    # k1-k6 are not identifiable: their z-scores are not held). OpenCV's own
    # stdDeviations of the same fits: pinhole5 the same, rational8 13.5 (z up to 91:
    # its pseudo-inverse of the unscaled JᵀJ drops the weak directions)
    z = [zs.z_scores(r) for r in fits(family)]
    pooled = pooled_rms(z)
    assert WINDOW[0] < pooled < WINDOW[1], (family, pooled)
    assert pooled_rms([{n: v * 2 for n, v in zz.items()} for zz in z]) > WINDOW[1]
    assert pooled_rms([{n: v / 2 for n, v in zz.items()} for zz in z]) < WINDOW[0]
    if family == "rational8":
        opencv = [
            zs.z_scores(r, zs.opencv_std(r, zs.views(zs.CAMERAS[family], s)))
            for s, r in zip(SEEDS, fits(family), strict=True)
        ]
        assert pooled_rms(opencv) > 3 * WINDOW[1], pooled_rms(opencv)


def test_every_family_reports_a_std_for_every_intrinsic():
    for family in zs.FAMILIES:
        r = zs.fit(family, 0)
        assert list(r.std) == list(zs.CAMERAS[family].truth), family
        assert all(np.isfinite(v) and v > 0 for v in r.std.values()), (family, r.std)
    assert "xi" in zs.fit("omnidir", 0).std


@pytest.mark.parametrize("family", zs.FAMILIES)
def test_covariance_is_sigma2_inverse_jtj_over_intrinsics_and_poses(family):
    # the whole matrix, poses included, against σ² (JᵀJ)⁻¹ from one SVD of the whole
    # column-scaled Jacobian, σ² = SSR / (2N - n) (measured: 4e-14 to 1.1e-8 of
    # sqrt(C_ii C_jj), the largest for rational8's weak directions)
    dets = zs.views(zs.CAMERAS[family], 1)
    r = calibrate_opencv(dets, zs.BOARD.corners_mm, zs.SIZE, camera_model=family)
    obj, img = arrays(r, dets)
    pc = parameter_covariance(family, obj, img, r.K, r.dist, r.rvecs, r.tvecs, r.xi)
    J, res = reprojection_jacobian(family, obj, img, r.K, r.dist, r.rvecs, r.tvecs, r.xi)
    m, n = J.shape
    ref = float(res @ res) / (m - n) * scaled_inverse(J)
    sd = np.sqrt(np.diag(ref))
    assert (pc.residuals, pc.parameters) == (m, n)
    assert np.abs((pc.covariance - ref) / np.outer(sd, sd)).max() < 1e-5
    assert pc.sigma_px == pytest.approx(np.sqrt(res @ res / (m - n)), rel=1e-12)
    assert pc.std() == r.std
    assert pc.pose_std().shape == (len(obj), 6)


def test_a_held_aspect_ratio_moves_fx_with_fy():
    # one focal parameter: fy's σ is OpenCV's (right for pinhole5, where OpenCV's
    # inverse does not collapse; it reports 0 for the held fx), and fx moves with it
    import cv2

    dets = zs.views(zs.CAMERAS["pinhole5"], 2)
    r = calibrate_opencv(dets, zs.BOARD.corners_mm, zs.SIZE, fix_aspect=True)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    out = cv2.calibrateCameraExtended(
        [zs.BOARD.corners_mm.astype(np.float64)] * len(dets),
        [d.corners_px for d in dets],
        zs.SIZE,
        None,
        None,
        flags=cv2.CALIB_FIX_ASPECT_RATIO,
        criteria=crit,
    )
    opencv = np.asarray(out[5]).ravel()[:9]
    assert opencv[0] == 0.0
    assert np.array(list(r.std.values()))[1:] == pytest.approx(opencv[1:], rel=1e-5)
    assert r.std["fx"] == pytest.approx(r.std["fy"] * r.fx / r.fy, rel=1e-12)


def view_field_views(camera, seed, errors: CornerErrorModel):
    """Projected corners plus errors drawn from a model with fields over each view."""
    clean = zs.views(camera, seed, noise_px=0.0)
    rng = np.random.default_rng(700 + seed)
    out = []
    for d in clean:
        C = errors.covariance([d.corners_px])
        e = np.linalg.cholesky(C) @ rng.normal(size=(len(C), 2))
        out.append(Detection(d.image, True, d.corners_px + e, d.ids, "", d.image_size))
    return out


FIELD = CornerErrorModel(iid_px=0.1, view_px=0.15, view_length_px=200.0)


def test_errors_that_are_fields_over_each_view():
    # a detector's error as a smooth field over each view (0.15 px, 200 px long) on
    # top of 0.1 px noise: the reported σ is too small (measured z RMS 2.04 over
    # seeds 0-15: the poses absorb most of the fields, so the residuals' σ is 0.135 px
    # where the corners' error is 0.18, and they look independent), and the
    # covariance under the model is right (1.08)
    camera, reported, modelled = zs.CAMERAS["pinhole5"], [], []
    for seed in range(16):
        dets = view_field_views(camera, seed, FIELD)
        r = calibrate_opencv(dets, zs.BOARD.corners_mm, zs.SIZE)
        obj, img = arrays(r, dets)
        cov = field_intrinsic_covariance(
            "pinhole5", obj, img, r.K, r.dist, r.rvecs, r.tvecs, None, FIELD
        )
        reported.append(zs.z_scores(r))
        modelled.append(zs.z_scores(r, dict(zip(r.std, np.sqrt(np.diag(cov)), strict=True))))
    assert pooled_rms(reported) > 1.5
    assert WINDOW[0] < pooled_rms(modelled) < WINDOW[1], pooled_rms(modelled)


def test_independent_errors_alone_give_the_jacobian_covariance():
    dets = zs.views(zs.CAMERAS["fisheye"], 3)
    r = calibrate_opencv(dets, zs.BOARD.corners_mm, zs.SIZE, camera_model="fisheye")
    obj, img = arrays(r, dets)
    pc = parameter_covariance("fisheye", obj, img, r.K, r.dist, r.rvecs, r.tvecs)
    cov = field_intrinsic_covariance(
        "fisheye", obj, img, r.K, r.dist, r.rvecs, r.tvecs, None, CornerErrorModel(pc.sigma_px)
    )
    sd = np.sqrt(np.diag(cov))
    assert np.abs((cov - pc.intrinsic_covariance) / np.outer(sd, sd)).max() < 1e-8


def test_the_error_model_is_measured_from_known_errors():
    rng = np.random.default_rng(5)
    pos = [rng.uniform(0, 1000, (60, 2)) for _ in range(12)]
    truth = CornerErrorModel(0.05, 0.08, 200.0, 0.03, 400.0)
    C = truth.covariance(pos)
    e = np.linalg.cholesky(C) @ rng.normal(size=(len(C), 2))
    parts = np.split(e, np.cumsum([len(p) for p in pos])[:-1])
    got = estimate_corner_error_model(parts, pos)
    # measured: iid 0.054, view 0.075 (200 px), shared 0.037 (400 px)
    assert got.rms_px == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-9)
    assert got.iid_px == pytest.approx(0.05, rel=0.25)
    assert got.view_px == pytest.approx(0.08, rel=0.25)
    assert 0.0 < got.shared_px < 0.06


def test_the_error_covariance_is_applied_in_blocks_as_it_is_whole():
    rng = np.random.default_rng(2)
    pos = [rng.uniform(0, 1000, (40, 2)) for _ in range(5)]
    model = CornerErrorModel(0.05, 0.08, 200.0, 0.03, 400.0)
    J = rng.normal(size=(200, 6))
    whole = J.T @ model.covariance(pos) @ J
    assert model.sandwich(pos, J, rows=7) == pytest.approx(whole, rel=1e-12, abs=1e-15)


def test_held_terms_get_no_variance_under_an_error_model():
    dets = zs.views(zs.CAMERAS["pinhole5"], 1)
    held = ("p1", "p2", "k3")
    r = calibrate_opencv(dets, zs.BOARD.corners_mm, zs.SIZE, held_zero=held)
    obj, img = arrays(r, dets)
    pc = parameter_covariance("pinhole5", obj, img, r.K, r.dist, r.rvecs, r.tvecs, held_zero=held)
    cov = field_intrinsic_covariance(
        "pinhole5",
        obj,
        img,
        r.K,
        r.dist,
        r.rvecs,
        r.tvecs,
        None,
        CornerErrorModel(pc.sigma_px),
        held_zero=held,
    )
    assert np.all(np.diag(cov)[-3:] == 0.0)
    sd = np.sqrt(np.diag(cov)[:6])
    assert np.abs((cov[:6, :6] - pc.intrinsic_covariance[:6, :6]) / np.outer(sd, sd)).max() < 1e-8


def test_many_corners_are_thinned_the_same_way_every_time():
    rng = np.random.default_rng(6)
    pos = [rng.uniform(0, 1000, (300, 2)) for _ in range(10)]
    truth = CornerErrorModel(0.05, 0.08, 200.0, 0.0, 400.0)
    e = np.concatenate(
        [np.linalg.cholesky(truth.covariance([p])) @ rng.normal(size=(300, 2)) for p in pos]
    )
    parts = np.split(e, np.cumsum([len(p) for p in pos])[:-1])
    got = estimate_corner_error_model(parts, pos, max_corners=1500)
    assert got == estimate_corner_error_model(parts, pos, max_corners=1500)
    assert got.iid_px == pytest.approx(0.05, rel=0.3) and got.view_px == pytest.approx(
        0.08, rel=0.3
    )
    assert got != estimate_corner_error_model(parts, pos)


@pytest.mark.slow
def test_known_outside_camera_is_within_3_sigma():
    # the set: 14 boards of 960 x 720 imaged through OpenCV's own pinhole +
    # Brown model (tests/outside_camera.py), camval's default detector. Every
    # intrinsic within 3 σ of the reported σ (measured: |z| at most 1.91, cy) and of
    # the σ under the error model measured from the corners' truth (at most 1.39),
    # which is 1.3-1.5x the reported one: the detector's error is half a field over
    # each view, which the residuals do not see
    from camval.detect.checkerboard import detect_checkerboard
    from tests.outside_camera import brown_set

    d = brown_set(14, seed=0)
    pairs = zip(d["images"], d["names"], strict=True)
    dets = [detect_checkerboard(im, (9, 6), name=n) for im, n in pairs]
    r = calibrate_opencv(dets, d["obj"], d["size"])
    K = d["K"]
    dist = np.array([-0.28, 0.11, 4e-4, -6e-4, -0.02])  # brown_set's camera
    truth = dict(zip(r.std, [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *dist], strict=True))
    got = dict(zip(r.std, [r.fx, r.fy, r.cx, r.cy, *r.dist], strict=True))
    z = {n: (got[n] - truth[n]) / r.std[n] for n in r.std}
    assert all(abs(v) < 3 for v in z.values()), z
    errors = [x.corners_px - t for x, t in zip(dets, d["truth"], strict=True)]
    model = estimate_corner_error_model(errors, d["truth"])
    obj = [d["obj"][x.ids] for x in dets]
    cov = field_intrinsic_covariance(
        "pinhole5", obj, [x.corners_px for x in dets], r.K, r.dist, r.rvecs, r.tvecs, None, model
    )
    sd = dict(zip(r.std, np.sqrt(np.diag(cov)), strict=True))
    assert all(abs(got[n] - truth[n]) < 3 * sd[n] for n in r.std)
    assert all(sd[n] > 1.2 * r.std[n] for n in CENTRE), (sd, r.std)


@pytest.mark.parametrize("family", zs.FAMILIES)
def test_view_jacobian_is_the_derivative_of_the_projection(family):
    # OpenCV's analytic derivatives, taken column by column for the family's
    # intrinsics (xi last for omnidir) and pose, against central differences of
    # project_points (measured: within 1e-7 of each column's largest entry)
    from camval.calibrate.covariance import numerical_jacobian
    from camval.calibrate.opencv import project_points
    from camval.calibrate.uncertainty import view_jacobian

    cam = zs.CAMERAS[family]
    dets = zs.views(cam, 0, noise_px=0.0)
    r = calibrate_opencv(dets, zs.BOARD.corners_mm, zs.SIZE, camera_model=family)
    obj, rvec, tvec = zs.BOARD.corners_mm, r.rvecs[1], r.tvecs[1]
    nd = len(cam.dist)

    def intrinsics(t):
        K = np.array([[t[0], 0.0, t[2]], [0.0, t[1], t[3]], [0.0, 0.0, 1.0]])
        xi = t[4 + nd] if family == "omnidir" else None
        return project_points(family, obj, rvec, tvec, K, t[4 : 4 + nd], xi)

    def pose(p):
        return project_points(family, obj, p[:3], p[3:], cam.K, cam.dist, cam.xi)

    jv = view_jacobian(family, obj, cam.K, cam.dist, rvec, tvec, cam.xi)
    for got, fn, x in (
        (jv.intrinsics, intrinsics, np.array(list(cam.truth.values()))),
        (jv.pose, pose, np.r_[rvec, tvec]),
    ):
        num = numerical_jacobian(fn, x)
        scale = np.abs(num).max(axis=0)
        assert np.abs((got - num) / scale).max() < 1e-5, family
