"""Thin and thick lens approximations, depth of field and circle of confusion."""

from __future__ import annotations

import math

import pytest

from camval.optics import (
    circle_of_confusion_mm,
    depth_of_field,
    load_lens,
    paraxial_analysis,
    thick_lens,
    thin_lens,
)


@pytest.mark.parametrize("focus_mm", [math.inf, 2000.0, 600.0])
def test_thick_lens_reproduces_paraxial_focus(focus_mm):
    d = paraxial_analysis(load_lens("dgauss.50mm"), focus_mm=focus_mm)
    t = thick_lens(d)
    # the thick lens is exact in first-order optics: same image distance from H'
    assert t.image_distance_mm == pytest.approx(
        d.image_plane_z_mm - d.rear_principal_z_mm, rel=1e-12
    )
    assert t.hh_mm == pytest.approx(d.rear_principal_z_mm - d.front_principal_z_mm, rel=1e-12)
    if not math.isinf(focus_mm):
        a = t.focus_a_mm
        assert 1 / a + 1 / t.image_distance_mm == pytest.approx(1 / t.efl_mm, rel=1e-12)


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
