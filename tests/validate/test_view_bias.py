"""The views' own bias: what the boards' spread in distance alone does to the intrinsics.

Checked against closed forms: a central lens's corners give no bias, and an image
scaled by 1 + ε about the principal point is a focal length (1 + ε) times longer
with nothing else moved (a pinhole-family projection is linear in fx, fy about
the principal point), so the bias is exactly ε in fx and fy and 0 in the centre.
"""

from __future__ import annotations

import functools
from types import SimpleNamespace

import numpy as np
import pytest

from camval.calibrate.opencv import CameraIntrinsics
from camval.calibrate.robust import calibrate_once
from camval.detect.checkerboard import Detection
from camval.models import make_model
from camval.optics import load_lens
from camval.render.frames import lens_from_cam, pixel_from_film
from camval.render.truth import image_points
from camval.sensor.spec import SensorModel
from camval.trace.mapping import lens_truth, own_distance_pixels
from camval.trace.system import optical_system
from camval.validate.board_scene import AUTO_TIERS, CANDIDATE_VIEWS, _choose_board
from camval.validate.comparisons import model_comparisons
from camval.validate.tolerances import load_tolerances
from camval.validate.view_bias import non_central_bias, predicted_non_central_bias

SENSOR = SensorModel(width_px=1280, height_px=960, pixel_pitch_um=20.0)
SIZE = (1280, 960)


@functools.cache
def _scene():
    system = optical_system(load_lens("dgauss.50mm"), f_number=8.0)
    scene = _choose_board(system, AUTO_TIERS[0], SENSOR, CANDIDATE_VIEWS, True, 0, 0.8)
    truth = lens_truth(scene.system, SENSOR, object_distance_mm=scene.nc.reference_distance_mm)
    return scene, truth


def _views(scale: float, count: int = 10):
    """Views whose chief-ray corners are the central mapping's, scaled about the axis."""
    scene, truth = _scene()
    board = scene.board
    centre = np.array(truth.principal_point_px)
    dets, rendered = [], []
    for k, q in enumerate(scene.poses[:count]):
        px = truth.pixels_of_points(q.to_cam(board.corners_mm))
        chief = centre + scale * (px - centre)
        ids = np.arange(len(px))
        dets.append(Detection(f"v{k}", True, chief, ids, "", SIZE))
        rendered.append(SimpleNamespace(pose=q, corners_chief_px=chief))
    return dets, rendered, board, truth


def _bias(scale: float, camera_model: str = "pinhole5", held=("p1", "p2", "k3")):
    dets, rendered, board, truth = _views(scale)
    cal = calibrate_once(dets, board.corners_mm, SIZE, camera_model=camera_model, held_zero=held)
    return non_central_bias(dets, rendered, board, cal, truth, "opencv")


def test_the_central_mapping_projects_where_its_rays_come_from():
    _, truth = _scene()
    rng = np.random.default_rng(0)
    # out to 16° of field: inside the mapping, which reaches the sensor corner (17.7°)
    pts = np.c_[rng.uniform(-200, 200, (50, 2)), rng.uniform(1000, 2000, 50)]
    rays = truth.rays_of_pixels(truth.pixels_of_points(pts))
    unit = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    assert np.allclose(rays, unit, atol=1e-6)
    # on the axis: the principal point; beyond the mapping's field: NaN
    assert np.allclose(
        truth.pixels_of_points(np.array([0.0, 0.0, 1000.0])), truth.principal_point_px
    )
    assert np.isnan(truth.pixels_of_points(np.array([1000.0, 0.0, 1.0]))).all()


def test_a_central_lens_has_no_bias_and_a_scaled_image_is_a_focal_length():
    none = _bias(1.0)
    assert none["focal_length_fx"] < 1e-5 and none["principal_point"] < 1e-4
    eps = 3e-4
    scaled = _bias(1.0 + eps)
    assert scaled["focal_length_fx"] == pytest.approx(100 * eps, rel=0.02)
    assert scaled["focal_length_fy"] == pytest.approx(100 * eps, rel=0.02)
    assert scaled["principal_point"] < 0.01


def test_no_bias_where_the_views_cannot_give_one():
    dets, rendered, board, truth = _views(1.0)
    cal = calibrate_once(dets, board.corners_mm, SIZE, camera_model="pinhole5")
    # a view without its truth: nothing to measure
    rendered[0] = SimpleNamespace(pose=None, corners_chief_px=None)
    assert non_central_bias(dets, rendered, board, cal, truth, "opencv") == {}
    # the omnidirectional model's focal length is not compared alone
    omni = SimpleNamespace(camera_model="omnidir")
    assert non_central_bias(dets, rendered, board, omni, truth, "opencv") == {}


