"""The rungs added for the fidelity ladder: post-process depth of field, the mapped model, spectral."""

from __future__ import annotations

import math

import numpy as np
import pytest

from camval.models import LADDER, make_model
from camval.models.approximate import pinhole_dof_model
from camval.models.spectral import photopic_weight, spectral_model
from camval.optics import load_lens, paraxial_analysis
from camval.render.postdof import _disk, blur_by_depth
from camval.render.renderer import film_irradiance
from camval.sensor.spec import SensorModel
from camval.targets.definitions import load_target
from camval.trace.analysis import distortion_curve, relative_illumination
from camval.trace.chief import trace_chief_rays
from camval.trace.tracer import lens_geometry


def test_ladder_order_and_names():
    assert LADDER == ("pinhole", "pinhole_dof", "thin", "thick", "mapped", "geometric", "spectral")


@pytest.mark.parametrize("focus_mm", [math.inf, 900.0])
def test_mapped_rays_come_from_the_real_chief_ray_of_their_image_height(focus_mm):
    p = load_lens("wide.22mm")
    par = paraxial_analysis(p, f_number=4.0, focus_mm=focus_mm)
    m = make_model("mapped", p, f_number=4.0, focus_mm=focus_mm, max_film_radius_mm=16.0)
    # trace real chief rays at known fields; the model's ray for each landing point
    # must come back at that field (independent: the tracer, not the model's table)
    fields = np.radians([5.0, 15.0, 25.0, 35.0])
    chief = trace_chief_rays(lens_geometry(p, par), par, fields)
    h = np.abs(chief.image_height_mm)
    rays = m.generate_rays(np.stack([h, np.zeros_like(h)], axis=-1), None)
    theta = np.arccos(-rays.direction[:, 2])
    assert np.max(np.abs(theta - fields)) < 2e-5  # table interpolation, 257 radii
    assert np.allclose(rays.origin[:, 2], par.entrance_pupil_z_mm)
    # inverted: a film point at +x looks toward -x
    assert np.all(rays.direction[:, 0] < 0)


def test_mapped_flat_field_follows_relative_illumination():
    p = load_lens("dgauss.50mm")
    par = paraxial_analysis(p, f_number=4.0)
    sensor = SensorModel(width_px=256, height_px=192, pixel_pitch_um=100.0)
    flat = load_target("flat_field")
    m = make_model("mapped", p, f_number=4.0, max_film_radius_mm=sensor.half_diagonal_mm * 1.01)
    e = film_irradiance(m, par, flat, None, sensor, spp=4, seed=0)
    # against an independent pupil integration at each pixel centre's radius
    ri = relative_illumination(p, heights=33, max_height_mm=sensor.half_diagonal_mm, f_number=4.0)
    yy, xx = np.mgrid[0:192, 0:256]
    r_mm = np.hypot(xx - 127.5, yy - 95.5) * 0.1
    pred = np.interp(r_mm, ri.image_height_mm, ri.irradiance_per_radiance_sr)
    # samples spread over the pixel: the falloff's slope over 0.07 mm is below 0.1 %
    assert np.max(np.abs(e / flat.radiance_W_m2_sr / pred - 1)) < 5e-3


def test_mapped_rays_beyond_the_lens_reach_are_dead():
    p = load_lens("fisheye.10mm")
    m = make_model("mapped", p, f_number=8.0, max_film_radius_mm=20.0)
    rays = m.generate_rays(np.array([[0.0, 0.0], [5.0, 0.0], [19.0, 0.0]]), None)
    assert rays.alive.tolist() == [True, True, False]
    assert rays.weight[2] == 0.0 and np.all(np.isfinite(rays.direction))


@pytest.mark.parametrize("focus_mm", [math.inf, 1500.0])
def test_circle_of_confusion_equals_the_thin_lens_image_space_blur(focus_mm):
    # a thin lens with its stop at the lens: pupil = lens, f_eq = image distance.
    # image-space blur of a point at D on the film focused for D_f: A |b_D - b_f| / b_D
    p = load_lens("singlet.bk7")
    par = paraxial_analysis(p, f_number=8.0, focus_mm=focus_mm)
    dof = pinhole_dof_model(par)
    f = 50.0
    a = 6.0
    df = math.inf if math.isinf(focus_mm) else 1500.0
    b_f = f if math.isinf(df) else f * df / (df - f)
    model = type(dof)(
        **{**dof.__dict__, "f_eq_mm": b_f, "pupil_diameter_mm": a, "focus_distance_mm": df}
    )
    for d in (400.0, 900.0, 3000.0, 1e5):
        b_d = f * d / (d - f)
        assert model.coc_diameter_mm(np.array([d]))[0] == pytest.approx(
            a * abs(b_d - b_f) / b_d, rel=1e-12
        )


