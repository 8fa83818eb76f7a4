"""The prescription-derived mapping at finite distances, and the non-centrality bound."""

from __future__ import annotations

import math

import numpy as np
import pytest

from camval.optics import load_lens
from camval.optics.paraxial import paraxial_analysis
from camval.render.views import board_poses, focus_for_distance
from camval.sensor.spec import SensorModel
from camval.targets.definitions import load_target
from camval.trace.chief import chief_rays_through_points
from camval.trace.mapping import lens_truth, needs_angle_model, non_centrality
from camval.trace.tracer import lens_geometry

SENSOR = SensorModel()


@pytest.mark.parametrize("name", ["dgauss.50mm", "fisheye.10mm"])
def test_far_points_give_the_infinity_mapping(name):
    p = load_lens(name)
    par = paraxial_analysis(p, f_number=8.0)
    at_infinity = lens_truth(p, par, SENSOR)
    far = lens_truth(p, par, SENSOR, object_distance_mm=1e6)
    n = min(len(far.height_px), len(at_infinity.height_px))
    assert n > 100
    # the entrance pupil's movement shifts images by about f Δ sin θ / D
    bound = at_infinity.f_eq_px * at_infinity.entrance_pupil_shift_mm / 1e6
    diff = np.max(np.abs(far.height_px[:n] - at_infinity.height_px[:n]))
    assert 0.05 * bound < diff < 1.5 * bound


def test_points_on_the_focused_plane_match_the_plane_mapping_near_the_axis():
    p = load_lens("dgauss.50mm")
    par = paraxial_analysis(p, f_number=8.0, focus_mm=focus_for_distance(p, 700.0, f_number=8.0))
    plane = lens_truth(p, par, SENSOR)
    # at small fields a sphere of radius D and the plane at D coincide
    sphere = lens_truth(p, par, SENSOR, object_distance_mm=700.0)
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
    poses = board_poses(p, par, board, SENSOR, count=9, distance_mm=300.0, seed=1)
    pts = np.concatenate([q.to_cam(board.corners_mm) for q in poses])
    near = non_centrality(p, par, SENSOR, pts)
    far = non_centrality(p, par, SENSOR, 2 * pts)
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
    nc = non_centrality(p, par, SENSOR, pts)
    assert lens_truth(p, par, SENSOR).entrance_pupil_shift_mm < 1e-9
    assert nc.max_px < 1e-6


def test_angle_model_needed_for_the_fisheye_only():
    for name, wide in (("dgauss.50mm", False), ("fisheye.10mm", True)):
        p = load_lens(name)
        truth = lens_truth(p, paraxial_analysis(p), SENSOR)
        assert needs_angle_model(truth, SENSOR)[0] is wide
