"""Validation reports: report.json (the source of truth), index.html, junit.xml.

Everything is written into a temporary folder beside the target and renamed into
place at the end, so a failed run leaves no half-written report. ``render_html``
rebuilds the HTML from report.json alone (``camval report JSON``).
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from camval.errors import CamvalError
from camval.verdicts import overall_verdict, verdict_of

__all__ = [
    "REPORT_SCHEMA",
    "ReportError",
    "build_report",
    "render_html",
    "render_junit",
    "write_report",
]

REPORT_SCHEMA = "camval.report/1"

# the page: readable at 1280 px and on a phone, no horizontal overflow (long words and
# code wrap, wide tables scroll in their own box), and printable (plots kept whole)
# a verdict's words, its page style and its table cell
_WORDS = {"pass": "PASSED", "fail": "FAILED", "inconclusive": "INCONCLUSIVE"}
_CLASS = {"pass": "ok", "fail": "bad", "inconclusive": "unsure"}
_CELL = {"pass": "pass", "fail": "FAIL", "inconclusive": "inconclusive"}

_CSS = (
    "body{font-family:system-ui,sans-serif;max-width:1100px;margin:1.5em auto;padding:0 1em;"
    "line-height:1.4;overflow-wrap:anywhere}"
    "table{border-collapse:collapse;display:block;max-width:100%;overflow-x:auto;margin:.5em 0}"
    "td,th{border:1px solid #ccc;padding:3px 8px;vertical-align:top;text-align:left}"
    "table.settings th{font-weight:normal;color:#444;white-space:nowrap}"
    "table.comparisons td:not(:last-child),table.comparisons th{white-space:nowrap}"
    "td,th{overflow-wrap:normal}td:last-child{overflow-wrap:anywhere}"
    "code{white-space:pre-wrap}"
    "img.plot{display:block;width:100%;max-width:1000px;height:auto}"
    ".thumbs{display:flex;flex-wrap:wrap;gap:1em}.thumbs img{max-width:100%;height:auto}"
    "figure{margin:0 0 1em 0;max-width:100%}figcaption{font-size:.9em;color:#444}"
    ".ok{color:#070}.bad{color:#b00;font-weight:bold}.unsure{color:#a55d00;font-weight:bold}"
    "@media print{body{max-width:none;margin:0}img,figure,table{break-inside:avoid}"
    "a{color:inherit;text-decoration:none}}"
)


class ReportError(CamvalError, RuntimeError):
    """A report that cannot be written or read."""


def _plain(obj: Any) -> Any:
    """Numpy scalars and arrays to plain Python, non-finite floats to None."""
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def build_report(
    results: list[Any], *, command: list[str] | None = None, kind: str = "validate"
) -> dict[str, Any]:
    """Return the report document for a list of LensValidation results."""
    from camval import __version__

    comparisons = [
        dict(c, lens=r.lens) for r in results for c in (x.as_dict() for x in r.comparisons)
    ]
    return _plain(
        {
            "schema": REPORT_SCHEMA,
            "kind": kind,
            "camval_version": __version__,
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
            "command": command if command is not None else sys.argv,
            "verdict": overall_verdict([verdict_of(r) for r in results]),
            "passed": all(r.passed for r in results),
            "comparisons": comparisons,
            "lenses": [r.as_dict() for r in results],
        }
    )


def render_junit(report: dict[str, Any]) -> str:
    """JUnit XML: one test suite per lens, one test case per comparison."""
    suites = ET.Element("testsuites", name="camval", tests=str(len(report["comparisons"])))
    for lens in report["lenses"]:
        comps = lens["comparisons"]
        verdicts = [verdict_of(c) for c in comps]
        suite = ET.SubElement(
            suites,
            "testsuite",
            name=lens.get("label") or lens["lens"],
            tests=str(len(comps)),
            failures=str(verdicts.count("fail")),
            skipped=str(verdicts.count("inconclusive")),
        )
        for c in comps:
            case = ET.SubElement(
                suite,
                "testcase",
                classname=f"camval.{lens.get('label') or lens['lens']}",
                name=c["name"],
            )
            verdict = verdict_of(c)
            value = "n/a" if c["value"] is None else f"{c['value']:.6g}"
            if verdict == "fail":
                f = ET.SubElement(
                    case,
                    "failure",
                    message=f"{c['name']} = {value} {c['unit']} > tolerance {c['tolerance']:.6g}",
                )
                f.text = c.get("detail", "")
            elif verdict == "inconclusive":
                # neither a pass nor a failure: the measurement could not tell
                ET.SubElement(
                    case,
                    "skipped",
                    message=f"inconclusive: {c['name']} = {value} {c['unit']}, "
                    f"tolerance {c['tolerance']:.6g}; {c.get('detail', '')}",
                )
    return ET.tostring(suites, encoding="unicode", xml_declaration=True)


def _png(fig: Any) -> str:
    buf = io.BytesIO()
    # tight: no title, label or legend cut at the figure's edge
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def _plots(lens: dict[str, Any]) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    out = []
    d = lens["data"]
    if "distortion" in d:
        fig, ax = plt.subplots(figsize=(9, 4.5))
        f = np.array(d["distortion"]["field_deg"])
        t = np.array(d["distortion"]["true_px"])
        m = np.array([np.nan if v is None else v for v in d["distortion"]["model_px"]])
        ax.plot(f, m - t, label="model - traced chief ray")
        ax.axhline(0, color="0.6", lw=0.8)
        ax.set_xlabel("field angle (deg)")
        ax.set_ylabel("radial difference (px)")
        ax.set_title("Distortion mapping: calibrated against traced")
        ax.legend()
        out.append(("Distortion mapping", _png(fig)))
    if "projection_difference" in d:
        uv = np.array(d["projection_difference"]["uv"])
        diff = np.array(
            [
                [np.nan if v is None else v for v in row]
                for row in d["projection_difference"]["diff"]
            ]
        )
        fig, ax = plt.subplots(figsize=(9, 6.5))
        mag = np.hypot(diff[:, 0], diff[:, 1])
        sc = ax.scatter(uv[:, 0], uv[:, 1], c=mag, cmap="viridis", s=30)
        ax.quiver(uv[:, 0], uv[:, 1], diff[:, 0], diff[:, 1], angles="xy", color="w", width=0.002)
        ax.invert_yaxis()
        ax.set_aspect("equal")
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
        fig.colorbar(sc, ax=ax, label="|difference| (px); arrows to scale")
        ax.set_title("Projection difference map (after the best small rotation)")
        out.append(("Projection difference", _png(fig)))
    if d.get("residuals"):
        fig, ax = plt.subplots(figsize=(9, 6.5))
        for view in d["residuals"]:
            uv = np.array(view["uv"])
            res = np.array(view["residual"])
            ax.quiver(
                uv[:, 0],
                uv[:, 1],
                res[:, 0],
                res[:, 1],
                angles="xy",
                scale_units="xy",
                scale=0.01,
                width=0.002,
            )
        ax.invert_yaxis()
        ax.set_aspect("equal")
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
        ax.set_title("Reprojection residuals of every view (arrows x100)")
        out.append(("Residual vectors", _png(fig)))
    if "falloff" in d:
        fig, ax = plt.subplots(figsize=(9, 4.5))
        r = d["falloff"]["radius_px"]
        ax.plot(r, d["falloff"]["relative_illumination"], label="relative illumination (traced)")
        if "measured" in d["falloff"]:
            measured = [float("nan") if v is None else v for v in d["falloff"]["measured"]]
            ax.plot(r, measured, "o", ms=3, label="measured flat-field profile")
        ax.plot(r, d["falloff"]["fitted"], "--", label="r⁶ polynomial fit")
        ax.plot(r, d["falloff"]["cos4"], ":", label="cos⁴")
        ax.set_xlabel("radius (px)")
        ax.set_ylabel("falloff")
        ax.legend()
        ax.set_title("Vignetting")
        out.append(("Falloff", _png(fig)))
    if "lensfun" in d:
        out += _lensfun_plots(d["lensfun"])
    return out


UNCERTAINTY_TITLE = "Projection uncertainty (1σ, px)"


def _uncertainty_text(doc: dict[str, Any]) -> str:
    """Return the map's numbers in words: the centre's σ, the corners', what they mean."""

    def num(v: Any) -> str:
        return "n/a" if v is None else f"{v:.3g} px"

    c = doc["corners_px"]
    masked = " (n/a: the model does not invert there)" if None in c.values() else ""
    where = (
        "points at infinity"
        if doc.get("distance_mm") is None
        else f"points {doc['distance_mm']:g} mm away"
    )
    noise = doc.get("noise_px")
    noise_text = "" if noise is None else f", corner noise {noise:.3g} px from the residuals"
    return (
        f"1σ at the image centre {num(doc['centre_px'])}; at the corners top-left "
        f"{num(c['top_left'])}, top-right {num(c['top_right'])}, bottom-right "
        f"{num(c['bottom_right'])}, bottom-left {num(c['bottom_left'])}{masked}. How far "
        f"noise in the detected board corners moves the projection of fixed {where} (mrcal's "
        f"{doc['method']} method, worst direction{noise_text}); it grows where no board was."
    )


