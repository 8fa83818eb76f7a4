"""camval.calibrate.splined against mrcal's own LENSMODEL_SPLINED_STEREOGRAPHIC.

One run of the system python (Debian's python3-mrcal) projects, unprojects and
places the knots for every case; the tests compare camval's numbers with those,
with closed forms, and torch with numpy.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from camval.calibrate.splined import (
    SplineConfig,
    SplinedModelError,
    fov_x_for,
    knots,
    parse_lensmodel,
    project_splined,
    project_splined_torch,
    unproject_splined,
)
from camval.errors import CamvalError
from tests.conftest import system_mrcal

CASES = {
    "cubic-16x12": SplineConfig(order=3, nx=16, ny=12, fov_x_deg=100.0),
    "quadratic-16x12": SplineConfig(order=2, nx=16, ny=12, fov_x_deg=100.0),
    "cubic-10x7-wide": SplineConfig(order=3, nx=10, ny=7, fov_x_deg=120.0),
    "quadratic-10x7-wide": SplineConfig(order=2, nx=10, ny=7, fov_x_deg=120.0),
}
# the antipode, the origin, and a point a rounding away from the antipode
SPECIAL = np.array([[0.0, 0.0, -2.0], [0.0, 0.0, 0.0], [1e-300, 0.0, -1.0]])
BEHIND = np.array([[1.0, 2.0, -3.0], [-0.3, 0.2, -0.1], [0.5, -0.4, -0.05]])


def _support_edges(config: SplineConfig) -> tuple[float, float]:
    """Half-widths of the fully supported region in u, from mrcal's documented rule."""
    margin = 2 if config.order == 3 else 1
    ex = 2.0 * math.tan(math.radians(config.fov_x_deg) / 4.0)
    return ex, ex * (config.ny - 1 - margin) / (config.nx - 1 - margin)


def _rays(u: np.ndarray) -> np.ndarray:
    """Unit rays with stereographic coordinates u (inverse stereographic map)."""
    n2 = np.sum(u * u, axis=1)
    return np.column_stack([u, 1.0 - n2 / 4.0]) / (1.0 + n2 / 4.0)[:, None]


def _case(config: SplineConfig, seed: int = 7) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    intrinsics = np.r_[700.0, 690.0, 639.5, 479.5, rng.uniform(-0.05, 0.05, config.n_values)]
    edges = np.array(_support_edges(config))
    inside = _rays(rng.uniform(-0.999, 0.999, (300, 2)) * edges)
    around = rng.uniform(-1.3, 1.3, (600, 2))
    around = around[np.abs(around).max(axis=1) > 1.02][:150] * edges
    ranges = rng.uniform(0.5, 5.0, (450, 1))
    return {
        "intrinsics": intrinsics,
        "inside": inside * ranges[:300],
        "outside": _rays(around) * ranges[300 : 300 + len(around)],
    }


@pytest.fixture(scope="module")
def mrcal_numbers(tmp_path_factory) -> dict[str, dict]:
    """mrcal's projections, unprojections and knots for every case, in one run."""
    data = {}
    for name, config in CASES.items():
        case = _case(config)
        points = np.concatenate([case["inside"], case["outside"], BEHIND, SPECIAL])
        pixels = project_splined(case["inside"], case["intrinsics"], config)
        data[name] = {
            "model": config.lensmodel(),
            "intrinsics": case["intrinsics"].tolist(),
            "points": points.tolist(),
            "pixels": pixels.tolist(),
        }
    path = tmp_path_factory.mktemp("splined") / "cases.json"  # too long for an argument
    path.write_text(json.dumps(data), encoding="utf-8")
    code = f"""
import json
import pathlib
import mrcal
import numpy as np
out = {{}}
for name, d in json.loads(pathlib.Path({str(path)!r}).read_text()).items():
    i = np.array(d["intrinsics"])
    out[name] = {{
        "q": mrcal.project(np.array(d["points"]), d["model"], i).tolist(),
        "v": mrcal.unproject(np.array(d["pixels"]), d["model"], i, normalize=True).tolist(),
        "knots": [k.tolist() for k in mrcal.knots_for_splined_models(d["model"])],
        "n_params": mrcal.lensmodel_num_params(d["model"]),
    }}
print(json.dumps(out))
"""
    return json.loads(system_mrcal(code))


