"""The figures of the camera-model table, each against a computation written here.

The reference: chief rays traced here from the centre of the stop (a dense fan of
stop angles, out of the front of the lens and on to the image plane), scene points
on spheres around the paraxial entrance pupil found by intersecting those rays, the
pixel grid's rays by interpolating that fan, every family's projection written out
by hand (no OpenCV), and the radial families' optimum by linear least squares (their
image radius is linear in ``f`` and ``f k_i``). Neither ``lens_truth`` nor the
table's fit is used.

The table interpolates its truth linearly between 481 fields: on the RF 16 mm
(fields to 59°) that costs its residuals up to 0.010 px, on the double-Gauss
(to 24°) 4e-4 px; the bounds below sit just above what was measured.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from camval.cli import main
from camval.models.camera_fit import fit_camera_models
from camval.optics import load_lens, paraxial_analysis
from camval.sensor.spec import SensorModel
from camval.trace.tracer import lens_geometry, trace_rays
from tests.conftest import system_mrcal

FULL_FRAME_6UM = SensorModel(width_px=6000, height_px=4000, pixel_pitch_um=6.0)
WIDE = "canon.rf16mm.f2.8.stm"  # every family leaves 0.028 px or more: all figures count
FAMILIES = [
    "pinhole0",
    "pinhole_k1",
    "pinhole_k1k2",
    "pinhole5",
    "rational8",
    "thinprism12",
    "fisheye",
    "omnidir",
    "ds",
    "eucm",
    "splined",
]
# radial families: image radius = sum of a_j x^(2j+1), x = tan θ (pinhole) or θ (fisheye)
RADIAL_TERMS = {"pinhole0": 1, "pinhole_k1": 2, "pinhole_k1k2": 3, "pinhole5": 4, "fisheye": 5}
NESTED_RADIAL = ["pinhole0", "pinhole_k1", "pinhole_k1k2", "pinhole5"]


def _chief_fan(lens, count=20001):
    """Chief rays by their angle at the stop centre, out to where the lens clips them.

    Returns the paraxial data, the object-space rays (a point on each, its direction
    toward the lens) and the image height of each, mm.
    """
    p = load_lens(lens)
    par = paraxial_analysis(p)
    g = lens_geometry(p, par)
    s = g.stop_index
    phi = np.linspace(0.0, math.radians(89.0), count)
    o = np.zeros((count, 3))
    o[:, 2] = g.vertex_z_mm[s]
    back = np.stack([np.zeros(count), -np.sin(phi), -np.cos(phi)], axis=-1)
    lam = par.wavelength_nm
    front = trace_rays(
        g, o, back, wavelength_nm=lam, toward="scene", first_surface=s - 1, last_surface=0
    )
    image = trace_rays(
        g, o, -back, wavelength_nm=lam, first_surface=s + 1, to_z_mm=par.image_plane_z_mm
    )
    alive = np.asarray(front.alive) & np.asarray(image.alive)
    end = count if alive.all() else int(np.argmin(alive))
    height = np.abs(image.origin[:end, 1])
    assert end > 1000 and np.all(np.diff(height) > 0)
    return par, front.origin[:end], -front.direction[:end], height


def _field(par, origin, direction, distance_mm):
    """Field angle at which the paraxial entrance pupil sees each ray's scene point.

    The point lies on the ray at ``distance_mm`` from the pupil (infinity: the ray's
    own angle to the axis).
    """
    if math.isinf(distance_mm):
        return np.arctan2(np.abs(direction[:, 1]), direction[:, 2])
    pupil = np.array([0.0, 0.0, par.entrance_pupil_z_mm])
    q = origin - pupil
    b = np.sum(direction * q, axis=-1)
    t = b + np.sqrt(b * b - np.sum(q * q, axis=-1) + distance_mm**2)
    point = origin - t[:, None] * direction
    return np.arctan2(np.abs(point[:, 1]), pupil[2] - point[:, 2])


def _reference(lens, sensor, distances_mm):
    """The table's samples, computed here: pixels, their rays, radius, field, corner flags."""
    par, origin, direction, height_mm = _chief_fan(lens)
    w, h = sensor.width_px, sensor.height_px
    rows = max(3, round(41 * h / w))  # the table's grid: 41 columns, square cells
    gu, gv = np.meshgrid(np.linspace(0, w - 1, 41), np.linspace(0, h - 1, rows))
    uv = np.stack([gu.ravel(), gv.ravel()], axis=-1)
    du, dv = uv[:, 0] - (w - 1) / 2, uv[:, 1] - (h - 1) / 2
    radius = np.hypot(du, dv)
    pitch = sensor.pixel_pitch_um / 1000.0
    assert radius.max() * pitch < height_mm[-1]  # the lens covers the whole sensor
    corner = radius == radius.max()
    assert corner.sum() == 4
    out = {"uv": [], "rays": [], "radius": [], "field": [], "corner": []}
    for d in distances_mm:
        theta = np.interp(radius * pitch, height_mm, _field(par, origin, direction, d))
        c = np.divide(du, radius, out=np.zeros_like(du), where=radius > 0)
        s = np.divide(dv, radius, out=np.zeros_like(dv), where=radius > 0)
        rays = np.stack([np.sin(theta) * c, np.sin(theta) * s, np.cos(theta)], axis=-1)
        for key, value in zip(out, (uv, rays, radius, theta, corner), strict=True):
            out[key].append(value)
    ref = {k: np.concatenate(v) for k, v in out.items()}
    ref["fan"] = (par, origin, direction, height_mm)
    return ref


