"""Rendering: radiometry, geometry of the image, truth, outputs, noise."""

from __future__ import annotations

import itertools
import json
import math

import cv2
import numpy as np
import pytest

from camval.cli import main
from camval.models import make_model
from camval.optics import load_lens, paraxial_analysis
from camval.render.renderer import RenderError, film_irradiance
from camval.scene.views import board_poses, default_distance_mm, focus_for_distance, render_views
from camval.sensor.exposure import ExposureSettings, FocalPlaneShutter, LeafShutter, expose
from camval.sensor.spec import SensorModel
from camval.targets.definitions import load_target
from camval.targets.poses import Pose, load_poses
from camval.trace.system import from_paraxial
from tests.brute_force import brute_force_irradiance

SMALL = SensorModel(width_px=320, height_px=240, pixel_pitch_um=80.0)


def fronto_pose(target, corner_index, z_mm):
    """A fronto-parallel pose that puts one board corner on the optical axis."""
    T = np.eye(4)
    T[:3, 3] = np.array([0.0, 0.0, z_mm]) - target.corners_mm[corner_index]
    return Pose(T)


@pytest.mark.parametrize("fused", [True, False])
def test_flat_field_through_pinhole_follows_cos4(fused):
    from camval.render.renderer import sample_pattern

    p = load_lens("dgauss.50mm")
    par = paraxial_analysis(p, f_number=4.0)
    m = make_model("pinhole", p, f_number=4.0)
    flat = load_target("flat_field")
    spp, seed = 16, 0
    e = film_irradiance(m, par, flat, None, SMALL, spp=spp, seed=seed, fused=fused)
    # the documented sampling: Halton points shifted per pixel, pixel centres at integers
    shifts = np.random.default_rng(seed).random((SMALL.height_px, SMALL.width_px, 4))
    smp = (sample_pattern(spp, seed)[None, None] + shifts[:, :, None, :]) % 1.0
    v, u = np.mgrid[0 : SMALL.height_px, 0 : SMALL.width_px]
    cu, cv_ = SMALL.principal_point_px
    us = u[..., None] + smp[..., 0] - 0.5 - cu
    vs = v[..., None] + smp[..., 1] - 0.5 - cv_
    r2 = (us**2 + vs**2) * SMALL.pixel_pitch_mm**2
    cos4 = (par.f_eq_mm**2 / (par.f_eq_mm**2 + r2)) ** 2
    expected = flat.radiance_W_m2_sr * math.pi / 4 / par.working_f_number**2 * cos4.mean(axis=-1)
    assert np.max(np.abs(e / expected - 1)) < 1e-12
    # and against cos^4 at the pixel centres, up to the sampling of the pixel area
    r2c = ((u - cu) ** 2 + (v - cv_) ** 2) * SMALL.pixel_pitch_mm**2
    centre = (
        flat.radiance_W_m2_sr
        * math.pi
        / 4
        / par.working_f_number**2
        * (par.f_eq_mm**2 / (par.f_eq_mm**2 + r2c)) ** 2
    )
    assert np.max(np.abs(e / centre - 1)) < 3e-4


def test_fused_and_numpy_renders_agree():
    p = load_lens("wide.22mm")
    par = paraxial_analysis(p, f_number=4.0, focus_mm=900.0)
    board = load_target("checkerboard_9x6_20mm")
    pose = fronto_pose(board, 22, 600.0)
    tiny = SensorModel(width_px=80, height_px=60, pixel_pitch_um=320.0)
    for kind in ("pinhole", "pinhole_dof", "thin", "thick", "mapped", "geometric", "spectral"):
        m = make_model(
            kind, p, f_number=4.0, focus_mm=900.0, max_film_radius_mm=tiny.half_diagonal_mm * 1.01
        )
        a = film_irradiance(m, par, board, pose, tiny, spp=4, seed=5, fused=True)
        b = film_irradiance(m, par, board, pose, tiny, spp=4, seed=5, fused=False)
        assert np.max(np.abs(a - b)) <= 1e-12 * np.max(b), kind