@pytest.mark.parametrize("name", CASES)
def test_projection_matches_mrcal_inside_and_outside_the_knot_grid(name, mrcal_numbers):
    config, case = CASES[name], _case(CASES[name])
    ours = project_splined(
        np.concatenate([case["inside"], case["outside"], BEHIND, SPECIAL]),
        case["intrinsics"],
        config,
    )
    theirs = np.array(mrcal_numbers[name]["q"], dtype=float)
    n_front = len(case["inside"]) + len(case["outside"])
    assert len(case["outside"]) > 100  # the extrapolated edge patches are exercised
    err = np.abs(ours[:n_front] - theirs[:n_front]).max()
    assert err < 1e-9, err
    # behind the camera mrcal extrapolates to huge but finite pixels: relative match
    np.testing.assert_allclose(ours[n_front:-3], theirs[n_front:-3], rtol=1e-12)
    assert np.isnan(theirs[-3:]).all() and np.isnan(ours[-3:]).all()
    assert mrcal_numbers[name]["n_params"] == 4 + config.n_values


@pytest.mark.parametrize("name", CASES)
def test_knots_match_mrcal(name, mrcal_numbers):
    ux, uy = knots(CASES[name])
    mx, my = (np.array(k) for k in mrcal_numbers[name]["knots"])
    assert ux.shape == mx.shape and uy.shape == my.shape
    np.testing.assert_allclose(ux, mx, rtol=0, atol=1e-15)
    np.testing.assert_allclose(uy, my, rtol=0, atol=1e-15)
    # the documented rule: the supported region's x edge is 2 tan(fov_x / 4)
    margin = CASES[name].order - 1
    step = ux[1] - ux[0]
    np.testing.assert_allclose(
        step * (CASES[name].nx - 1 - margin) / 2, _support_edges(CASES[name])[0]
    )


@pytest.mark.parametrize("name", CASES)
def test_unproject_inverts_projection_and_matches_mrcal(name, mrcal_numbers):
    config, case = CASES[name], _case(CASES[name])
    rays = case["inside"] / np.linalg.norm(case["inside"], axis=1, keepdims=True)
    pixels = project_splined(case["inside"], case["intrinsics"], config)
    back = unproject_splined(pixels, case["intrinsics"], config)
    assert not np.isnan(back).any()
    angle = 2 * np.arcsin(np.minimum(np.linalg.norm(back - rays, axis=1) / 2, 1)).max()
    assert angle < 1e-9, angle
    reprojected = project_splined(back, case["intrinsics"], config)
    assert np.abs(reprojected - pixels).max() < 1e-9
    theirs = np.array(mrcal_numbers[name]["v"])
    assert np.abs(back - theirs).max() < 1e-8


def test_unproject_gives_nan_where_it_does_not_converge():
    config = CASES["cubic-16x12"]
    case = _case(config)
    pixels = project_splined(case["inside"][:20], case["intrinsics"], config)
    pixels[3] = np.nan
    rays = unproject_splined(pixels, case["intrinsics"], config)
    assert np.isnan(rays[3]).all() and not np.isnan(np.delete(rays, 3, axis=0)).any()
    # no iterations allowed: the spline-free start is pixels away, so nothing passes
    assert np.isnan(unproject_splined(pixels, case["intrinsics"], config, max_iter=0)).all()


@pytest.mark.parametrize("order", [2, 3])
def test_zero_spline_is_the_plain_stereographic_projection(order):
    config = SplineConfig(order=order, nx=9, ny=6, fov_x_deg=90.0)
    rng = np.random.default_rng(3)
    fx, fy, cx, cy = 812.0, 790.0, 511.5, 383.5
    theta = rng.uniform(0.0, math.radians(170.0), 200)  # far outside the knot grid too
    phi = rng.uniform(-math.pi, math.pi, 200)
    points = np.column_stack(
        [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]
    ) * rng.uniform(0.1, 10.0, (200, 1))
    radius = 2.0 * np.tan(theta / 2.0)
    expected = np.column_stack([fx * radius * np.cos(phi) + cx, fy * radius * np.sin(phi) + cy])
    intrinsics = np.r_[fx, fy, cx, cy, np.zeros(config.n_values)]
    np.testing.assert_allclose(project_splined(points, intrinsics, config), expected, atol=1e-9)
    back = unproject_splined(expected, intrinsics, config)
    np.testing.assert_allclose(back, points / np.linalg.norm(points, axis=1)[:, None], atol=1e-12)


@pytest.mark.parametrize(("order", "weight"), [(3, (2 / 3) ** 2), (2, (3 / 4) ** 2)])
def test_spline_values_are_interleaved_per_knot_row_major_by_y(order, weight):
    """A knot's value k sits at intrinsics[4 + 2 (iy Nx + ix) + k]; at the knot it weighs w²."""
    config = SplineConfig(order=order, nx=10, ny=7, fov_x_deg=120.0)
    ux, uy = knots(config)
    ix, iy = 6, 2
    for k in (0, 1):
        intrinsics = np.r_[500.0, 500.0, 0.0, 0.0, np.zeros(config.n_values)]
        intrinsics[4 + 2 * (iy * config.nx + ix) + k] = 0.01
        at_knot = _rays(np.array([[ux[ix], uy[iy]]]))
        q = project_splined(at_knot, intrinsics, config)[0]
        expected = 500.0 * np.array([ux[ix], uy[iy]])
        expected[k] += 500.0 * 0.01 * weight
        np.testing.assert_allclose(q, expected, atol=1e-9)


