"""Camera-model families fitted to the real chief-ray mapping (camval.models.camera_fit)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from camval.calibrate.opencv import project_points
from camval.cli import main
from camval.errors import CamvalError
from camval.models.camera_fit import (
    CameraFitError,
    fit_camera_models,
    mapping_problems,
)
from camval.optics import load_lens, paraxial_analysis
from camval.sensor.spec import SensorModel
from camval.trace.mapping import lens_truth
from camval.trace.system import from_paraxial

FULL_FRAME_6UM = SensorModel(width_px=6000, height_px=4000, pixel_pitch_um=6.0)
NESTED = ["pinhole0", "pinhole_k1", "pinhole_k1k2", "pinhole5", "rational8", "thinprism12"]


@pytest.fixture(scope="module")
def dgauss_table():
    return fit_camera_models("dgauss.50mm", FULL_FRAME_6UM)


@pytest.fixture(scope="module")
def fisheye_table():
    return fit_camera_models("fisheye.10mm", SensorModel())


def test_more_terms_never_fit_worse(dgauss_table, fisheye_table):
    for table in (dgauss_table, fisheye_table):
        rms = [table.model(n).rms_residual_px for n in NESTED]
        assert all(math.isfinite(r) for r in rms)
        for simpler, richer, a, b in zip(rms, rms[1:], NESTED, NESTED[1:], strict=False):
            assert richer <= simpler * (1 + 1e-9), (table.lens_name, a, simpler, b, richer)
    # and the terms matter: the double-Gauss distorts by tens of px at the corner
    assert dgauss_table.model("pinhole0").max_residual_px > 10
    for table, simpler, richer in [
        (dgauss_table, "pinhole_k1", "pinhole_k1k2"),
        (dgauss_table, "pinhole_k1k2", "pinhole5"),
        (fisheye_table, "pinhole5", "rational8"),
    ]:
        assert table.model(richer).rms_residual_px < 0.2 * table.model(simpler).rms_residual_px


def test_dgauss_full_frame_pinhole5_within_005px(dgauss_table):
    m = dgauss_table.model("pinhole5")
    assert m.usable and m.monotonic and m.problems == ()
    assert m.max_residual_px < 0.05  # the figure asked for
    assert m.max_residual_px < 0.01  # the figure reached (0.002 px)
    assert m.residual_at_corner_px <= m.max_residual_px
    assert dgauss_table.covered_fraction == 1.0
    # the recommendation is the cheapest within the tolerance
    rec = dgauss_table.model(dgauss_table.recommended)
    assert rec.max_residual_px <= dgauss_table.tolerance_px
    cheaper = [
        x
        for x in dgauss_table.models
        if x.parameter_count < rec.parameter_count and x.usable and x.monotonic
    ]
    assert all(x.max_residual_px > dgauss_table.tolerance_px for x in cheaper)
    # fx = fy, principal point fixed at the sensor's
    p = m.parameters
    assert p["fx"] == p["fy"]
    assert (p["cx"], p["cy"]) == FULL_FRAME_6UM.principal_point_px


@pytest.mark.parametrize(("table_name", "model"), [("dgauss", "pinhole5"), ("fisheye", "fisheye")])
def test_residuals_checked_independently(dgauss_table, fisheye_table, table_name, model):
    """Reproject the truth's rays at pixels the fit never saw, with OpenCV directly."""
    table, lens, sensor = {
        "dgauss": (dgauss_table, "dgauss.50mm", FULL_FRAME_6UM),
        "fisheye": (fisheye_table, "fisheye.10mm", SensorModel()),
    }[table_name]
    m = table.model(model)
    p = load_lens(lens)
    truth = lens_truth(from_paraxial(p, paraxial_analysis(p)), sensor, samples=961)
    rng = np.random.default_rng(7)
    uv = rng.uniform([0, 0], [sensor.width_px - 1, sensor.height_px - 1], size=(3000, 2))
    corners = np.array(
        [
            [0, 0],
            [sensor.width_px - 1, 0],
            [0, sensor.height_px - 1],
            [sensor.width_px - 1, sensor.height_px - 1],
        ],
        float,
    )
    if table_name == "dgauss":
        uv = np.concatenate([uv, corners])
    rays = truth.rays_of_pixels(uv)
    ok = np.all(np.isfinite(rays), axis=-1)
    assert ok.sum() > 2000
    back = project_points(m.camera_model, rays[ok], np.zeros(3), np.zeros(3), m.K, m.dist, m.xi)
    err = np.linalg.norm(back - uv[ok], axis=-1)
    assert err.max() < 0.05
    # what the table says agrees with what we measure
    assert err.max() <= 1.5 * m.max_residual_px + 0.002
    assert np.sqrt(np.mean(err**2)) == pytest.approx(m.rms_residual_px, rel=0.5, abs=2e-4)


def test_fisheye_needs_an_angle_model(fisheye_table):
    t = fisheye_table
    for name in NESTED[:4]:
        m = t.model(name)
        assert (not m.usable) or m.max_residual_px > 10, name
    assert t.model("fisheye").max_residual_px < 3
    assert t.model("omnidir").max_residual_px < 3
    assert t.recommended in ("fisheye", "omnidir")
    # the image circle is smaller than this sensor: corners carry no ray
    assert 0.5 < t.covered_fraction < 1.0


