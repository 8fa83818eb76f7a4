"""The double sphere, EUCM and splined models: projection, calibration and export.

Held against what does not share their code: OpenCV's Mei model (which both unified
models reduce to), their own closed-form inverses, autograd against finite
differences, and mrcal projecting the splined model camval exports.
"""

from __future__ import annotations

import functools
import json

import cv2
import numpy as np
import pytest

from camval.calibrate.central_models import (
    project_central,
    project_central_torch,
    splined_model_name,
    unproject_central,
)
from camval.calibrate.crossval import cross_validate
from camval.calibrate.opencv import CalibrationError, CameraIntrinsics, project_points
from camval.calibrate.torch_solver import calibrate_torch
from camval.calibrate.uncertainty import view_jacobian
from camval.cli import main
from camval.detect.checkerboard import Detection
from camval.models.camera_export import export_camera, read_camera
from tests.calibrate.test_opencv import BOARD, SIZE, fisheye_poses
from tests.conftest import system_mrcal

K = np.array([[330.0, 0.0, 639.5], [0.0, 332.0, 479.5], [0.0, 0.0, 1.0]])
TRUTH = {"ds": np.array([-0.25, 0.58]), "eucm": np.array([0.62, 1.1])}


def _rays(n=600, max_field_rad=1.65, seed=0):
    rng = np.random.default_rng(seed)
    th, ph = rng.uniform(0.0, max_field_rad, n), rng.uniform(0.0, 2 * np.pi, n)
    unit = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1)
    return unit * rng.uniform(0.5, 3.0, (n, 1))


def _mei(points, K_mei, xi):
    out, _ = cv2.omnidir.projectPoints(
        points.reshape(1, -1, 3), np.zeros((1, 3)), np.zeros((1, 3)), K_mei, xi, np.zeros(4)
    )
    return out.reshape(-1, 2)


def test_double_sphere_with_alpha_zero_is_meis_model():
    p = _rays()
    for xi in (0.3, 0.8, 1.2):
        got = project_central("ds", p, K, np.array([xi, 0.0]))
        ok = np.isfinite(got[:, 0])
        assert ok.mean() > 0.9
        assert np.max(np.abs(got[ok] - _mei(p[ok], K, xi))) < 1e-9


def test_eucm_with_beta_one_is_meis_model_scaled():
    # f x / (α d + (1 - α) z) = (f / (1 - α)) x / (z + ξ d) with ξ = α / (1 - α)
    p = _rays()
    for alpha in (0.3, 0.5, 0.62):
        K_mei = K.copy()
        K_mei[:2, :2] /= 1.0 - alpha
        got = project_central("eucm", p, K, np.array([alpha, 1.0]))
        ok = np.isfinite(got[:, 0])
        assert np.max(np.abs(got[ok] - _mei(p[ok], K_mei, alpha / (1 - alpha)))) < 1e-9


@pytest.mark.parametrize("model", ["ds", "eucm"])
def test_unprojection_inverts_projection_past_90_degrees(model):
    p = _rays()
    uv = project_central(model, p, K, TRUTH[model])
    ok = np.isfinite(uv[:, 0])
    assert ok.all()  # these parameters image the whole 94.5° half-field
    back = unproject_central(model, uv, K, TRUTH[model])
    unit = p / np.linalg.norm(p, axis=1, keepdims=True)
    assert np.max(np.linalg.norm(back - unit, axis=1)) < 1e-12


def test_points_outside_the_valid_region_are_nan_not_garbage():
    # EUCM α = 0.7: valid only where z > -(1 - α)/α ρ; the antipode is not
    behind = np.array([[0.0, 0.0, -1.0], [0.3, 0.0, -1.0], [0.0, 0.0, 1.0]])
    uv = project_central("eucm", behind, K, np.array([0.7, 1.0]))
    assert np.all(np.isnan(uv[:2])) and np.all(np.isfinite(uv[2]))
    # and a pixel beyond the model's image circle unprojects to NaN
    far = np.array([[639.5 + 10 * 330.0, 479.5]])
    assert np.all(np.isnan(unproject_central("eucm", far, K, np.array([0.7, 1.0]))))