def _project(family, rays, K, dist, xi):
    """Pixels of camera-frame rays by each family's equations, written out."""
    x, y, z = rays.T
    if family in ("pinhole5", "rational8", "thinprism12"):
        k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = np.pad(dist, (0, 12 - len(dist)))
        a, b = x / z, y / z
        r2 = a * a + b * b
        radial = (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / (1 + k4 * r2 + k5 * r2**2 + k6 * r2**3)
        xd = a * radial + 2 * p1 * a * b + p2 * (r2 + 2 * a * a) + s1 * r2 + s2 * r2**2
        yd = b * radial + p1 * (r2 + 2 * b * b) + 2 * p2 * a * b + s3 * r2 + s4 * r2**2
    elif family == "fisheye":  # Kannala-Brandt in the field angle
        k1, k2, k3, k4 = dist
        theta = np.arctan2(np.hypot(x, y), z)
        td = theta * (1 + k1 * theta**2 + k2 * theta**4 + k3 * theta**6 + k4 * theta**8)
        rho = np.hypot(x, y)
        scale = np.divide(td, rho, out=np.zeros_like(rho), where=rho > 0)
        xd, yd = x * scale, y * scale
    elif family == "ds":  # double sphere (Usenko et al. 2018, eq. 40)
        xi, alpha = dist
        d1 = np.sqrt(x * x + y * y + z * z)
        d2 = np.sqrt(x * x + y * y + (xi * d1 + z) ** 2)
        den = alpha * d2 + (1 - alpha) * (xi * d1 + z)
        xd, yd = x / den, y / den
    elif family == "eucm":  # Khomutenko et al. 2016, eq. 1-2
        alpha, beta = dist
        den = alpha * np.sqrt(beta * (x * x + y * y) + z * z) + (1 - alpha) * z
        xd, yd = x / den, y / den
    elif family.startswith("splined_"):
        return _mrcal_project(family, rays, K, dist)
    else:  # Mei: the unit sphere seen from ξ behind its centre, then Brown-Conrady
        assert family == "omnidir"
        k1, k2, p1, p2 = dist
        n = np.sqrt(x * x + y * y + z * z)
        a, b = x / (z + xi * n), y / (z + xi * n)
        r2 = a * a + b * b
        radial = 1 + k1 * r2 + k2 * r2**2
        xd = a * radial + 2 * p1 * a * b + p2 * (r2 + 2 * a * a)
        yd = b * radial + p1 * (r2 + 2 * b * b) + 2 * p2 * a * b
    return np.stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=-1)


def _mrcal_project(family, rays, K, dist):
    """Pixels of rays by mrcal's own splined model (Debian's python3-mrcal)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "rays.npz"
        intr = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], dist])
        np.savez(path, rays=rays, intrinsics=intr)
        lensmodel = "LENSMODEL_SPLINED_STEREOGRAPHIC_" + family[len("splined_") :]
        out = system_mrcal(
            "import mrcal, numpy as np, sys\n"
            f"d = np.load({str(path)!r})\n"
            f"q = mrcal.project(d['rays'], {lensmodel!r}, d['intrinsics'])\n"
            f"np.save({str(Path(tmp) / 'q.npy')!r}, q)\n"
        )
        assert out == ""
        return np.load(Path(tmp) / "q.npy")


def _figures(err, corner):
    return {"max": err.max(), "rms": math.sqrt(np.mean(err**2)), "corner": err[corner].max()}


def _evaluated(model, ref):
    """The table's fitted model, projected here against the reference rays."""
    back = _project(model.camera_model, ref["rays"], model.K, model.dist, model.xi)
    return _figures(np.linalg.norm(back - ref["uv"], axis=-1), ref["corner"])


