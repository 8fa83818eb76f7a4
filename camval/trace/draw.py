"""Draw a lens: element outlines and traced ray fans (like pbrt's lens drawings)."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from camval.fileio import temporary_name
from camval.optics.paraxial import ParaxialData, paraxial_analysis
from camval.optics.prescription import Prescription, surface_sag_mm
from camval.trace.analysis import full_field_rad
from camval.trace.chief import trace_chief_rays
from camval.trace.tracer import LensGeometry, lens_geometry, trace_rays

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["draw_lens"]


def draw_lens(
    p: Prescription,
    path: str | Path,
    *,
    f_number: float | None = None,
    focus_mm: float | None = None,
    rays_per_fan: int = 9,
) -> Path:
    """Write a PNG of the lens section (meridional plane) with three ray fans.

    The fans come from the axis, half the full field and the full field, fill the
    stop, and are drawn surface to surface up to the image plane; rays that die
    stop where they die. Written to a temporary file, then renamed.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    par = paraxial_analysis(p, f_number=f_number, focus_mm=focus_mm)
    g = lens_geometry(p, par)
    fig, ax = plt.subplots(figsize=(10, 4.5))
    _draw_elements(ax, p, g)
    theta_max = full_field_rad(p, par, g)
    colors = ["tab:blue", "tab:green", "tab:orange"]
    for field, color in zip((0.0, 0.5 * theta_max, theta_max), colors, strict=True):
        fan = _fan_path(g, par, field, rays_per_fan)
        if fan is not None:
            ax.plot(fan[:, :, 2], fan[:, :, 1], color=color, lw=0.6)
    ax.axvline(par.image_plane_z_mm, color="0.5", lw=1, ls="--")
    ax.axhline(0, color="0.7", lw=0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("z (mm, from the first vertex)")
    ax.set_ylabel("y (mm)")
    focus = "infinity" if math.isinf(par.focus_mm) else f"{par.focus_mm:g} mm"
    ax.set_title(f"{p.name}: EFL {par.efl_mm:.2f} mm, f/{par.f_number:.2f}, focus {focus}")
    fig.tight_layout()
    return _save_png(fig, Path(path))


def _draw_elements(ax: Axes, p: Prescription, g: LensGeometry) -> None:
    """Draw each surface's profile (its real sag) and join the glass edges; the stop as bars.

    The stop is drawn from its current semi-diameter (``g``) out past the widest surface.
    """
    z = np.asarray(g.vertex_z_mm)
    for k, s in enumerate(p.surfaces):
        r = np.linspace(-s.semi_diameter_mm, s.semi_diameter_mm, 101)
        color = "0.2" if not s.is_stop else "tab:red"
        if s.is_stop:
            top = max(g.semi_diameter_mm) * 1.1
            ax.plot([z[k], z[k]], [g.semi_diameter_mm[k], top], color=color, lw=2)
            ax.plot([z[k], z[k]], [-g.semi_diameter_mm[k], -top], color=color, lw=2)
            continue
        ax.plot(z[k] + surface_sag_mm(s, r), r, color=color, lw=1)  # the real sag
        if not s.material.is_air and k + 1 < len(p.surfaces):
            nxt = p.surfaces[k + 1]
            edge = min(s.semi_diameter_mm, nxt.semi_diameter_mm)
            for sign in (1, -1):
                ax.plot(
                    [z[k] + surface_sag_mm(s, edge), z[k + 1] + surface_sag_mm(nxt, edge)],
                    [sign * edge, sign * edge],
                    color=color,
                    lw=1,
                )


def _fan_path(
    g: LensGeometry, par: ParaxialData, field_rad: float, rays_per_fan: int
) -> np.ndarray | None:
    """Trace a meridional fan of one field surface by surface; return its polylines.

    The fan runs across the entrance pupil along the real chief ray's direction,
    aimed through the paraxial pupil, from a quarter of the total track before the
    first surface to the image plane.

    Returns
    -------
    ndarray of shape (surfaces + 2, rays_per_fan, 3) or None
        The rays' points (lens frame, mm), NaN from where a ray dies; None where the
        field has no chief ray.
    """
    chief = trace_chief_rays(g, par, np.array([field_rad]))
    if not chief.found[0]:
        return None
    d = chief.direction[0]
    # fan across the entrance pupil, aimed through the paraxial pupil
    h = np.linspace(-1, 1, rays_per_fan) * par.entrance_pupil.diameter_mm / 2
    o = chief.origin[0] + np.stack([np.zeros_like(h), h / max(d[2], 1e-9), np.zeros_like(h)], -1)
    dirs = np.broadcast_to(d, o.shape).copy()
    pts = [o]
    alive = np.ones(len(h), bool)
    cur_o, cur_d = o, dirs
    for k in range(len(g.vertex_z_mm)):
        r = trace_rays(
            g, cur_o, cur_d, wavelength_nm=par.wavelength_nm, first_surface=k, last_surface=k
        )
        alive &= r.alive
        pts.append(np.where(alive[:, None], r.origin, np.nan))
        cur_o, cur_d = r.origin, r.direction
    end = cur_o + cur_d * ((par.image_plane_z_mm - cur_o[:, 2]) / cur_d[:, 2])[:, None]
    pts.append(np.where(alive[:, None], end, np.nan))
    pts[0] = pts[1] - dirs * 0.25 * par.total_track_mm
    return np.stack(pts)


def _save_png(fig: Figure, path: Path) -> Path:
    """Write the figure to ``path`` as a PNG through a temporary file, then close it."""
    import matplotlib.pyplot as plt

    tmp = str(temporary_name(path, ".png"))  # savefig creates it, with the umask
    try:
        fig.savefig(tmp, dpi=120)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.remove(tmp)
    return path