def test_blur_by_depth_spreads_a_point_into_its_disk():
    sensor = SensorModel(width_px=81, height_px=81, pixel_pitch_um=10.0)
    par = paraxial_analysis(load_lens("dgauss.50mm"), f_number=2.8, focus_mm=1000.0)
    dof = pinhole_dof_model(par)
    img = np.zeros((81, 81))
    img[40, 40] = 1.0
    depth = 700.0
    radius_px = 0.5 * float(dof.coc_diameter_mm(np.array([depth]))[0]) / sensor.pixel_pitch_mm
    assert 3 < radius_px < 30
    assert (2 * radius_px) % 1 != 0  # between two levels
    out = blur_by_depth(img, dof, np.full(img.shape, depth), sensor)
    assert out.sum() == pytest.approx(1.0, rel=1e-9)  # energy kept
    yy, xx = np.mgrid[0:81, 0:81]
    second = np.sum(out * ((xx - 40) ** 2 + (yy - 40) ** 2))
    # a uniform disk of radius R has <r²> = R² / 2 (pixel coverage adds ~1/6 px²)
    assert second == pytest.approx(radius_px**2 / 2 + 1 / 6, rel=0.03)
    # in focus: unchanged
    assert np.allclose(
        blur_by_depth(
            img,
            dof,
            np.full(img.shape, 1000.0 - par.total_track_mm + par.entrance_pupil_z_mm),
            sensor,
        ).sum(),
        1.0,
    )
    assert _disk(0.2).shape == (3, 3)


@pytest.mark.parametrize("radius_px", [1.13, 2.37, 4.61])
def test_blended_blur_levels_match_the_exact_disk(radius_px):
    # an edge blurred at a radius between two levels: the blend of the two levels
    # against the disk of that radius itself
    import cv2

    from camval.render.postdof import LEVEL_STEP_PX

    img = np.zeros((101, 101))
    img[:, 50:] = 1.0
    exact = cv2.filter2D(img, -1, _disk(radius_px), borderType=cv2.BORDER_REFLECT)
    lo = math.floor(radius_px / LEVEL_STEP_PX) * LEVEL_STEP_PX
    f = (radius_px - lo) / LEVEL_STEP_PX
    a = cv2.filter2D(img, -1, _disk(lo), borderType=cv2.BORDER_REFLECT) if lo > 0 else img
    b = cv2.filter2D(img, -1, _disk(lo + LEVEL_STEP_PX), borderType=cv2.BORDER_REFLECT)
    assert np.max(np.abs((1 - f) * a + f * b - exact)) < 2.5e-3


def test_spectral_nodes_share_the_image_plane_and_one_node_is_the_geometric_model():
    p = load_lens("achromat.100mm")
    par = paraxial_analysis(p, f_number=8.0, focus_mm=2000.0)
    sm = spectral_model(p, par, max_film_radius_mm=5.0)
    assert sum(sm.weights) == pytest.approx(1.0)
    assert all(m.image_plane_z_mm == pytest.approx(par.image_plane_z_mm) for m in sm.members)
    # the stop opening is the same at every node
    stops = [m.paraxial.stop_semi_diameter_mm for m in sm.members]
    assert np.allclose(stops, par.stop_semi_diameter_mm, rtol=1e-9)
    assert photopic_weight(np.array([559.0]))[0] == pytest.approx(1.019)
    one = spectral_model(p, par, max_film_radius_mm=5.0, wavelengths_nm=(par.wavelength_nm,))
    geo = make_model("geometric", p, f_number=8.0, focus_mm=2000.0, max_film_radius_mm=5.0)
    film = np.array([[1.0, 2.0]])
    u = np.random.default_rng(0).random((16, 2))
    a = one.members[0].generate_rays(film, u)
    b = geo.generate_rays(film, u)
    assert np.allclose(a.direction, b.direction, atol=1e-13)
    assert np.allclose(a.weight, b.weight, rtol=1e-12)


def test_spectral_distortion_differs_by_the_lateral_colour():
    # the singlet's image height changes with wavelength: the spectral model sees it
    p = load_lens("singlet.bk7")
    par = paraxial_analysis(p, f_number=8.0)
    c_blue = distortion_curve(p, field_deg=np.array([5.0]), wavelength_nm=470.0)
    c_red = distortion_curve(p, field_deg=np.array([5.0]), wavelength_nm=650.0)
    assert abs(c_blue.image_height_mm[0] - c_red.image_height_mm[0]) > 1e-3
    sm = spectral_model(p, par, max_film_radius_mm=5.0)
    assert sm.wavelengths_nm[0] == 470.0 and sm.wavelengths_nm[-1] == 650.0