@pytest.mark.parametrize(
    ("name", "heights_mm"),
    [
        ("dgauss.50mm", [0.0, 10.0, 19.0]),
        ("wide.22mm", [0.0, 8.0, 15.0]),
        ("fisheye.10mm", [0.0, 6.0, 12.0]),
    ],
)
def test_geometric_flat_field_matches_the_brute_force_irradiance(name, heights_mm):
    # one pixel of 0.25 mm at each height, rendered with many samples, against the
    # directions counted on a grid (no exit-pupil bounds, no rear-plane weights)
    p = load_lens(name)
    par = paraxial_analysis(p)
    pitch_mm = 0.25
    half = round(max(heights_mm) / pitch_mm)
    sensor = SensorModel(width_px=2 * half + 1, height_px=1, pixel_pitch_um=1000 * pitch_mm)
    m = make_model("geometric", p, max_film_radius_mm=sensor.half_diagonal_mm * 1.01)
    flat = load_target("flat_field")
    cols = [half + round(h / pitch_mm) for h in heights_mm]
    e = np.array(
        [
            film_irradiance(m, par, flat, None, sensor, spp=65536, seed=1, window_px=(c, 0, 1, 1))[
                0, 0
            ]
            for c in cols
        ]
    )
    ref = brute_force_irradiance(p, par, (np.array(cols) - half) * pitch_mm)
    # measured within 5.3e-4 (65536 samples; the grid's own error is about 1e-4)
    assert np.max(np.abs(e / flat.radiance_W_m2_sr / ref - 1)) < 2e-3
    assert ref[-1] < 0.5 * ref[0]  # the heights reach well into the falloff


def detect(img8, pattern):
    ok, c = cv2.findChessboardCornersSB(img8, pattern, flags=cv2.CALIB_CB_ACCURACY)
    assert ok
    return c.reshape(-1, 2)


