"""--model auto: the cheapest rung whose predicted error meets the tolerance, checked by rendering."""

from __future__ import annotations

import numpy as np
import pytest

from camval.cli import main
from camval.detect.checkerboard import detect_checkerboard
from camval.models.auto import choose_model
from camval.optics import load_lens, paraxial_analysis
from camval.render.views import board_poses, default_distance_mm, focus_for_distance, render_views
from camval.sensor.spec import SensorModel
from camval.targets.definitions import load_target
from tests.conftest import tiny_render_args

SENSOR = SensorModel(width_px=640, height_px=480, pixel_pitch_um=40.0)
BOARD = load_target("checkerboard_9x6_20mm")


def scene(name, count=4):
    p = load_lens(name)
    distance = default_distance_mm(BOARD, paraxial_analysis(p, f_number=8.0).f_eq_mm, SENSOR)
    par = paraxial_analysis(p, f_number=8.0, focus_mm=focus_for_distance(p, distance, f_number=8.0))
    poses = board_poses(p, par, BOARD, SENSOR, count=count, distance_mm=distance, seed=3)
    pts = np.concatenate([q.to_cam(BOARD.corners_mm) for q in poses])
    return p, par, poses, pts


def corners(p, par, poses, model, spp):
    rs = render_views(
        p,
        BOARD,
        sensor=SENSOR,
        model=model,
        poses=poses,
        spp=spp,
        f_number=8.0,
        focus_mm=par.focus_mm,
        seed=1,
        noise=False,
    )
    out = []
    for v in rs.views:
        d = detect_checkerboard(v.dn, BOARD.inner_corners, method="subpix")
        assert d.found
        out.append(d.corners_px)
    return np.concatenate(out)


@pytest.mark.parametrize(
    ("name", "tolerance_px", "expected"),
    [("wide.22mm", 1.5, "mapped"), ("telephoto.250mm", 1.0, "pinhole_dof")],
)
def test_the_choice_meets_its_tolerance_against_the_geometric_reference(
    name, tolerance_px, expected
):
    p, par, poses, pts = scene(name)
    choice = choose_model(p, par, SENSOR, pts, tolerance_px=tolerance_px)
    assert choice.model == expected, choice.reason
    chosen = choice.predictions[[q.model for q in choice.predictions].index(expected)]
    assert chosen.error_px <= tolerance_px and chosen.ri_error <= 0.02
    # every cheaper rung is predicted to miss
    for q in choice.predictions[: [q.model for q in choice.predictions].index(expected)]:
        assert q.error_px > tolerance_px or q.ri_error > 0.02
    # rendered: the chosen rung's corners against a 64-sample geometric reference
    reference = corners(p, par, poses, "geometric", 64)
    measured = np.hypot(*(corners(p, par, poses, expected, 16) - reference).T)
    assert measured.max() <= tolerance_px
    # and the pinhole, predicted to miss on position for the wide lens, does miss
    if name == "wide.22mm":
        pinhole = np.hypot(*(corners(p, par, poses, "pinhole", 16) - reference).T)
        assert pinhole.max() > tolerance_px


def test_looser_tolerance_never_picks_a_dearer_rung():
    p, par, _, pts = scene("dgauss.50mm", count=3)
    order = ["pinhole", "pinhole_dof", "thin", "thick", "mapped", "geometric", "spectral"]
    ranks = [
        order.index(choose_model(p, par, SENSOR, pts, tolerance_px=t).model)
        for t in (0.05, 0.5, 2.0, 20.0)
    ]
    assert ranks == sorted(ranks, reverse=True)
    assert ranks[-1] == 0  # 20 px: the pinhole is enough


def test_auto_needs_a_tolerance(tmp_path, capsys):
    args = tiny_render_args(tmp_path / "r")
    assert main([*args, "--model", "auto"]) == 2
    assert "--tolerance-px" in capsys.readouterr().err
    assert main([*args, "--model", "auto", "--tolerance-px", "5"]) == 0
    assert "model auto chose" in capsys.readouterr().out
