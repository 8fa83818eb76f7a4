"""Cross-validation as a checked prediction: measured against predicted, and its verdict."""

from __future__ import annotations

import functools
import json
import math
import warnings

import numpy as np
import pytest
from scipy.stats import chi2

from camval.calibrate import crossval
from camval.calibrate.corner_errors import (
    CornerErrorModel,
    estimate_corner_error_model,
    field_intrinsic_covariance,
)
from camval.calibrate.crossval import cross_validate, ratio_tail_probability
from camval.calibrate.misfit import residual_checks
from camval.calibrate.opencv import CalibrationError, corners_used
from camval.calibrate.robust import calibrate_robust
from tests.calibrate import crossval_sets as cs

# Over seeds, the ratio (measured / predicted RMS inside the boards' coverage) of a
# right model has an RMS near 1; one split's ratio is close to |z| of one normal
# (the difference lies along about 1.2 directions of the intrinsics), so its median
# is near 0.67 and it passes 1.5 in up to 13 % of splits. Its p-value (how often a
# right model gives a ratio that large) is then uniform: mean 0.5, standard error
# 0.059 over 24 seeds.
SEEDS = range(24)
RATIO_RMS_WINDOW = (0.7, 1.5)
MEAN_P_WINDOW = (0.35, 0.65)


@functools.cache
def right_model_runs(family: str, seeds: range = SEEDS):
    return tuple(
        cross_validate(
            cs.right_model(family, s), cs.BOARD.corners_mm, cs.SIZE, seed=s, camera_model=family
        )
        for s in seeds
    )


def ratio_rms(runs) -> float:
    return float(np.sqrt(np.mean([r.ratio**2 for r in runs])))


@pytest.mark.slow
@pytest.mark.parametrize("family", ["pinhole5", "fisheye"])
def test_a_right_model_differs_as_its_covariances_predict(family):
    # measured over seeds 0-23, 14 views, 0.2 px noise (inside the coverage):
    # pinhole5 ratio RMS 0.82, median 0.63, 5-95 % 0.24-1.36, mean p 0.54, 24 pass;
    # fisheye RMS 0.87, median 0.71, 5-95 % 0.36-1.61, mean p 0.51, 22 pass and
    # 2 inconclusive (ratios 1.66 and 1.75, which a right model gives in 9 and 7 %
    # of splits: a verdict of ratio > 1.5 alone would fail them)
    runs = right_model_runs(family)
    assert RATIO_RMS_WINDOW[0] < ratio_rms(runs) < RATIO_RMS_WINDOW[1], ratio_rms(runs)
    mean_p = np.mean([r.p_value for r in runs])
    assert MEAN_P_WINDOW[0] < mean_p < MEAN_P_WINDOW[1], mean_p
    verdicts = [r.verdict for r in runs]
    assert verdicts.count("fail") == 0 and verdicts.count("pass") >= 20, verdicts
    # a covariance 4x too small (σ halved; measured): RMS 1.64 and 1.74, mean p 0.26
    # and 0.20, 3 fails each: every one of these three checks fails
    for r in runs:
        assert r.covered_rms_px <= r.rms_px * 1.5 and r.corner_errors == "independent"
        assert r.ratio == pytest.approx(r.covered_rms_px / r.covered_predicted_rms_px)


def test_a_model_that_cannot_follow_the_lens_fails_and_says_why():
    # a fisheye imaged out to 70° of field, calibrated as pinhole5: measured ratio
    # 2.9-8.1 over seeds 0-5 (median 4.5), all fail, 26-40 % of the residual
    # variance radial (noise alone: 0.5 %); over seeds 0-11 1.9-8.1, 11 fail and
    # one inconclusive (1.92, p 0.04). The same views calibrated as fisheye: seed
    # 0 ratio 0.55; seeds 0-7 6 pass, 2 inconclusive
    runs = [
        cross_validate(cs.wrong_model(s), cs.BOARD.corners_mm, cs.SIZE, seed=s) for s in range(6)
    ]
    ratios = np.array([r.ratio for r in runs])
    assert np.median(ratios) > 1.5 and ratio_rms(runs) > 2.5, ratios
    fails = [r for r in runs if r.verdict == "fail"]
    assert len(fails) >= 5, [r.verdict for r in runs]
    for r in fails:
        assert r.p_value < crossval.FAIL_PROBABILITY
        assert r.residual_checks.ranked()[0].name == "too few parameters"
        assert r.detail.startswith("the model or the data does not hold")
        assert "1. too few parameters (" in r.detail and "% of the residual variance" in r.detail
    right = cross_validate(
        cs.wrong_model(0), cs.BOARD.corners_mm, cs.SIZE, seed=0, camera_model="fisheye"
    )
    assert right.verdict == "pass" and right.ratio < 1.5


