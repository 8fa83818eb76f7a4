"""The report page in a real headless browser (Debian's Chromium): it loads cleanly and fits.

Opened at 1280 px wide, the page must load every image without an error and have
no horizontal overflow; it must show the run's own settings (the lens drawn at
the run's f-number and focus), the rendered view, its detected corners and the
flat field. A report made wider than any page (a lens name of 300 letters without
a space, a long command, wide tables) must still fit: words wrap, tables scroll in
their own box, nothing sticks out (also at 500 px, the narrowest window headless
Chromium opens). Without Chromium the browser tests are skipped, except where
``CAMVAL_REQUIRE_BROWSER`` is set (``.ci/run`` sets it and installs Chromium). The
thumbnails' pixels are checked without a browser (``test_thumbnails.py``).
"""

from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from camval.report.thumbnails import thumbnail
from camval.report.writer import build_report, render_html, write_report
from camval.validate.run import validate

BROWSER = shutil.which("chromium") or shutil.which("chromium-browser")

# the error listener goes first in <head>; the probe runs once everything has loaded
_LISTEN = (
    "<script>window.__errors=[];window.addEventListener('error',function(e){"
    "window.__errors.push(String(e.message||(e.target&&(e.target.src||e.target.href))))},true)"
    "</script>"
)
_PROBE = (
    "<script>window.addEventListener('load',function(){var imgs=[].slice.call(document.images);"
    "var r={scroll_width:document.documentElement.scrollWidth,inner_width:window.innerWidth,"
    "images:imgs.length,broken:imgs.filter(function(i){return !(i.complete&&i.naturalWidth>0)})"
    ".length,errors:window.__errors};var p=document.createElement('pre');p.id='probe';"
    "p.textContent=JSON.stringify(r);document.body.appendChild(p)})</script>"
)
# where the page is wider than the window: every element (outside the tables, which
# may scroll in their own box) that reaches past the window's right edge; each
# table's box and the width of what it holds; each thumbnail's shown and own width
_LAYOUT = (
    "<script>window.addEventListener('load',function(){var vw=window.innerWidth;"
    "var all=[].slice.call(document.body.querySelectorAll('*'));"
    "var out=all.filter(function(el){var t=el.parentElement&&el.parentElement.closest('table');"
    "return !t&&el.id!=='probe'&&el.getBoundingClientRect().right>vw+0.5})"
    ".map(function(el){return el.tagName+':'+Math.round(el.getBoundingClientRect().right)});"
    "var tables=[].map.call(document.querySelectorAll('table'),function(t){var b=t.getBoundingClientRect();"
    "return {right:b.right,client_width:t.clientWidth,scroll_width:t.scrollWidth,"
    "overflow_x:getComputedStyle(t).overflowX}});"
    "var thumbs=[].map.call(document.querySelectorAll('.thumbs img'),function(i){"
    "return {shown:i.getBoundingClientRect().width,natural:i.naturalWidth,"
    "right:i.getBoundingClientRect().right}});"
    "var p=document.createElement('pre');p.id='layout';"
    "p.textContent=JSON.stringify({outside:out,tables:tables,thumbs:thumbs});"
    "document.body.appendChild(p)})</script>"
)


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    r = validate("dgauss.50mm", size=(320, 240), pixel_um=80.0, poses=6, spp=4, f_number=5.6)
    doc = build_report([r], command=["camval", "validate", "dgauss.50mm"])
    return write_report(doc, tmp_path_factory.mktemp("report") / "rep")


def test_the_page_shows_the_runs_own_settings_and_images(report_dir):
    page = (report_dir / "index.html").read_text()
    report = json.loads((report_dir / "report.json").read_text())
    s = report["lenses"][0]["settings"]
    assert s["f_number"] == 5.6
    # the drawing's caption names the run's f-number and focus, not the file's
    focus = f"{s['focus_mm']:.0f} mm"
    assert f"at f/5.6, focus {focus}" in page
    # settings as a table, not a JSON dump
    assert "<table class='settings'>" in page and "<th>f_number</th><td>5.6</td>" in page
    assert "settings: <code>" not in page
    titles = [t["title"] for t in report["lenses"][0]["data"]["thumbnails"]]
    assert len(titles) == 3 and "corners detected" in titles[1] and titles[2] == "the flat field"
    assert all(t in page for t in titles)


_COMMON = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--hide-scrollbars",
    "--virtual-time-budget=20000",
]


def _need_browser() -> str:
    if BROWSER is None:
        if os.environ.get("CAMVAL_REQUIRE_BROWSER"):
            pytest.fail("CAMVAL_REQUIRE_BROWSER is set but no chromium is installed")
        pytest.skip("no chromium here (apt-get install chromium)")
    return BROWSER


