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
from camval.trace.chief import trace_chief_rays
from camval.trace.system import from_paraxial
from camval.trace.tracer import lens_geometry
from tests.brute_force import brute_force_irradiance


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


@pytest.mark.parametrize("name", ["dgauss.50mm", pytest.param("wide.22mm", marks=pytest.mark.slow)])
def test_mapped_flat_field_follows_the_brute_force_irradiance(name):
    p = load_lens(name)
    par = paraxial_analysis(p, f_number=4.0)
    sensor = SensorModel(width_px=200, height_px=150, pixel_pitch_um=100.0)
    flat = load_target("flat_field")
    m = make_model("mapped", p, f_number=4.0, max_film_radius_mm=sensor.half_diagonal_mm * 1.01)
    e = film_irradiance(m, par, flat, None, sensor, spp=4, seed=0)
    # against directions counted on a grid at 17 radii (no pupil bounds or rear-plane
    # weights, which the mapped model's table shares with the RI analysis)
    heights = np.linspace(0.0, sensor.half_diagonal_mm, 17)
    ref = brute_force_irradiance(p, par, heights)
    yy, xx = np.mgrid[0:150, 0:200]
    r_mm = np.hypot(xx - 99.5, yy - 74.5) * 0.1
    pred = np.interp(r_mm, heights, ref)
    # measured: 1.9e-3 (double-Gauss), 2.1e-3 (wide), the noise of the model's own
    # RI table; 33 or 65 radii instead of 17 change it by under 3e-4
    assert np.max(np.abs(e / flat.radiance_W_m2_sr / pred - 1)) < 4e-3
    assert ref[-1] < 0.95 * ref[0]  # the frame reaches into the falloff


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
    # in focus: unchanged, pixel for pixel (a sum of 1 would also pass for a blur)
    sharp = blur_by_depth(
        img, dof, np.full(img.shape, 1000.0 - par.total_track_mm + par.entrance_pupil_z_mm), sensor
    )
    assert np.allclose(sharp, img, rtol=0.0, atol=1e-12)
    assert _disk(0.2).shape == (3, 3)


def _disk_area(radius_px, n=2000):
    """Pixel coverage of a centred disk, from the chord length at n columns per pixel.

    Independent of postdof's 8x supersampled kernel; accurate to 1e-5 at 1 px.
    """
    half = math.ceil(radius_px + 0.5)
    edges = np.arange(-half, half + 2) - 0.5
    x = (np.arange((2 * half + 1) * n) + 0.5) / n - half - 0.5
    chord = np.sqrt(np.clip(radius_px**2 - x**2, 0.0, None))[:, None]
    over = np.clip(np.minimum(chord, edges[1:]) - np.maximum(-chord, edges[:-1]), 0.0, None)
    k = over.reshape(2 * half + 1, n, 2 * half + 1).mean(axis=1)
    return k / k.sum()


@pytest.mark.parametrize("radius_px", [1.13, 2.37, 4.61])
def test_blended_blur_levels_match_the_exact_disk(radius_px):
    # an edge blurred by blur_by_depth at a depth whose circle of confusion lies between
    # two levels, against the edge filtered with the exact disk of that radius
    import cv2
    from scipy.optimize import brentq

    from camval.render.postdof import LEVEL_STEP_PX

    assert (radius_px / LEVEL_STEP_PX) % 1 > 0.2  # well between two levels
    sensor = SensorModel(width_px=101, height_px=101, pixel_pitch_um=10.0)
    dof = pinhole_dof_model(
        paraxial_analysis(load_lens("dgauss.50mm"), f_number=2.8, focus_mm=1000.0)
    )
    pitch = sensor.pixel_pitch_mm
    depth = brentq(
        lambda d: 0.5 * dof.coc_diameter_mm(np.array([d]))[0] / pitch - radius_px,
        10.0,
        dof.focus_distance_mm,
    )
    img = np.zeros((101, 101))
    img[:, 50:] = 1.0
    out = blur_by_depth(img, dof, np.full(img.shape, depth), sensor)
    exact = cv2.filter2D(img, -1, _disk_area(radius_px), borderType=cv2.BORDER_REFLECT)
    # measured 2.9e-3, 1.4e-3, 1.9e-3 of the edge's contrast; the lower level alone
    # errs by 2.6e-2, 5.2e-2, 7.7e-3. (postdof's docstring claims 0.2 %: that holds
    # against its own 8x kernel of the radius, whose coverage is 0.15 % off at 1.13 px.)
    assert np.max(np.abs(out - exact)) < 3.5e-3