@pytest.mark.parametrize(
    ("make", "cause"),
    [
        (cs.wrong_model, "too few parameters"),
        (cs.bent_board, "board not flat"),
        (cs.heavy_tails, "outliers"),
        (cs.noisy_views, "views disagree"),
        (functools.partial(cs.right_model, "pinhole5"), None),
        (functools.partial(cs.with_errors, errors=cs.VIEW_FIELD), None),
    ],
    ids=["wrong-model", "bent-board", "heavy-tails", "noisy-views", "right-model", "field"],
)
def test_the_residual_checks_rank_a_planted_cause_first(make, cause):
    # measured, seeds 0-2: wrong model radial 41-47 % (noise 0.5 %); a 0.6 mm sag
    # leaves a paraboloid explaining 10-12 % (noise 0.2 %); 10 % of corners 0.6 px
    # off: RMS / 1.4826 MAD 1.83-1.92; three views of 14 at 0.4 px among 0.15 px:
    # the largest per-view RMS 2.6-2.8x the median. Right models, and corner errors
    # that are fields (which residuals cannot see): nothing seen (radial at most
    # 0.4 %, paraboloid 0.2 %, tails 0.99-1.05, views 1.08-1.22)
    for seed in range(2):
        dets = make(seed)
        fit = calibrate_robust(dets, cs.BOARD.corners_mm, cs.SIZE)
        checks = residual_checks([(fit, dets)], cs.BOARD.corners_mm)
        seen = [c.name for c in checks.ranked()]
        assert (seen[:1] == [cause]) if cause else seen == [], (seed, seen, checks)
        assert checks.corners == sum(len(d.ids) for d in corners_used(dets, fit) if d is not None)


@functools.cache
def field_runs():
    out = []
    for s in range(10):
        dets = cs.with_errors(s, cs.VIEW_FIELD)
        out.append(
            tuple(
                cross_validate(dets, cs.BOARD.corners_mm, cs.SIZE, seed=s, corner_errors=ce)
                for ce in ("independent", cs.VIEW_FIELD)
            )
        )
    return out


@pytest.mark.slow
def test_corner_errors_that_are_fields_are_counted_by_their_model():
    # 0.1 px noise plus a 0.15 px field over each view (200 px long), seeds 0-9:
    # with σ from the residuals the halves differ 2.08x the prediction (ratio RMS;
    # median 1.45, 4 fail); the error model's prediction gives 1.13 (median 0.78,
    # 7 pass, 3 inconclusive, none fail)
    independent, field = zip(*field_runs(), strict=True)
    assert ratio_rms(independent) > 1.5, ratio_rms(independent)
    assert RATIO_RMS_WINDOW[0] < ratio_rms(field) < RATIO_RMS_WINDOW[1], ratio_rms(field)
    assert all(f.corner_errors == "field" and f.verdict != "fail" for f in field)
    # the measured differences are the same; only the prediction changed
    for a, b in zip(independent, field, strict=True):
        assert a.covered_rms_px == b.covered_rms_px and a.views_a == b.views_a


def test_the_field_prediction_is_each_halfs_field_covariance_and_their_correlation():
    # the joint covariance's blocks: each half's field_intrinsic_covariance (1e-10),
    # and between the halves zero without a shared field, not zero with one
    dets = cs.with_errors(0, cs.VIEW_FIELD)
    used = [d for d in dets if d.found]
    halves = crossval._calibrate_halves(
        dets,
        used,
        cs.BOARD.corners_mm,
        cs.SIZE,
        camera_model="pinhole5",
        solver="opencv",
        device="cpu",
        seed=0,
    )
    shared = CornerErrorModel(0.1, 0.15, 200.0, 0.05, 400.0)
    for model in (cs.VIEW_FIELD, shared):
        joint = crossval._field_joint_covariance(halves, cs.BOARD.corners_mm, model)
        p = len(joint) // 2
        for k, (fit, hdets, _) in enumerate(halves):
            u = [d for d in corners_used(hdets, fit) if d is not None]
            own = field_intrinsic_covariance(
                "pinhole5",
                [cs.BOARD.corners_mm[d.ids] for d in u],
                [d.corners_px for d in u],
                fit.K,
                fit.dist,
                fit.rvecs,
                fit.tvecs,
                None,
                model,
            )
            block = joint[k * p : (k + 1) * p, k * p : (k + 1) * p]
            sd = np.sqrt(np.diag(own))
            assert np.abs((block - own) / np.outer(sd, sd)).max() < 1e-10
        cross = joint[:p, p:] / np.sqrt(np.outer(np.diag(joint)[:p], np.diag(joint)[p:]))
        if model.shared_px == 0:
            assert np.abs(cross).max() < 1e-12
        else:
            assert np.abs(cross).max() > 0.05