def _probe(page: str, tmp_path, width: int = 1280) -> dict:
    """Open a page ``width`` px wide in headless Chromium; what the probes saw once it loaded.

    The load probe's keys, and ``layout``: what sticks out, the tables, the thumbnails.
    """
    probe = tmp_path / f"probe{width}.html"
    probe.write_text(
        page.replace("<head>", "<head>" + _LISTEN, 1).replace(
            "</body>", _PROBE + _LAYOUT + "</body>"
        )
    )
    dom = subprocess.run(
        [_need_browser(), *_COMMON, f"--window-size={width},1000", "--dump-dom", probe.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    )
    found = re.search(r"<pre id=\"probe\">(.*?)</pre>", dom.stdout, re.S)
    layout = re.search(r"<pre id=\"layout\">(.*?)</pre>", dom.stdout, re.S)
    assert found and layout, dom.stderr[-2000:]
    return {
        **json.loads(html.unescape(found.group(1))),
        "layout": json.loads(html.unescape(layout.group(1))),
    }


def test_the_browser_check_sees_an_overflow_and_a_broken_image(tmp_path):
    page = (
        "<!doctype html><html><head><meta charset='utf-8'></head><body>"
        "<div style='width:2000px'>wide</div><img src='missing.png'></body></html>"
    )
    result = _probe(page, tmp_path)
    assert result["scroll_width"] > result["inner_width"] == 1280
    assert result["broken"] == 1 and result["errors"]


def test_the_page_loads_cleanly_and_fits_1280_px_in_a_real_browser(report_dir, tmp_path):
    result = _probe((report_dir / "index.html").read_text(), tmp_path)
    assert result["errors"] == [] and result["broken"] == 0
    assert result["images"] >= 8  # 3 thumbnails, the drawing, 4 plots
    assert result["inner_width"] == 1280
    assert result["scroll_width"] <= result["inner_width"], result
    assert result["layout"]["outside"] == []
    shot = tmp_path / "page.png"
    subprocess.run(
        [
            _need_browser(),
            *_COMMON,
            "--window-size=1280,1000",
            f"--screenshot={shot}",
            (report_dir / "index.html").as_uri(),
        ],
        capture_output=True,
        timeout=120,
        check=True,
    )
    import cv2

    img = cv2.imread(str(shot))
    assert img is not None and img.shape[1] == 1280


LONG_NAME = "canon.ef" + "x" * 300 + ".mm"  # no space to break at


def _wide_report() -> dict:
    """A report whose every part is wider than a page: names, command, tables, settings."""
    view = np.tile(np.linspace(0.0, 1.0, 2000), (1500, 1))
    corners = np.stack(np.meshgrid(np.arange(100, 1900, 150.0), np.arange(100, 1400, 150.0)), -1)
    thumbs = [
        thumbnail(view, f"{LONG_NAME} as rendered"),
        thumbnail(view, "the 108 corners detected", corners_px=corners.reshape(-1, 2)),
    ]
    comparisons = [
        {
            "name": f"comparison_{k}_" + "long" * 30,
            "value": 0.123456 * k,
            "tolerance": 1.0,
            "unit": "px_" + "u" * 40,
            "passed": k % 2 == 0,
            "detail": "a long detail without a space " + "d" * 400,
            "noise_sigma": 0.01,
        }
        for k in range(4)
    ]
    settings = {
        "lens": {"name": LONG_NAME, "path": None, "sha256": "0123456789abcdef" * 8},
        "target": "checkerboard_" + "9x6" * 60,
        "poses": 15,
        "files": ["/very/long/path/" + "p" * 200 + f"/view_{k:03d}.png" for k in range(3)],
        "key_" + "k" * 150: "value_" + "v" * 300,
        "tolerances": {f"tolerance_{k}": 0.5 for k in range(30)},
        "camera_model": "pinhole5",
        "camera_models": {
            "tolerance_px": 0.1,
            "recommendation": "pinhole5 " + "r" * 300,
            "recommended": "pinhole5",
            "models": [
                {
                    "name": name + "_" + "n" * 60,
                    "parameter_count": 9,
                    "max_residual_px": 0.5,
                    "rms_residual_px": 0.2,
                    "residual_at_corner_px": 0.4,
                    "monotonic": True,
                    "problems": ["problem " + "q" * 200],
                }
                for name in ("pinhole5", "rational8", "fisheye")
            ],
        },
        "model_choice": {
            "reason": "the reason " + "w" * 300,
            "model": "geometric",
            "predictions": [
                {
                    "model": "geometric_" + "m" * 80,
                    "spp": 16,
                    "position_px": 0.01,
                    "pilot_bias_px": 0.02,
                    "noise_px": 0.03,
                    "blur_px": 0.04,
                    "ri_error": 0.001,
                    "error_px": 0.05,
                }
            ],
        },
    }
    lens = {
        "lens": LONG_NAME,
        "label": LONG_NAME + " at f/5.6",
        "passed": False,
        "comparisons": comparisons,
        "settings": settings,
        "data": {"thumbnails": thumbs},
    }
    return {
        "schema": "camval.report/1",
        "kind": "validate",
        "camval_version": "0.0",
        "created": "2000-01-01T00:00:00+00:00",
        "command": ["camval", "validate", LONG_NAME, "--out", "/x/" + "o" * 300, *["--flag"] * 40],
        "passed": False,
        "comparisons": comparisons,
        "lenses": [lens, dict(lens, label=LONG_NAME + " at f/8")],
    }


@pytest.mark.parametrize("width", [1280, 500])
def test_a_report_wider_than_any_page_still_fits_the_window(tmp_path, width):
    page = render_html(_wide_report())
    assert LONG_NAME in page and "<table class='settings'>" in page
    result = _probe(page, tmp_path, width)
    layout = result["layout"]
    assert result["errors"] == [] and result["broken"] == 0 and result["images"] == 4
    assert result["inner_width"] == width
    assert result["scroll_width"] <= width, result
    assert layout["outside"] == [], layout["outside"]
    # every table is a box inside the window that scrolls sideways, and each of these
    # holds more than its box shows (measured 1228-4800 px in boxes of 1100 and 468)
    tables = layout["tables"]
    assert len(tables) == 9  # the catalog index, then 4 a lens
    assert all(t["right"] <= width + 0.5 and t["overflow_x"] == "auto" for t in tables), tables
    assert all(t["scroll_width"] > t["client_width"] + 100 for t in tables), tables
    # the thumbnails (480 px PNGs) shown at their own width where it fits, else narrower
    for t in layout["thumbs"]:
        assert t["natural"] == 480 and t["right"] <= width + 0.5
        assert t["shown"] == pytest.approx(min(480, width - 32), abs=1), t
