"""Tracing conic and even-asphere surfaces: closed forms, a reference tracer, backends."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from camval.optics import Material, Prescription, Surface, load_lens, paraxial_analysis
from camval.optics.glass import AIR
from camval.optics.lensfile import read_lens_toml
from camval.optics.prescription import surface_sag_mm
from camval.trace import tracer as tracer_module
from camval.trace.chief import trace_chief_rays
from camval.trace.tracer import ALIVE, CLIPPED, MISSED, TIR, lens_geometry, trace_rays

DATA = Path(__file__).resolve().parents[1] / "data"
LAM = 587.5618
N_GLASS = 1.5168


def lens(name):
    p = read_lens_toml(DATA / f"{name}.toml")
    par = paraxial_analysis(p)
    return p, par, lens_geometry(p, par)


def one_surface(front: Surface, semi_stop: float = 3.0) -> Prescription:
    """Stop, then ``front`` into glass, then a flat back: surface 2 is the one under test."""
    stop = Surface(math.inf, 2.0, AIR, semi_stop, is_stop=True)
    front = replace(front, thickness_mm=6.0, material=Material(n_d=N_GLASS, V_d=64.17))
    return Prescription("t", (stop, front, Surface(math.inf, 0.0, AIR, front.semi_diameter_mm)))


def through_surface(p: Prescription, o, d):
    """Trace rays (starting ahead of the lens) through surface 2 only (0-based 1)."""
    g = lens_geometry(p)
    return g, trace_rays(
        g,
        np.asarray(o, float),
        np.asarray(d, float),
        wavelength_nm=LAM,
        first_surface=1,
        last_surface=1,
    )


def snell(d, n, n1, n2):
    """Refract unit d at unit normal n (either orientation), vector form, independent."""
    n = n * np.sign(-(n * d).sum(-1, keepdims=True))  # face the incoming ray
    cosi = -(n * d).sum(-1, keepdims=True)
    eta = n1 / n2
    k = 1 - eta**2 * (1 - cosi**2)
    return eta * d + (eta * cosi - np.sqrt(k)) * n


# -- golden values from Optiland ---------------------------------------------------------

REF = json.loads((DATA / "reference_asphere.json").read_text())


@pytest.mark.parametrize("name", sorted(REF["lenses"]))
def test_against_optiland(name):
    ref = REF["lenses"][name]
    _p, par, g = lens(name)
    assert par.efl_mm == pytest.approx(ref["efl_mm"], abs=1e-6)
    assert par.bfl_mm == pytest.approx(ref["bfl_mm"], abs=1e-6)
    chief = trace_chief_rays(g, par, np.radians(ref["fields_deg"]))
    assert chief.found.all()
    h = np.abs(chief.image_height_mm)
    assert np.max(np.abs(h - np.asarray(ref["chief_height_mm"]))) < 1e-6
    # measured: |dEFL|, |dBFL| <= 5e-15 mm, chief heights <= 3e-14 mm (see the report)


# -- closed forms ------------------------------------------------------------------------


@pytest.mark.parametrize("h", [0.5, 1.7, 2.9])
def test_axial_ray_on_a_paraboloid(h):
    # z = r² / (2R) exactly; the normal there is (0, -r/R, 1) normalised
    radius = 8.0
    p = one_surface(Surface(radius, 0.0, AIR, 3.0, conic=-1.0))
    g, r = through_surface(p, [[0.0, h, -1.0]], [[0.0, 0.0, 1.0]])
    z0 = g.vertex_z_mm[1]
    assert r.status[0] == ALIVE
    assert np.allclose(r.origin[0], [0.0, h, z0 + h * h / (2 * radius)], rtol=0, atol=1e-12)
    n = np.array([0.0, -h / radius, 1.0]) / math.hypot(1.0, h / radius)
    want = snell(np.array([0.0, 0.0, 1.0]), n, 1.0, N_GLASS)
    assert np.allclose(r.direction[0], want, rtol=0, atol=1e-13)


@pytest.mark.parametrize("k", [-0.6, 0.8, -2.5])
def test_oblique_rays_on_conics_against_the_quadratic(k):
    # a conic is r² - 2Rz + (1 + k) z² = 0: a ray in it gives a quadratic in t
    radius, semi = 9.0, 3.0
    p = one_surface(Surface(radius, 0.0, AIR, semi, conic=k))
    rng = np.random.default_rng(4)
    n = 200
    o = np.stack([rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), np.full(n, -1.0)], -1)
    d = np.stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n), np.ones(n)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    g, r = through_surface(p, o, d)
    z0 = g.vertex_z_mm[1]
    p0 = o - [0.0, 0.0, z0]
    a = d[:, 0] ** 2 + d[:, 1] ** 2 + (1 + k) * d[:, 2] ** 2
    b = (
        2 * (p0[:, 0] * d[:, 0] + p0[:, 1] * d[:, 1] + (1 + k) * p0[:, 2] * d[:, 2])
        - 2 * radius * d[:, 2]
    )
    c = p0[:, 0] ** 2 + p0[:, 1] ** 2 + (1 + k) * p0[:, 2] ** 2 - 2 * radius * p0[:, 2]
    roots = np.stack(
        [(-b - np.sqrt(b * b - 4 * a * c)) / (2 * a), (-b + np.sqrt(b * b - 4 * a * c)) / (2 * a)],
        -1,
    )
    pts = p0[:, None, :] + roots[..., None] * d[:, None, :]
    # the vertex branch: |z| below the sag of the turning point, the root nearer the vertex
    t = np.where(np.abs(pts[:, 0, 2]) < np.abs(pts[:, 1, 2]), roots[:, 0], roots[:, 1])
    hit = p0 + t[:, None] * d
    inside = hit[:, 0] ** 2 + hit[:, 1] ** 2 <= semi**2
    assert np.array_equal(r.status == ALIVE, inside)
    assert np.max(np.abs(r.origin[inside] - (hit[inside] + [0, 0, z0]))) < 1e-12
    # the normal from the implicit function's gradient (x, y, (1 + k) z - R)
    grad = np.stack([hit[:, 0], hit[:, 1], (1 + k) * hit[:, 2] - radius], -1)
    grad /= np.linalg.norm(grad, axis=-1, keepdims=True)
    want = snell(d, grad, 1.0, N_GLASS)
    assert np.max(np.abs(r.direction[inside] - want[inside])) < 1e-12


def test_asphere_hit_lies_on_the_sag_and_normal_matches_finite_differences():
    s = Surface(7.0, 0.0, AIR, 3.0, conic=-0.7, asphere=(-4e-3, 6e-4, -3e-5), asphere_r2=0.01)
    p = one_surface(s)
    rng = np.random.default_rng(11)
    n = 300
    o = np.stack([rng.uniform(-2.5, 2.5, n), rng.uniform(-2.5, 2.5, n), np.full(n, -1.0)], -1)
    d = np.stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-0.4, 0.4, n), np.ones(n)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    g, r = through_surface(p, o, d)
    ok = r.status == ALIVE
    assert ok.sum() > 0.5 * n
    x, y, z = r.origin[ok].T
    rho = np.hypot(x, y)
    assert np.max(np.abs(z - g.vertex_z_mm[1] - surface_sag_mm(p.surfaces[1], rho))) < 1e-12
    # the hit is on the ray
    along = np.cross(r.origin[ok] - o[ok], d[ok])
    assert np.max(np.abs(along)) < 1e-12
    # normal from central differences of the sag (step 1e-5 mm: error ~ 1e-10)
    e = 1e-5
    f = p.surfaces[1]
    dzdx = (surface_sag_mm(f, np.hypot(x + e, y)) - surface_sag_mm(f, np.hypot(x - e, y))) / (2 * e)
    dzdy = (surface_sag_mm(f, np.hypot(x, y + e)) - surface_sag_mm(f, np.hypot(x, y - e))) / (2 * e)
    normal = np.stack([-dzdx, -dzdy, np.ones_like(x)], -1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    want = snell(d[ok], normal, 1.0, N_GLASS)
    assert np.max(np.abs(r.direction[ok] - want)) < 1e-8


# -- robustness --------------------------------------------------------------------------


def test_rim_and_grazing_rays_converge_or_die_cleanly():
    p, _par, g = lens("asphere_phone")
    # rays parallel to the axis reaching surface 2 at 0.999 of its semi-diameter, all azimuths
    semi = p.surfaces[1].semi_diameter_mm
    phi = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    rho = 0.999 * semi
    o = np.stack([rho * np.cos(phi), rho * np.sin(phi), np.full_like(phi, -0.5)], -1)
    d = np.tile([0.0, 0.0, 1.0], (len(phi), 1))
    r = trace_rays(g, o, d, wavelength_nm=LAM, first_surface=1, last_surface=1)
    assert (r.status == ALIVE).all()
    z = r.origin[:, 2] - g.vertex_z_mm[1]
    assert np.max(np.abs(z - surface_sag_mm(p.surfaces[1], np.hypot(*r.origin[:, :2].T)))) < 1e-12
    assert np.max(np.abs(np.hypot(*r.origin[:, :2].T) - rho)) < 1e-12
    # grazing rays: 85 to 89.9 degrees off the axis, through the surface's whole height
    rng = np.random.default_rng(5)
    n = 4000
    ang = np.radians(rng.uniform(85.0, 89.9, n))
    az = rng.uniform(0, 2 * np.pi, n)
    d = np.stack([np.sin(ang) * np.cos(az), np.sin(ang) * np.sin(az), np.cos(ang)], -1)
    start = np.stack(
        [
            rng.uniform(-1, 1, n),
            rng.uniform(-1, 1, n),
            g.vertex_z_mm[1] + rng.uniform(-0.2, 0.05, n),
        ],
        -1,
    )
    o = start - 3.0 * d
    r = trace_rays(g, o, d, wavelength_nm=LAM, first_surface=1, last_surface=1)
    assert np.isfinite(r.origin).all() and np.isfinite(r.direction).all()
    assert set(np.unique(r.status)) <= {ALIVE, MISSED, CLIPPED, TIR}
    live = r.status == ALIVE
    assert live.sum() > 100
    z = r.origin[live, 2] - g.vertex_z_mm[1]
    rr = np.hypot(*r.origin[live, :2].T)
    assert np.max(np.abs(z - surface_sag_mm(p.surfaces[1], rr))) < 1e-11
    assert np.allclose(np.linalg.norm(r.direction[live], axis=-1), 1.0, atol=1e-12)


def test_rays_that_miss_the_asphere_are_missed_not_nan():
    _p, _par, g = lens("asphere_singlet")
    zk = g.vertex_z_mm[1]
    o = np.array(
        [
            [0.0, -10.0, zk + 3.0],  # across, beyond the sag: no root at all
            [0.0, 0.0, zk + 2.0],  # past the surface, going on: nothing ahead
            [0.0, 1.0, zk - 1.0],  # going away from it
            [0.0, 20.0, zk - 1.0],  # toward the axis but ending far outside
        ]
    )
    d = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 0.6, 0.8]])
    for backend in ("numpy", "torch"):
        oo = o if backend == "numpy" else torch.from_numpy(o)
        dd = d if backend == "numpy" else torch.from_numpy(d)
        r = trace_rays(g, oo, dd, wavelength_nm=LAM, first_surface=1, last_surface=1)
        status = np.asarray(r.status)
        assert (status[:3] == MISSED).all(), backend
        assert status[3] in (MISSED, CLIPPED)
        assert (
            np.isfinite(np.asarray(r.origin)).all() and np.isfinite(np.asarray(r.direction)).all()
        )
    from camval.trace.fused import trace_rays_fused

    f = trace_rays_fused(g, o, d, wavelength_nm=LAM)
    assert (f.status[:3] == MISSED).all() and np.isfinite(f.origin).all()


# -- backends ----------------------------------------------------------------------------


def random_rays(g, par, n, toward, seed=0):
    rng = np.random.default_rng(seed)
    semi = max(g.semi_diameter_mm)
    if toward == "film":
        o = np.stack(
            [rng.uniform(-semi, semi, n), rng.uniform(-semi, semi, n), np.full(n, -1.0)], -1
        )
        sign = 1.0
    else:
        o = np.stack(
            [
                rng.uniform(-semi, semi, n),
                rng.uniform(-semi, semi, n),
                np.full(n, par.image_plane_z_mm),
            ],
            -1,
        )
        sign = -1.0
    th = rng.uniform(-0.45, 0.45, (n, 2))
    d = np.stack([np.sin(th[:, 0]), np.sin(th[:, 1]), sign * np.ones(n)], -1)
    return o, d / np.linalg.norm(d, axis=-1, keepdims=True)


@pytest.mark.parametrize("name", ["asphere_singlet", "asphere_phone"])
@pytest.mark.parametrize("toward", ["film", "scene"])
def test_numpy_torch_fused_agree(name, toward):
    from camval.trace.fused import trace_rays_fused

    _p, par, g = lens(name)
    o, d = random_rays(g, par, 6000, toward)
    to_z = par.image_plane_z_mm if toward == "film" else -3.0
    ref = trace_rays(g, o, d, wavelength_nm=LAM, toward=toward, to_z_mm=to_z)
    ok = ref.alive
    assert 200 < ok.sum() < len(ok)
    t64 = trace_rays(
        g, torch.from_numpy(o), torch.from_numpy(d), wavelength_nm=LAM, toward=toward, to_z_mm=to_z
    )
    fast = trace_rays_fused(g, o, d, wavelength_nm=LAM, toward=toward, to_z_mm=to_z)
    for other in (t64, fast):
        assert np.array_equal(np.asarray(other.status), ref.status)
        assert np.array_equal(np.asarray(other.surface), ref.surface)
        assert np.max(np.abs(np.asarray(other.origin)[ok] - ref.origin[ok])) < 1e-9
        assert np.max(np.abs(np.asarray(other.direction)[ok] - ref.direction[ok])) < 1e-9
    # float32: the tolerance follows the dtype; positions within a few eps32 x scale per surface
    t32 = trace_rays(
        g,
        torch.from_numpy(o).float(),
        torch.from_numpy(d).float(),
        wavelength_nm=LAM,
        toward=toward,
        to_z_mm=to_z,
    )
    alive32 = t32.alive.numpy()
    both = ok & alive32
    assert both.sum() > 0.99 * ok.sum()
    scale = max(abs(par.image_plane_z_mm), max(g.semi_diameter_mm))
    bound = 4 * len(g.vertex_z_mm) * float(np.finfo(np.float32).eps) * scale
    assert np.max(np.abs(t32.origin.numpy()[both] - ref.origin[both])) < bound
    assert np.isfinite(t32.origin.numpy()).all()


def with_terms_to_a20(p: Prescription) -> Prescription:
    """``p`` with A14 ... A20 added to every aspheric surface, each worth ~1e-3 mm at its rim."""
    surfaces = []
    for s in p.surfaces:
        if s.is_aspheric:
            h = s.semi_diameter_mm
            extra = tuple(sign * 1e-3 / h ** (14 + 2 * j) for j, sign in enumerate((1, -1, 1, -1)))
            s = replace(s, asphere=(*s.asphere, 0.0, 0.0, 0.0, 0.0, 0.0)[:5] + extra)
        surfaces.append(s)
    return replace(p, surfaces=tuple(surfaces))


@pytest.mark.parametrize(
    "name", ["canon.rf16mm.f2.8.stm", "canon.rf50mm.f1.8.stm", "nikon.z14-30mm.f4.s", "to_a20"]
)
def test_fused_against_numpy_ray_for_ray_with_terms_beyond_a8(name):
    """The shipped patent lenses carry A10 and A12 (the fused kernel's 6-term Horner form);
    ``to_a20`` adds A14 ... A20 to the RF 50 (its 10-term form). Each ray: same fate, same
    surface, and position and direction within 1e-9 of numpy (measured: bit for bit)."""
    from camval.trace.fused import trace_rays_fused

    if name == "to_a20":
        p = with_terms_to_a20(load_lens("canon.rf50mm.f1.8.stm"))
        assert max(len(s.asphere) for s in p.surfaces) == 9
    else:
        p = load_lens(name)
        assert max(len(s.asphere) for s in p.surfaces) >= 4  # beyond A8 (A4 is the first)
    par = paraxial_analysis(p)
    g = lens_geometry(p, par)
    o, d = random_rays(g, par, 60000, "film", seed=5)
    # aim through the front of the lens: start 1 mm before its first vertex
    o[:, 2] = g.vertex_z_mm[0] - 1.0
    o[:, :2] *= 0.6
    ref = trace_rays(g, o, d, wavelength_nm=LAM, to_z_mm=par.image_plane_z_mm)
    fast = trace_rays_fused(g, o, d, wavelength_nm=LAM, to_z_mm=par.image_plane_z_mm)
    ok = ref.alive
    assert ok.sum() > 500, ok.sum()  # measured 523 (Z 14-30) to 29167 (RF 50)
    assert np.array_equal(fast.status, ref.status)
    assert np.array_equal(fast.surface, ref.surface)
    assert np.max(np.abs(fast.origin[ok] - ref.origin[ok])) < 1e-9
    assert np.max(np.abs(fast.direction[ok] - ref.direction[ok])) < 1e-9


def test_torch_gradient_through_aspheres_matches_finite_differences():
    _p, par, g = lens("asphere_phone")
    h = torch.tensor([0.3, 0.55], dtype=torch.float64, requires_grad=True)
    zero = torch.zeros_like(h)
    o = torch.stack([zero, h, zero - 0.5], -1)
    d = torch.stack([zero, zero, zero + 1.0], -1)
    r = trace_rays(g, o, d, wavelength_nm=LAM, to_z_mm=par.image_plane_z_mm)
    assert r.alive.all()
    (grad,) = torch.autograd.grad(r.origin[:, 1].sum(), h)
    e = 1e-6
    hs = np.array([0.3, 0.55])
    plus = trace_rays(g, *parallel(hs + e), wavelength_nm=LAM, to_z_mm=par.image_plane_z_mm)
    minus = trace_rays(g, *parallel(hs - e), wavelength_nm=LAM, to_z_mm=par.image_plane_z_mm)
    fd = (plus.origin[:, 1] - minus.origin[:, 1]) / (2 * e)
    assert np.all(np.isfinite(grad.numpy()))
    assert np.allclose(grad.numpy(), fd, rtol=0, atol=1e-6)


def parallel(h):
    o = np.stack([np.zeros_like(h), h, np.full_like(h, -0.5)], -1)
    return o, np.tile([0.0, 0.0, 1.0], (len(h), 1))


def test_fused_render_of_an_aspheric_lens_matches_numpy():
    from camval.models import make_model
    from camval.render.renderer import film_irradiance
    from camval.sensor.spec import SensorModel
    from camval.targets.definitions import load_target

    p = read_lens_toml(DATA / "asphere_singlet.toml")
    par = paraxial_analysis(p)
    tiny = SensorModel(width_px=24, height_px=16, pixel_pitch_um=400.0)
    m = make_model("geometric", p, max_film_radius_mm=tiny.half_diagonal_mm * 1.01)
    flat = load_target("flat_field")
    a = film_irradiance(m, par, flat, None, tiny, spp=4, seed=3, fused=True)
    b = film_irradiance(m, par, flat, None, tiny, spp=4, seed=3, fused=False)
    assert np.max(b) > 0
    assert np.max(np.abs(a - b)) <= 1e-12 * np.max(b)


# -- spheres keep the old arithmetic -------------------------------------------------------


def sphere_reference(g, o, d, n_media, to_z):
    """The sphere-only tracer as it was before aspheres (toward the film, no Fresnel)."""
    x, y, z = o[:, 0].copy(), o[:, 1].copy(), o[:, 2].copy()
    dx, dy, dz = d[:, 0].copy(), d[:, 1].copy(), d[:, 2].copy()
    alive = np.ones(len(x), bool)
    for k in range(len(g.vertex_z_mm)):
        zk, c, semi = g.vertex_z_mm[k], g.curvature_per_mm[k], g.semi_diameter_mm[k]
        pz = z - zk
        with np.errstate(divide="ignore", invalid="ignore"):
            if c == 0.0:
                hit = dz != 0
                t = -pz / np.where(hit, dz, 1.0)
                hit &= t >= -1e-9
            else:
                b = c * (x * dx + y * dy + pz * dz) - dz
                cc = c * (x * x + y * y + pz * pz) - 2.0 * pz
                disc = b * b - c * cc
                q = -b - np.copysign(np.sqrt(np.maximum(disc, 0.0)), b)
                t1 = cc / np.where(q != 0, q, 1.0)
                t2 = q / c
                ok1 = (disc >= 0) & (q != 0) & (t1 >= -1e-9) & (c * (pz + t1 * dz) < 1.0)
                ok2 = (disc >= 0) & (t2 >= -1e-9) & (c * (pz + t2 * dz) < 1.0)
                t = np.where(ok1 & (~ok2 | (t1 <= t2)), t1, t2)
                hit = ok1 | ok2
        t = np.where(hit, t, 0.0)
        x, y, zl = x + t * dx, y + t * dy, pz + t * dz
        z = zl + zk
        alive &= hit & (x * x + y * y <= semi * semi)
        if g.same_medium[k]:
            continue
        nx, ny, nz = c * x, c * y, c * zl - 1.0
        cosi = -(nx * dx + ny * dy + nz * dz)
        eta = n_media[k] / n_media[k + 1]
        k2 = 1.0 - eta * eta * (1.0 - cosi * cosi)
        alive &= k2 >= 0
        g2 = eta * cosi - np.copysign(np.sqrt(np.maximum(k2, 0.0)), cosi)
        dx = np.where(alive, eta * dx + g2 * nx, dx)
        dy = np.where(alive, eta * dy + g2 * ny, dy)
        dz = np.where(alive, eta * dz + g2 * nz, dz)
    t = np.where(alive & (dz != 0), (to_z - z) / np.where(dz != 0, dz, 1.0), 0.0)
    return np.stack([x + t * dx, y + t * dy, z + t * dz], -1), alive


def test_spherical_lens_takes_the_old_path_bit_for_bit(monkeypatch):
    p = load_lens("dgauss.50mm")
    par = paraxial_analysis(p)
    g = lens_geometry(p, par)
    assert not any(g.aspheric)

    def forbidden(*args, **kwargs):
        raise AssertionError("a spherical surface took the asphere path")

    monkeypatch.setattr(tracer_module, "_asphere_hit", forbidden)
    monkeypatch.setattr(tracer_module, "_asphere_terms", forbidden)
    o, d = random_rays(g, par, 5000, "film", seed=2)
    o[:, 2] = -5.0
    r = trace_rays(g, o, d, wavelength_nm=LAM, to_z_mm=par.image_plane_z_mm)
    want, alive = sphere_reference(g, o, d, g.indices(LAM), par.image_plane_z_mm)
    assert np.array_equal(r.alive, alive) and 0 < alive.sum() < len(alive)
    assert np.array_equal(r.origin[alive], want[alive])
    from camval.trace.fused import trace_rays_fused

    f = trace_rays_fused(g, o, d, wavelength_nm=LAM, to_z_mm=par.image_plane_z_mm)
    assert np.array_equal(f.origin[alive], want[alive])


def test_drawing_uses_the_real_sag(tmp_path, monkeypatch):
    from camval.trace import draw

    p = read_lens_toml(DATA / "asphere_phone.toml")
    seen = []

    def spy(surface, r_mm):
        seen.append(surface)
        return surface_sag_mm(surface, r_mm)

    monkeypatch.setattr(draw, "surface_sag_mm", spy)
    out = draw.draw_lens(p, tmp_path / "phone.png", rays_per_fan=3)
    assert out.stat().st_size > 1000
    drawn = {id(s) for s in seen}
    assert all(id(s) in drawn for s in p.surfaces if s.is_aspheric)