def _uncertainty_html(doc: dict[str, Any] | None) -> list[str]:
    """Return the projection-uncertainty map (a colour map over the image grid) and its numbers."""
    if not doc:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    e = html.escape
    u = np.array(doc["grid"]["u_px"], float)
    v = np.array(doc["grid"]["v_px"], float)
    sigma = np.array([[np.nan if x is None else x for x in row] for row in doc["sigma_px"]], float)
    from matplotlib.colors import LogNorm

    fig, ax = plt.subplots(figsize=(9, 6.5))
    ax.set_facecolor("0.85")  # masked pixels: the model does not invert there
    shown = np.ma.masked_invalid(sigma)
    lo, hi = (float(shown.min()), float(shown.max())) if shown.count() else (1.0, 1.0)
    # a log scale: the centre's tenths of a pixel and the corners' pixels both show
    norm = LogNorm(lo, hi) if 0 < lo < hi else None
    mesh = ax.pcolormesh(u, v, shown, shading="gouraud", cmap="viridis", norm=norm)
    levels = [m * 10.0**k for k in range(-3, 4) for m in (1, 2, 5) if lo < m * 10.0**k < hi]
    if shown.count() >= 4 and levels:
        cs = ax.contour(u, v, shown, levels=levels, colors="w", linewidths=0.6)
        ax.clabel(cs, fontsize=8, fmt="%g")
    ax.set_xlim(u[0], u[-1])
    ax.set_ylim(v[-1], v[0])
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    fig.colorbar(mesh, ax=ax, label="1σ, worst direction (px)")
    ax.set_title(UNCERTAINTY_TITLE)
    png = _png(fig)
    return [
        f"<h3>{e(UNCERTAINTY_TITLE)}</h3><img class='plot' alt='{e(UNCERTAINTY_TITLE)}' "
        f"src='data:image/png;base64,{png}'>",
        f"<p>{e(_uncertainty_text(doc))}</p>",
    ]


