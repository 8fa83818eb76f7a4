"""Board deformation (mrcal's calobject_warp) in camval's torch solver."""

from __future__ import annotations

import functools
import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from camval.calibrate.covariance import calibration_covariance
from camval.calibrate.opencv import CalibrationError
from camval.calibrate.projection_uncertainty import projection_uncertainty
from camval.calibrate.robust import calibrate_once, calibrate_robust, corner_residuals_px
from camval.calibrate.torch_solver import board_warp_basis, calibrate_torch, warped_board_mm
from camval.calibrate.uncertainty import WARP_NAMES
from camval.cli import main
from camval.detect.checkerboard import Detection
from camval.targets.definitions import load_target
from camval.targets.poses import generate_poses
from tests.conftest import system_mrcal

BOARD = load_target("checkerboard_9x6_20mm")
SIZE = (1280, 960)
K_TRUE = np.array([[2600.0, 0, 640.2], [0, 2600.0, 479.6], [0, 0, 1]])
DIST5 = np.array([-0.12, 0.05, 0.0003, -0.0002, 0.01])
WARP_MM = (0.8, -0.5)
NOISE_PX = 0.1


def warped_set(warp_mm, *, seed=0, noise_seed=None, n=12, noise=NOISE_PX):
    """Corners of a board bowed by ``warp_mm`` through the true camera, iid noise."""
    poses = generate_poses(
        BOARD, count=n, distance_mm=700, f_eq_mm=52, sensor_size_mm=(25.6, 19.2), seed=seed
    )
    rng = np.random.default_rng(seed if noise_seed is None else noise_seed)
    X = warped_board_mm(BOARD.corners_mm, warp_mm)
    dets = []
    for k, p in enumerate(poses):
        proj, _ = cv2.projectPoints(X, cv2.Rodrigues(p.R)[0], p.t_mm, K_TRUE, DIST5)
        pts = proj.reshape(-1, 2) + rng.normal(0, noise, (len(X), 2))
        dets.append(Detection(f"v{k}", True, pts, np.arange(len(X)), "", SIZE))
    return dets


@functools.cache
def fits():
    """Warped and flat sets, each fitted with and without the deformation term."""
    warped, flat = warped_set(WARP_MM), warped_set(None)
    return {
        "warped": calibrate_torch(warped, BOARD.corners_mm, SIZE, board_deformation=True),
        "warped_flat_model": calibrate_torch(warped, BOARD.corners_mm, SIZE),
        "flat": calibrate_torch(flat, BOARD.corners_mm, SIZE, board_deformation=True),
    }


def test_basis_is_mrcal_parabola():
    b = board_warp_basis(BOARD.corners_mm)
    ix = np.round(BOARD.corners_mm[:, 0] / 20.0)
    iy = np.round(BOARD.corners_mm[:, 1] / 20.0)
    xr, yr = ix / 8, iy / 5  # 9 x 6 corners
    assert np.allclose(b[:, 0], 4 * xr * (1 - xr))
    assert np.allclose(b[:, 1], 4 * yr * (1 - yr))
    assert b[ix == 0, 0] == pytest.approx(0.0) and b[ix == 8, 0] == pytest.approx(0.0)
    moved = warped_board_mm(BOARD.corners_mm, (1.0, 0.0))
    assert np.array_equal(moved[:, :2], BOARD.corners_mm[:, :2])
    assert moved[:, 2].max() == pytest.approx(1.0 - (2 * 4 / 8 - 1) ** 2)


@pytest.mark.skipif(not Path("/usr/bin/python3").exists(), reason="no system python")
def test_basis_matches_mrcal_ref_calibration_object():
    """Against mrcal itself (Debian's python3-mrcal); ``CAMVAL_REQUIRE_MRCAL`` (set by
    ``.ci/run``, which installs it) makes a missing mrcal a failure, not a skip."""
    code = (
        "import mrcal, numpy as np, json; "
        "o = mrcal.ref_calibration_object(9, 6, 20.0, calobject_warp=np.array([0.8, -0.5])); "
        "print(json.dumps(o.reshape(-1, 3).tolist()))"
    )
    stdout = system_mrcal(code)
    theirs = np.array(json.loads(stdout))
    # mrcal's grid is row-major with x fastest, at (i, j) * spacing: camval's board order
    assert np.allclose(theirs, warped_board_mm(BOARD.corners_mm, WARP_MM), atol=1e-12)


def test_warp_recovered_within_3_sigma():
    r = fits()["warped"]
    assert r.board_warp_mm is not None and r.board_warp_std_mm is not None
    for est, sd, truth in zip(r.board_warp_mm, r.board_warp_std_mm, WARP_MM, strict=True):
        # a sane sigma: well under the warp itself, and not vanishing
        assert 1e-3 < sd < 0.05, sd
        assert abs(est - truth) < 3 * sd, (est, truth, sd)
    for name, truth in (("fx", 2600.0), ("fy", 2600.0), ("cx", 640.2), ("cy", 479.6)):
        assert abs(getattr(r, name) - truth) < 3 * r.std[name], name
    # the residuals are the noise: sqrt(2) 0.1 px per corner, less the fitted degrees of freedom
    assert r.rms_px == pytest.approx(np.sqrt(2) * NOISE_PX, rel=0.1)


