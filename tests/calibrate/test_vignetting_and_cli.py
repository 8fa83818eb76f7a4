"""Flat-field falloff fits, RAW captures, and the calibrate / vignetting commands."""

from __future__ import annotations

import json

import numpy as np
import pytest

from camval.calibrate.vignetting import VignettingError, fit_vignetting, read_flat_field
from camval.cli import main
from camval.optics import load_lens
from camval.scene.views import render_views
from camval.sensor.spec import SensorModel
from camval.targets.definitions import load_target


def falloff_image(
    h=480, w=640, centre=(330.0, 235.0), k=(-0.35, 0.08, -0.02), amplitude=1000.0, flare=0.0, seed=0
):
    yy, xx = np.mgrid[0:h, 0:w]
    norm = 0.5 * np.hypot(w, h)
    r2 = ((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2) / norm**2
    v = 1 + k[0] * r2 + k[1] * r2**2 + k[2] * r2**3
    return amplitude * v + flare + np.random.default_rng(seed).normal(0, 5, v.shape)


def test_recovers_known_polynomial_and_centre():
    r = fit_vignetting([falloff_image()])
    assert r.center_px == pytest.approx((330.0, 235.0), abs=0.3)
    assert r.coefficients == pytest.approx((-0.35, 0.08, -0.02), abs=5e-3)
    assert r.flare_offset is None and "cannot be told apart" in r.note
    # the sampled curve agrees with the true falloff everywhere
    radii = np.linspace(0, r.radius_norm_px, 50)
    true = (
        1
        - 0.35 * (radii / r.radius_norm_px) ** 2
        + 0.08 * (radii / r.radius_norm_px) ** 4
        - 0.02 * (radii / r.radius_norm_px) ** 6
    )
    assert np.max(np.abs(r.falloff(radii) - true)) < 2e-3
    assert r.as_dict()["samples"][0]["falloff"] == 1.0


def test_flare_offset_from_a_dark_patch():
    img = falloff_image(flare=40.0)
    img[200:260, 300:360] = 40.0 + np.random.default_rng(3).normal(0, 2, (60, 60))
    r = fit_vignetting([img])
    assert r.flare_offset == pytest.approx(40.0, abs=1.0)
    assert r.coefficients[0] == pytest.approx(-0.35, abs=5e-3)
    # without the patch the same capture gives no flare number, and the offset biases the falloff
    plain = fit_vignetting([falloff_image(flare=40.0)])
    assert plain.flare_offset is None
    assert plain.coefficients[0] > -0.35 + 0.005


def test_errors():
    with pytest.raises(VignettingError, match="no flat-field"):
        fit_vignetting([])
    with pytest.raises(VignettingError, match="differ in size"):
        fit_vignetting([np.ones((10, 10)), np.ones((12, 10))])


def test_raw_flat_field_through_a_dng(tmp_path):
    """Render a flat field through the geometric model with a Bayer mosaic, write it as DNG,
    read it back through rawpy (black levels, white level, pattern) and fit per channel."""
    sensor = SensorModel(
        width_px=320, height_px=240, pixel_pitch_um=80.0, bayer="RGGB", read_noise_e=2.0
    )
    render_views(
        load_lens("dgauss.50mm"),
        load_target("flat_field"),
        sensor=sensor,
        model="geometric",
        spp=64,
        out_dir=tmp_path,
        formats=("dng",),
        seed=1,
        f_number=4.0,
    )
    flat = read_flat_field(str(tmp_path / "flat_000.dng"))
    assert flat.pattern.tolist() == [[0, 1], [3, 2]]
    assert abs(np.median(flat.signal)) > 100  # the black level was removed, the signal stays
    r = fit_vignetting([flat])
    assert set(r.channels) == {"R", "G", "B", "G2"}
    cu, cv = sensor.principal_point_px
    for ch in r.channels.values():
        assert ch.center_px == pytest.approx((cu, cv), abs=2.0)
    # the falloff of each channel is the same lens falloff (the mosaic scales the amplitude only)
    ks = np.array([ch.coefficients[0] for ch in r.channels.values()])
    assert np.ptp(ks) < 0.02
    assert r.channels["R"].amplitude < r.channels["G"].amplitude


def test_cli_calibrate_and_vignetting(tmp_path, capsys):
    sensor_args = ["--size", "640x480", "--pixel-um", "40"]
    main(
        [
            "render",
            "dgauss.50mm",
            "--target",
            "checkerboard_9x6_20mm",
            "--poses",
            "8",
            "--f-number",
            "5.6",
            "--spp",
            "8",
            *sensor_args,
            "-o",
            str(tmp_path / "set"),
            "--quiet",
            "--seed",
            "3",
        ]
    )
    images = sorted(str(p) for p in (tmp_path / "set").glob("view_*.png"))
    (tmp_path / "junk.png").write_bytes((tmp_path / "set" / "view_000.png").read_bytes()[:100])
    capsys.readouterr()
    assert (
        main(
            [
                "calibrate",
                *images,
                "--target",
                "checkerboard_9x6_20mm",
                "--json",
                "-o",
                str(tmp_path / "cal"),
            ]
        )
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    for key in ("image_size", "fx", "fy", "cx", "cy", "dist", "rms_px", "std", "views"):
        assert key in doc
    assert doc["image_size"] == [640, 480] and len(doc["views"]) == 8
    assert {"image", "found", "rms_px"} <= set(doc["views"][0])
    # every board of these sharp renders is found by SB's accuracy pass in its region
    assert [v["accuracy_path"] for v in doc["views"]] == ["sb-accuracy-region"] * 8
    truth = json.loads((tmp_path / "set" / "truth.json").read_text())
    assert doc["fx"] == pytest.approx(truth["f_eq_mm"] / truth["pixel_pitch_mm"], rel=0.01)
    import cv2

    fs = cv2.FileStorage(str(tmp_path / "cal" / "calibration.yaml"), cv2.FILE_STORAGE_READ)
    assert fs.getNode("camera_matrix").mat()[0, 0] == pytest.approx(doc["fx"])
    assert fs.getNode("image_width").real() == 640
    fs.release()
    assert (
        main(
            [
                "calibrate",
                str(tmp_path / "junk.png"),
                "--target",
                "checkerboard_9x6_20mm",
                "-o",
                str(tmp_path / "c2"),
            ]
        )
        == 2
    )
    main(
        [
            "render",
            "dgauss.50mm",
            "--target",
            "flat_field",
            *sensor_args,
            "--format",
            "npy",
            "--no-noise",
            "-o",
            str(tmp_path / "flat"),
            "--quiet",
        ]
    )
    capsys.readouterr()
    assert (
        main(
            [
                "vignetting",
                str(tmp_path / "flat" / "flat_000.npy"),
                "--json",
                "-o",
                str(tmp_path / "vig"),
            ]
        )
        == 0
    )
    vdoc = json.loads(capsys.readouterr().out)
    assert {"center_px", "coefficients", "flare_offset", "samples"} <= set(vdoc)
    assert vdoc["flare_offset"] is None and vdoc["samples"][0]["falloff"] == 1.0


def test_calibrate_from_raw_dng(tmp_path, capsys):
    sensor = SensorModel(width_px=640, height_px=480, pixel_pitch_um=40.0, bayer="RGGB")
    render_views(
        load_lens("dgauss.50mm"),
        load_target("checkerboard_9x6_20mm"),
        sensor=sensor,
        model="pinhole",
        n_poses=6,
        spp=8,
        f_number=5.6,
        out_dir=tmp_path,
        formats=("dng",),
        seed=4,
    )
    images = sorted(str(p) for p in tmp_path.glob("view_*.dng"))
    assert (
        main(
            [
                "calibrate",
                *images,
                "--target",
                "checkerboard_9x6_20mm",
                "--json",
                "-o",
                str(tmp_path / "cal"),
            ]
        )
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert all(v["found"] for v in doc["views"])
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert doc["fx"] == pytest.approx(truth["f_eq_mm"] / truth["pixel_pitch_mm"], rel=0.01)


def test_measured_profile_follows_an_image_circle_the_polynomial_cannot():
    # a fisheye-like falloff: cos^4 of a 10 mm equidistant lens, cut off at 300 px
    h, w = 480, 640
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(xx - 319.5, yy - 239.5)
    theta = r / 500.0
    true = np.cos(theta) ** 4 * np.clip((300.0 - r) / 6.0 + 0.5, 0.0, 1.0)
    img = 1000.0 * true + np.random.default_rng(1).normal(0, 5, true.shape)
    fit = fit_vignetting([img], auto_dark=False)
    radii = np.linspace(0, 320, 81)
    expected = np.cos(radii / 500.0) ** 4 * np.clip((300.0 - radii) / 6.0 + 0.5, 0.0, 1.0)
    measured = fit.measured_falloff(radii)
    # at the cliff's kinks, interpolation between annuli 4 px apart on a slope of
    # 1/6 per px errs by up to slope x 4 px / 4 = 0.042
    assert np.nanmax(np.abs(measured - expected)) < 0.05
    inside = radii < 280
    assert np.max(np.abs(measured[inside] - expected[inside])) < 3e-3
    # the r^6 polynomial cannot follow the cliff
    assert np.max(np.abs(fit.falloff(radii) - expected)) > 0.1
    doc = fit.as_dict()
    assert len(doc["profile"]["radius_px"]) == len(doc["profile"]["falloff"]) > 20
