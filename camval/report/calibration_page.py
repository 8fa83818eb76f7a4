"""The page ``camval calibrate`` writes beside a calibration: report.html.

Built from the calibration's JSON document alone (``calibration.json``): the
model and its figures, the views, ``--camera-model auto``'s table, and the
residual maps, each fit's mean residual vector per cell of a grid over the image
(``residual_maps``, :func:`camval.calibrate.model_choice.binned_residuals`), drawn
as arrows at a stated exaggeration. Where a leaner model leaves structure, its map
shows it next to the chosen model's.
"""

from __future__ import annotations

import html
import math
from typing import Any

from camval.report.writer import _CSS, _png

__all__ = ["render_calibration_html", "residual_map_scale"]


def residual_map_scale(
    maps: list[dict[str, Any]], image_width_px: float, grid_columns: int
) -> float:
    """Return one exaggeration for every map: the longest mean arrow drawn 0.45 cell long.

    A power of ten times 1, 2 or 5 (at least 1), so that the caption's factor reads
    plainly; maps drawn at one scale compare at a glance.
    """
    longest = max(
        (math.hypot(*v) for m in maps for v in m["mean_px"] if v[0] is not None),
        default=0.0,
    )
    if longest == 0.0:
        return 1.0
    raw = 0.45 * image_width_px / grid_columns / longest
    decade = 10 ** math.floor(math.log10(raw))
    return float(max(1.0, max(s * decade for s in (1, 2, 5) if s * decade <= raw)))


def _map_png(entry: dict[str, Any], size: tuple[int, int], scale: float) -> str:
    """One residual map as a base64 PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    w, h = size
    centres = np.array(entry["centres_px"], dtype=float)
    mean = np.array([[np.nan, np.nan] if v[0] is None else v for v in entry["mean_px"]])
    seen = np.isfinite(mean[:, 0])
    fig, ax = plt.subplots(figsize=(6.4, 6.4 * h / w))
    ax.quiver(
        centres[seen, 0],
        centres[seen, 1],
        scale * mean[seen, 0],
        scale * mean[seen, 1],
        angles="xy",
        scale_units="xy",
        scale=1.0,
        color="#b00",
        width=0.004,
    )
    ax.plot(centres[~seen, 0], centres[~seen, 1], "o", color="#bbb", markersize=3)
    gx, gy = entry["grid"]
    for k in range(1, gx):
        ax.axvline(k * w / gx, color="#eee", lw=0.8, zorder=0)
    for k in range(1, gy):
        ax.axhline(k * h / gy, color="#eee", lw=0.8, zorder=0)
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("u px")
    ax.set_ylabel("v px")
    ax.set_title(f"{entry['model']}: mean residual per cell, arrows x{scale:g}")
    return _png(fig)


def _choice_rows(choice: dict[str, Any]) -> list[str]:
    """``--camera-model auto``'s table as HTML rows, the chosen one marked."""
    e = html.escape

    def num(v: Any, fmt: str = ".3g") -> str:
        return "n/a" if v is None else format(v, fmt)

    rows = [
        "<h2>Camera model (auto)</h2>",
        f"<p>{e(choice['reason'])}</p>",
        "<table><tr><th>family</th><th>parameters</th><th>RMS px</th><th>cross-val px</th>"
        "<th>predicted px</th><th>verdict</th><th>structure px</th><th>structure p</th>"
        "<th>noise p</th><th>holds</th></tr>",
    ]
    for r in choice["table"]:
        mark = " class='ok'" if r["name"] == choice["chosen"] else ""
        rows.append(
            f"<tr{mark}><td>{e(r['name'])}</td><td>{r['parameters']}</td>"
            f"<td>{num(r['rms_px'])}</td><td>{num(r['cross_validation_rms_px'])}</td>"
            f"<td>{num(r['predicted_rms_px'])}</td><td>{e(r['cross_validation_verdict'])}</td>"
            f"<td>{num(r['structured_residual_px'])}</td>"
            f"<td>{num(r['structure_p_value'], '.2g')}</td>"
            f"<td>{num(r.get('excess_residual_p_value'), '.2g')}</td>"
            f"<td>{'yes' if r['holds'] else 'no'}</td></tr>"
        )
    rows.append("</table>")
    return rows


def _views_rows(doc: dict[str, Any]) -> list[str]:
    """Return the views as HTML rows: found, RMS, why left out."""
    e = html.escape
    rows = [
        "<h2>Views</h2>",
        "<table><tr><th>image</th><th>found</th><th>RMS px</th><th>note</th></tr>",
    ]
    for v in doc["views"]:
        rms = "n/a" if v["rms_px"] is None else f"{v['rms_px']:.3g}"
        note = v["reason"] or ""
        rows.append(
            f"<tr><td>{e(v['image'])}</td><td>{'yes' if v['found'] else 'no'}</td>"
            f"<td>{rms}</td><td>{e(note)}</td></tr>"
        )
    rows.append("</table>")
    return rows


def render_calibration_html(doc: dict[str, Any]) -> str:
    """Return the self-contained page of a calibration's JSON document.

    Parameters
    ----------
    doc : dict
        ``calibration.json``'s document (``CalibrationResult.as_dict`` and the
        extra keys ``calibrate`` adds: ``camera_model_choice``, ``residual_maps``,
        ``cross_validation``).

    Returns
    -------
    str
        HTML, plots embedded as PNG.
    """
    e = html.escape
    size = tuple(doc["image_size"])
    parts = [
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>camval calibration: {e(doc['camera_model'])}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>camval calibration: {e(doc['camera_model'])} ({e(doc['solver'])})</h1>",
        f"<p>fx {doc['fx']:.3f}, fy {doc['fy']:.3f}, cx {doc['cx']:.3f}, cy {doc['cy']:.3f} px; "
        f"reprojection RMS {doc['rms_px']:.4f} px; {size[0]} x {size[1]} px images</p>",
    ]
    if doc.get("cross_validation"):
        cv = doc["cross_validation"]
        parts.append(f"<p>Cross-validation: {e(cv['verdict'])}: {e(cv['detail'])}</p>")
    if doc.get("camera_model_choice"):
        parts += _choice_rows(doc["camera_model_choice"])
    maps = doc.get("residual_maps") or []
    if maps:
        scale = residual_map_scale(maps, size[0], maps[0]["grid"][0])
        parts.append(
            "<h2>Residuals over the image</h2><p>Each arrow is one cell's mean residual "
            "(projected less detected), averaged per view and then over the views that see "
            f"the cell, drawn {scale:g} times its length; grey: fewer views than the test "
            "needs. A model that cannot follow the lens leaves the same arrow in every view.</p>"
        )
        for m in maps:
            caption = (
                f"{m['model']} ({m['role']}): RMS {m['rms_px']:.3g} px, structure "
                f"{'n/a' if m['structured_residual_px'] is None else format(m['structured_residual_px'], '.3g')} px"
            )
            parts.append(
                f"<figure><img class='plot' alt='residual map of {e(m['model'])}' "
                f"src='data:image/png;base64,{_map_png(m, size, scale)}'>"
                f"<figcaption>{e(caption)}</figcaption></figure>"
            )
    parts += _views_rows(doc)
    parts.append("</body></html>")
    return "\n".join(parts)
