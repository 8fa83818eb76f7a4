"""Iterative outlier rejection by the estimated noise (mrcal's thresholds)."""

from __future__ import annotations

import functools
import json
from dataclasses import replace

import numpy as np
import pytest

from camval.calibrate.robust import (
    REJECT_SIGMA,
    TRIGGER_SIGMA,
    calibrate_once,
    calibrate_robust,
    reject_outlier_corners,
)
from camval.cli import main
from tests.calibrate.test_board_deformation import BOARD, NOISE_PX, SIZE, WARP_MM, warped_set
from tests.conftest import REAL_CAPTURES

TRUE = {"fx": 2600.0, "fy": 2600.0, "cx": 640.2, "cy": 479.6}
OUTLIER_FRACTION = 0.02
OUTLIER_PX = 5.0


def planted(warp_mm=None, seed=0):
    """A set with 2 % of its corners moved 5 px in seeded directions; their (view, id)s."""
    dets = warped_set(warp_mm, seed=seed)
    rng = np.random.default_rng(1000 + seed)
    n_all = sum(len(d.ids) for d in dets)
    picks = rng.choice(n_all, size=round(OUTLIER_FRACTION * n_all), replace=False)
    where = set()
    dets = [replace(d, corners_px=d.corners_px.copy()) for d in dets]
    for flat in picks:
        k, i = divmod(int(flat), len(BOARD.corners_mm))
        angle = rng.uniform(0, 2 * np.pi)
        dets[k].corners_px[i] += OUTLIER_PX * np.array([np.cos(angle), np.sin(angle)])
        where.add((k, i))
    return dets, where


def rejected_set(result):
    return {(k, i) for k, v in enumerate(result.views) for i in v.dropped_corners}


@functools.cache
def opencv_case():
    dets, where = planted()
    return dets, where, calibrate_robust(dets, BOARD.corners_mm, SIZE, reject_outliers=True)


def test_every_planted_outlier_rejected_few_others():
    _, where, r = opencv_case()
    got = rejected_set(r)
    assert where <= got, sorted(where - got)
    assert len(got - where) <= 2, sorted(got - where)
    rej = r.outlier_rejection
    assert rej is not None and rej.converged
    assert rej.rejected == len(got) and rej.corners == 12 * 54
    assert (rej.reject_sigma, rej.trigger_sigma) == (REJECT_SIGMA, TRIGGER_SIGMA) == (4.0, 5.0)
    # sigma is the noise's once the outliers are out (less the fitted degrees of freedom)
    assert rej.sigma_px == pytest.approx(NOISE_PX, rel=0.1)
    assert any(n.startswith("outlier rejection:") for n in r.notes)


def test_intrinsics_back_within_3_sigma():
    dets, _, r = opencv_case()
    for name, truth in TRUE.items():
        assert abs(getattr(r, name) - truth) < 3 * r.std[name], name
    # while the plain solve over the planted set is pulled off and fits at 5x the noise
    plain = calibrate_once(dets, BOARD.corners_mm, SIZE)
    assert plain.rms_px > 3 * r.rms_px
    assert r.rms_px == pytest.approx(np.sqrt(2) * NOISE_PX, rel=0.1)


def test_clean_set_loses_nothing():
    dets = warped_set(None, seed=3)
    r = calibrate_robust(dets, BOARD.corners_mm, SIZE, reject_outliers=True)
    assert r.outlier_rejection.rejected == 0 and r.outlier_rejection.iterations == 0
    assert rejected_set(r) == set()
    assert r.as_dict()["outlier_rejection"]["rejected"] == 0


def test_default_behaviour_unchanged():
    dets, _ = planted()
    r = calibrate_robust(dets, BOARD.corners_mm, SIZE)
    assert r.outlier_rejection is None
    assert "outlier_rejection" not in r.as_dict()


def test_pass_limit_is_reported():
    dets, _ = planted()

    def solve(d):
        return calibrate_once(d, BOARD.corners_mm, SIZE)

    first = solve(dets)
    r, _, dropped, rej, notes = reject_outlier_corners(
        first, dets, BOARD.corners_mm, solve, max_passes=0
    )
    assert r is first and dropped == {} and rej.rejected == 0
    assert not rej.converged and "stopped at the limit of 0" in notes[-1]


def test_torch_with_board_deformation_and_outliers():
    dets, where = planted(WARP_MM, seed=1)
    r = calibrate_robust(
        dets, BOARD.corners_mm, SIZE, solver="torch", board_deformation=True, reject_outliers=True
    )
    got = rejected_set(r)
    assert where <= got and len(got - where) <= 2, (sorted(where - got), sorted(got - where))
    for est, sd, truth in zip(r.board_warp_mm, r.board_warp_std_mm, WARP_MM, strict=True):
        assert abs(est - truth) < 3 * sd, (est, truth, sd)
    for name, truth in TRUE.items():
        assert abs(getattr(r, name) - truth) < 3 * r.std[name], name


def test_cli_reject_outliers_on_a_real_set(tmp_path, capsys):
    target = tmp_path / "lifecam_10x10.toml"
    target.write_text(
        'schema = "camval.target/1"\nkind = "checkerboard"\n'
        "inner_corners = [10, 10]\nsquare_size_mm = 25.4\n"
    )
    images = sorted(str(p) for p in (REAL_CAPTURES / "lifecam-checkerboard-640x480").glob("*.png"))
    out = tmp_path / "out"
    args = ["calibrate", *images, "--target", str(target), "--reject-outliers", "--json"]
    code = main([*args, "-o", str(out)])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    rej = doc["outlier_rejection"]
    assert rej["reject_sigma"] == 4.0 and rej["trigger_sigma"] == 5.0 and rej["converged"]
    assert 0 < rej["rejected"] < 0.05 * rej["corners"]
    assert sum(len(v["dropped_corners"]) for v in doc["views"]) == rej["rejected"]
    assert "board_deformation" not in doc
    assert json.loads((out / "calibration.json").read_text())["outlier_rejection"] == rej