def test_flat_board_gives_zero_warp():
    r = fits()["flat"]
    for est, sd in zip(r.board_warp_mm, r.board_warp_std_mm, strict=True):
        assert abs(est) < 3 * sd, (est, sd)


def test_flat_model_fits_a_warped_board_worse():
    with_term, without = fits()["warped"], fits()["warped_flat_model"]
    assert without.board_warp_mm is None
    assert without.rms_px > 3 * with_term.rms_px, (without.rms_px, with_term.rms_px)
    # and the flat model's focal length is pulled off beyond its sigma (5.2 sigma here)
    assert abs(without.fx - 2600.0) > 4 * without.std["fx"]


def test_residuals_and_json_carry_the_warp():
    dets = warped_set(WARP_MM)
    r = fits()["warped"]
    res = np.concatenate(
        [e for e in corner_residuals_px(r, dets, BOARD.corners_mm) if e is not None]
    )
    assert np.sqrt(np.mean(np.sum(res**2, axis=1))) == pytest.approx(r.rms_px, rel=1e-9)
    doc = r.as_dict()["board_deformation"]
    assert doc == {
        "x_mm": r.board_warp_mm[0],
        "y_mm": r.board_warp_mm[1],
        "x_std_mm": r.board_warp_std_mm[0],
        "y_std_mm": r.board_warp_std_mm[1],
    }
    assert "board_deformation" not in fits()["warped_flat_model"].as_dict()


def test_covariance_of_a_bowed_solve_is_the_torch_solvers():
    """The OpenCV-Jacobian covariance with the warp's terms (camval.calibrate.covariance)
    against the torch solver's own, from autograd: two codes, one covariance."""
    r = fits()["warped"]
    cov = calibration_covariance(r, warped_set(WARP_MM), BOARD.corners_mm)
    assert cov.names[-2:] == WARP_NAMES and cov.intrinsic_names == tuple(r.std)
    assert cov.warp_std_mm() == pytest.approx(r.board_warp_std_mm, rel=2e-3)
    for name, sd in cov.std().items():
        assert sd == pytest.approx(r.std[name], rel=2e-3), name
    # per unit of noise, the warp's two terms widen fx: they trade off with it
    flat = calibration_covariance(
        replace(r, board_warp_mm=None), warped_set(WARP_MM), BOARD.corners_mm
    )
    assert flat.warp_std_mm() is None
    assert flat.std()["fx"] / flat.sigma_px < cov.std()["fx"] / cov.sigma_px


def test_projection_uncertainty_of_a_bowed_solve_counts_the_warp():
    r = fits()["warped"]
    dets = warped_set(WARP_MM)
    bowed = projection_uncertainty(r, dets, BOARD.corners_mm)
    assert bowed.centre_px is not None and bowed.centre_px > 0


def test_opencv_solver_refuses_board_deformation():
    dets = warped_set(None)
    with pytest.raises(CalibrationError, match="torch solver"):
        calibrate_once(dets, BOARD.corners_mm, SIZE, solver="opencv", board_deformation=True)
    with pytest.raises(CalibrationError, match="torch solver"):
        calibrate_robust(dets, BOARD.corners_mm, SIZE, board_deformation=True)


def test_cli_names_the_flag_and_the_fix(tmp_path, capsys):
    code = main(
        [
            "calibrate",
            str(tmp_path / "none.png"),
            "--target",
            "checkerboard_9x6_20mm",
            "--board-deformation",
            "-o",
            str(tmp_path / "out"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert "--board-deformation needs --solver torch" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_warp_sigma_describes_its_scatter():
    # one pose set, eight fresh noise draws: the warp's z-scores (16 of them) have RMS
    # 1 within about 0.18 when sigma is right; the window is 3 standard errors wide
    z = []
    for draw in range(8):
        dets = warped_set(WARP_MM, noise_seed=100 + draw)
        r = calibrate_torch(dets, BOARD.corners_mm, SIZE, board_deformation=True)
        z += [
            (e - t) / s
            for e, s, t in zip(r.board_warp_mm, r.board_warp_std_mm, WARP_MM, strict=True)
        ]
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.5 < rms < 1.55, (rms, z)


@pytest.mark.slow
def test_cross_validation_with_the_warp_solved_agrees_with_its_prediction():
    """A bowed board's halves: solved with the warp they differ as their covariances
    (with the warp's terms) predict; held flat, the misfit shows (four seeded sets)."""
    from camval.calibrate.crossval import cross_validate

    verdicts = {True: [], False: []}
    for seed in range(4):
        dets = warped_set(WARP_MM, seed=seed, n=16)
        for bowed in (True, False):
            cv = cross_validate(
                dets, BOARD.corners_mm, SIZE, solver="torch", board_deformation=bowed, seed=seed
            )
            verdicts[bowed].append(cv.verdict)
    assert verdicts[True] == ["pass"] * 4, verdicts
    assert verdicts[False].count("fail") >= 2, verdicts
