"""Views designed to decide: the predicted σ is the calibration's, and the design beats drawn views.

The design's prediction is checked against what calibrating its own views gives:
the corners of the chosen poses projected by the camera that holds the lens,
with Gaussian noise of the assumed level, calibrated by OpenCV with the same
terms held; the σ camval reports for those fits (independent code: the
calibration's own Jacobian at its solution) must agree with the prediction to
10 %.
"""

from __future__ import annotations

import functools
import json
import math
import re

import cv2
import numpy as np
import pytest

from camval.calibrate.opencv import CameraIntrinsics, calibrate_opencv, project_points
from camval.cli import main
from camval.detect.checkerboard import Detection
from camval.errors import CamvalError
from camval.optics import load_lens
from camval.sensor.spec import SensorModel
from camval.targets.poses import Pose, printed_outline_mm
from camval.trace.mapping import lens_truth
from camval.trace.system import optical_system
from camval.validate.board_scene import (
    AUTO_TIERS,
    CANDIDATE_VIEWS,
    MIN_SQUARE_PX,
    _choose_board,
    _imaged_whole,
    calibrated_family,
    design_scene,
    designed_views,
)
from camval.validate.camera_choice import choose_camera_model, held_zero_terms
from camval.validate.tolerances import load_tolerances
from camval.validate.view_design import DRAWN_VIEWS, MAX_VIEWS, MIN_VIEWS, design_views

SENSOR = SensorModel(width_px=1280, height_px=960, pixel_pitch_um=20.0)


@functools.cache
def _scene(lens: str = "dgauss.50mm"):
    p = load_lens(lens)
    tol = load_tolerances(None, p.name)
    scene = _choose_board(
        optical_system(p, f_number=8.0), AUTO_TIERS[0], SENSOR, CANDIDATE_VIEWS, True, 0, 0.8
    )
    chosen, _, table = choose_camera_model(scene.system, SENSOR, scene.nc.reference_distance_mm)
    fit = table.model(table.recommended)
    cam = CameraIntrinsics(chosen, fit.K, fit.dist, (1280, 960), None)
    truth = lens_truth(scene.system, SENSOR, object_distance_mm=scene.nc.reference_distance_mm)
    return scene, cam, truth, tol, held_zero_terms(chosen, table, "opencv")


def _design(views=None, lens="dgauss.50mm", **kw):
    scene, cam, truth, tol, held = _scene(lens)
    return design_views(
        cam, truth, SENSOR, scene.board, list(scene.poses), tol, held_zero=held, views=views, **kw
    )


def test_predicted_sigma_is_the_calibrations() -> None:
    scene, cam, _, _, held = _scene()
    plan = _design(views=12)
    predicted = {p.name: p.sigma for p in plan.predicted}
    rng = np.random.default_rng(3)
    fx_pct, pp = [], []
    for _ in range(4):
        dets = []
        for k, q in enumerate(plan.poses):
            rvec = cv2.Rodrigues(q.R)[0].ravel()
            px = project_points(
                cam.camera_model, scene.board.corners_mm, rvec, q.t_mm, cam.K, cam.dist
            )
            px = px + rng.normal(0.0, plan.corner_noise_px, px.shape)
            dets.append(Detection(f"v{k}", True, px, np.arange(len(px)), "", (1280, 960)))
        res = calibrate_opencv(dets, scene.board.corners_mm, (1280, 960), held_zero=held)
        fx_pct.append(100 * res.std["fx"] / _scene()[2].f_eq_px)
        pp.append(math.hypot(res.std["cx"], res.std["cy"]))
    assert np.mean(fx_pct) == pytest.approx(predicted["focal_length_fx"], rel=0.1)
    assert np.mean(pp) == pytest.approx(predicted["principal_point"], rel=0.1)


def test_designed_views_beat_the_views_as_drawn() -> None:
    scene, cam, truth, tol, held = _scene()
    designed = _design(views=10)
    drawn = design_views(
        cam, truth, SENSOR, scene.board, list(scene.poses[:10]), tol, held_zero=held, views=10
    )
    worst = {p.name: p.ratio for p in designed.predicted}
    as_drawn = {p.name: p.ratio for p in drawn.predicted}
    # asked for a count, the design spends it on the worst comparison
    assert worst["principal_point"] < 0.8 * as_drawn["principal_point"]
    assert max(worst.values()) < max(as_drawn.values())


def test_the_count_is_the_fewest_that_resolve_and_the_rest_is_said() -> None:
    plan = _design()
    assert MIN_VIEWS <= len(plan.poses) < MAX_VIEWS
    unresolved = [p for p in plan.predicted if p.ratio > 1.0]
    resolved = [p for p in plan.predicted if p.ratio <= 1.0]
    # the double-Gauss's principal point needs hundreds of views of this board
    assert [p.name for p in unresolved] == ["principal_point"]
    assert not plan.resolved and "principal_point: predicted σ" in plan.advice
    assert "views to resolve" in plan.advice
    assert len(resolved) == 6
    # one view fewer leaves a comparison it resolves unresolved
    fewer = _design(views=len(plan.poses) - 1)
    if len(plan.poses) > MIN_VIEWS:
        assert sum(p.ratio > 1.0 for p in fewer.predicted) > 1


