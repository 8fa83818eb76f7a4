"""The prescription-derived mapping at finite distances, and the non-centrality bound."""

from __future__ import annotations

import math

import numpy as np
import pytest

from camval.optics import load_lens
from camval.optics.paraxial import paraxial_analysis
from camval.scene.views import board_poses, focus_for_distance
from camval.sensor.spec import SensorModel
from camval.targets.definitions import load_target
from camval.trace.analysis import distortion_curve
from camval.trace.chief import chief_rays_through_points
from camval.trace.mapping import lens_truth, needs_angle_model, non_centrality
from camval.trace.system import from_paraxial
from camval.trace.tracer import lens_geometry

SENSOR = SensorModel()


@pytest.mark.parametrize(("name", "rel"), [("dgauss.50mm", 0.01), ("fisheye.10mm", 0.2)])
def test_far_points_give_the_infinity_mapping(name, rel):
    p = load_lens(name)
    par = paraxial_analysis(p, f_number=8.0)
    at_infinity = lens_truth(from_paraxial(p, par), SENSOR)
    distance = 1e6
    far = lens_truth(from_paraxial(p, par), SENSOR, object_distance_mm=distance)
    n = min(len(far.height_px), len(at_infinity.height_px))
    assert n > 100
    # parallax of the moving pupil: the chief ray from a point at D and field θ
    # crosses the axis Δ(θ) behind the paraxial pupil, so it arrives Δ sin θ / D
    # flatter and lands h'(θ) Δ sin θ / D lower (Δ from the infinity chief rays)
    theta = at_infinity.field_rad[:n]
    c = distortion_curve(
        p, field_deg=np.degrees(theta), focus_mm=par.focus_mm, wavelength_nm=par.wavelength_nm
    )
    shift = c.entrance_pupil_z_mm - c.entrance_pupil_z_mm[0]
    slope = np.gradient(at_infinity.height_px[:n], theta, edge_order=2)
    expected = -slope * shift * np.sin(theta) / distance
    diff = far.height_px[:n] - at_infinity.height_px[:n]
    # measured: the effect peaks at 3.2e-3 px (double-Gauss) and 1.6e-3 px (fisheye);
    # the first-order law holds to 0.09 % and 7 % of that (the fisheye's residual,
    # 1e-4 px, is the tracer's rounding for rays started 1e6 mm away). A distance
    # off by 2x, a 1/D² law or a flipped pupil shift misses by 50 % or more.
    assert np.max(np.abs(diff - expected)) < rel * np.max(np.abs(expected))


def test_points_on_the_focused_plane_match_the_plane_mapping_near_the_axis():
    p = load_lens("dgauss.50mm")
    par = paraxial_analysis(p, f_number=8.0, focus_mm=focus_for_distance(p, 700.0, f_number=8.0))
    plane = lens_truth(from_paraxial(p, par), SENSOR)
    # at small fields a sphere of radius D and the plane at D coincide
    sphere = lens_truth(from_paraxial(p, par), SENSOR, object_distance_mm=700.0)
    small = plane.field_rad < math.radians(3.0)
    assert np.max(np.abs(sphere.height_px[small] - plane.height_px[small])) < 1e-3


def test_chief_rays_through_wide_field_points_converge():
    # the fisheye's chief rays at 70° from a point 500 mm away (the aim's first guess
    # must descend toward the pupil, else the secant leaves the table)
    p = load_lens("fisheye.10mm")
    par = paraxial_analysis(p, f_number=8.0, focus_mm=500.0)
    g = lens_geometry(p, par)
    theta = np.radians([10.0, 40.0, 60.0, 70.0])
    rho = 500.0 * np.sin(theta)
    z = par.entrance_pupil_z_mm - 500.0 * np.cos(theta)
    o, d, ok = chief_rays_through_points(g, par, rho, z)
    assert ok.all()
    # each ray passes through its point
    t = (z - o[:, 2]) / d[:, 2]
    assert np.allclose(o[:, 1] + t * d[:, 1], rho, atol=1e-7)


def test_non_centrality_falls_as_one_over_distance():
    p = load_lens("fisheye.10mm")
    board = load_target("checkerboard_9x6_60mm")
    par = paraxial_analysis(p, f_number=8.0, focus_mm=focus_for_distance(p, 300.0, f_number=8.0))
    poses = board_poses(from_paraxial(p, par), board, SENSOR, count=9, distance_mm=300.0, seed=1)
    pts = np.concatenate([q.to_cam(board.corners_mm) for q in poses])
    near = non_centrality(from_paraxial(p, par), SENSOR, pts)
    far = non_centrality(from_paraxial(p, par), SENSOR, 2 * pts)
    assert near.distance_range_mm[0] < near.reference_distance_mm < near.distance_range_mm[1]
    assert far.reference_distance_mm == pytest.approx(2 * near.reference_distance_mm)
    # every distance doubled at the same fields: the shift, ∝ Δ (1/D - 1/D_ref), halves
    assert near.max_px / far.max_px == pytest.approx(2.0, rel=0.1)
    assert far.max_px > 0.1


def test_a_lens_with_its_stop_in_front_is_central():
    # a thin singlet with the stop at its first vertex: the entrance pupil is the
    # stop for every field, so boards at any distances see one centre
    p = load_lens("singlet.bk7")
    par = paraxial_analysis(p, f_number=8.0, focus_mm=1000.0)
    pts = np.array([[0.0, 0.0, 500.0], [60.0, 20.0, 900.0], [-80.0, 40.0, 1500.0]])
    nc = non_centrality(from_paraxial(p, par), SENSOR, pts)
    assert lens_truth(from_paraxial(p, par), SENSOR).entrance_pupil_shift_mm < 1e-9
    assert nc.max_px < 1e-6


def test_angle_model_needed_for_the_fisheye_only():
    for name, wide in (("dgauss.50mm", False), ("fisheye.10mm", True)):
        p = load_lens(name)
        truth = lens_truth(from_paraxial(p, paraxial_analysis(p)), SENSOR)
        assert needs_angle_model(truth, SENSOR)[0] is wide