def _lensfun_plots(doc: dict[str, Any]) -> list[tuple[str, str]]:
    """Distortion curves and falloff against RI of a lensfun comparison."""
    import matplotlib.pyplot as plt
    import numpy as np

    out = []
    dist = doc.get("distortion")
    if dist and dist.get("curve"):
        c = dist["curve"]
        h = np.array([q["image_height_mm"] for q in c])
        fig, ax = plt.subplots(figsize=(9, 4.5))
        ax.plot(h, [q["prescription_pct"] for q in c], label="prescription (real chief ray)")
        ax.plot(h, [q["lensfun_pct"] for q in c], "--", label=f"lensfun {dist['model']}")
        ax.set_xlabel("image height (mm)")
        ax.set_ylabel("distortion (%)")
        ax.set_title(
            f"Distortion: shape differs by {dist['max_difference_mm']:.3g} mm "
            f"(focal scale {dist['focal_scale']:.4f})"
        )
        ax.legend()
        out.append(("lensfun distortion", _png(fig)))
    vig = [v for v in doc.get("vignetting", []) if v.get("curve")]
    if vig:
        fig, ax = plt.subplots(figsize=(9, 4.5))
        for k, v in enumerate(vig):
            h = [q["image_height_mm"] for q in v["curve"]]
            colour = f"C{k % 10}"
            label = f"f/{v['f_number']:g}, {v['distance_m']:g} m"
            ax.plot(h, [q["prescription"] for q in v["curve"]], color=colour, label=label)
            ax.plot(h, [q["lensfun"] for q in v["curve"]], "--", color=colour)
        ax.set_xlabel("image height (mm)")
        ax.set_ylabel("relative illumination")
        ax.set_title("Falloff: traced RI (solid) against lensfun pa (dashed)")
        ax.legend(fontsize=7, ncol=2)
        out.append(("lensfun vignetting", _png(fig)))
    return out