def _optimum(name, ref):
    """The family's own best fit (linear least squares on the image radius)."""
    x = ref["field"] if name == "fisheye" else np.tan(ref["field"])
    A = np.stack([x ** (2 * j + 1) for j in range(RADIAL_TERMS[name])], axis=-1)
    a, *_ = np.linalg.lstsq(A, ref["radius"], rcond=None)
    return _figures(np.abs(A @ a - ref["radius"]), ref["corner"])


# OpenCV's order of each family's distortion terms (absent terms are 0)
ORDER = {
    "pinhole5": ("k1", "k2", "p1", "p2", "k3"),
    "rational8": ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
    "thinprism12": ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"),
    "fisheye": ("k1", "k2", "k3", "k4"),
    "omnidir": ("k1", "k2", "p1", "p2"),
    "ds": ("xi", "alpha"),
    "eucm": ("alpha", "beta"),
}


class _Model:
    """A ``models`` entry of the JSON document as arrays."""

    def __init__(self, entry):
        q = entry["parameters"]
        self.camera_model = entry["camera_model"]
        self.K = np.array([[q["fx"], 0.0, q["cx"]], [0.0, q["fy"], q["cy"]], [0.0, 0.0, 1.0]])
        if self.camera_model.startswith("splined_"):
            self.dist = np.array(entry["dist"])
        else:
            self.dist = np.array([q.get(k, 0.0) for k in ORDER[self.camera_model]])
        self.xi = q.get("xi")


def _run(argv):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(argv) == 0
    return buf.getvalue()


def _table_rows(text):
    """``name: {max, rms, corner}`` from the printed table."""
    rows = {}
    for line in text.splitlines():
        cells = line.split()
        if len(cells) == 6 and cells[0] in FAMILIES:
            rows[cells[0]] = dict(
                zip(("max", "rms", "corner"), map(float, cells[2:5]), strict=True)
            )
    return rows


@pytest.fixture(scope="module")
def wide():
    """`camval lens camera-models` of the RF 16 mm on full frame, as text and JSON (one fit)."""
    import camval.models.camera_fit as camera_fit

    real, tables = camera_fit.fit_camera_models, []

    def fit_once(*args, **kwargs):
        if not tables:
            tables.append(real(*args, **kwargs))
        return tables[0]

    argv = ["lens", "camera-models", WIDE, "--size", "6000x4000", "--pixel-um", "6"]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(camera_fit, "fit_camera_models", fit_once)
        text = _run(argv)
        doc = json.loads(_run([*argv, "--json"]))
    return text, doc, _reference(WIDE, FULL_FRAME_6UM, [math.inf])


def test_each_familys_residuals_against_its_model_projected_here(wide):
    """max, RMS and corner residual of every family: its fitted model against the reference.

    Measured |table - here|: max and corner up to 0.0104 px (pinhole0; rational8's
    corner 0.0070 px), RMS up to 3.4e-5 of it (pinhole_k1k2 at 4.77 px) and 8.6e-5
    px on the small ones, 2.1e-4 px on EUCM (1.02 px; its error is largest where the
    interpolated truth is coarsest); the splined model projected by mrcal itself. A figure taken the wrong way is off by far more (pinhole0:
    the mean 99.5 px for the RMS 113.8, the larger pixel component 315 px for the
    distance 378.7, the next sample inward 339 px for the corner).
    """
    _, doc, ref = wide
    models = {m["name"]: m for m in doc["models"]}
    assert list(models) == FAMILIES
    for name, entry in models.items():
        assert entry["usable"], name
        here = _evaluated(_Model(entry), ref)
        for figure, key in (("max", "max_residual_px"), ("corner", "residual_at_corner_px")):
            assert entry[key] == pytest.approx(here[figure], abs=0.012), (name, figure)
        assert entry["rms_residual_px"] == pytest.approx(here["rms"], rel=6e-5, abs=2.5e-4), name