def test_spectral_nodes_share_the_image_plane_and_one_node_is_the_geometric_model():
    p = load_lens("achromat.100mm")
    par = paraxial_analysis(p, f_number=8.0, focus_mm=2000.0)
    sm = spectral_model(from_paraxial(p, par), max_film_radius_mm=5.0)
    assert sum(sm.weights) == pytest.approx(1.0)
    assert all(m.image_plane_z_mm == pytest.approx(par.image_plane_z_mm) for m in sm.members)
    # the stop opening is the same at every node
    stops = [m.paraxial.stop_semi_diameter_mm for m in sm.members]
    assert np.allclose(stops, par.stop_semi_diameter_mm, rtol=1e-9)
    # V(λ) against the CIE 1924 photopic table (= CIE 1931 ȳ), 470-650 nm every 5 nm,
    # written here from the CIE's publication (a Gaussian fit erred by up to 0.061)
    cie = np.concatenate(
        [
            [0.09098, 0.1126, 0.13902, 0.1693, 0.20802, 0.2586, 0.323, 0.4073, 0.503, 0.6082],
            [0.71, 0.7932, 0.862, 0.91485, 0.954, 0.9803, 0.99495, 1.0, 0.995, 0.9786, 0.952],
            [0.9154, 0.87, 0.8163, 0.757, 0.6949, 0.631, 0.5668, 0.503, 0.4412, 0.381, 0.321],
            [0.265, 0.217, 0.175, 0.1382, 0.107],
        ]
    )
    lam = np.arange(470.0, 651.0, 5.0)
    assert np.max(np.abs(photopic_weight(lam) - cie)) < 1e-12
    assert photopic_weight(np.array([555.0]))[0] == 1.0
    assert np.all(photopic_weight(np.array([300.0, 800.0])) == 0.0)
    at_nodes = cie[np.searchsorted(lam, sm.wavelengths_nm)]
    assert np.allclose(sm.weights, at_nodes / at_nodes.sum(), rtol=1e-12, atol=0.0)
    one = spectral_model(
        from_paraxial(p, par), max_film_radius_mm=5.0, wavelengths_nm=(par.wavelength_nm,)
    )
    geo = make_model("geometric", p, f_number=8.0, focus_mm=2000.0, max_film_radius_mm=5.0)
    film = np.array([[1.0, 2.0]])
    u = np.random.default_rng(0).random((16, 2))
    a = one.members[0].generate_rays(film, u)
    b = geo.generate_rays(film, u)
    assert np.allclose(a.direction, b.direction, atol=1e-13)
    assert np.allclose(a.weight, b.weight, rtol=1e-12)


def test_spectral_distortion_differs_by_the_lateral_colour():
    # the singlet's image height changes with wavelength: the spectral model's rays
    # carry it. Where each node's rays image a distant point at 5° (the film height
    # whose pupil-weighted mean ray leaves at 5°) against the real chief ray traced at
    # that wavelength to the same (reference) image plane
    p = load_lens("singlet.bk7")
    par = paraxial_analysis(p, f_number=8.0)
    sm = spectral_model(from_paraxial(p, par), max_film_radius_mm=5.0)
    mono = make_model("geometric", p, f_number=8.0, max_film_radius_mm=5.0)
    assert sm.wavelengths_nm[0] == 470.0 and sm.wavelengths_nm[-1] == 650.0
    theta = math.radians(5.0)
    g = lens_geometry(p, par)
    chief = np.array(
        [
            trace_chief_rays(g, par, np.array([theta]), wavelength_nm=lam).image_height_mm[0]
            for lam in (*sm.wavelengths_nm, par.wavelength_nm)
        ]
    )
    u = (np.stack(np.meshgrid(np.arange(16), np.arange(16)), axis=-1).reshape(-1, 2) + 0.5) / 16

    def height(generate):
        def field(h):
            r = generate(np.tile([[h, 0.0]], (len(u), 1)), u)
            d = np.sum(r.weight[:, None] * r.direction, axis=0)
            return math.atan2(math.hypot(d[0], d[1]), -d[2]) - theta

        h0, h1 = 4.0, 4.5
        f0, f1 = field(h0), field(h1)
        for _ in range(20):  # secant
            if abs(f1) < 1e-14:
                break
            h0, h1, f0 = h1, h1 - f1 * (h1 - h0) / (f1 - f0), f1
            f1 = field(h1)
        assert abs(f1) < 1e-12
        return h1

    rays = np.array(
        [
            height(lambda xy, uv, lam=lam: sm.generate_rays(xy, uv, wavelength_nm=lam))
            for lam in sm.wavelengths_nm
        ]
    )
    h_mono = height(mono.generate_rays)
    # the colour over the nodes: 12.5 µm from 470 to 650 nm (f = 51 mm, BK7)
    assert np.all(np.diff(chief[:-1]) > 0) and chief[-2] - chief[0] > 0.01
    # each node's rays follow its wavelength's chief ray (up to the coma of the mean
    # ray, 6.6-7.1 µm at every node, which does not depend on the wavelength)
    offset = rays - chief[:-1]
    assert np.ptp(offset) < 0.05 * (chief[-2] - chief[0])
    # the spectral image (the nodes' images summed with V(λ) weights) differs from the
    # monochrome by the V-weighted mean chief height less the reference's: -2.04 µm
    w = np.array(sm.weights)
    shift = w @ chief[:-1] - chief[-1]
    assert abs(shift) > 1.5e-3
    assert w @ rays - h_mono == pytest.approx(shift, rel=0.02)