def _lens_drawing(lens: dict[str, Any]) -> tuple[str, str] | None:
    """Return the lens section at the run's f-number and focus and its caption (None: no file)."""
    s = lens.get("settings", {})
    path = (s.get("lens") or {}).get("path")
    if not path or not Path(path).is_file():
        return None
    from camval.optics.library import load_lens
    from camval.optics.paraxial import paraxial_analysis
    from camval.trace.draw import draw_lens

    p = load_lens(path)
    f_number, focus = s.get("f_number"), s.get("focus_mm")
    par = paraxial_analysis(p, f_number=f_number, focus_mm=focus)
    with tempfile.TemporaryDirectory() as tmp:
        png = Path(tmp) / "lens.png"
        draw_lens(p, png, f_number=f_number, focus_mm=focus)
        data = base64.b64encode(png.read_bytes()).decode()
    where = "infinity" if math.isinf(par.focus_mm) else f"{par.focus_mm:.0f} mm"
    caption = (
        f"{p.name} at f/{par.f_number:.3g}, focus {where}, {par.wavelength_nm:.1f} nm: the run's "
        "setting; ray fans from the axis, half and full field through the stop"
    )
    return data, caption


def _settings_html(s: dict[str, Any]) -> list[str]:
    """Return the run's settings and inputs as a two-column table (nested values flattened)."""
    e = html.escape
    shown_elsewhere = {"calibration", "camera_models", "model_choice", "tolerances"}

    def text(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.6g}"
        if isinstance(v, list) and all(not isinstance(q, dict | list) for q in v):
            return " x ".join(text(q) for q in v) if len(v) == 2 else ", ".join(text(q) for q in v)
        if v is None:
            return "none"
        return str(v) if not isinstance(v, dict | list) else json.dumps(v)

    rows = []
    for key, value in s.items():
        if key in shown_elsewhere:
            continue
        if isinstance(value, dict):
            rows += [(f"{key}.{k}", text(v)) for k, v in value.items()]
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            rows += [(f"{key}[{i}]", text(v)) for i, v in enumerate(value)]
        else:
            rows.append((key, text(value)))
    out = ["<h3>Settings and inputs</h3><table class='settings'>"]
    out += [f"<tr><th>{e(k)}</th><td>{e(v)}</td></tr>" for k, v in rows]
    out.append("</table>")
    if s.get("tolerances"):
        tol = ", ".join(f"{k} {v:g}" for k, v in s["tolerances"].items())
        out.append(f"<p><small>tolerances: {e(tol)}</small></p>")
    return out


def _thumbnails_html(thumbs: list[dict[str, str]] | None) -> list[str]:
    """Return the pictures the run judged (a view, its detected corners, the flat field)."""
    if not thumbs:
        return []
    e = html.escape
    out = ["<h3>What was judged</h3><div class='thumbs'>"]
    for t in thumbs:
        out.append(
            f"<figure><img alt='{e(t['title'])}' src='data:image/png;base64,{t['png']}'>"
            f"<figcaption>{e(t['title'])}</figcaption></figure>"
        )
    out.append("</div>")
    return out


def _num3(v: Any) -> str:
    """Return a table cell's number to 3 significant digits ("n/a" for none)."""
    return "n/a" if v is None else f"{v:.3g}"