def test_pinhole_unusable_beyond_90_degrees():
    # the 10.5 mm DX fisheye on a full-frame sensor sees past 90°
    t = fit_camera_models(
        "nikon.afdx.fisheye10.5mm.f2.8",
        FULL_FRAME_6UM,
        models=["pinhole0", "pinhole5", "rational8", "fisheye", "omnidir"],
    )
    assert t.max_field_deg > 90
    for name in ("pinhole0", "pinhole5", "rational8", "fisheye"):
        m = t.model(name)
        assert not m.usable and m.parameters is None and m.monotonic is None
        assert "90°" in m.problems[0]
        assert math.isnan(m.max_residual_px)
    assert t.model("omnidir").usable
    assert t.recommended in (None, "omnidir")
    doc = json.loads(json.dumps(t.as_dict(), allow_nan=True))
    assert doc["models"][0]["parameters"] is None


def test_rational_pole_in_frame_is_flagged(dgauss_table):
    fitted = dgauss_table.model("rational8")
    field = math.radians(dgauss_table.max_field_deg)
    assert mapping_problems("rational8", fitted.K, fitted.dist, None, field) == (True, ())
    # by hand: 1 + k4 r^2 = 0 at r_u = 0.3 (16.7°), inside the 23.6° frame
    dist = np.zeros(8)
    dist[5] = -1 / 0.3**2
    ok, problems = mapping_problems("rational8", fitted.K, dist, None, field)
    assert not ok
    assert any("pole" in s and "0.3" in s for s in problems)
    # the same pole outside the frame is no problem
    dist[5] = -1 / 0.6**2
    assert mapping_problems("rational8", fitted.K, dist, None, field) == (True, ())


def test_radial_fold_is_flagged(dgauss_table):
    K = dgauss_table.model("pinhole5").K
    field = math.radians(dgauss_table.max_field_deg)
    # r_d = r (1 - 2 r^2) turns over at r_u = 0.408 (22.2°), inside the frame
    ok, problems = mapping_problems("pinhole5", K, np.array([-2.0, 0, 0, 0, 0]), None, field)
    assert not ok
    assert any("not monotonic" in s for s in problems)
    assert mapping_problems("pinhole5", K, np.array([-0.5, 0, 0, 0, 0]), None, field)[0]


def test_several_distances_count_non_centrality():
    near_far = fit_camera_models(
        "dgauss.50mm", FULL_FRAME_6UM, distances_mm=[500.0, 2000.0], models=["pinhole5"]
    )
    one = fit_camera_models(
        "dgauss.50mm", FULL_FRAME_6UM, distances_mm=[2000.0], models=["pinhole5"]
    )
    assert one.non_centrality_px is None
    nc = near_far.non_centrality_px
    assert nc > 1.0
    both = near_far.model("pinhole5").max_residual_px
    # no central model can follow both distances: about half the spread remains
    assert both > 0.4 * nc
    assert one.model("pinhole5").max_residual_px < 0.1 * both
    assert near_far.recommended is None and "non-centrality" in near_far.recommendation


def test_bad_arguments_raise_camval_errors():
    for kw in ({"tolerance_px": 0.0}, {"distances_mm": [0.0]}, {"models": ["pinhole9"]}):
        with pytest.raises(CameraFitError):
            fit_camera_models("dgauss.50mm", SensorModel(), **kw)
    assert issubclass(CameraFitError, CamvalError) and issubclass(CameraFitError, ValueError)


def test_cli_json_keys(capsys):
    assert main(["lens", "camera-models", "dgauss.50mm", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {"models", "recommended", "tolerance_px", "non_centrality_px"} <= set(doc)
    names = [m["name"] for m in doc["models"]]
    assert names == [*NESTED, "fisheye", "omnidir", "ds", "eucm", "splined"]
    for m in doc["models"]:
        assert {
            "name",
            "parameter_count",
            "parameters",
            "max_residual_px",
            "rms_residual_px",
            "residual_at_corner_px",
            "monotonic",
            "problems",
        } <= set(m)
    assert doc["recommended"] in names
    assert doc["tolerance_px"] == 0.1
    assert doc["non_centrality_px"] is None


def test_cli_text_and_tolerance(capsys):
    argv = ["lens", "camera-models", "dgauss.50mm", "--size", "640x480", "--pixel-um", "40"]
    assert main([*argv, "--tolerance-px", "1e-6"]) == 0
    out = capsys.readouterr().out
    assert "pinhole5" in out and "recommended (tolerance 1e-06 px): no usable" in out


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["nosuch.lens"], "nosuch.lens"),
        (["dgauss.50mm", "--size", "12x"], "--size"),
        (["dgauss.50mm", "--size", "0x480"], "positive"),
        (["dgauss.50mm", "--distance-mm", "-5"], "distance"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2(capsys, argv, said):
    assert main(["lens", "camera-models", *argv]) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and said in lines[0] and "Traceback" not in cap.err
    assert cap.out == ""
