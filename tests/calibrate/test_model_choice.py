"""``calibrate --camera-model auto``: the cheapest family the photographs require.

The structure test is checked on residuals whose truth is planted: a field every
view shares (a model that cannot follow the lens leaves one) is seen, a field of
each view's own (a detector's error) is not; and the choice on the real LifeCam
set and on a wide fisheye that pinhole5 cannot follow.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from camval.calibrate.model_choice import (
    STRUCTURE_PROBABILITY,
    choose_photo_model,
    residual_structure,
)
from camval.calibrate.robust import calibrate_robust
from camval.cli import main
from tests.calibrate import crossval_sets as cs
from tests.calibrate import zscore_sets as zs
from tests.conftest import REAL_CAPTURES


def _shared_field(dets, amplitude_px):
    """Add the same displacement at each image position to every view's corners.

    Three periods across and two down the image: more than a pose, a focal length
    or a low-order distortion can follow (a smooth field is largely absorbed).
    """
    out = []
    for d in dets:
        u, v = 2 * np.pi * d.corners_px[:, 0] / 1280, 2 * np.pi * d.corners_px[:, 1] / 960
        shift = amplitude_px * np.stack(
            [np.sin(3 * u) * np.sin(2 * v), np.cos(3 * u) * np.sin(2 * v)], 1
        )
        out.append(replace(d, corners_px=d.corners_px + shift))
    return out


def _structure(dets):
    fit = calibrate_robust(dets, cs.BOARD.corners_mm, cs.SIZE)
    return residual_structure(fit, dets, cs.BOARD.corners_mm)


def test_a_field_every_view_shares_is_structure_a_field_of_each_views_own_is_not():
    # iid noise and a per-view field (0.15 px, 200 px long, the detector-like
    # errors of test_zscores): no structure; measured p 0.90 and 0.48
    for dets in (cs.right_model("pinhole5", 0), cs.with_errors(0, cs.VIEW_FIELD)):
        structure, p = _structure(dets)
        assert p >= STRUCTURE_PROBABILITY and structure < 0.05, (structure, p)
    # the same views with a shared field of 0.3 px on top: measured 0.13 px, p 1e-7
    structure, p = _structure(_shared_field(cs.right_model("pinhole5", 0), 0.3))
    assert p < STRUCTURE_PROBABILITY and structure > 0.1, (structure, p)


def test_auto_takes_the_first_family_that_holds():
    # a 70° fisheye (Kannala-Brandt): pinhole5 cannot follow it (its cross-validation
    # fails). The double sphere passes cross-validation and the structure test but
    # leaves residuals 26 % above the noise (0.168 px RMS against 0.134 px): the F
    # test refuses it. EUCM, with 6 parameters, is 0.7 % above (p 0.011): it holds
    # and is taken, before the fisheye family itself
    choice = choose_photo_model(cs.wrong_model(0), cs.BOARD.corners_mm, cs.SIZE)
    rows = {f.name: f for f in choice.table}
    names = ["pinhole_k1", "pinhole_k1k2", "ds", "eucm", "fisheye", "pinhole5", "rational8"]
    assert [f.name for f in choice.table] == [*names, "thinprism12"]
    assert [f.parameters for f in choice.table] == [5, 6, 6, 6, 8, 9, 12, 16]
    ds = rows["ds"]
    assert ds.cross_validation_verdict == "pass" and ds.structure_p_value > 0.1
    assert ds.excess_residual_p_value < 1e-100 and not ds.holds
    assert rows["eucm"].result.solver == "torch" and rows["eucm"].holds
    assert rows["fisheye"].holds
    # the reduced models are pinhole5 with the rest held at zero
    k1k2 = rows["pinhole_k1k2"].result
    assert k1k2.camera_model == "pinhole5" and k1k2.held_zero == ("p1", "p2", "k3")
    assert np.all(k1k2.dist[2:] == 0.0)
    assert rows["pinhole5"].cross_validation_verdict == "fail" and not rows["pinhole5"].holds
    assert choice.chosen == "eucm"
    assert choice.reason.startswith("eucm (6 parameters): the first whose")
    assert choice.reason.endswith("pinhole_k1, pinhole_k1k2, ds did not")
    assert choice.result.camera_model == "eucm"


@pytest.mark.slow  # 75 s: every family, its halves and the page, on 14 real photographs
def test_auto_on_the_real_lifecam_set(tmp_path, capsys):
    images = sorted((REAL_CAPTURES / "lifecam-checkerboard-640x480").glob("*.png"))
    board = tmp_path / "board.toml"
    board.write_text(
        'schema = "camval.target/1"\nkind = "checkerboard"\n'
        "inner_corners = [10, 10]\nsquare_size_mm = 25.4\n"
    )
    out = tmp_path / "cal"
    args = ["calibrate", *map(str, images), "--target", str(board), "--camera-model", "auto"]
    assert main([*args, "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "chosen: thinprism12 (16 parameters)" in text and "fisheye" in text
    doc = json.loads((out / "calibration.json").read_text())
    choice_doc = doc["camera_model_choice"]
    rows = {row["name"]: row for row in choice_doc["table"]}
    # measured: fisheye's halves differ 1.22 px against 0.73 predicted (inconclusive)
    # and its residuals' cells p 0.022; pinhole5's 0.75 against 0.73, p 0.28, but its
    # residuals (0.209 px RMS) are 4.5 % above thinprism12's (0.200 px) over 7 more
    # parameters and about 2800 residuals: more than noise leaves
    assert rows["fisheye"]["cross_validation_verdict"] != "pass"
    assert not rows["fisheye"]["holds"]
    assert rows["pinhole5"]["structure_p_value"] > 0.1
    assert rows["pinhole5"]["excess_residual_p_value"] < 0.01 and not rows["pinhole5"]["holds"]
    assert choice_doc["reason"].endswith("pinhole5, rational8 did not")
    assert choice_doc["chosen"] == doc["camera_model"] == "thinprism12"
    assert set(choice_doc["table"][0]) >= {
        "name",
        "parameters",
        "rms_px",
        "cross_validation_rms_px",
        "predicted_rms_px",
        "structured_residual_px",
        "excess_residual_p_value",
    }
    # auto chooses the family; a guess fixes one
    guess = out / "calibration.yaml"
    assert main([*args, "--guess", str(guess), "-o", str(tmp_path / "no")]) == 2
    assert "give one of them" in capsys.readouterr().err


@pytest.mark.slow  # 32 s: eight families on a set none can follow, torch fits crawling
@pytest.mark.parametrize("seed", [1])
def test_every_family_is_in_the_table_even_where_none_holds(seed):
    # a shared field of 0.5 px no family can follow: none holds; the least structured is taken
    dets = _shared_field(cs.right_model("pinhole5", seed), 0.5)
    choice = choose_photo_model(dets, cs.BOARD.corners_mm, cs.SIZE)
    assert not any(f.holds for f in choice.table) and len(choice.table) == 8
    least = min(choice.table, key=lambda f: f.structured_residual_px)
    assert choice.chosen == least.name and choice.reason.startswith("no family held")


def test_the_f_test_finds_terms_cross_validation_cannot_tell():
    # the pinhole5 camera's tangential terms (4e-4, -6e-4) and k3 (-0.02) are below
    # what the halves' cross-validation can tell from 14 views at 0.2 px, but the
    # residuals the reduced model leaves (56.07 px² against pinhole5's 53.99 over
    # 1420 degrees of freedom) are not noise: the true family is chosen
    # (the pinhole ladder alone: the F test's reference, thinprism12, is the same)
    pinholes = ("pinhole_k1", "pinhole_k1k2", "pinhole5", "rational8", "thinprism12")
    dets = cs.right_model("pinhole5", 0)
    choice = choose_photo_model(dets, cs.BOARD.corners_mm, cs.SIZE, families=pinholes)
    rows = {f.name: f for f in choice.table}
    k1k2 = rows["pinhole_k1k2"]
    assert k1k2.cross_validation_verdict == "pass" and k1k2.structure_p_value > 0.5
    assert k1k2.excess_residual_p_value < 1e-6 and not k1k2.holds
    assert choice.chosen == "pinhole5" and rows["pinhole5"].excess_residual_p_value > 0.05
    assert next(f.name for f in choice.table if f.holds) == "pinhole5"


def test_a_reduced_model_chosen_is_calibrated_with_its_terms_held(tmp_path, capsys):
    # the synthetic pinhole5 camera with its tangential terms and k3 at zero: pinhole5
    # with k1 and k2 holds first (with its tangential terms 4e-4, -6e-4 and k3 -0.02
    # kept, the F test finds them: pinhole5 is chosen, test_the_f_test_...)
    from camval.detect.corner_files import write_detections

    camera = replace(zs.CAMERAS["pinhole5"], dist=np.array([-0.28, 0.11, 0.0, 0.0, 0.0]))
    path = write_detections(tmp_path / "d.json", zs.views(camera, 200), cs.BOARD, cs.SIZE)
    out = tmp_path / "cal"
    args = [
        "calibrate",
        "--corners",
        str(path),
        "--target",
        cs.BOARD.name,
        "--camera-model",
        "auto",
    ]
    assert main([*args, "-o", str(out)]) == 0
    capsys.readouterr()
    doc = json.loads((out / "calibration.json").read_text())
    assert doc["camera_model_choice"]["chosen"] == "pinhole_k1k2"
    assert doc["camera_model"] == "pinhole5" and doc["held_zero"] == ["p1", "p2", "k3"]
    assert doc["dist"][2:] == [0.0, 0.0, 0.0]
    # the page shows the chosen model's residual map and the leaner one's before it
    maps = doc["residual_maps"]
    assert [(m["model"], m["role"]) for m in maps] == [
        ("pinhole_k1k2", "chosen"),
        ("pinhole_k1", "before"),
    ]
    page = (out / "report.html").read_text()
    assert page.count("<figure><img class='plot' alt='residual map of ") == 2
    assert "pinhole_k1 (before)" in page and "noise p" in page
    # k1 alone leaves what the map shows: its cells' RMS mean beyond k1 k2's
    rms = [np.sqrt(np.nanmean(np.array(m["mean_px"], dtype=float) ** 2)) for m in maps]
    # measured: 0.035 and 0.107 px; structure beyond the views' scatter 0 and 0.12 px
    assert rms[1] > 2 * rms[0], rms
    assert maps[0]["structured_residual_px"] < 0.02 < 0.08 < maps[1]["structured_residual_px"]


def test_binned_residuals_are_each_cells_mean_of_its_views_means():
    from camval.calibrate.model_choice import binned_residuals
    from camval.calibrate.robust import corner_residuals_px

    dets = cs.right_model("pinhole5", 0)
    fit = calibrate_robust(dets, cs.BOARD.corners_mm, cs.SIZE, camera_model="pinhole5")
    binned = binned_residuals(fit, dets, cs.BOARD.corners_mm, grid=(4, 3))
    res = corner_residuals_px(fit, dets, cs.BOARD.corners_mm)
    w, h = cs.SIZE
    # the cell of column 1, row 2 (u in [w/4, w/2), v in [2h/3, h)), by hand
    means = []
    for d, r in zip(dets, res, strict=True):
        u, v = d.corners_px[:, 0], d.corners_px[:, 1]
        inside = (u >= w / 4) & (u < w / 2) & (v >= 2 * h / 3)
        if inside.any():
            means.append(r[inside].mean(axis=0))
    c = 2 * 4 + 1
    assert binned.views[c] == len(means) >= 4
    assert np.allclose(binned.mean_px[c], np.mean(means, axis=0), atol=1e-12)
    se = np.std(means, axis=0, ddof=1) / np.sqrt(len(means))
    assert np.allclose(binned.standard_error_px[c], se, atol=1e-12)
    assert np.allclose(binned.centres_px[c], [1.5 * w / 4, 2.5 * h / 3])


def test_residual_maps_share_one_plain_exaggeration():
    from camval.report.calibration_page import residual_map_scale

    maps = [{"mean_px": [[0.03, 0.04], [None, None]]}, {"mean_px": [[0.0, 0.01]]}]
    # longest 0.05 px; 0.45 of a 160 px cell is 72 px, x1440: the plain step below is x1000
    assert residual_map_scale(maps, 1280, 8) == 1000.0
    assert residual_map_scale([{"mean_px": [[None, None]]}], 1280, 8) == 1.0
    assert residual_map_scale([{"mean_px": [[100.0, 0.0]]}], 1280, 8) == 1.0


def test_a_family_holds_only_where_all_three_tests_do():
    from camval.calibrate.model_choice import FamilyFit

    def fit(verdict, structure_p, excess_p):
        return FamilyFit(
            "pinhole5",
            9,
            0.2,
            0.7,
            0.7,
            verdict,
            0.0,
            structure_p,
            "",
            excess_residual_p_value=excess_p,
        )

    assert fit("pass", 0.5, 0.5).holds
    for verdict in ("fail", "inconclusive", "error"):
        assert not fit(verdict, 0.5, 0.5).holds, verdict
    assert not fit("pass", 0.005, 0.5).holds and not fit("pass", None, 0.5).holds
    assert not fit("pass", 0.5, 0.005).holds and not fit("pass", 0.5, None).holds