def test_the_truth_sigma_joins_the_comparisons():
    _, truth = _scene()
    f = truth.f_eq_px
    cu, cv = truth.principal_point_px
    K = np.array([[f * 1.001, 0.0, cu + 0.3], [0.0, f * 1.001, cv], [0.0, 0.0, 1.0]])
    cam = CameraIntrinsics("pinhole5", K, np.zeros(5), SIZE, None)
    tol = load_tolerances(None, "dgauss.50mm")
    std = {"fx": 0.2, "fy": 0.2, "cx": 0.1, "cy": 0.1}
    plain = {c.name: c for c in model_comparisons(cam, truth, SENSOR, tol, std)[0]}
    bias = {"focal_length_fx": 0.05, "focal_length_fy": 1e-4, "principal_point": 0.5}
    got = {c.name: c for c in model_comparisons(cam, truth, SENSOR, tol, std, None, bias)[0]}
    for name, b in bias.items():
        assert got[name].sigma == pytest.approx(np.hypot(plain[name].sigma, b), rel=1e-12)
        assert got[name].value == plain[name].value
    assert "boards' spread in distance" in got["focal_length_fx"].detail
    # a term under a tenth of the σ is added but not worth a word
    assert "boards' spread in distance" not in got["focal_length_fy"].detail
    # the principal point's σ now exceeds a third of its tolerance: no longer a pass
    assert plain["principal_point"].verdict == "pass"
    assert got["principal_point"].verdict == "inconclusive"


def _traced_chief_px(system, points_cam):
    """The chief rays' pixels, traced point by point as the renderer traces them."""
    model = make_model("geometric", system, max_film_radius_mm=SENSOR.half_diagonal_mm * 1.001)
    pts = lens_from_cam(points_cam, system.paraxial.entrance_pupil_z_mm)
    chief_mm, _, _ = image_points(model, pts, pupil_grid=3)
    return pixel_from_film(chief_mm, SENSOR)


def test_own_distance_pixels_are_the_traced_chief_rays():
    # the fisheye, whose pupil moves 3.3 mm over its field: the interpolation in 1/D
    # between five traced distances against each corner traced at its own
    system = optical_system(load_lens("fisheye.10mm"), f_number=8.0)
    scene = _choose_board(system, AUTO_TIERS[0], SENSOR, 6, True, 0, 0.8)
    pts = np.concatenate([q.to_cam(scene.board.corners_mm) for q in scene.poses])
    own = own_distance_pixels(scene.system, SENSOR, pts)
    traced = _traced_chief_px(scene.system, pts)
    ref = scene.nc.reference_distance_mm
    central = lens_truth(scene.system, SENSOR, object_distance_mm=ref).pixels_of_points(pts)
    err = np.hypot(*(own - traced).T)
    shift = np.hypot(*(central - traced).T)
    # measured: interpolation 0.0005 px at most, against the 0.77 px the central map is off
    assert err.max() < 0.02 and shift.max() > 10 * err.max(), (err.max(), shift.max())


def test_the_predicted_bias_is_the_rendered_one():
    # without rendering, the prediction of the views' bias; against the bias of the
    # same views' traced chief rays (what validate measures on its renders)
    scene, truth = _scene()
    poses = scene.poses[:10]
    board = scene.board
    predicted = predicted_non_central_bias(
        scene.system, SENSOR, board, poses, "pinhole5", ("p1", "p2", "k3"), truth
    )
    dets, rendered = [], []
    for k, q in enumerate(poses):
        chief = _traced_chief_px(scene.system, q.to_cam(board.corners_mm))
        dets.append(Detection(f"v{k}", True, chief, np.arange(len(chief)), "", SIZE))
        rendered.append(SimpleNamespace(pose=q, corners_chief_px=chief))
    cal = calibrate_once(dets, board.corners_mm, SIZE, held_zero=("p1", "p2", "k3"))
    measured = non_central_bias(dets, rendered, board, cal, truth, "opencv")
    assert measured["focal_length_fx"] > 0.01  # the double-Gauss's: 0.03 %
    for name in measured:
        assert predicted[name] == pytest.approx(measured[name], rel=0.1, abs=1e-3), name


def test_a_bias_more_views_cannot_lower_is_said():
    from camval.validate.view_design import PredictedComparison

    p = PredictedComparison("focal_length_fx", 0.05, 0.5, 0.02, 40, bias=0.18)
    assert p.ratio == pytest.approx(np.hypot(0.05, 0.18) / (0.5 / 3))
    assert p.views_to_resolve is None
    assert "more views of this design do not lower that part" in p.remedy()
    assert "plus 0.18 that the boards' spread in distance alone gives" in p.remedy()
    q = PredictedComparison("focal_length_fx", 0.3, 0.5, 0.2, 40, bias=0.1)
    # σ² falls as 1/views, the bias stays: 40 (0.2² / ((0.5/3)² - 0.1²)) views
    assert q.views_to_resolve == int(np.ceil(40 * 0.04 / ((0.5 / 3) ** 2 - 0.01)))