def test_the_ratio_tail_is_the_chi_square_tail_where_the_weights_are_equal():
    for k in (1, 2, 5):
        for r in (0.3, 1.0, 1.5, 2.5):
            assert ratio_tail_probability(np.ones(k), r) == pytest.approx(
                chi2.sf(k * r * r, k), rel=1e-6, abs=1e-9
            )
    # unequal weights, against 400000 draws (standard error at most 8e-4)
    w = np.array([1.0, 0.3, 0.05, 0.01, 1e-15])
    draws = np.random.default_rng(0).normal(size=(400_000, len(w))) ** 2 @ w / w.sum()
    for r in (0.5, 1.5, 2.5):
        assert ratio_tail_probability(w, r) == pytest.approx(np.mean(draws >= r * r), abs=3e-3)
    # far in the tail the bound, without the oscillating integrals' warnings: at
    # least the one-direction tail, at most 1e-9
    for r in (8.0, 20.0, 60.0):
        p = ratio_tail_probability(w, r)
        assert chi2.sf(r * r / w[0] * w.sum(), 1) <= p <= 1e-9


def test_where_the_integrals_do_not_converge_draws_count_the_tail(monkeypatch):
    from scipy.integrate import IntegrationWarning

    def fails(w, b):
        warnings.warn("did not converge", IntegrationWarning, stacklevel=1)

    monkeypatch.setattr(crossval, "_imhof", fails)
    for k, r in ((1, 1.5), (3, 1.2), (5, 2.0)):
        assert ratio_tail_probability(np.ones(k), r) == pytest.approx(
            chi2.sf(k * r * r, k), abs=3e-3
        )


def _comparison(rms, predicted, weights):
    spread = np.diag(np.sqrt(weights))
    return crossval._Comparison(rms, rms, predicted, spread, np.zeros(3))


def test_the_verdict_rule():
    checks = residual_checks(
        [(calibrate_robust(d := cs.right_model("pinhole5", 0), cs.BOARD.corners_mm, cs.SIZE), d)],
        cs.BOARD.corners_mm,
    )
    judge = crossval._judge
    # one dominant direction: ratio 1.4 passes, 1.8 is a right model's in 7 % of
    # splits (inconclusive), 3.0 in 0.3 % (fails)
    one = np.array([1.0, 1e-3])
    assert judge(_comparison(1.4, 1.0, one), 500, checks, "independent")[2] == "pass"
    ratio, p, verdict, detail = judge(_comparison(1.8, 1.0, one), 500, checks, "independent")
    assert verdict == "inconclusive" and 0.05 < p < 0.1 and "one split cannot tell" in detail
    assert "the residuals point to" not in detail
    # an inconclusive ratio still names what the residuals point to
    bent = cs.wrong_model(0)
    suspect = residual_checks(
        [(calibrate_robust(bent, cs.BOARD.corners_mm, cs.SIZE), bent)], cs.BOARD.corners_mm
    )
    detail = judge(_comparison(1.8, 1.0, one), 500, suspect, "independent")[3]
    assert "If it does not hold, the residuals point to: too few parameters (" in detail
    ratio, p, verdict, detail = judge(_comparison(3.0, 1.0, one), 500, checks, "independent")
    assert verdict == "fail" and p < 0.01 and ratio == 3.0
    assert "No residual check points to a cause" in detail and "Not seen: too few" in detail
    assert "correlated over the image" in detail
    field = judge(_comparison(3.0, 1.0, one), 500, checks, cs.VIEW_FIELD)[3]
    assert "correlated over the image" not in field
    # many equal directions: 1.8 is beyond a right model's 1 %
    assert judge(_comparison(1.8, 1.0, np.ones(16)), 500, checks, "independent")[2] == "fail"
    # "field" alone names no model: refused before any work
    with pytest.raises(CalibrationError, match="give 'independent' or a CornerErrorModel"):
        cross_validate(d, cs.BOARD.corners_mm, cs.SIZE, corner_errors="field")
    # no prediction, too little coverage
    for comp, n in ((_comparison(1.0, math.nan, one), 500), (_comparison(1.0, 1.0, one), 19)):
        ratio, p, verdict, detail = judge(comp, n, checks, "independent")
        assert (ratio, p, verdict) == (None, None, "inconclusive") and detail


