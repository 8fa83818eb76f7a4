"""Numerical soundness at the edges of the lens space (issue 7).

Fast and slow apertures, focal lengths from 5 to 1000 mm, focus from infinity to
1:1, float32, and requests that are not physical. Fields beyond 90°, rim rays,
grazing incidence and total internal reflection are covered in tests/trace.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camval.cli import main
from camval.errors import FocusError
from camval.models import make_model
from camval.optics import Material, Prescription, Surface, load_lens, paraxial_analysis
from camval.render.renderer import film_irradiance
from camval.render.truth import image_points
from camval.sensor.spec import SensorModel
from camval.targets.definitions import load_target
from camval.targets.poses import Pose
from camval.trace.analysis import distortion_curve, relative_illumination
from camval.validate.run import Comparison
from tests.conftest import tiny_render_args

FLAT = load_target("flat_field")
BOARD = load_target("checkerboard_9x6_20mm")


def fast_singlet() -> Prescription:
    """A thick n = 1.9 biconvex lens behind a stop, f/0.96 wide open."""
    return Prescription(
        "fast.singlet",
        (
            Surface(math.inf, 2.0, Material(1.0), 16.0, is_stop=True),
            Surface(50.0, 20.0, Material(1.9, 31.0), 17.0),
            Surface(-50.0, 0.0, Material(1.0), 17.0),
        ),
    )


def test_f1_and_faster_has_no_nan_and_masks_dead_rays():
    p = fast_singlet()
    par = paraxial_analysis(p)
    assert par.f_number < 1.0
    sensor = SensorModel(width_px=48, height_px=36, pixel_pitch_um=400.0)
    ri = relative_illumination(p, heights=9, max_height_mm=sensor.half_diagonal_mm, samples=64)
    assert np.all(np.isfinite(ri.relative_illumination))
    assert np.all((ri.relative_illumination >= 0) & (ri.relative_illumination <= 1 + 1e-9))
    m = make_model("geometric", p, max_film_radius_mm=sensor.half_diagonal_mm * 1.01)
    u = np.random.default_rng(0).random((4096, 2))
    rays = m.generate_rays(np.broadcast_to([4.0, 3.0], (4096, 2)), u)
    assert np.all(np.isfinite(rays.weight)) and np.all(rays.weight >= 0)
    assert np.all(np.isfinite(rays.direction[rays.alive]))
    assert not rays.alive.all()  # the steep rim rays die (clipped or reflected), masked
    e = film_irradiance(m, par, FLAT, None, sensor, spp=8, seed=0)
    assert np.all(np.isfinite(e)) and e.min() >= 0 and e.max() > 0


def test_f32_and_slower_stays_sound():
    p = load_lens("dgauss.50mm")
    sensor = SensorModel(width_px=48, height_px=36, pixel_pitch_um=530.0)
    out = {}
    for n in (8.0, 32.0, 64.0):
        par = paraxial_analysis(p, f_number=n)
        m = make_model(
            "geometric", p, f_number=n, max_film_radius_mm=sensor.half_diagonal_mm * 1.01
        )
        e = film_irradiance(m, par, FLAT, None, sensor, spp=32, seed=1)
        assert np.all(np.isfinite(e)) and e.min() > 0
        ri = relative_illumination(p, heights=5, f_number=n, samples=128)
        assert np.all(np.isfinite(ri.relative_illumination))
        out[n] = ri.irradiance_per_radiance_sr[0]
        # the render's centre agrees with the pupil integration (sampling noise ~1 %)
        centre = e[14:22, 20:28].mean() / FLAT.radiance_W_m2_sr
        assert centre == pytest.approx(out[n], rel=0.04)
    # on-axis irradiance falls as the entrance pupil's area, 1 / N²
    assert out[8.0] / out[32.0] == pytest.approx(16.0, rel=5e-3)
    assert out[32.0] / out[64.0] == pytest.approx(4.0, rel=5e-3)


@settings(max_examples=12, deadline=None)
@given(st.floats(0.1, 20.0), st.sampled_from(["dgauss.50mm", "wide.22mm", "fisheye.10mm"]))
def test_scaled_lenses_from_5_to_1000_mm(scale, name):
    base = load_lens(name)
    p = base.scaled(scale)
    a, b = paraxial_analysis(base), paraxial_analysis(p)
    assert b.efl_mm == pytest.approx(scale * a.efl_mm, rel=1e-12)
    assert b.f_number == pytest.approx(a.f_number, rel=1e-12)
    fields = np.array([0.0, 10.0, 20.0])
    da = distortion_curve(base, field_deg=fields)
    db = distortion_curve(p, field_deg=fields)
    # distortion is dimensionless: the same at every scale
    assert np.allclose(db.distortion_pct, da.distortion_pct, atol=1e-9)
    assert np.allclose(db.image_height_mm, scale * da.image_height_mm, rtol=1e-10, atol=1e-12)


def test_a_scaled_scene_renders_the_same_image():
    # lens, sensor pitch and board all x 4: the same pixels (scale invariance of the trace)
    base = load_lens("wide.22mm")
    images = []
    for k in (1.0, 4.0):
        p = base.scaled(k)
        par = paraxial_analysis(p, f_number=8.0, focus_mm=1000.0 * k)
        sensor = SensorModel(width_px=64, height_px=48, pixel_pitch_um=300.0 * k)
        board = load_target("checkerboard_9x6_20mm")
        board = type(board)(**{**board.__dict__, "square_size_mm": 20.0 * k, "margin_mm": 15.0 * k})
        T = np.eye(4)
        T[:3, 3] = [-80.0 * k, -50.0 * k, 600.0 * k]
        m = make_model(
            "geometric",
            p,
            f_number=8.0,
            focus_mm=1000.0 * k,
            max_film_radius_mm=sensor.half_diagonal_mm * 1.01,
        )
        e = film_irradiance(m, par, board, Pose(T), sensor, spp=4, seed=3)
        images.append(e / e.max())
    assert np.max(np.abs(images[0] - images[1])) < 1e-6


@pytest.mark.parametrize("name", ["dgauss.50mm", "telephoto.250mm", "fisheye.10mm", "singlet.bk7"])
def test_exactly_one_to_one_is_never_refused_by_rounding(name):
    # (4f + HH') - HH' rounds below 4f for some scales (29 of 300 scaled lenses
    # were refused before): the nearest distance the error names must focus
    from camval.optics.approx import thick_lens

    for k in range(50):
        p = load_lens(name).scaled(0.1 * 1.09**k)
        par = paraxial_analysis(p)
        one_to_one = 4 * par.efl_mm + (par.rear_principal_z_mm - par.front_principal_z_mm)
        near = paraxial_analysis(p, focus_mm=one_to_one)
        assert near.magnification == pytest.approx(-1.0, abs=1e-6)
        thick_lens(near)
        with pytest.raises(FocusError, match="closer"):
            paraxial_analysis(p, focus_mm=one_to_one * (1 - 1e-9))


@pytest.mark.parametrize("name", ["dgauss.50mm", "telephoto.250mm"])
def test_focus_from_infinity_to_one_to_one(name):
    p = load_lens(name)
    base = paraxial_analysis(p)
    # 1:1: object 2f before H, image 2f behind H', so 4f + HH' from the image plane
    one_to_one = 4.0 * base.efl_mm + base.rear_principal_z_mm - base.front_principal_z_mm
    sensor = SensorModel(width_px=32, height_px=24, pixel_pitch_um=500.0)
    for focus in (math.inf, 20 * one_to_one, one_to_one):
        par = paraxial_analysis(p, f_number=8.0, focus_mm=focus)
        m = make_model(
            "geometric",
            p,
            f_number=8.0,
            focus_mm=focus,
            max_film_radius_mm=sensor.half_diagonal_mm * 1.01,
        )
        e = film_irradiance(m, par, FLAT, None, sensor, spp=4, seed=0)
        assert np.all(np.isfinite(e)) and e.max() > 0
        if math.isinf(focus):
            continue
        # an axial point on the focused plane images on the axis, and a point 1 mm
        # off it, by its real chief ray, at the magnification (distortion there is
        # below 3e-5; an image plane 0.01 mm off moves it by ~1e-4 at 1:1)
        obj = np.array([[0.0, 0.0, par.object_z_mm], [0.0, 1.0, par.object_z_mm]])
        chief, centroid, found = image_points(m, obj)
        assert found.all() and np.allclose(centroid[0], 0.0, atol=1e-9)
        assert chief[1, 1] == pytest.approx(par.magnification, rel=1e-4)
    # the traced magnification at 1:1, not only the paraxial figure
    assert chief[1, 1] == pytest.approx(-1.0, abs=1e-4)
    # closer than 1:1 is a clear error, also just inside the HH' margin
    for focus in (0.999 * one_to_one, 0.5 * one_to_one):
        with pytest.raises(FocusError, match="closer than the lens can focus"):
            paraxial_analysis(p, focus_mm=focus)


@pytest.mark.parametrize("kind", ["pinhole", "mapped", "geometric"])
def test_float32_render_error_bound(kind):
    import torch  # noqa: F401  (a required test dependency: the float32 render runs on it)

    p = load_lens("dgauss.50mm")
    par = paraxial_analysis(p, f_number=4.0)
    sensor = SensorModel(width_px=48, height_px=36, pixel_pitch_um=530.0)
    m = make_model(kind, p, f_number=4.0, max_film_radius_mm=sensor.half_diagonal_mm * 1.01)
    ref = film_irradiance(m, par, FLAT, None, sensor, spp=8, seed=2, fused=False)
    f32 = film_irradiance(m, par, FLAT, None, sensor, spp=8, seed=2, device="cpu", dtype="float32")
    # the bound the README states for float32 flat-field irradiance: 1e-5 relative
    assert np.max(np.abs(f32 - ref)) <= 1e-5 * ref.max()


def test_non_finite_values_never_reach_a_report():
    c = Comparison("x", math.inf, 1.0, "px", False)
    doc = json.dumps(c.as_dict(), allow_nan=False)
    assert json.loads(doc)["value"] is None


def test_unphysical_requests_are_clear_errors(tmp_path, capsys):
    base = tiny_render_args(tmp_path / "r")
    assert main([*base, "--focus-mm", "50"]) == 2
    assert "closer than the lens can focus" in capsys.readouterr().err
    assert main([*base, "--model", "auto", "--tolerance-px", "0"]) == 2
    assert "tolerances must be > 0" in capsys.readouterr().err
    assert main(["lens", "distortion", "fisheye.10mm", "--max-field-deg", "85"]) == 2