def test_plan_prints_the_views_to_shoot(capsys) -> None:
    assert main(["plan", "dgauss.50mm", "--views", "9", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["views"]) == 9
    assert {"distance_mm", "tilt_deg", "centre_px"} <= set(doc["views"][0])
    assert {p["name"] for p in doc["predicted"]} >= {"principal_point", "focal_length_fx"}
    # the printed form, of the board the design chose, named
    assert main(["plan", "dgauss.50mm", "--views", "9", "--target", "checkerboard_21x14_20mm"]) == 0
    text = capsys.readouterr().out
    # nine views of the 9 x 6 board cannot resolve the principal point; of the 21 x 14 they can
    assert doc["target"] == "checkerboard_21x14_20mm" and doc["resolved"]
    assert "9 views of checkerboard_21x14_20mm" in text and "principal_point" in text


def test_a_lens_no_design_resolves_takes_the_drawn_count_and_says_so() -> None:
    plan = _design(lens="telephoto.250mm")
    at_most = {p.name for p in plan.predicted if p.ratio > 1.0}
    assert len(plan.poses) == DRAWN_VIEWS and not plan.resolved
    assert "principal_point" in at_most
    assert all(f"{name}: predicted σ" in plan.advice for name in at_most)


def test_plan_refuses_what_it_cannot_design(capsys) -> None:
    assert main(["plan", "dgauss.50mm", "--views", "0"]) == 2
    assert re.search(r"from \d+ candidate poses: ask for 1 to \d+", capsys.readouterr().err)
    assert main(["plan", "dgauss.50mm", "--target", "flat_field"]) == 2
    assert "give a checkerboard target" in capsys.readouterr().err


def test_a_longer_lens_gets_the_board_and_distance_that_resolve() -> None:
    # the 9 x 6 board leaves the double-Gauss's principal point unresolved at either
    # distance; the 21 x 14 board at 55 % of the frame images its squares at 32 px
    # (passed over), at 80 % resolves everything with the fewest views
    p = load_lens("dgauss.50mm")
    tol = load_tolerances(None, p.name)
    d = design_scene(optical_system(p, f_number=8.0), "auto", SENSOR, tol, autofocus=True, seed=0)
    assert d.plan is not None and d.plan.resolved and len(d.scene.poses) == MIN_VIEWS
    assert (d.scene.board.name, d.scene.fill) == ("checkerboard_21x14_20mm", 0.8)
    assert d.scene.square_px >= MIN_SQUARE_PX and d.held_zero == ("p1", "p2", "k3")
    assert len(d.tried) == 3
    assert d.tried[0].startswith("checkerboard_9x6_20mm spanning 55% of the frame: 1 of 7")
    assert "squares 32 px" in d.tried[2]
    # a named board is kept, only its distance is designed
    named = design_scene(
        optical_system(p, f_number=8.0),
        "checkerboard_9x6_20mm",
        SENSOR,
        tol,
        autofocus=True,
        seed=0,
    )
    assert named.scene.board.name == "checkerboard_9x6_20mm" and named.scene.reason == "as asked"
    assert not named.plan.resolved and len(named.tried) == 2


def test_candidates_the_lens_images_partly_outside_the_frame_are_left_out() -> None:
    scene, cam, *_ = _scene()
    kept = _imaged_whole(cam, scene.board, list(scene.poses))
    assert 0.5 * len(scene.poses) < len(kept) < len(scene.poses)
    edge = printed_outline_mm(scene.board)
    for q in scene.poses:
        rvec = cv2.Rodrigues(q.R)[0]
        px = project_points(cam.camera_model, edge, rvec, q.t_mm, cam.K, cam.dist)
        inside = bool(np.all((px >= 2.0) & (px <= np.array([1277.0, 957.0]))))
        assert inside == any(q is k for k in kept)
    with pytest.raises(CamvalError, match="no candidate view images the whole board"):
        # boards moved 5 m to the side
        shift = np.zeros((4, 4))
        shift[0, 3] = 5000.0
        _imaged_whole(cam, scene.board, [Pose(q.T_cam_board + shift) for q in scene.poses[:3]])


def test_a_pool_smaller_than_the_most_views_is_chosen_from_whole():
    scene, cam, truth, tol, held = _scene()
    few = list(scene.poses[:20])
    plan = design_views(cam, truth, SENSOR, scene.board, few, tol, held_zero=held)
    assert len(plan.poses) <= 20 and {p.most_views for p in plan.predicted} == {20}


def test_a_bias_the_views_give_is_in_the_plan():
    # the fisheye's pupil moves 3.3 mm over its field: its focal length's σ from
    # noise is 0.07 %, the views' own bias 0.18 %, so no count of them resolves it
    p = load_lens("fisheye.10mm")
    tol = load_tolerances(None, p.name)
    scene = _choose_board(
        optical_system(p, f_number=8.0), AUTO_TIERS[0], SENSOR, CANDIDATE_VIEWS, True, 0, 0.8
    )
    chosen, _, table, held = calibrated_family(
        scene.system, SENSOR, "auto", "opencv", scene.nc.reference_distance_mm
    )
    _, plan = designed_views(scene, SENSOR, tol, chosen, table, held, None)
    fx = plan.unresolved("focal_length_fx")
    assert fx is not None and fx.bias > 0.1 > fx.sigma and fx.views_to_resolve is None
    assert "more views of this design do not lower that part" in plan.advice
    assert plan.unresolved("distortion_mapping_rms") is None