def test_radial_families_reach_their_least_squares_optimum(wide):
    """The nested pinhole families and the fisheye against their optimum found here.

    Measured: max and corner within 0.0055 px (pinhole0 at 378.7 px), RMS within
    3.8e-4 of the optimum's (fisheye; the others within 5e-5).
    """
    _, doc, ref = wide
    models = {m["name"]: m for m in doc["models"]}
    for name in RADIAL_TERMS:
        best = _optimum(name, ref)
        m = models[name]
        assert m["max_residual_px"] == pytest.approx(best["max"], abs=0.008), name
        assert m["residual_at_corner_px"] == pytest.approx(best["corner"], abs=0.008), name
        assert m["rms_residual_px"] == pytest.approx(best["rms"], rel=5e-4), name
    # and the terms matter: each nested family at least halves the one before
    rms = [_optimum(n, ref)["rms"] for n in NESTED_RADIAL]
    assert all(b < 0.5 * a for a, b in itertools.pairwise(rms))


def test_the_printed_table_shows_the_reference_figures(wide):
    text, doc, ref = wide
    rows = _table_rows(text)
    assert list(rows) == FAMILIES
    for entry in doc["models"]:
        row, name = rows[entry["name"]], entry["name"]
        here = _evaluated(_Model(entry), ref)
        # 4 decimals printed: 5e-5 px of rounding on top of the bounds above
        assert row["max"] == pytest.approx(here["max"], abs=0.012), name
        assert row["corner"] == pytest.approx(here["corner"], abs=0.012), name
        assert row["rms"] == pytest.approx(here["rms"], rel=6e-5, abs=3e-4), name
    # the header: the widest field of the samples (measured 59.04° both ways)
    widest = math.degrees(ref["field"].max())
    assert f"field to {widest:.1f}°" in text
    assert "lens covers 100 % of the grid" in text and "non-centrality -" in text


def test_two_distances_non_centrality_and_corner_residuals():
    """Boards at 500 mm and 2 m at once: the spread of the true image height, and the fits.

    The spread is taken here from the same traced rays seen at the two distances: at
    one stop angle the image height is the ray's, the field the point's on each
    sphere. Measured: 10.46562 px here against the table's 10.46566 px (4e-6), the
    widest field 23.67848° both; residuals within 3.6e-4 px. The two distances'
    corners differ (pinhole5 5.416 and 4.989 px, pinhole0 43.01 and 31.97 px): the
    corner figure is the larger.
    """
    distances = [500.0, 2000.0]
    t = fit_camera_models(
        "dgauss.50mm", FULL_FRAME_6UM, distances_mm=distances, models=["pinhole0", "pinhole5"]
    )
    ref = _reference("dgauss.50mm", FULL_FRAME_6UM, distances)
    par, origin, direction, height_mm = ref["fan"]
    widest = ref["field"].max()
    assert t.max_field_deg == pytest.approx(math.degrees(widest), abs=1e-4)
    theta = np.linspace(0.0, widest, 4001)
    heights = [np.interp(theta, _field(par, origin, direction, d), height_mm) for d in distances]
    spread_px = np.abs(heights[0] - heights[1]) / (FULL_FRAME_6UM.pixel_pitch_um / 1000.0)
    assert spread_px.max() > 10.0  # the entrance pupil moves: 10.5 px at 23.7°
    assert t.non_centrality_px == pytest.approx(spread_px.max(), rel=1e-4)
    for name in ("pinhole0", "pinhole5"):
        m = t.model(name)
        here, best = _evaluated(m, ref), _optimum(name, ref)
        for figure, value in (
            ("max", m.max_residual_px),
            ("rms", m.rms_residual_px),
            ("corner", m.residual_at_corner_px),
        ):
            assert value == pytest.approx(here[figure], abs=1e-3), (name, figure)
            assert value == pytest.approx(best[figure], abs=1e-3), (name, figure)
        n = len(ref["corner"]) // 2
        near, far = (ref["corner"][:n], ref["corner"][n:])
        err = np.linalg.norm(
            _project(m.camera_model, ref["rays"], m.K, m.dist, m.xi) - ref["uv"], axis=-1
        )
        assert abs(err[:n][near].max() - err[n:][far].max()) > 0.3  # the corners differ
