"""Thin and thick lens approximations, depth of field and circle of confusion."""

from __future__ import annotations

import math

import pytest
from scipy.optimize import brentq

from camval.optics import (
    circle_of_confusion_mm,
    depth_of_field,
    load_lens,
    paraxial_analysis,
    thick_lens,
    thin_lens,
)


def _ynu(p, lam, y, u):
    """Paraxial y-nu trace written here (not camval's), from the first vertex.

    Returns the last vertex's z and the height and slope after the last surface.
    """
    n = p.indices(lam)
    z = 0.0
    for k, s in enumerate(p.surfaces):
        c = 0.0 if math.isinf(s.radius_mm) else 1.0 / s.radius_mm
        u = (n[k] * u - y * c * (n[k + 1] - n[k])) / n[k + 1]
        if k < len(p.surfaces) - 1:
            y, z = y + s.thickness_mm * u, z + s.thickness_mm
    return z, y, u


def _image_z(p, lam, z_obj):
    """Where the paraxial ray from the axial point at z_obj (lens frame) crosses the axis."""
    z_last, y, u = _ynu(p, lam, -z_obj * 1e-3, 1e-3)  # y(z) = u (z - z_obj), u = 1e-3
    return z_last - y / u


@pytest.mark.parametrize("name", ["dgauss.50mm", "telephoto.250mm"])
@pytest.mark.parametrize("focus_in_f", [math.inf, 40.0, 12.0])
def test_thick_lens_reproduces_paraxial_focus(name, focus_in_f):
    p = load_lens(name)
    focus_mm = focus_in_f * paraxial_analysis(p).efl_mm
    d = paraxial_analysis(p, focus_mm=focus_mm)
    t = thick_lens(d)
    lam = d.wavelength_nm
    # cardinal points from the test's own trace: a ray parallel to the axis gives f
    # and F'; the object point whose rays leave parallel (exit slope 0) is F
    z_last, y_a, u_a = _ynu(p, lam, 1.0, 0.0)
    _, _, u_b = _ynu(p, lam, 0.0, 1.0)
    f = -1.0 / u_a
    z_rear_principal = z_last - y_a / u_a - f
    z_front_principal = u_b / u_a + f
    assert t.efl_mm == pytest.approx(f, rel=1e-12)
    assert t.hh_mm == pytest.approx(z_rear_principal - z_front_principal, rel=1e-10)
    if math.isinf(focus_mm):
        z_obj, z_img = -math.inf, z_last - y_a / u_a
    else:
        # focus by search, not by the conjugate quadratic: the far-side object whose
        # traced image lies focus_mm behind it (from z = -D down to 1:1 at H - 2f)
        z_obj = brentq(
            lambda z: _image_z(p, lam, z) - z - focus_mm,
            -focus_mm,
            z_front_principal - 2 * f,
            xtol=1e-13,
            rtol=1e-15,
        )
        z_img = _image_z(p, lam, z_obj)
        assert t.focus_a_mm == pytest.approx(z_front_principal - z_obj, abs=1e-9)
    assert d.image_plane_z_mm == pytest.approx(z_img, abs=1e-9)
    assert t.image_distance_mm == pytest.approx(z_img - z_rear_principal, abs=1e-9)


def test_thin_lens_gaussian_equation():
    d = paraxial_analysis(load_lens("singlet.bk7"), focus_mm=500.0)
    t = thin_lens(d)
    assert t.is_thin and t.hh_mm == 0.0
    a, b = t.focus_a_mm, t.image_distance_mm
    assert a + b == pytest.approx(500.0, rel=1e-14)
    assert 1 / a + 1 / b == pytest.approx(1 / d.efl_mm, rel=1e-12)
    assert t.aperture_diameter_mm == pytest.approx(d.efl_mm / 8.0, rel=1e-14)


@pytest.mark.parametrize("make", [thin_lens, thick_lens])
@pytest.mark.parametrize("focus_mm", [800.0, 3000.0])
def test_depth_of_field_limits_have_the_acceptable_blur(make, focus_mm):
    lens = make(paraxial_analysis(load_lens("dgauss.50mm"), focus_mm=focus_mm, f_number=4.0))
    c = 0.03
    dof = depth_of_field(lens, c)
    assert dof.near_mm < focus_mm < dof.far_mm
    assert circle_of_confusion_mm(lens, dof.near_mm) == pytest.approx(c, rel=1e-9)
    assert circle_of_confusion_mm(lens, dof.far_mm) == pytest.approx(c, rel=1e-9)
    assert circle_of_confusion_mm(lens, focus_mm) == pytest.approx(0.0, abs=1e-12)


def test_hyperfocal_far_limit_is_infinity():
    p = load_lens("dgauss.50mm")
    c = 0.03
    base = thick_lens(paraxial_analysis(p, f_number=8.0))
    h = depth_of_field(base, c).hyperfocal_mm
    at_h = thick_lens(paraxial_analysis(p, f_number=8.0, focus_mm=h))
    dof = depth_of_field(at_h, c)
    assert math.isinf(dof.far_mm) or dof.far_mm > 1e9
    # an object at infinity then blurs by exactly c
    assert circle_of_confusion_mm(at_h, math.inf) == pytest.approx(c, rel=1e-9)
    # the classic approximation H ~ f^2 / (N c)
    assert h == pytest.approx(base.efl_mm**2 / (8.0 * c), rel=0.02)
