"""validate --camera-model auto: the family comes from the fit of every family to the prescription."""

from __future__ import annotations

import json

import pytest

from camval.optics import load_lens, paraxial_analysis
from camval.report.writer import render_html
from camval.sensor.spec import SensorModel
from camval.trace.system import from_paraxial
from camval.validate.run import CALIBRATED_FAMILIES, choose_camera_model

# validate's default sensor
SENSOR = SensorModel(width_px=1280, height_px=960, pixel_pitch_um=20.0)


def _choose(name: str, **kw):
    p = load_lens(name)
    par = paraxial_analysis(p, f_number=8.0)
    return choose_camera_model(from_paraxial(p, par), SENSOR, **kw)


@pytest.mark.parametrize(
    ("lens", "fitted", "family"),
    [
        # measured at 0.1 px: the double-Gauss's k1k2 fit is 7e-4 px off, k1 alone 0.16 px;
        # the wide-angle's k1k2 6e-3 px (k1 2.3 px); the fisheye's Kannala-Brandt 8e-4 px
        # while every pinhole family is 39 px or more off; the telephoto needs k1 only (3e-3 px)
        ("dgauss.50mm", "pinhole_k1k2", "pinhole5"),
        ("wide.22mm", "pinhole_k1k2", "pinhole5"),
        ("fisheye.10mm", "fisheye", "fisheye"),
        ("telephoto.250mm", "pinhole_k1", "pinhole5"),
    ],
)
def test_auto_calibrates_the_family_holding_the_cheapest_fit(lens, fitted, family):
    chosen, why, table = _choose(lens)
    assert table.recommended == fitted
    assert chosen == family and fitted in CALIBRATED_FAMILIES[chosen]
    fit = table.model(fitted)
    assert fit.max_residual_px <= 0.1 and fit.monotonic
    assert fitted in why and "0.1 px" in why
    # every cheaper fit misses the tolerance
    cheaper = [m for m in table.models if m.parameter_count < fit.parameter_count and m.usable]
    assert all(m.max_residual_px > 0.1 or not m.monotonic for m in cheaper)


def test_auto_without_a_family_in_tolerance_takes_the_closest_and_says_so():
    chosen, why, table = _choose("fisheye.10mm", tolerance_px=1e-6)
    assert table.recommended is None
    closest = min(
        (m for m in table.models if m.usable and m.name in ("fisheye", "rational8", "pinhole5")),
        key=lambda m: m.max_residual_px,
    )
    assert chosen == closest.camera_model == "fisheye"
    assert "comes closest" in why


@pytest.mark.slow
def test_the_fit_is_in_the_settings_and_on_the_report_page(tmp_path):
    from camval.validate.run import validate

    r = validate("dgauss.50mm", size=(320, 240), pixel_um=80.0, poses=6, spp=4)
    table = r.settings["camera_models"]
    json.dumps(table, allow_nan=False)
    assert r.settings["camera_model"] == "pinhole5"
    # 80 um pixels: k1 alone leaves 0.16 px x 20/80 = 0.04 px, within 0.1 px
    assert table["recommended"] == "pinhole_k1"
    assert {m["name"] for m in table["models"]} >= {"pinhole0", "pinhole5", "fisheye", "omnidir"}
    doc = {
        "kind": "validate",
        "passed": r.passed,
        "camval_version": "test",
        "created": "now",
        "command": ["camval", "validate"],
        "lenses": [r.as_dict()],
    }
    html = render_html(doc)
    assert "Camera model (auto)" in html and "<td>pinhole_k1</td>" in html
    # a family given explicitly is not fitted
    r2 = validate(
        "dgauss.50mm", size=(320, 240), pixel_um=80.0, poses=6, spp=4, camera_model="pinhole5"
    )
    assert r2.settings["camera_models"] is None