def _model_choice_html(choice: dict[str, Any] | None) -> list[str]:
    """Return the ``--model auto`` choice as HTML: its reason and every rung's prediction."""
    if not choice:
        return []
    e = html.escape
    num = _num3
    rows = [
        "<h3>Lens model (auto)</h3>",
        f"<p>{e(choice['reason'])}</p>",
        "<table><tr><th>rung</th><th>spp</th><th>position px</th><th>detected bias px</th>"
        "<th>sampling noise px</th><th>blur px</th><th>RI error</th><th>error px</th></tr>",
    ]
    for q in choice["predictions"]:
        mark = " class='ok'" if q["model"] == choice["model"] else ""
        rows.append(
            f"<tr{mark}><td>{e(q['model'])}</td><td>{q['spp'] if q['spp'] is not None else 'n/a'}</td>"
            f"<td>{num(q['position_px'])}</td><td>{num(q.get('pilot_bias_px'))}</td>"
            f"<td>{num(q.get('noise_px'))}</td><td>{num(q['blur_px'])}</td>"
            f"<td>{num(q['ri_error'])}</td><td>{num(q['error_px'])}</td></tr>"
        )
    rows.append("</table>")
    return rows


def _camera_models_html(table: dict[str, Any] | None, chosen: str | None) -> list[str]:
    """Return the ``--camera-model auto`` fit as HTML: every family's residuals, the choice marked."""
    if not table:
        return []
    e = html.escape
    num = _num3
    rows = [
        "<h3>Camera model (auto)</h3>",
        f"<p>Every family fitted to the prescription's real chief-ray mapping over the sensor, "
        f"{table['tolerance_px']:g} px tolerance: {e(table['recommendation'])}</p>",
        "<table><tr><th>family</th><th>parameters</th><th>max px</th><th>RMS px</th>"
        "<th>at corner px</th><th>monotonic</th><th>problems</th></tr>",
    ]
    for m in table["models"]:
        mark = " class='ok'" if m["name"] == table.get("recommended") else ""
        mono = "n/a" if m["monotonic"] is None else ("yes" if m["monotonic"] else "no")
        rows.append(
            f"<tr{mark}><td>{e(m['name'])}</td><td>{m['parameter_count']}</td>"
            f"<td>{num(m['max_residual_px'])}</td><td>{num(m['rms_residual_px'])}</td>"
            f"<td>{num(m['residual_at_corner_px'])}</td><td>{mono}</td>"
            f"<td>{e('; '.join(m['problems']))}</td></tr>"
        )
    rows.append("</table>")
    if chosen:
        rows.append(f"<p>Calibrated as <b>{e(chosen)}</b>.</p>")
    return rows


def render_html(report: dict[str, Any]) -> str:
    """Return a self-contained HTML page (plots embedded as PNG) of the report document."""
    e = html.escape
    verdict = _WORDS[verdict_of(report)]
    parts = [
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>camval {e(report['kind'])}: {verdict}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>camval {e(report['kind'])}: <span class='{_CLASS[verdict_of(report)]}'>{verdict}</span></h1>",
        f"<p>camval {e(report['camval_version'])}, {e(report['created'])}<br>command: <code>{e(' '.join(report['command']))}</code></p>",
    ]
    parts += _catalog_index_html(report)
    for lens in report["lenses"]:
        parts += _catalog_index_html(report, lens)
        parts.append(
            f"<h2>{e(lens.get('label') or lens['lens'])}: <span class='{_CLASS[verdict_of(lens)]}'>{_WORDS[verdict_of(lens)].lower()}</span></h2>"
        )
        parts.append(
            "<table class='comparisons'><tr><th>comparison</th><th>value</th><th>tolerance</th>"
            "<th>σ</th><th>unit</th><th>verdict</th><th>detail</th></tr>"
        )
        for c in lens["comparisons"]:
            value = "n/a" if c["value"] is None else f"{c['value']:.4g}"
            sigma = "" if c.get("noise_sigma") is None else f"{c['noise_sigma']:.3g}"
            v = verdict_of(c)
            parts.append(
                f"<tr><td>{e(c['name'])}</td><td>{value}</td><td>{c['tolerance']:.4g}</td><td>{sigma}</td><td>{e(c['unit'])}</td>"
                f"<td class='{_CLASS[v]}'>{_CELL[v]}</td><td>{e(c.get('detail', ''))}</td></tr>"
            )
        parts.append("</table>")
        s = lens.get("settings", {})
        parts += _thumbnails_html(lens.get("data", {}).get("thumbnails"))
        parts += _settings_html(s)
        parts += _model_choice_html(s.get("model_choice"))
        parts += _camera_models_html(s.get("camera_models"), s.get("camera_model"))
        drawing = _lens_drawing(lens)
        if drawing:
            png, caption = drawing
            parts.append(
                f"<h3>Lens</h3><figure><img class='plot' alt='lens drawing' "
                f"src='data:image/png;base64,{png}'><figcaption>{e(caption)}</figcaption></figure>"
            )
        for title, png in _plots(lens):
            parts.append(
                f"<h3>{e(title)}</h3><img class='plot' alt='{e(title)}' "
                f"src='data:image/png;base64,{png}'>"
            )
        parts += _uncertainty_html(lens.get("data", {}).get("uncertainty"))
    parts.append("</body></html>")
    return "\n".join(parts)