@pytest.mark.parametrize("model", ["ds", "eucm"])
def test_torch_projection_and_jacobian_match_numpy_and_finite_differences(model):
    import torch

    p = _rays(50)
    intr = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], TRUTH[model]])
    got = project_central_torch(model, torch.as_tensor(p), torch.as_tensor(intr)).numpy()
    assert np.max(np.abs(got - project_central(model, p, K, TRUTH[model]))) < 1e-9
    rvec, tvec = np.array([0.1, -0.2, 0.05]), np.array([10.0, -20.0, 300.0])
    jac = view_jacobian(model, BOARD.corners_mm, K, TRUTH[model], rvec, tvec)
    for j, h in enumerate([1e-4, 1e-4, 1e-4, 1e-4, 1e-7, 1e-7]):
        Kp, Km, dp, dm = K.copy(), K.copy(), TRUTH[model].copy(), TRUTH[model].copy()
        if j < 4:
            idx = [(0, 0), (1, 1), (0, 2), (1, 2)][j]
            Kp[idx] += h
            Km[idx] -= h
        else:
            dp[j - 4] += h
            dm[j - 4] -= h
        fd = (
            project_points(model, BOARD.corners_mm, rvec, tvec, Kp, dp)
            - project_points(model, BOARD.corners_mm, rvec, tvec, Km, dm)
        ) / (2 * h)
        assert np.max(np.abs(jac.intrinsics[:, j] - fd.ravel())) < 1e-4 * (1 + np.abs(fd).max()), j


def _views(model, dist, seed=0, noise_px=0.1):
    rng = np.random.default_rng(seed)
    dets = []
    for k, pose in enumerate(fisheye_poses()):
        rvec, _ = cv2.Rodrigues(pose.R)
        px = project_points(model, BOARD.corners_mm, rvec, pose.t_mm, K, dist)
        px = px + rng.normal(0.0, noise_px, px.shape)
        dets.append(Detection(f"v{k}", True, px, np.arange(len(px)), None, SIZE))
    return dets


@pytest.mark.parametrize("model", ["ds", "eucm"])
def test_calibration_recovers_the_model_within_its_sigma(model):
    # the scan start matters: from Zhang's pinhole start (fx 96 px for 330) the joint
    # EUCM solve of half these views ended at 0.61 px RMS
    result = calibrate_torch(
        _views(model, TRUTH[model]), BOARD.corners_mm, SIZE, camera_model=model
    )
    assert result.solver == "torch" and result.camera_model == model
    assert 0.12 < result.rms_px < 0.15  # 0.1 px per axis
    got = [result.fx, result.fy, result.cx, result.cy, *result.dist]
    names = ["fx", "fy", "cx", "cy", *(("xi", "alpha") if model == "ds" else ("alpha", "beta"))]
    true = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *TRUTH[model]]
    z = [(g - t) / result.std[n] for g, t, n in zip(got, true, names, strict=True)]
    assert np.max(np.abs(z)) < 4.0, dict(zip(names, z, strict=True))


def test_the_halves_of_a_right_eucm_model_agree():
    dets = _views("eucm", TRUTH["eucm"])
    cv = cross_validate(dets, BOARD.corners_mm, SIZE, camera_model="eucm", solver="torch")
    assert cv.verdict == "pass" and cv.ratio < 1.5


def test_opencv_refuses_the_models_it_lacks():
    from camval.calibrate.opencv import calibrate_opencv

    with pytest.raises(CalibrationError, match="use the torch solver"):
        calibrate_opencv(_views("ds", TRUTH["ds"]), BOARD.corners_mm, SIZE, camera_model="ds")


