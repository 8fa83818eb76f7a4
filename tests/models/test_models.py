"""The four lens models behind one interface."""

from __future__ import annotations

import math

import numpy as np
import pytest

from camval.errors import CamvalError
from camval.models import disk_sample, make_model
from camval.optics import load_lens, paraxial_analysis
from tests.brute_force import brute_force_irradiance


def stratified(n, seed=0):
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    return np.stack([(i + rng.random((n, n))) / n, (j + rng.random((n, n))) / n], -1).reshape(-1, 2)


def test_disk_sample_is_uniform_and_inside():
    xy = np.stack(disk_sample(stratified(64), 2.0), -1)
    r = np.hypot(xy[:, 0], xy[:, 1])
    assert r.max() <= 2.0 + 1e-12
    # uniform over area: half the samples inside r = 2 / sqrt(2)
    assert np.mean(r < 2.0 / math.sqrt(2)) == pytest.approx(0.5, abs=0.01)


@pytest.mark.parametrize("focus_mm", [math.inf, 1200.0])
def test_pinhole_projects_with_f_eq(focus_mm):
    p = load_lens("dgauss.50mm")
    par = paraxial_analysis(p, focus_mm=focus_mm)
    m = make_model("pinhole", p, focus_mm=focus_mm)
    film = np.array([[3.0, -4.0], [0.0, 0.0]])
    r = m.generate_rays(film, None)
    d = r.direction
    # inverted image: a film point at +x, -y looks toward -x, +y; tan(theta) = h / f_eq
    assert np.allclose(d[0, :2] / -d[0, 2], np.array([-3.0, 4.0]) / par.f_eq_mm, rtol=1e-12)
    assert math.hypot(d[0, 0], d[0, 1]) / -d[0, 2] == pytest.approx(5.0 / par.f_eq_mm, rel=1e-12)
    assert np.allclose(r.origin[:, 2], par.entrance_pupil_z_mm)
    cos_t = -d[:, 2]
    assert np.allclose(r.weight, math.pi / 4 * cos_t**4 / par.working_f_number**2, rtol=1e-14)


@pytest.mark.parametrize("kind", ["thin", "thick"])
@pytest.mark.parametrize("focus_mm", [math.inf, 900.0])
def test_thin_and_thick_rays_meet_at_the_conjugate(kind, focus_mm):
    p = load_lens("dgauss.50mm")
    m = make_model(kind, p, focus_mm=focus_mm, f_number=2.8)
    u = stratified(8)
    r = m.generate_rays(np.array([2.0, 1.0]), u)
    if math.isinf(focus_mm):
        assert np.allclose(r.direction, r.direction[0], atol=1e-14)  # a parallel bundle
    else:
        # every ray reaches the same point on the focus plane, a before H
        z_plane = m.front_principal_z_mm - m.focus_a_mm
        t = (z_plane - r.origin[:, 2]) / r.direction[:, 2]
        hit = r.origin + t[:, None] * r.direction
        assert np.ptp(hit[:, 0]) < 1e-9 and np.ptp(hit[:, 1]) < 1e-9
        # magnification -b/a of the thin-lens equation
        assert hit[0, 0] == pytest.approx(-2.0 * m.focus_a_mm / m.image_distance_mm, rel=1e-12)
        assert 1 / m.focus_a_mm + 1 / m.image_distance_mm == pytest.approx(1 / m.efl_mm, rel=1e-12)
    # the aperture: ray origins fill a disk of radius EFL / 2N in the principal plane
    rad = np.hypot(r.origin[:, 0], r.origin[:, 1])
    assert rad.max() <= m.efl_mm / 2.8 / 2 + 1e-12
    assert rad.max() > 0.9 * m.efl_mm / 2.8 / 2


def test_thick_lens_separates_principal_planes():
    p = load_lens("dgauss.50mm")
    thin, thick = make_model("thin", p), make_model("thick", p)
    par = paraxial_analysis(p)
    assert thick.rear_principal_z_mm == pytest.approx(par.rear_principal_z_mm, abs=1e-12)
    assert thick.front_principal_z_mm == pytest.approx(par.front_principal_z_mm, abs=1e-12)
    assert thin.front_principal_z_mm == thin.rear_principal_z_mm


@pytest.mark.parametrize(
    ("name", "heights"),
    [
        ("dgauss.50mm", [0.0, 10.0, 19.0]),
        ("wide.22mm", [0.0, 8.0, 15.0]),
        ("fisheye.10mm", [0.0, 6.0, 12.0]),
    ],
)
def test_geometric_weights_average_to_the_brute_force_irradiance(name, heights):
    # the model's samples (inside its exit-pupil bounds, weighted cos^4/dz^2 on the
    # rear plane) against directions counted on a grid, with neither bounds nor weights
    p = load_lens(name)
    par = paraxial_analysis(p)
    m = make_model("geometric", p, max_film_radius_mm=max(heights) + 1)
    ref = brute_force_irradiance(p, par, np.array(heights))
    u = stratified(256, seed=2)
    for h, e in zip(heights, ref, strict=True):
        w = m.generate_rays(np.array([0.0, h]), u).weight
        # 256 x 256 stratified samples: measured within 4.2e-4
        assert w.mean() == pytest.approx(e, rel=1.5e-3)
        # rotational symmetry: the same film radius at another azimuth
        w2 = m.generate_rays(np.array([h * math.sin(2.0), h * math.cos(2.0)]), u).weight
        assert w2.mean() == pytest.approx(w.mean(), rel=1e-9)


def test_geometric_tends_to_pinhole_near_the_axis():
    p = load_lens("dgauss.50mm")
    geo = make_model("geometric", p, f_number=8.0, max_film_radius_mm=5.0)
    pin = make_model("pinhole", p, f_number=8.0)
    film = np.array([0.0, 0.05])
    r = geo.generate_rays(film, stratified(32))
    mean_dir = (r.direction * r.weight[:, None]).sum(0)
    mean_dir /= np.linalg.norm(mean_dir)
    d_pin = pin.generate_rays(film[None], None).direction[0]
    assert np.allclose(mean_dir, d_pin, atol=1e-6)
    assert r.weight.mean() == pytest.approx(pin.generate_rays(film[None], None).weight[0], rel=0.01)


def test_model_errors():
    p = load_lens("dgauss.50mm")
    with pytest.raises(CamvalError, match="unknown lens model"):
        make_model("fisheye-magic", p)
    m = make_model("geometric", p, max_film_radius_mm=10.0)
    with pytest.raises(CamvalError, match="beyond the model's bounds table"):
        m.generate_rays(np.array([0.0, 12.0]), np.array([0.5, 0.5]))