def as8(e):
    return cv2.normalize(e, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


@pytest.mark.parametrize("model", ["pinhole", "geometric"])
def test_detected_corners_match_truth(model):
    board = load_target("checkerboard_9x6_20mm")
    p = load_lens("dgauss.50mm")
    sensor = SensorModel(width_px=640, height_px=480, pixel_pitch_um=40.0)
    pose = fronto_pose(board, 22, 700.0)
    rs = render_views(
        p,
        board,
        sensor=sensor,
        model=model,
        poses=[pose],
        spp=64,
        f_number=5.6,
        noise=False,
        seed=3,
    )
    v = rs.views[0]
    c = detect(as8(v.dn.astype(float)), board.inner_corners)
    if np.linalg.norm(c[0] - v.corners_px[0]) > np.linalg.norm(c[0] - v.corners_px[-1]):
        c = c[::-1]
    err = np.linalg.norm(c - v.corners_px, axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.05
    if model == "pinhole":
        assert err.max() < 0.05
        assert np.allclose(v.corners_px, v.corners_chief_px)


def test_pixel_centres_and_orientation():
    board = load_target("checkerboard_9x6_20mm")
    p = load_lens("dgauss.50mm")
    sensor = SensorModel(width_px=641, height_px=481, pixel_pitch_um=40.0)
    k = 22  # corner (4, 2) of the 9 x 6 board, put on the optical axis
    rs = render_views(
        p,
        board,
        sensor=sensor,
        model="pinhole",
        poses=[fronto_pose(board, k, 700.0)],
        spp=64,
        noise=False,
        f_number=5.6,
    )
    v = rs.views[0]
    cu, cv_ = sensor.principal_point_px
    assert np.allclose(v.corners_px[k], (cu, cv_), atol=1e-9)
    c = detect(as8(v.dn.astype(float)), board.inner_corners)
    if np.linalg.norm(c[0] - v.corners_px[0]) > np.linalg.norm(c[0] - v.corners_px[-1]):
        c = c[::-1]
    # a half-pixel shift in the renderer would show here as 0.5 px
    assert np.linalg.norm(c[k] - (cu, cv_)) < 0.05
    # board x (columns) runs right and board y (rows) runs down: up-left corner first, no mirror
    first, along_x, along_y = v.corners_px[0], v.corners_px[1], v.corners_px[9]
    assert first[0] < cu and first[1] < cv_
    ex, ey = along_x - first, along_y - first
    assert ex[0] > 0 and abs(ex[1]) < 1e-9 and ey[1] > 0
    assert ex[0] * ey[1] - ex[1] * ey[0] > 0


def test_same_seed_same_image_and_noise_changes_with_seed():
    p = load_lens("singlet.bk7")
    flat = load_target("flat_field")
    a = render_views(p, flat, sensor=SMALL, model="thin", seed=4).views[0].dn
    b = render_views(p, flat, sensor=SMALL, model="thin", seed=4).views[0].dn
    c = render_views(p, flat, sensor=SMALL, model="thin", seed=5).views[0].dn
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_flat_field_noise_statistics():
    p = load_lens("singlet.bk7")
    par = paraxial_analysis(p)
    m = make_model("pinhole", p)
    sensor = SensorModel(
        width_px=200, height_px=200, pixel_pitch_um=20.0, read_noise_e=12.0, gain_e_per_dn=1.5
    )
    e = film_irradiance(m, par, load_target("flat_field"), None, sensor, spp=4, seed=0)
    settings = ExposureSettings().resolve_auto(e, sensor, tau=0.9, wavelength_nm=par.wavelength_nm)
    dn, electrons = expose(
        e, sensor, settings, tau=0.9, wavelength_nm=par.wavelength_nm, rng=np.random.default_rng(9)
    )
    mean_dn = electrons / sensor.gain_e_per_dn + sensor.black_level_dn
    var_dn = (electrons + sensor.read_noise_e**2) / sensor.gain_e_per_dn**2 + 1 / 12
    z = (dn - mean_dn) / np.sqrt(var_dn)
    assert abs(z.mean()) < 0.03  # 40000 pixels: standard error 0.005
    assert z.var() == pytest.approx(1.0, abs=0.04)
    assert electrons.max() == pytest.approx(0.7 * sensor.full_well_e, rel=0.02)


@pytest.mark.parametrize("signal_e", [0.0, 6.0, 40.0])
def test_dark_and_low_signal_frames_read_noise_about_the_black_level(signal_e):
    # a real sensor keeps its read noise about the black level: a dark frame's mean
    # is the black level and its variance read noise plus quantisation; clipping
    # at 0 e- before the black level is added would lift the mean by 0.4 sigma
    sensor = SensorModel(
        width_px=200, height_px=200, pixel_pitch_um=20.0, read_noise_e=12.0, gain_e_per_dn=1.5
    )
    settings = ExposureSettings(exposure_time_s=0.01)
    _, per_unit = expose(np.ones((200, 200)), sensor, settings, tau=1.0, wavelength_nm=550.0)
    e = np.full((200, 200), signal_e / per_unit[0, 0])  # irradiance for signal_e electrons
    dn, electrons = expose(
        e, sensor, settings, tau=1.0, wavelength_nm=550.0, rng=np.random.default_rng(3)
    )
    assert electrons.mean() == pytest.approx(signal_e, abs=1e-9)
    g, black = sensor.gain_e_per_dn, sensor.black_level_dn
    mean = black + signal_e / g
    var = (signal_e + sensor.read_noise_e**2) / g**2 + 1 / 12
    n = dn.size
    d = dn.astype(float)
    assert abs(d.mean() - mean) < 4 * math.sqrt(var / n)  # 0.16 DN; the bug: 3.2 DN at 0 e-
    assert d.var() == pytest.approx(var, rel=4 * math.sqrt(2 / n))  # 2.8 %
    if signal_e == 0.0:
        # dark pixels read below black: P(x < black - 0.5 DN) = P(z < -1/16) = 47.5 %
        assert np.mean(d < black) == pytest.approx(0.4751, abs=0.01)


def test_the_adc_clips_below_zero_and_above_the_white_level():
    # with no black level the ADC itself clips the dark frame's negative half at 0 DN
    sensor = SensorModel(width_px=100, height_px=100, read_noise_e=6.0, black_level_dn=0.0)
    settings = ExposureSettings(exposure_time_s=0.01)
    dn, _ = expose(
        np.zeros((100, 100)),
        sensor,
        settings,
        tau=1.0,
        wavelength_nm=550.0,
        rng=np.random.default_rng(1),
    )
    # 3 DN of read noise; rounding to 0 below +0.5 DN: P(z < 1/6) = 56.6 % of pixels at 0
    assert np.mean(dn == 0) == pytest.approx(0.5662, abs=0.02)
    # a 12-bit ADC saturates before the full well: everything above reads the white level
    small = SensorModel(width_px=100, height_px=100, bit_depth=12, full_well_e=100_000.0)
    _, unit = expose(np.ones((100, 100)), small, settings, tau=1.0, wavelength_nm=550.0)
    bright = np.full((100, 100), 20_000.0 / unit[0, 0])  # 20000 e- = 10000 DN > 4095
    dn, _ = expose(
        bright, small, settings, tau=1.0, wavelength_nm=550.0, rng=np.random.default_rng(2)
    )
    assert np.all(dn == small.white_level_dn)


def test_leaf_shutter_efficiency_from_its_opening_curve():
    # the stop's open fraction over time, integrated: it ramps up while the blades
    # cross the stop (a stop of diameter fraction s in s of their travel), stays
    # open, ramps down; the rated time counts from half open to half closed
    leaf = LeafShutter(opening_s=0.002, open_s=0.01, closing_s=0.003)
    rated = 0.01 + 0.002 / 2 + 0.003 / 2
    etas = []
    for s in (1.0, 0.5, 0.25):
        t1, t3 = 0.002 * s, 0.003 * s
        total = rated + t1 / 2 + t3 / 2
        t = np.linspace(0.0, total, 2_000_001)
        opened = np.clip(t / t1, 0, 1) * np.clip((total - t) / t3, 0, 1)
        exposure_s = np.trapezoid(opened, t)
        assert exposure_s == pytest.approx(rated, rel=1e-9)
        assert leaf.total_s(s) == pytest.approx(total, rel=1e-12)
        assert leaf.efficiency(s) == pytest.approx(exposure_s / total, rel=1e-9)
        etas.append(leaf.efficiency(s))
        # and the exposure integrates that curve: the same electrons as an ideal
        # shutter open for the integrated time
        sensor = SensorModel(width_px=4, height_px=4)
        e = np.full((4, 4), 1e-3)
        _, with_leaf = expose(
            e, sensor, ExposureSettings(shutter=leaf), tau=1.0, wavelength_nm=550.0, stop_fraction=s
        )
        _, ideal = expose(
            e, sensor, ExposureSettings(exposure_time_s=exposure_s), tau=1.0, wavelength_nm=550.0
        )
        assert np.allclose(with_leaf, ideal, rtol=1e-9)
    assert etas[0] < etas[1] < etas[2]  # a small stop is uncovered sooner


def test_focal_plane_shutter_and_flare():
    sensor = SensorModel(width_px=4, height_px=100)
    e = np.full((100, 4), 1e-3)
    fp = ExposureSettings(shutter=FocalPlaneShutter(0.01, 0.003, 0.004))
    _, el = expose(e, sensor, fp, tau=1.0, wavelength_nm=550.0)
    assert el[-1, 0] > el[0, 0]  # the slower second curtain exposes the bottom longer
    flare = ExposureSettings(exposure_time_s=0.01, flare_fraction=0.1)
    _, with_flare = expose(e, sensor, flare, tau=1.0, wavelength_nm=550.0)
    _, without = expose(
        e, sensor, ExposureSettings(exposure_time_s=0.01), tau=1.0, wavelength_nm=550.0
    )
    assert np.allclose(with_flare / without, 1.1)


def test_dng_round_trip_through_rawpy(tmp_path):
    import rawpy

    p = load_lens("dgauss.50mm")
    sensor = SensorModel(
        width_px=160,
        height_px=120,
        pixel_pitch_um=160.0,
        bayer="RGGB",
        bit_depth=12,
        black_level_dn=64,
    )
    rs = render_views(
        p,
        load_target("flat_field"),
        sensor=sensor,
        model="pinhole",
        out_dir=tmp_path,
        formats=("dng", "png"),
    )
    with rawpy.imread(str(tmp_path / "flat_000.dng")) as raw:
        assert np.array_equal(raw.raw_image_visible, rs.views[0].dn)
        assert list(raw.black_level_per_channel) == [64, 64, 64, 64]
        assert raw.white_level == 4095
        assert raw.raw_pattern.tolist() == [[0, 1], [3, 2]]
    # the mosaic: red sites respond less than green ones in a flat field
    dn = rs.views[0].dn.astype(float)
    assert dn[0::2, 0::2].mean() < dn[0::2, 1::2].mean()
    png = cv2.imread(str(tmp_path / "flat_000.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16 and np.array_equal(png, rs.views[0].dn)


def test_truth_file_contract(tmp_path):
    p = load_lens("dgauss.50mm")
    board = load_target("checkerboard_9x6_20mm")
    render_views(p, board, sensor=SMALL, model="thick", n_poses=2, spp=4, out_dir=tmp_path, seed=2)
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["image_size"] == [320, 240]
    assert truth["pixel_pitch_mm"] == pytest.approx(0.08)
    assert truth["target"]["kind"] == "checkerboard"
    assert truth["target"]["inner_corners"] == [9, 6] and truth["target"]["square_size_mm"] == 20.0
    assert len(truth["views"]) == 2
    for view in truth["views"]:
        assert (tmp_path / view["image"]).is_file()
        assert np.array(view["corners_px"]).shape == (54, 2)
        assert np.array(view["corners_chief_px"]).shape == (54, 2)
    assert not list(tmp_path.glob(".*"))  # no temporary files left


def test_poses_file_and_generator():
    board = load_target("checkerboard_9x6_20mm")
    poses = load_poses("synthetic_targets/poses_example.toml")
    assert len(poses) == 3 and np.allclose(poses[0].R, np.eye(3))
    from camval.targets.poses import generate_poses

    gen = generate_poses(
        board, count=9, distance_mm=700.0, f_eq_mm=52.0, sensor_size_mm=(25.6, 19.2), seed=3
    )
    again = generate_poses(
        board, count=9, distance_mm=700.0, f_eq_mm=52.0, sensor_size_mm=(25.6, 19.2), seed=3
    )
    assert all(
        np.array_equal(a.T_cam_board, b.T_cam_board) for a, b in zip(gen, again, strict=True)
    )
    tilts = [math.degrees(math.acos(np.clip(q.R[2, 2], -1, 1))) for q in gen]
    assert tilts[0] == 0 and max(tilts) > 15 and max(tilts) < 65
    # every board corner stays in front of the camera and inside the frame (pinhole)
    for q in gen:
        c = q.to_cam(board.corners_mm)
        img = 52.0 * c[:, :2] / c[:, 2:3]
        assert np.all(np.abs(img[:, 0]) < 12.8) and np.all(np.abs(img[:, 1]) < 9.6)


def test_charuco_layout_matches_opencv():
    board = load_target("charuco_6x8_20mm")
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    cvb = cv2.aruco.CharucoBoard((6, 8), 20.0, 14.0, d)
    img = cvb.generateImage((1200, 1600), marginSize=0, borderBits=1)
    yy, xx = np.mgrid[0:1600, 0:1200]
    mine = board.reflectance((xx + 0.5) * 0.1 - 20, (yy + 0.5) * 0.1 - 20) > 0.5
    disagree = mine != (img > 127)
    # only resampling at cell edges differs: no square or marker cell is wrong
    assert disagree.reshape(8, 200, 6, 200).mean(axis=(1, 3)).max() < 0.02
    assert np.allclose(board.corners_mm[:, :2] + 20.0, cvb.getChessboardCorners()[:, :2])


def test_cli_render(tmp_path, capsys):
    out = tmp_path / "set"
    code = main(
        [
            "render",
            "singlet.bk7",
            "--target",
            "checkerboard_9x6_20mm",
            "--poses",
            "1",
            "--model",
            "pinhole",
            "--spp",
            "4",
            "--size",
            "160x120",
            "--pixel-um",
            "160",
            "--seed",
            "1",
            "-o",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    assert (out / "truth.json").is_file() and (out / "view_000.png").is_file()
    assert main(["render", "singlet.bk7", "--target", "nope", "-o", str(out)]) == 2
    assert (
        main(
            [
                "render",
                "singlet.bk7",
                "--target",
                "flat_field",
                "--format",
                "dng",
                "-o",
                str(out),
                "--quiet",
            ]
        )
        == 2
    )
    assert "--bayer" in capsys.readouterr().err


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_fresnel_through_a_plate_at_brewsters_angle_and_beyond(backend):
    # a plate of n = 1.5 in air: at Brewster's angle tan(theta) = n the p wave passes
    # whole and R_s = ((n^2 - 1) / (n^2 + 1))^2 at both faces (inside, the ray meets
    # the second face at its own Brewster angle); at other angles the sine and
    # tangent forms of Fresnel's equations, not the cosine form the tracer uses
    from camval.trace.tracer import lens_geometry, trace_rays
    from tests.conftest import make_lens

    n = 1.5
    g = lens_geometry(
        make_lens([(math.inf, 10.0, n, 40.0), (math.inf, 5.0, 1.0, 40.0)], stop_semi=40.0)
    )
    brewster = math.atan(n)
    angles = np.array([brewster, math.radians(10.0), math.radians(40.0), math.radians(75.0)])
    d = np.stack([np.sin(angles), np.zeros_like(angles), np.cos(angles)], -1)
    o = np.tile([0.0, 0.0, -1.0], (len(angles), 1))
    if backend == "torch":
        import torch

        o, d = torch.from_numpy(o), torch.from_numpy(d)
    r = trace_rays(g, o, d, wavelength_nm=550.0, fresnel=True)
    t = np.asarray(r.transmittance)
    rs_brewster = ((n**2 - 1) / (n**2 + 1)) ** 2
    assert t[0] == pytest.approx((1 - rs_brewster / 2) ** 2, rel=1e-12)
    ti = angles[1:]
    tt = np.arcsin(np.sin(ti) / n)
    rs = np.sin(ti - tt) ** 2 / np.sin(ti + tt) ** 2
    rp = np.tan(ti - tt) ** 2 / np.tan(ti + tt) ** 2
    assert np.allclose(t[1:], (1 - (rs + rp) / 2) ** 2, rtol=1e-12)
    assert np.all(np.asarray(r.alive))


def test_fresnel_per_ray():
    from camval.sensor.exposure import fresnel_normal_transmittance
    from camval.trace.pupil import rear_plane_rays
    from camval.trace.tracer import lens_geometry

    p = load_lens("dgauss.50mm")
    par = paraxial_analysis(p, f_number=16.0)
    g = lens_geometry(p, par)
    # near the axis at f/16 the rays meet every surface almost normally
    plane = np.array([[0.0, 0.0], [0.2, 0.0], [0.0, 0.3]])
    r, _ = rear_plane_rays(g, par, np.zeros(2), plane, fresnel=True)
    t0 = fresnel_normal_transmittance(p, par.wavelength_nm)
    assert r.alive.all()
    assert np.allclose(r.transmittance, t0, rtol=2e-4)
    # normal incidence written another way: 4 n1 n2 / (n1 + n2)^2 per interface
    n = p.indices(par.wavelength_nm)
    closed = np.prod([4 * a * b / (a + b) ** 2 for a, b in itertools.pairwise(n)])
    assert t0 == pytest.approx(closed, rel=1e-12)
    assert 0.55 < t0 < 0.65  # 8 surfaces at about 94 % each
    # off axis the angles grow and the loss with them; fused and numpy renders agree
    sensor = SensorModel(width_px=60, height_px=40, pixel_pitch_um=400.0)
    m = make_model("geometric", p, max_film_radius_mm=sensor.half_diagonal_mm * 1.01, fresnel=True)
    plain = make_model("geometric", p, max_film_radius_mm=sensor.half_diagonal_mm * 1.01)
    par_w = paraxial_analysis(p)
    flat = load_target("flat_field")
    a = film_irradiance(m, par_w, flat, None, sensor, spp=16, seed=1, fused=True)
    b = film_irradiance(m, par_w, flat, None, sensor, spp=16, seed=1, fused=False)
    c = film_irradiance(plain, par_w, flat, None, sensor, spp=16, seed=1)
    assert np.max(np.abs(a - b)) <= 1e-12 * b.max()
    ratio = a / c
    # wide open (f/2) the cone's marginal rays meet the surfaces obliquely and
    # reflect more: the centre loses a little more than at normal incidence
    assert t0 * 0.99 < ratio[20, 30] < t0
    assert np.all(ratio < t0)


@pytest.mark.parametrize(
    "target_name",
    [
        "checkerboard_9x6_20mm",
        pytest.param("charuco_6x8_20mm", marks=pytest.mark.slow),
        pytest.param("circles_4x11_asym", marks=pytest.mark.slow),
        pytest.param("flat_field_black_patch", marks=pytest.mark.slow),
    ],
)
def test_torch_device_render_matches_numpy(target_name):
    p = load_lens("dgauss.50mm")
    par = paraxial_analysis(p, f_number=4.0, focus_mm=900.0)
    target = load_target(target_name)
    pose = None if target.kind == "flat_field" else fronto_pose(target, 7, 500.0)
    tiny = SensorModel(width_px=48, height_px=36, pixel_pitch_um=400.0)
    for kind in ("pinhole", "pinhole_dof", "thin", "thick", "mapped", "geometric", "spectral"):
        m = make_model(
            kind, p, f_number=4.0, focus_mm=900.0, max_film_radius_mm=tiny.half_diagonal_mm * 1.01
        )
        ref = film_irradiance(m, par, target, pose, tiny, spp=4, seed=2, fused=False)
        on_torch = film_irradiance(m, par, target, pose, tiny, spp=4, seed=2, device="cpu")
        assert isinstance(on_torch, np.ndarray)
        # same samples and formulas; torch may round an operation one ulp differently
        assert np.max(np.abs(on_torch - ref)) <= 1e-9 * ref.max(), kind


def test_wide_lens_boards_are_placed_by_field_out_to_the_image_circle():
    from camval.optics.paraxial import paraxial_analysis
    from camval.scene.views import board_poses
    from camval.trace.mapping import lens_truth

    p = load_lens("fisheye.10mm")
    sensor = SensorModel()
    board = load_target("checkerboard_9x6_60mm")
    par = paraxial_analysis(p, f_number=8.0, focus_mm=500.0)
    poses = board_poses(from_paraxial(p, par), board, sensor, count=9, distance_mm=500.0, seed=2)
    truth = lens_truth(from_paraxial(p, par), sensor)
    circle_px = truth.height_px[-1]
    widest = []
    for k, q in enumerate(poses):
        c = q.to_cam(board.corners_mm)
        theta = np.arctan2(np.hypot(c[:, 0], c[:, 1]), c[:, 2])
        r_px = np.interp(theta, truth.field_rad, truth.height_px)
        scale = r_px / np.hypot(c[:, 0], c[:, 1])
        u, v = c[:, 0] * scale, c[:, 1] * scale
        # every corner images inside the frame and inside the image circle
        assert np.all(np.abs(u) < sensor.width_px / 2) and np.all(np.abs(v) < sensor.height_px / 2)
        assert np.all(r_px < circle_px)
        # the board centre stands at the nominal distance (the first without spread)
        centre = q.to_cam(board.corners_mm.mean(axis=0))
        if k == 0:
            assert np.linalg.norm(centre) == pytest.approx(500.0, rel=1e-9)
        widest.append(math.degrees(theta.max()))
    # corner views reach far beyond what a pinhole placement gives (58° at the frame corner)
    assert max(widest) > 65.0


@pytest.mark.parametrize(
    ("rung", "fused"),
    [
        pytest.param(r, f, marks=[pytest.mark.slow] if r in ("mapped", "spectral") else [])
        for r in ("pinhole", "pinhole_dof", "mapped", "geometric", "spectral")
        for f in (True, False)
    ],
)
def test_a_window_renders_exactly_those_pixels_of_the_whole_image(rung, fused):
    board = load_target("checkerboard_9x6_20mm")
    sensor = SensorModel(width_px=160, height_px=120, pixel_pitch_um=160.0)
    p = load_lens("dgauss.50mm")
    distance = default_distance_mm(board, paraxial_analysis(p).f_eq_mm, sensor)
    # f/2.8 focused behind the board: edges blurred, noise at 16 samples
    focus = focus_for_distance(p, 1.3 * distance, f_number=2.8)
    par = paraxial_analysis(p, f_number=2.8, focus_mm=focus)
    m = make_model(rung, p, focus_mm=focus, f_number=2.8, max_film_radius_mm=16.1)
    pose = board_poses(from_paraxial(p, par), board, sensor, count=1, distance_mm=distance, seed=3)[
        0
    ]
    whole = film_irradiance(m, par, board, pose, sensor, spp=16, seed=4, fused=fused)
    window = film_irradiance(
        m, par, board, pose, sensor, spp=16, seed=4, fused=fused, window_px=(37, 21, 30, 25)
    )
    assert window.shape == (25, 30)
    assert np.abs(window - whole[21:46, 37:67]).max() <= 1e-12 * whole.max()
    assert np.ptp(window) > 0.1 * whole.max()  # the window holds edges
    with pytest.raises(RenderError, match="reaches past"):
        film_irradiance(m, par, board, pose, sensor, spp=1, seed=0, window_px=(150, 0, 20, 5))


@pytest.mark.parametrize("lens", ["dgauss.50mm", "canon.rf16mm.f2.8.stm"])
def test_the_row_block_kernel_gives_the_per_sample_kernels_bits(lens, monkeypatch):
    """The geometric renders traced a row at a time equal the per-sample loop, bit for bit."""
    import camval.render.fused as fk

    p = load_lens(lens)
    par = paraxial_analysis(p, f_number=4.0, focus_mm=900.0)
    board = load_target("checkerboard_9x6_20mm")
    pose = fronto_pose(board, 22, 600.0)
    tiny = SensorModel(width_px=96, height_px=64, pixel_pitch_um=300.0)
    m = make_model(
        "geometric", p, f_number=4.0, focus_mm=900.0, max_film_radius_mm=tiny.half_diagonal_mm
    )
    rows = film_irradiance(m, par, board, pose, tiny, spp=8, seed=3, fused=True)
    monkeypatch.setattr(fk, "geometric_kernel", None)
    samples = film_irradiance(m, par, board, pose, tiny, spp=8, seed=3, fused=True)
    assert np.array_equal(rows, samples)
    assert rows.max() > 0  # the board is lit: there is something to compare