def _catalog_index_html(report: dict[str, Any], lens: dict[str, Any] | None = None) -> list[str]:
    """Return the catalog index of a many-entry report, or the anchor of one entry.

    The index has one row an entry (a lens at one setting): its label, verdict,
    worst comparison (the failed one furthest over its tolerance, else the one
    nearest to it) and a link to its section. Given ``lens``, return the anchor that
    starts that entry's section. A report of one entry gets neither.
    """
    entries = report["lenses"]
    if len(entries) < 2:
        return []
    if lens is not None:
        k = next((k for k, q in enumerate(entries) if q is lens), None)
        if k is None:
            return []
        label = html.escape(lens.get("label") or lens["lens"])
        return [
            f"<hr><p id='entry-{k + 1}'><small>entry {k + 1} of {len(entries)}: {label} "
            "(<a href='#catalog-index'>index</a>)</small></p>"
        ]
    e = html.escape

    def over(c: dict[str, Any]) -> float:
        if c["value"] is None:
            return 0.0 if c["passed"] else float("inf")
        if c["tolerance"] == 0:
            return float("inf") if c["value"] else 0.0
        return abs(c["value"]) / c["tolerance"]

    found = [verdict_of(q) for q in entries]
    rows = [
        f"<h2 id='catalog-index'>Catalog index</h2><p>{found.count('pass')} of {len(entries)} "
        f"entries passed, {found.count('fail')} failed, {found.count('inconclusive')} inconclusive.</p>",
        "<table><tr><th>#</th><th>entry</th><th>verdict</th><th>worst comparison</th>"
        "<th>value</th><th>tolerance</th></tr>",
    ]
    for k, q in enumerate(entries):
        label = q.get("label") or q["lens"]
        verdict = "error" if "error" in q else _WORDS[verdict_of(q)].lower()
        cls = _CLASS[verdict_of(q)]
        worst = max(q["comparisons"], key=lambda c: (not c["passed"], over(c)), default=None)
        if worst is None:
            cells = "<td></td><td></td><td></td>"
        else:
            value = "n/a" if worst["value"] is None else f"{worst['value']:.4g} {worst['unit']}"
            cells = (
                f"<td>{e(worst['name'])}</td><td>{e(value)}</td>"
                f"<td>{worst['tolerance']:.4g} {e(worst['unit'])}</td>"
            )
        rows.append(
            f"<tr><td>{k + 1}</td><td><a href='#entry-{k + 1}'>{e(label)}</a></td>"
            f"<td class='{cls}'>{verdict}</td>{cells}</tr>"
        )
    rows.append("</table>")
    return rows


def write_report(report: dict[str, Any], out_dir: str | Path) -> Path:
    """Write report.json, index.html and junit.xml into ``out_dir`` atomically."""
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    tmp.chmod(0o755)
    try:
        (tmp / "report.json").write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
        (tmp / "junit.xml").write_text(render_junit(report))
        (tmp / "index.html").write_text(render_html(report))
        if out.exists():
            old = out.with_name(f".{out.name}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