@pytest.mark.parametrize("model", ["ds", "eucm"])
def test_kalibr_export_reads_back_in_kalibrs_order(tmp_path, model):
    cam = CameraIntrinsics(model, K, TRUTH[model], SIZE)
    written = export_camera(cam, SIZE, "kalibr", tmp_path / "camchain.yaml")
    text = (tmp_path / "camchain.yaml").read_text()
    # Kalibr's wiki: ds [xi alpha fu fv pu pv], eucm [alpha beta fu fv pu pv]
    a, b = TRUTH[model]
    assert f"camera_model: {model}" in text and "distortion_model: none" in text
    assert f"intrinsics: [{float(a)!r}, {float(b)!r}, 330.0, 332.0, 639.5, 479.5]" in text
    back = read_camera(tmp_path / "camchain.yaml").camera
    assert written.native_model == f"{model}-none" and back.camera_model == model
    assert np.array_equal(back.K, K) and np.array_equal(back.dist, TRUTH[model])


def test_a_splined_model_exported_projects_in_mrcal_as_in_camval(tmp_path):
    name = splined_model_name(3, 10, 8, 120.0)
    rng = np.random.default_rng(3)
    values = rng.uniform(-0.02, 0.02, 2 * 10 * 8)
    cam = CameraIntrinsics(name, K, values, SIZE)
    export_camera(cam, SIZE, "mrcal", tmp_path / "cal.cameramodel")
    p = _rays(200, max_field_rad=1.0)
    ours = project_points(name, p, np.zeros(3), np.zeros(3), K, values)
    out = system_mrcal(
        "import mrcal, json, numpy as np\n"
        f"m = mrcal.cameramodel({str(tmp_path / 'cal.cameramodel')!r})\n"
        f"p = np.array(json.loads({json.dumps(p.tolist())!r}))\n"
        "print(json.dumps(mrcal.project(p, *m.intrinsics()).tolist()))\n"
    )
    assert np.max(np.abs(np.array(json.loads(out)) - ours)) < 1e-9
    back = read_camera(tmp_path / "cal.cameramodel").camera
    assert back.camera_model == name and np.array_equal(back.dist, values)


@functools.cache
def _splined_fit():
    """The EUCM camera's views calibrated with a 7 x 6 splined model (shared)."""
    dets = _views("eucm", TRUTH["eucm"])
    name = splined_model_name(3, 7, 6, 118.0)
    return dets, name, calibrate_torch(dets, BOARD.corners_mm, SIZE, camera_model=name)


def test_a_splined_calibration_follows_a_fisheye_to_its_noise():
    _, name, result = _splined_fit()
    # 0.1 px per axis; 84 spline values and 4 intrinsics over 810 corners
    assert 0.12 < result.rms_px < 0.14
    # the fit images every board, at its solved pose, where the noise-free truth does
    # (the principal point alone is not fixed: the spline can take it up)
    err = []
    for k, pose in enumerate(fisheye_poses()):
        rvec, _ = cv2.Rodrigues(pose.R)
        truth = project_points("eucm", BOARD.corners_mm, rvec, pose.t_mm, K, TRUTH["eucm"])
        fit = project_points(
            name, BOARD.corners_mm, result.rvecs[k], result.tvecs[k], result.K, result.dist
        )
        err.append(fit - truth)
    rms = float(np.sqrt(np.mean(np.sum(np.concatenate(err) ** 2, axis=1))))
    assert rms < 0.06, rms