def test_torch_projection_equals_numpy_and_its_jacobians_match_finite_differences():
    torch = pytest.importorskip("torch")
    config = CASES["cubic-10x7-wide"]
    case = _case(config)
    points = np.concatenate([case["inside"][:40], case["outside"][:20], BEHIND, SPECIAL])
    ours = project_splined(points, case["intrinsics"], config)
    tq = project_splined_torch(torch.tensor(points), torch.tensor(case["intrinsics"]), config)
    assert tq.dtype == torch.float64
    np.testing.assert_array_equal(np.isnan(tq.numpy()), np.isnan(ours))
    n_front = 60
    assert np.abs(tq.numpy()[:n_front] - ours[:n_front]).max() < 1e-12
    np.testing.assert_allclose(tq.numpy()[n_front:-3], ours[n_front:-3], rtol=1e-14)

    def project(p, i):
        return project_splined_torch(p, i, config)

    p0 = np.concatenate([case["inside"][:4], case["outside"][:2]])
    args = (torch.tensor(p0), torch.tensor(case["intrinsics"]))
    fwd = torch.func.jacfwd(project, argnums=(0, 1))(*args)
    rev = torch.autograd.functional.jacobian(project, args)
    funcs = (
        lambda p: project_splined(p, case["intrinsics"], config),
        lambda i: project_splined(p0, i, config),
    )
    for j_fwd, j_rev, func, x in zip(fwd, rev, funcs, (p0, case["intrinsics"]), strict=True):
        np.testing.assert_allclose(j_fwd.numpy(), j_rev.numpy(), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(j_fwd.numpy(), _central_difference(func, x), atol=1e-5)
    assert np.abs(fwd[1].numpy()[..., 4:]).max() > 100  # the spline values do move pixels


def _central_difference(func, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    out = np.empty(func(x).shape + x.shape)
    for index in np.ndindex(x.shape):
        step = np.zeros_like(x)
        step[index] = h
        out[(..., *index)] = (func(x + step) - func(x - step)) / (2 * h)
    return out


def test_parse_lensmodel_round_trips():
    for config in [*CASES.values(), SplineConfig(), SplineConfig(2, 30, 20, 170)]:
        name = config.lensmodel()
        assert name.startswith("LENSMODEL_SPLINED_STEREOGRAPHIC_order=")
        assert parse_lensmodel(name) == config
    assert SplineConfig().lensmodel() == (
        "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=100"
    )
    assert SplineConfig().n_values == 2 * 16 * 12


@pytest.mark.parametrize(
    ("name", "named"),
    [
        ("LENSMODEL_OPENCV8", "LENSMODEL_OPENCV8"),
        ("LENSMODEL_SPLINED_STEREOGRAPHIC", "_order="),
        ("LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12", "fov_x_deg"),
        ("LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=x_fov_x_deg=100", "_Ny="),
        ("LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=100.5", "'.5'"),
        ("LENSMODEL_SPLINED_STEREOGRAPHIC_order=4_Nx=16_Ny=12_fov_x_deg=100", "order=4"),
        ("LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=3_Ny=12_fov_x_deg=100", "nx=3"),
        ("LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=360", "fov_x_deg=360"),
    ],
)
def test_parse_lensmodel_rejects_a_malformed_string_naming_it(name, named):
    with pytest.raises(SplinedModelError) as caught:
        parse_lensmodel(name)
    assert isinstance(caught.value, CamvalError) and isinstance(caught.value, ValueError)
    assert name in str(caught.value) and named in str(caught.value)


def test_bad_configurations_and_intrinsics_are_refused():
    with pytest.raises(SplinedModelError, match=r"fov_x_deg=100\.5"):
        SplineConfig(fov_x_deg=100.5)
    with pytest.raises(SplinedModelError, match="ny=2"):
        SplineConfig(order=2, ny=2)
    with pytest.raises(SplinedModelError, match=r"\(388,\)"):
        project_splined(np.ones((2, 3)), np.ones(10), SplineConfig())


def test_fov_x_for_covers_the_field():
    for half in (0.3, 0.9, 1.6):
        fov = fov_x_for(half)
        assert fov == round(fov) and fov > math.degrees(2 * half)
        config = SplineConfig(nx=12, ny=9, fov_x_deg=fov)
        edge = _support_edges(config)[0]
        assert 2 * math.atan(edge / 2) >= half
    with pytest.raises(SplinedModelError):
        fov_x_for(math.pi)
