"""The projection-uncertainty map of a report: its JSON against the schema, its page section."""

from __future__ import annotations

import base64
import functools
import html
import io
import json
from pathlib import Path

import pytest

from camval.report.writer import UNCERTAINTY_TITLE, build_report, render_html
from camval.validate.comparisons import Comparison, LensValidation

SCHEMA = Path(__file__).resolve().parents[2] / "camval" / "report" / "schema.json"


@functools.cache
def uncertainty(family):
    """The ``uncertainty`` document of a synthetic calibration (see the calibrate tests)."""
    from camval.calibrate.projection_uncertainty import projection_uncertainty
    from tests.calibrate import test_projection_uncertainty as t

    if family == "fisheye":
        *_, dets, r = t.fisheye_case()
    else:
        *_, dets, r = t.pinhole_case()
    return projection_uncertainty(r, dets, t.BOARD.corners_mm).as_dict()


def report_with(doc):
    comp = Comparison("reprojection_rms", 0.1, 0.5, "px", True, "a detail")
    settings = {"lens": {"name": "x", "path": None, "sha256": None}, "tolerances": {"a": 1.0}}
    lv = LensValidation("x", True, [comp], settings, {"uncertainty": doc})
    return build_report([lv], command=["camval", "validate", "x"])


@pytest.mark.parametrize("family", ["pinhole5", "fisheye"])
def test_the_report_json_holds_the_map_and_meets_the_schema(family):
    jsonschema = pytest.importorskip("jsonschema")
    report = report_with(uncertainty(family))
    text = json.dumps(report, allow_nan=False)  # masked pixels are null, never NaN
    back = json.loads(text)
    jsonschema.validate(back, json.loads(SCHEMA.read_text()))
    doc = back["lenses"][0]["data"]["uncertainty"]
    assert doc["method"] == "mean-frames"
    assert any(None in row for row in doc["sigma_px"]) is (family == "fisheye")
    # the schema holds the structure: a wrong method or a missing corner is refused
    bad = json.loads(text)
    bad["lenses"][0]["data"]["uncertainty"]["method"] = "other"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, json.loads(SCHEMA.read_text()))
    bad = json.loads(text)
    del bad["lenses"][0]["data"]["uncertainty"]["corners_px"]["top_left"]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, json.loads(SCHEMA.read_text()))


@pytest.mark.parametrize("family", ["pinhole5", "fisheye"])
def test_the_page_shows_the_map_with_its_numbers(family):
    from PIL import Image

    doc = uncertainty(family)
    page = render_html(report_with(doc))
    title = html.escape(UNCERTAINTY_TITLE)
    assert f"<h3>{title}</h3>" in page
    section = page.split(f"<h3>{title}</h3>", 1)[1]
    png = section.split("base64,", 1)[1].split("'", 1)[0]
    img = Image.open(io.BytesIO(base64.b64decode(png)))
    assert img.width > 600 and img.height > 400
    # the centre's and the corners' σ are stated in words
    text = section.split("<p>", 1)[1].split("</p>", 1)[0]
    assert f"centre {doc['centre_px']:.3g} px" in text
    for key, words in (("top_left", "top-left"), ("bottom_right", "bottom-right")):
        v = doc["corners_px"][key]
        shown = "n/a" if v is None else f"{v:.3g} px"
        assert f"{words} {shown}" in text
    assert "mean-frames" in text and "points at infinity" in text


def test_a_report_without_the_map_has_no_section():
    report = report_with(None)
    del report["lenses"][0]["data"]["uncertainty"]
    assert html.escape(UNCERTAINTY_TITLE) not in render_html(report)