def test_cli_calibrates_ds_from_corners_and_refuses_opencv_for_it(tmp_path, capsys):
    from camval.detect.corner_files import write_detections

    path = write_detections(tmp_path / "d.json", _views("ds", TRUTH["ds"]), BOARD, SIZE)
    out = tmp_path / "cal"
    base = ["calibrate", "--corners", str(path), "--target", BOARD.name, "--camera-model", "ds"]
    assert main([*base, "--solver", "opencv", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "fitted by camval's torch solver" in err and "Traceback" not in err
    assert not out.exists()
    assert main([*base, "--export", "kalibr", "-o", str(out)]) == 0
    doc = json.loads((out / "calibration.json").read_text())
    assert doc["camera_model"] == "ds" and doc["solver"] == "torch"
    assert set(doc["std"]) == {"fx", "fy", "cx", "cy", "xi", "alpha"}
    assert read_camera(out / "camchain.yaml").camera.camera_model == "ds"
    # camval's own YAML reads back as the same model
    assert read_camera(out / "calibration.yaml").camera.camera_model == "ds"
    # every file written whole through a temporary one, with the user's umask (the
    # temporary files' 0600 once left them unreadable to the user's group)
    import os

    mask = os.umask(0)
    os.umask(mask)
    names = {"calibration.yaml", "calibration.json", "detections.json", "report.html"}
    assert names | {"camchain.yaml"} == {p.name for p in out.iterdir()}
    for p in out.iterdir():
        assert p.stat().st_mode & 0o777 == 0o666 & ~mask, p.name


@pytest.mark.parametrize(
    ("model", "fmt", "name"), [("ds", "kalibr", "c.yaml"), ("splined", "mrcal", "c.cameramodel")]
)
def test_check_model_holds_a_central_models_axis_focal_length_to_the_lens(
    tmp_path, capsys, model, fmt, name
):
    # the double sphere fitted to the fisheye has fx 447.4 px and xi -0.104: on the
    # axis fx / (1 + xi) = 499.4 px, the lens's f_eq 499.6 (fx alone was 10.4 % off)
    path = tmp_path / name
    args = ["lens", "export-camera", "fisheye.10mm", "--format", fmt, "--model", model]
    assert main([*args, "-o", str(path)]) == 0
    capsys.readouterr()
    assert main(["check-model", "fisheye.10mm", "--claimed", str(path), "--pixel-um", "20"]) == 0
    text = capsys.readouterr().out
    line = next(row for row in text.splitlines() if "focal_length_fx" in row)
    assert line.split()[0] == "ok" and float(line.split()[2]) < 0.05, line


def test_the_splined_solve_ends_at_the_minimum_of_its_regularised_cost():
    # the stated cost: the corners' squared residuals plus (0.001 (D / 2) v)² per
    # spline value; at the solution its gradient Jᵀr vanishes against its parts' sizes
    import torch

    from camval.calibrate.torch_solver import (
        _pack_parameters,
        _reprojection_problem,
        spline_ridge_px,
    )

    dets, name, result = _splined_fit()
    obj = [BOARD.corners_mm for _ in dets]
    img = [d.corners_px for d in dets]
    ridge = spline_ridge_px(name, SIZE)
    problem = _reprojection_problem(obj, img, name, len(result.dist), device="cpu", ridge_px=ridge)
    theta = torch.as_tensor(_pack_parameters(result.K, result.dist, result.rvecs, result.tvecs))
    r = problem.residual(theta)
    J = problem.jacobian(theta)
    grad = (J.T @ r).numpy()
    data_part = (J[: problem.m_data].T @ r[: problem.m_data]).numpy()
    values = slice(4, 4 + len(result.dist))
    # the regularisation's share of the gradient is balanced by the data's (measured:
    # the sum within 0.2 % of either part; a solve ignoring the regularisation would
    # leave all of it)
    ridge_part = ridge**2 * result.dist
    assert np.abs(ridge_part).max() > 0.01
    assert np.abs(data_part[values] + ridge_part).max() < 0.01 * np.abs(ridge_part).max()
    assert np.abs(grad[values]).max() < 0.01 * np.abs(ridge_part).max()


@pytest.mark.parametrize("model", ["ds", "eucm"])
def test_the_focal_scan_starts_near_the_cameras_focal_length(model):
    # Zhang's homographies start a fisheye's focal length 3x short (96 px for 330);
    # the scan (steps of 12 %) takes the stereographic mapping that best fits the
    # whole field, which sits below the axis focal on a wider mapping (measured:
    # EUCM 283 px, 14 % below 330)
    from camval.calibrate.central_models import axis_focal_px
    from camval.calibrate.torch_solver import central_start

    dets = _views(model, TRUTH[model])
    obj = [BOARD.corners_mm for _ in dets]
    K0, rvecs, tvecs = central_start(model, obj, [d.corners_px for d in dets], SIZE)
    (f_axis, _), _ = axis_focal_px(model, K, TRUTH[model])
    assert abs(K0[0, 0] / f_axis - 1) < 0.2, (K0[0, 0], f_axis)
    assert len(rvecs) == len(tvecs) == len(dets)
