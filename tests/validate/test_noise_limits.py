"""Comparisons of a calibrated model allow for what calibration noise alone gives them.

The spread of the mapping and projection differences is predicted from the
calibration's covariance (:func:`camval.validate.compare.comparison_spread`); it is
held here to the scatter of those differences over noise seeds, on a narrow-field
camera whose focal length the boards barely fix (the telephoto's case).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from camval.calibrate.covariance import intrinsic_covariance
from camval.calibrate.opencv import project_points
from camval.calibrate.robust import calibrate_once
from camval.detect.checkerboard import Detection
from camval.targets.definitions import load_target
from camval.targets.poses import generate_poses
from camval.trace.mapping import LensTruth
from camval.validate.compare import (
    CameraIntrinsics,
    comparison_spread,
    distortion_mapping_difference,
    projection_difference,
)
from camval.validate.run import _model_comparisons
from camval.validate.tolerances import DEFAULT_TOLERANCES

BOARD = load_target("checkerboard_9x6_20mm")
SIZE = (1280, 960)
PITCH_MM = 250.0 / 13836.583
K0 = np.array([[13836.583, 0.0, 639.5], [0.0, 13836.583, 479.5], [0.0, 0.0, 1.0]])
DIST0 = np.array([0.4, 0.0, 0.0, 0.0, 0.0])  # 0.1 % at 3.3°: about the telephoto's
N_SEEDS = 20
Z_WINDOW = (0.6, 1.6)  # RMS of 20 unit z-scores: outside with probability under 0.5 %


class _Sensor:
    """The two sensor figures the comparisons read."""

    pixel_pitch_mm = PITCH_MM
    half_diagonal_mm = 0.5 * math.hypot(*SIZE) * PITCH_MM


def _truth() -> LensTruth:
    th = np.linspace(0.0, math.radians(3.4), 200)
    rays = np.stack([np.sin(th), np.zeros_like(th), np.cos(th)], axis=-1)
    uv = project_points("pinhole5", rays, np.zeros(3), np.zeros(3), K0, DIST0)
    return LensTruth(th, uv[:, 0] - K0[0, 2], K0[0, 0], (639.5, 479.5), True, 0.0)


def _views(seed: int) -> list[Detection]:
    poses = generate_poses(
        BOARD,
        count=15,
        distance_mm=3558.0,
        f_eq_mm=250.0,
        sensor_size_mm=(SIZE[0] * PITCH_MM, SIZE[1] * PITCH_MM),
        seed=seed,
        distance_spread=0.04,
    )
    rng = np.random.default_rng(1000 + seed)
    dets = []
    for k, p in enumerate(poses):
        rvec, _ = cv2.Rodrigues(p.R)
        proj, _ = cv2.projectPoints(BOARD.corners_mm, rvec, p.t_mm, K0, DIST0)
        pts = proj.reshape(-1, 2) + rng.normal(0.0, 0.1, (54, 2))
        dets.append(Detection(f"v{k}", True, pts, np.arange(54), "", SIZE))
    return dets


def _calibrated(seed: int) -> tuple[CameraIntrinsics, np.ndarray, dict]:
    dets = _views(seed)
    cal = calibrate_once(dets, BOARD.corners_mm, SIZE, camera_model="pinhole5")
    cov = intrinsic_covariance(cal, dets, BOARD.corners_mm)
    return CameraIntrinsics("pinhole5", cal.K, cal.dist, SIZE), cov, cal.std


def _z(seed: int, truth: LensTruth) -> tuple[float, float]:
    """Mapping difference at the sensor corner and projection difference at the grid corner,
    each over its predicted sigma."""
    cam, cov, _ = _calibrated(seed)
    r_max = _Sensor.half_diagonal_mm / PITCH_MM
    _, r_true, r_model = distortion_mapping_difference(cam, truth, r_max)
    _, diff, rvec = projection_difference(cam, truth)
    s_map, s_proj = comparison_spread(cam, truth, r_max, cov, rvec)
    return (r_model - r_true)[-1] / s_map[-1], math.hypot(*diff[0]) / s_proj[0]


def _model(theta: np.ndarray) -> CameraIntrinsics:
    K = np.array([[theta[0], 0.0, theta[2]], [0.0, theta[1], theta[3]], [0.0, 0.0, 1.0]])
    return CameraIntrinsics("pinhole5", K, np.asarray(theta[4:]), SIZE)


def test_spread_is_the_covariance_carried_through_the_comparisons():
    # independent of comparison_spread's route (a numerical Jacobian, a covariance root,
    # the rotation projected out linearly): move the intrinsics one sigma either way
    # along each eigenvector of the covariance, run the comparisons themselves (the
    # projection difference refitting its rotation each time) and add the half
    # differences in quadrature. Measured agreement: mapping 6e-7 relative, projection
    # 9e-5 (median), 6e-4 px at worst (of a 2.5 px maximum), where the spread is small
    # (a covariance x1.46 gives 1.21, var_x + var_y averaged instead of summed 0.71)
    cam, cov, _ = _calibrated(0)
    truth = _truth()
    r_max = _Sensor.half_diagonal_mm / PITCH_MM
    _, _, rvec = projection_difference(cam, truth)
    s_map, s_proj = comparison_spread(cam, truth, r_max, cov, rvec)
    theta = np.array([cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2], *cam.dist])
    vals, vecs = np.linalg.eigh(cov)
    var_map, var_proj = 0.0, 0.0
    for lam, v in zip(vals, vecs.T, strict=True):
        step = math.sqrt(max(lam, 0.0)) * v
        up, down = _model(theta + step), _model(theta - step)
        d_map = distortion_mapping_difference(up, truth, r_max)[2]
        d_map = d_map - distortion_mapping_difference(down, truth, r_max)[2]
        d_proj = projection_difference(up, truth)[1] - projection_difference(down, truth)[1]
        var_map = var_map + (d_map / 2) ** 2
        var_proj = var_proj + np.sum((d_proj / 2) ** 2, axis=1)
    assert s_map == pytest.approx(np.sqrt(var_map), rel=2e-3)
    ref = np.sqrt(var_proj)
    assert s_proj == pytest.approx(ref, rel=2e-3, abs=2e-3 * ref.max())
    # the spreads are those of a focal length fixed to ~0.2 %: about 1-2 px at the corner
    assert 0.5 < s_map[-1] < 5 and 0.5 < s_proj.max() < 5


@pytest.mark.slow
def test_predicted_spread_matches_the_scatter_over_noise_seeds():
    # end to end, calibrations and their covariances over 20 seeds: a coarse check
    # (the RMS of 20 z values is 1 within 0.16, so a covariance x1.46 moves it by only
    # 1.2 standard errors). The sharp checks are its two halves: the covariance against
    # the scatter of 100 fits (tests/calibrate/test_covariance.py) and its propagation
    # through the comparisons (above)
    truth = _truth()
    z = np.array([_z(s, truth) for s in range(N_SEEDS)])
    z_map = float(np.sqrt(np.mean(z[:, 0] ** 2)))
    # |d| / sqrt(var_x + var_y) has mean square 1 whatever the 2 x 2 covariance
    z_proj = float(np.sqrt(np.mean(z[:, 1] ** 2)))
    assert Z_WINDOW[0] < z_map < Z_WINDOW[1], z[:, 0]
    assert Z_WINDOW[0] < z_proj < Z_WINDOW[1], z[:, 1]


def _by_name(comps):
    return {c.name: c for c in comps}


def test_a_claimed_model_holds_to_the_tolerances_alone():
    cam, _, _ = _calibrated(0)
    tol = {k: v[0] for k, v in DEFAULT_TOLERANCES.items()}
    comps = _by_name(_model_comparisons(cam, _truth(), _Sensor(), tol, None, None)[0])
    for name in ("distortion_mapping_max", "distortion_mapping_rms"):
        assert comps[name].tolerance == tol[f"{name}_px"]
        assert comps[name].noise_sigma is None


def test_noise_limited_comparisons_are_inconclusive_and_a_real_error_still_fails():
    cam, cov, std = _calibrated(0)
    truth = _truth()
    tol = {k: v[0] for k, v in DEFAULT_TOLERANCES.items()}
    comps = _by_name(_model_comparisons(cam, truth, _Sensor(), tol, std, cov)[0])
    rms = comps["distortion_mapping_rms"]
    # these views fix the focal length to about 0.2 %: ~1 px at the sensor corner
    assert rms.noise_sigma > tol["distortion_mapping_rms_px"] / 3
    # the tolerance stays as asked; the verdict says the views cannot tell
    assert rms.tolerance == tol["distortion_mapping_rms_px"]
    assert rms.verdict == "inconclusive" and not rms.passed
    assert f"σ {rms.noise_sigma:.3g} px" in rms.detail  # the reason names the spread
    assert not [c.name for c in comps.values() if c.verdict == "fail"]
    # a model whose focal length is 6 sigma off (and more than the tolerance) fails
    off = cam.K.copy()
    off[0, 0] *= 1 + 6 * std["fx"] / cam.K[0, 0]
    off[1, 1] *= 1 + 6 * std["fy"] / cam.K[1, 1]
    bad = CameraIntrinsics("pinhole5", off, cam.dist, SIZE)
    comps = _by_name(_model_comparisons(bad, truth, _Sensor(), tol, std, cov)[0])
    assert comps["focal_length_fx"].verdict == "fail"
    assert comps["distortion_mapping_max"].verdict != "pass"
    assert comps["projection_difference_rms"].verdict != "pass"