def test_the_json_document_keeps_its_keys_and_adds_the_verdict():
    cv = right_model_runs("pinhole5")[0]
    doc = cv.as_dict()
    old = {
        "rms_px",
        "max_px",
        "predicted_rms_px",
        "covered_rms_px",
        "covered_predicted_rms_px",
        "views_a",
        "views_b",
        "rotation_deg",
    }
    assert old | {
        "ratio",
        "p_value",
        "verdict",
        "detail",
        "residual_checks",
        "corner_errors",
    } == set(doc)
    assert doc["verdict"] == "pass" and doc["ratio"] == cv.ratio
    assert set(doc["residual_checks"]) >= {"radial_fraction", "tail_ratio", "seen"}
    json.dumps(doc, allow_nan=False)
    # a ratio that cannot be computed is null
    assert (
        crossval.CrossValidation(1, 1, 1, math.nan, math.nan, [], [], 0).as_dict()["covered_rms_px"]
        is None
    )


def test_cli_prints_the_verdict_and_exits_0_on_a_failing_cross_validation(tmp_path, capsys):
    # calibrate has no verdicts (exit 0, or 2 for bad input): a failing
    # cross-validation is printed and written, not an exit code. The webcam's
    # halves (seed 3): 13.7 px apart inside the coverage where 0.66 is predicted
    from camval.cli import main
    from tests.conftest import REAL_CAPTURES

    target = tmp_path / "lifecam_10x10.toml"
    target.write_text(
        'schema = "camval.target/1"\nkind = "checkerboard"\n'
        "inner_corners = [10, 10]\nsquare_size_mm = 25.4\n"
    )
    images = sorted((REAL_CAPTURES / "lifecam-checkerboard-640x480").glob("*.png"))
    out = tmp_path / "o"
    args = ["calibrate", *map(str, images), "--target", str(target), "-o", str(out)]
    assert main([*args, "--cross-validate", "--seed", "3"]) == 0
    line = next(
        x
        for x in capsys.readouterr().out.splitlines()
        if x.startswith("cross-validation: measured")
    )
    assert "(ratio " in line and "): FAIL — the model or the data does not hold" in line
    cv = json.loads((out / "calibration.json").read_text())["cross_validation"]
    assert cv["verdict"] == "fail" and cv["ratio"] > 10 and cv["p_value"] < 1e-6
    assert f"ratio {cv['ratio']:.2f}" in line


@pytest.mark.slow
@pytest.mark.parametrize("family", ["pinhole5", "fisheye"])
def test_a_right_model_over_sixty_seeds(family):
    # the default lane's check with 60 seeds (mean p standard error 0.037). Measured:
    # pinhole5 ratio RMS 0.90, median 0.64, 5-95 % 0.25-1.47, mean p 0.51, 57 pass
    # and 3 inconclusive; fisheye RMS 0.97, median 0.69, 5-95 % 0.33-1.87, mean p
    # 0.50, 52 pass and 8 inconclusive (13 %: each would fail on ratio > 1.5 alone)
    runs = right_model_runs(family, range(60))
    assert 0.75 < ratio_rms(runs) < 1.3, ratio_rms(runs)
    mean_p = np.mean([r.p_value for r in runs])
    assert 0.4 < mean_p < 0.6, mean_p
    assert sum(r.verdict == "fail" for r in runs) <= 2


@pytest.mark.slow
def test_detected_corners_on_camval_renders_keep_to_the_prediction_either_way():
    # camval's renders of the double-Gauss (640 x 480, 4 spp), corners detected, the
    # error model measured from their truth: iid 0.13-0.16 px, fields over each view
    # 0.02-0.04 px, shared 0-0.02 px. Measured over these 3 sets x 3 splits: ratio
    # RMS 1.22 independent, 1.17 field (7 and 8 of 9 pass, none fail): the errors are
    # mostly independent here and both predictions hold; the field model's
    # prediction is the larger (by 2-7 %). The shared field moves both halves alike and cancels in
    # their difference, so the 1.6x of the σ on detected corners against truth
    # (docs/calibration.md) is not a 1.6x cross-validation ratio
    independent, field = [], []
    for seed in range(3):
        dets, truth, size = cs.rendered_set(seed)
        errors = [d.corners_px - t for d, t in zip(dets, truth, strict=True)]
        model = estimate_corner_error_model(errors, truth)
        assert model.iid_px > model.view_px
        for split in range(3):
            for ce, out in (("independent", independent), (model, field)):
                out.append(
                    cross_validate(dets, cs.BOARD.corners_mm, size, seed=split, corner_errors=ce)
                )
    for runs in (independent, field):
        assert RATIO_RMS_WINDOW[0] < ratio_rms(runs) < RATIO_RMS_WINDOW[1], ratio_rms(runs)
        assert all(r.verdict != "fail" for r in runs)
    for a, b in zip(independent, field, strict=True):
        assert b.covered_predicted_rms_px > a.covered_predicted_rms_px
        assert b.covered_rms_px == a.covered_rms_px
