"""A far but finite focus gives the infinity answers, continuously (issue 14 item 5).

ray-optics writes 1e10 mm for infinity; camval used to fail there (no chief ray: the
rays started on the far object plane and missed the first surface, and the secant
held far points to 1e-10 mm). Each quantity at a focus D is held to its infinity
value by its physical first-order change, ``K EFL / D`` relative with a constant K
per quantity (so 1e-9 relative at D = 1e9 EFL for K = 1), plus a float64 floor; and
the change must scale as 1/D (continuous with Newton's ``EFL² / D``, not snapped to
infinity). Measured with the fixes (max over the four lenses, D = 1e10 / 1e12 /
1e15 mm): chief-ray image height 1.9e-9 / 1.9e-11 / 2e-14 relative, relative
illumination 2.2e-9 / 2.4e-11 / 2e-14, f_eq 3.5e-8 / 3.5e-10 / 3.5e-13 (the
telephoto: ``|m| / m_p`` with m = -2.5e-8 at 1e10).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from camval.cli import main
from camval.optics import load_lens
from camval.optics.approx import thick_lens, thin_lens
from camval.optics.paraxial import paraxial_analysis, unit_focus_image_distance_mm
from camval.sensor.spec import SensorModel
from camval.trace.analysis import distortion_curve, full_field_rad, relative_illumination, spot
from camval.trace.chief import chief_rays_toward, trace_chief_rays
from camval.trace.mapping import lens_truth
from camval.trace.system import from_paraxial
from camval.trace.tracer import lens_geometry
from camval.validate.run import check_model

LENSES = ["dgauss.50mm", "wide.22mm", "fisheye.10mm", "telephoto.250mm"]
SENSOR = SensorModel()
FLOOR = 1e-13  # float64 rounding of the traced quantities, relative


def distances(efl_mm: float) -> list[float]:
    """The far focuses tested: 1e9 EFL and 1e10, 1e12, 1e15 mm."""
    return [1e9 * efl_mm, 1e10, 1e12, 1e15]


def rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape and np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    nz = b != 0
    return float(np.max(np.abs(a[nz] / b[nz] - 1.0))) if nz.any() else 0.0


@pytest.fixture(scope="module", params=LENSES)
def lens(request):
    p = load_lens(request.param)
    return p, paraxial_analysis(p)


# -- paraxial ------------------------------------------------------------------------


def test_unit_focus_conjugate_is_newton_and_stable():
    f = 50.0
    # 1:1 and a near focus: the textbook root
    assert unit_focus_image_distance_mm(f, 4 * f) == 2 * f
    for span in (250.0, 1e3, 1e5):
        textbook = 0.5 * (span - math.sqrt(span * span - 4 * f * span))
        assert unit_focus_image_distance_mm(f, span) == pytest.approx(textbook, rel=1e-13)
    # far: b - f = f² / (a - f) (Newton) to the spacing of b, up to spans whose square
    # overflows; infinity gives f
    for span in (1e10, 1e12, 1e15, 1e200, 1e300):
        b = unit_focus_image_distance_mm(f, span)
        assert abs((b - f) - f * f / (span - b - f)) <= 2 * np.spacing(b)
    assert unit_focus_image_distance_mm(f, math.inf) == f
    # the 50 mm lens at 1e10 mm: the image plane moves 2.5e-7 mm, not 0 and not 6.9e-7
    assert unit_focus_image_distance_mm(f, 1e10) - f == pytest.approx(2.5e-7, rel=1e-6)


def test_paraxial_values_at_far_focus(lens):
    p, inf = lens
    f = inf.efl_mm
    for d in distances(f):
        par = paraxial_analysis(p, focus_mm=d)
        # nothing that belongs to the lens alone moves with focus
        for name in (
            "efl_mm",
            "bfl_mm",
            "ffl_mm",
            "front_principal_mm",
            "rear_principal_mm",
            "pupil_magnification",
            "f_number",
            "stop_semi_diameter_mm",
            "lens_length_mm",
        ):
            assert getattr(par, name) == getattr(inf, name), name
        assert par.entrance_pupil == inf.entrance_pupil and par.exit_pupil == inf.exit_pupil
        # the image plane: Newton's shift f² / x, x from the front focal point, to a few
        # spacings of the track length (2.5e-7 mm for the 50 mm lens at 1e10 mm)
        # a: object to front principal plane; b: rear principal plane to image
        hh = inf.rear_principal_z_mm - inf.front_principal_z_mm
        a = d - hh - (par.image_plane_z_mm - inf.rear_principal_z_mm)
        shift = par.image_plane_z_mm - inf.image_plane_z_mm
        assert abs(shift - f * f / (a - f)) <= 4 * np.spacing(inf.image_plane_z_mm), d
        assert shift > 0
        # f_eq = EFL (1 + |m| / m_p) and N_w = N (1 + |m| / m_p), each continuous with
        # infinity: their change is |m| / m_p (1e-9 / m_p at 1e9 EFL)
        m = abs(par.magnification)
        assert m == pytest.approx(f / (a - f), rel=1e-12)
        grow = 1 + m / inf.pupil_magnification
        assert par.f_eq_mm == pytest.approx(inf.f_eq_mm * grow, rel=1e-14)
        assert par.working_f_number == pytest.approx(inf.working_f_number * grow, rel=1e-13)
        assert rel_diff(par.f_eq_mm, inf.f_eq_mm) <= 1.5 * f / d / inf.pupil_magnification
        # the thin and thick lenses focus by the same conjugates
        for approx in (thin_lens, thick_lens):
            b_inf, b = approx(inf).image_distance_mm, approx(par).image_distance_mm
            assert b - b_inf == pytest.approx(f * f / (approx(par).focus_a_mm - f), rel=1e-6)


# -- chief rays: the lens distortion path -----------------------------------------------


def test_chief_ray_distortion_at_far_focus(lens):
    p, inf = lens
    f = inf.efl_mm
    top = math.degrees(full_field_rad(p, inf, lens_geometry(p, inf)))
    fields = np.linspace(0.0, 0.999 * top, 12)
    ref = distortion_curve(p, field_deg=fields)
    changes = {}
    for d in distances(f):
        c = distortion_curve(p, field_deg=fields, focus_mm=d)  # raises if a field is lost
        # a height grows with f_eq at most: |m| / m_p (the telephoto's m_p is 0.72)
        dh = rel_diff(c.image_height_mm[1:], ref.image_height_mm[1:])
        assert dh <= 1.5 * f / d / inf.pupil_magnification + FLOOR, (d, dh)
        assert np.max(np.abs(c.distortion_pct - ref.distortion_pct)) <= 100 * 3 * f / d + 1e-11
        assert (
            np.max(np.abs(c.entrance_pupil_z_mm - ref.entrance_pupil_z_mm)) <= 1e3 * f / d + 1e-12
        )
        changes[d] = c.image_height_mm[1:] - ref.image_height_mm[1:]
    # continuous in 1/D: the change at 1e10 is 100 times that at 1e12, not rounding
    # and not 0 (a far focus snapped to infinity)
    big = np.argmax(np.abs(changes[1e10]))
    assert changes[1e10][big] != 0
    assert changes[1e10][big] / changes[1e12][big] == pytest.approx(100.0, rel=0.02)


def test_the_default_distortion_curve_and_the_full_field_at_far_focus(lens):
    # the lens distortion command's own path: the full field from the chief-ray limit
    p, inf = lens
    ref = distortion_curve(p, fields=9)
    for d in distances(inf.efl_mm):
        c = distortion_curve(p, fields=9, focus_mm=d)
        grow = 1.5 * inf.efl_mm / d / inf.pupil_magnification
        assert rel_diff(c.field_deg, ref.field_deg) <= grow + 1e-12
        assert rel_diff(c.image_height_mm[1:], ref.image_height_mm[1:]) <= grow + 1e-12


def test_chief_rays_toward_points_use_a_relative_criterion(lens):
    # scene points parameterised by field and inverse distance: w = 0 is infinity, and a
    # point at 1e15 mm converges as one at 1e3 mm does
    p, inf = lens
    g = lens_geometry(p, inf)
    theta = np.linspace(0.0, 0.9 * full_field_rad(p, inf, g), 7)
    at_inf = trace_chief_rays(g, inf, theta)
    for w in (0.0, 1e-15, 1e-12, 1e-10, 1e-3):
        o, d, ok = chief_rays_toward(g, inf, theta, np.full(theta.shape, w))
        assert ok.all(), w
        # the ray passes through its point: the way from o to the point, over D, is
        # parallel to -d
        ep = inf.entrance_pupil_z_mm
        u = np.stack([np.sin(theta) - o[:, 1] * w, -np.cos(theta) + (ep - o[:, 2]) * w], -1)
        miss = u[:, 1] * d[:, 1] - u[:, 0] * d[:, 2]
        assert np.max(np.abs(miss)) < 1e-11
        if w <= 1e-10:
            # the point seen at θ is the direction θ at infinity, to the pupil's parallax
            angle = np.arctan2(-d[:, 1], d[:, 2])
            assert np.max(np.abs(angle - at_inf.field_rad)) <= 1e3 * w + 1e-13


# -- lens_truth: the mapping a camera is compared with ---------------------------------


def test_lens_truth_at_far_focus(lens):
    p, inf = lens
    f = inf.efl_mm
    ref = lens_truth(from_paraxial(p, inf), SENSOR)
    radii = np.linspace(0.0, ref.height_px[-1], 200)[1:-1]
    for d in distances(f):
        par = paraxial_analysis(p, focus_mm=d)
        t = lens_truth(from_paraxial(p, par), SENSOR)
        assert len(t.field_rad) == len(ref.field_rad) and t.covers_sensor == ref.covers_sensor
        # f_eq and the traced fields (which end at the sensor corner) grow by |m| / m_p
        grow = 1.5 * f / d / inf.pupil_magnification
        assert rel_diff(t.f_eq_px, ref.f_eq_px) <= grow + FLOOR
        assert rel_diff(t.field_rad, ref.field_rad) <= grow + FLOOR
        # the map itself: the field of each pixel radius
        assert rel_diff(t.field_of_radius(radii), ref.field_of_radius(radii)) <= grow + 1e-12
        assert abs(t.entrance_pupil_shift_mm - ref.entrance_pupil_shift_mm) <= 1e3 * f / d + 1e-12


def test_mapping_at_far_object_distances_launches_rays_at_the_lens(lens):
    # points at one distance from the pupil (validate's boards): the map tends to the
    # infinity map as the pupil's parallax, ∝ 1/D; rays from points 1e8 mm away used
    # to land 0.05 px off on the fisheye (sphere intersections far from the lens)
    p, inf = lens
    ref = lens_truth(from_paraxial(p, inf), SENSOR)
    shift = {}
    for d in (1e8, 1e10, 1e15, math.inf):
        t = lens_truth(from_paraxial(p, inf), SENSOR, object_distance_mm=d)
        assert len(t.height_px) == len(ref.height_px)
        shift[d] = t.height_px - ref.height_px
    big = np.argmax(np.abs(shift[1e8]))
    assert shift[1e8][big] * 1e8 == pytest.approx(shift[1e10][big] * 1e10, rel=0.01, abs=2e-3)
    assert np.max(np.abs(shift[1e15])) < 1e-10
    assert np.max(np.abs(shift[math.inf])) < 1e-10


# -- relative illumination: the lens vignetting path ------------------------------------


def test_relative_illumination_at_far_focus(lens):
    p, inf = lens
    f = inf.efl_mm
    ref = relative_illumination(p, heights=5, samples=32)
    for d in distances(f):
        ri = relative_illumination(p, heights=5, samples=32, focus_mm=d)
        grow = 1.5 * f / d / inf.pupil_magnification
        assert rel_diff(ri.image_height_mm[1:], ref.image_height_mm[1:]) <= grow + FLOOR
        assert np.max(np.abs(ri.relative_illumination - ref.relative_illumination)) <= f / d + FLOOR
        assert np.max(np.abs(ri.cos4 - ref.cos4)) <= f / d + FLOOR
        # E / L itself falls as 1 / N_w² (working f-number): 2 |m| / m_p, and more at the rim
        assert (
            rel_diff(ri.irradiance_per_radiance_sr, ref.irradiance_per_radiance_sr)
            <= 5 * f / d + FLOOR
        )


def test_spot_at_far_focus():
    p = load_lens("dgauss.50mm")
    ref = spot(p, 15.0, samples=41)
    for d in (1e10, 1e12, 1e15):
        s = spot(p, 15.0, samples=41, focus_mm=d)
        assert s.rays == ref.rays
        assert rel_diff(s.chief_height_mm, ref.chief_height_mm) <= 50 / d + FLOOR
        assert rel_diff(s.centroid_mm[1], ref.centroid_mm[1]) <= 50 / d + FLOOR
        # the spot's size follows the image plane, which moves f² / D (2.5e-7 mm at 1e10)
        assert abs(s.rms_radius_mm - ref.rms_radius_mm) <= 50**2 / d + 1e-15


# -- check-model -----------------------------------------------------------------------


def claimed(tmp_path, p, inf, pitch_mm=0.02):
    """A camval-JSON claim near the lens (pinhole5, or equidistant fisheye): values well off 0."""
    f = inf.f_eq_mm / pitch_mm
    fisheye = p.name.startswith("fisheye")
    doc = {
        "fx": f * 1.0005,
        "fy": f * 0.9995,
        "cx": 639.5 + 0.3,
        "cy": 479.5 - 0.2,
        "dist": [0.0] * (4 if fisheye else 5),
        "image_size": [1280, 960],
        "pixel_pitch_mm": pitch_mm,
        "camera_model": "fisheye" if fisheye else "pinhole5",
    }
    path = tmp_path / f"{p.name}.json"
    path.write_text(json.dumps(doc))
    return path


def test_check_model_at_far_focus(lens, tmp_path):
    p, inf = lens
    f = inf.efl_mm
    path = claimed(tmp_path, p, inf)
    ref = {c.name: c for c in check_model(p, path).comparisons}
    half_diagonal_px = math.hypot(1280, 960) / 2
    for d in distances(f):
        got = {c.name: c for c in check_model(p, path, focus_mm=d).comparisons}
        assert got.keys() == ref.keys()
        for name, c in got.items():
            assert c.passed == ref[name].passed, name
            diff = abs(c.value - ref[name].value)
            if c.unit == "%":
                # 100 x the relative change of f_eq, |m| / m_p
                bound = 100 * 1.5 * f / d / inf.pupil_magnification + 1e-12
            else:
                # px: the mapping's change over the sensor, plus the rotation fit's own
                # convergence (scipy least_squares at its default 1e-8 tolerances: up to
                # 1e-8 px on the maximum, a first-order quantity of the fitted rotation)
                floor = 2e-8 if name == "projection_difference_max" else 1e-10
                bound = half_diagonal_px * 2 * f / d + floor
            assert diff <= bound, (name, d, diff, bound)


# -- the CLI commands of the measurements ----------------------------------------------


@pytest.mark.parametrize("focus", ["5e9", "1e10", "1e12", "1e15"])
def test_cli_at_far_focus_exits_0_with_the_infinity_numbers(focus, capsys, tmp_path):
    def run(args):
        code = main(args)
        return code, json.loads(capsys.readouterr().out)

    base = ["lens", "distortion", "dgauss.50mm", "--fields", "5", "--json"]
    code, far = run([*base, "--focus-mm", focus])
    assert code == 0
    _, at_inf = run([*base, "--focus-mm", "inf"])
    d = float(focus)
    assert rel_diff(far["f_eq_mm"], at_inf["f_eq_mm"]) <= 50 / d + FLOOR
    for key in ("field_deg", "image_height_mm", "ideal_height_mm", "entrance_pupil_z_mm"):
        a, b = ([row[key] for row in doc["fields"]] for doc in (far, at_inf))
        assert rel_diff(a, b) <= 50 / d + FLOOR, key

    base = ["lens", "vignetting", "dgauss.50mm", "--heights", "3", "--samples", "16", "--json"]
    code, far = run([*base, "--focus-mm", focus])
    assert code == 0
    _, at_inf = run([*base, "--focus-mm", "inf"])
    for key in ("image_height_mm", "relative_illumination", "cos4"):
        a, b = ([row[key] for row in doc["samples"]] for doc in (far, at_inf))
        assert rel_diff(a, b) <= 50 / d + FLOOR, key

    p = load_lens("dgauss.50mm")
    inf = paraxial_analysis(p)
    path = claimed(tmp_path, p, inf)
    # a claim that passes (the focal error of the helper's claim alone fails)
    doc = json.loads(path.read_text())
    doc.update(fx=inf.f_eq_mm / 0.02, fy=inf.f_eq_mm / 0.02, cx=639.5, cy=479.5)
    truth = lens_truth(
        from_paraxial(p, inf), SensorModel(width_px=1280, height_px=960, pixel_pitch_um=20.0)
    )
    keep = (truth.height_px <= 800) & (truth.field_rad > 0)
    t, r = np.tan(truth.field_rad[keep]), truth.height_px[keep]
    fpx = truth.f_eq_px
    k = np.linalg.lstsq(fpx * np.stack([t**3, t**5, t**7], -1), r - fpx * t, rcond=None)[0]
    doc["dist"] = [k[0], k[1], 0.0, 0.0, k[2]]
    path.write_text(json.dumps(doc))
    base = ["check-model", "dgauss.50mm", "--claimed", str(path), "--json"]
    code, far = run([*base, "--focus-mm", focus])
    assert code == 0


def test_relative_illumination_names_a_missing_full_field_chief_ray(monkeypatch):
    # the far-focus failure showed as "no ray reaches the axis of the image; is the stop
    # open?": the full field's chief ray was lost and every image height became NaN
    import camval.trace.analysis as analysis

    monkeypatch.setattr(analysis, "full_field_rad", lambda *lens: math.radians(80.0))
    with pytest.raises(analysis.FieldError, match="full field 80°"):
        relative_illumination(load_lens("dgauss.50mm"), heights=3, samples=8)


# -- the render truth: where scene points image (PSF centroid and chief ray) ----------


def test_render_truth_of_far_scene_points_tends_to_the_infinity_image(lens):
    """Scene points 1e12 and 1e15 mm away image where the infinity chief rays do.

    The chief ray and the PSF rays are launched beside the lens, not at the point: a
    ray started 1e15 mm away meets the first sphere with its position rounded to
    about 0.1 mm. Between 1e12 and 1e15 mm the image moves by the pupil's parallax,
    ∝ 1/D (1e-12 of the height at most); the PSF centroid of a focused far point
    lies within its aberration spread of the chief ray.
    """
    from camval.models.geometric import geometric_model
    from camval.render.truth import image_points

    p, inf = lens
    from camval.trace.tracer import trace_rays

    g = lens_geometry(p, inf)
    theta = np.array([0.3, 0.6]) * min(full_field_rad(p, inf, g), math.radians(60.0))
    o, d, ok = chief_rays_toward(g, inf, theta, np.zeros_like(theta))
    assert ok.all()
    at_inf = trace_rays(
        g, o, d, wavelength_nm=inf.wavelength_nm, to_z_mm=inf.image_plane_z_mm
    ).origin[:, 1]
    model = geometric_model(
        from_paraxial(p, inf), max_film_radius_mm=1.2 * float(np.max(np.abs(at_inf)))
    )
    chief = {}
    for dist in (1e12, 1e15):
        pts = np.stack(
            [
                np.zeros_like(theta),
                dist * np.sin(theta),
                inf.entrance_pupil_z_mm - dist * np.cos(theta),
            ],
            axis=-1,
        )
        c_mm, cen_mm, found = image_points(model, pts)
        assert found.all()
        # the film is mirrored: a point at +y images at -y
        chief[dist] = -c_mm[:, 1]
        assert rel_diff(chief[dist], -at_inf) < 1e-9
        assert np.all(np.abs(cen_mm[:, 0]) < 1e-9)
        assert np.max(np.abs(cen_mm[:, 1] - c_mm[:, 1])) < 0.05
    assert rel_diff(chief[1e15], chief[1e12]) < 1e-9
