"""--model auto: the cheapest rung whose predicted error meets the tolerance, checked by rendering."""

from __future__ import annotations

import numpy as np
import pytest

from camval.cli import main
from camval.detect.checkerboard import detect_checkerboard
from camval.errors import CamvalError
from camval.models import make_model
from camval.models.auto import CornerPilot, choose_model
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


def corners(p, par, poses, model, spp, seed=1):
    rs = render_views(
        p,
        BOARD,
        sensor=SENSOR,
        model=model,
        poses=poses,
        spp=spp,
        f_number=8.0,
        focus_mm=par.focus_mm,
        seed=seed,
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
def test_the_choice_meets_its_tolerance_against_the_traced_reference(name, tolerance_px, expected):
    p, par, poses, pts = scene(name, count=2)
    choice = choose_model(
        p, par, SENSOR, pts, tolerance_px=tolerance_px, target=BOARD, poses=poses, spp=16
    )
    assert (choice.model, choice.spp) == (expected, 16), choice.reason
    chosen = choice.predictions[[q.model for q in choice.predictions].index(expected)]
    assert chosen.meets(tolerance_px, 0.02) and chosen.noise_px > 0
    # every cheaper rung is predicted to miss
    for q in choice.predictions[: [q.model for q in choice.predictions].index(expected)]:
        assert not q.meets(tolerance_px, 0.02)
    # rendered: the chosen rung's corners against the spectral trace at 128 samples
    reference = corners(p, par, poses, "spectral", 128)
    measured = np.hypot(*(corners(p, par, poses, expected, 16) - reference).T)
    assert measured.max() <= tolerance_px
    # and the pinhole, predicted to miss on position for the wide lens, does miss
    if name == "wide.22mm":
        pinhole = np.hypot(*(corners(p, par, poses, "pinhole", 16) - reference).T)
        assert pinhole.max() > tolerance_px


def test_auto_raises_the_samples_where_the_sampling_noise_needs_them():
    # the double-Gauss at 1 px: only the traces are close enough, and at 4 samples
    # their corners scatter by more than the tolerance
    p, par, poses, pts = scene("dgauss.50mm", count=2)
    choice = choose_model(p, par, SENSOR, pts, tolerance_px=1.0, target=BOARD, poses=poses, spp=4)
    assert choice.model in ("geometric", "spectral") and choice.spp > 4, choice.reason
    assert f"{choice.spp} spp, not 4" in choice.reason
    reference = corners(p, par, poses, "spectral", 128)
    at_4 = np.hypot(*(corners(p, par, poses, choice.model, 4) - reference).T)
    chosen = np.hypot(*(corners(p, par, poses, choice.model, choice.spp) - reference).T)
    assert at_4.max() > 1.0 >= chosen.max()


def test_piloted_noise_matches_the_scatter_of_whole_renders():
    # the pilot's σ (largest per-corner RMS scatter over its windows) against the
    # scatter of the detected corners of whole renders with different seeds
    p, par, poses, pts = scene("dgauss.50mm", count=2)
    rad = SENSOR.half_diagonal_mm * 1.001
    build = {"focus_mm": par.focus_mm, "f_number": 8.0, "max_film_radius_mm": rad}
    geometric = make_model("geometric", p, **build)
    pilot = CornerPilot(
        par, BOARD, poses, SENSOR, geometric, mapped=make_model("mapped", p, **build), seed=2
    )
    bias, beyond_noise, noise = pilot.measure(geometric, 16)
    sigma_pilot = noise / np.sqrt(np.log(len(pts)))
    runs = np.stack([corners(p, par, poses, "geometric", 16, seed=s) for s in range(5)])
    scatter = runs - runs.mean(axis=0)
    sigma_whole = np.sqrt((scatter**2).sum(axis=(0, 2)) / (len(runs) - 1)).max()
    assert 0.5 * sigma_whole <= sigma_pilot <= 2.0 * sigma_whole
    # held to itself, a rung's detected bias is its noise (of the mean of six renders
    # and of the one reference render), not a model error
    assert bias <= 1.5 * noise and beyond_noise <= 0.5 * sigma_pilot
    # more samples, less noise
    assert pilot.measure(geometric, 64)[2] < 0.7 * noise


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
    # squares of 4 px: no render's corners can be trusted to 5 px
    assert main([*args, "--model", "auto", "--tolerance-px", "5"]) == 2
    assert "no rung meets 5 px" in capsys.readouterr().err
    larger = ["--size", "320x240", "--pixel-um", "80"]
    assert main([*args, *larger, "--model", "auto", "--tolerance-px", "5"]) == 0
    assert "model auto chose" in capsys.readouterr().out


def test_the_truth_held_to_decides_which_trace_carries_the_colour():
    # polychromatic truth: the monochrome trace errs by the lateral colour; held to
    # the monochrome trace (validate's truth), the spectral one does, by the same
    p, par, _, pts = scene("dgauss.50mm", count=2)
    colour = {}
    for truth in ("spectral", "geometric"):
        c = choose_model(p, par, SENSOR, pts, tolerance_px=1.0, truth=truth)
        colour[truth] = {q.model: q.position_px for q in c.predictions}
    assert colour["spectral"]["spectral"] == 0.0 == colour["geometric"]["geometric"]
    assert colour["spectral"]["geometric"] == colour["geometric"]["spectral"] > 0.2
    with pytest.raises(CamvalError, match="truth"):
        choose_model(p, par, SENSOR, pts, tolerance_px=1.0, truth="mono")
