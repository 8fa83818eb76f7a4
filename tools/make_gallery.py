"""Regenerate the README's gallery: python tools/make_gallery.py [--only PART ...]

Writes small PNGs into docs/images/ and the numbers they show into
docs/images/gallery.json:

- ``lens_<name>.png``: each lens drawn by :func:`camval.trace.draw.draw_lens`;
- ``render_<name>.png``: the same checkerboard scene rendered through each lens
  (the idea of Kolb 1995's figure: one scene, one camera position, one sensor,
  different lenses);
- ``distortion.png`` and ``illumination.png``: the real chief ray's distortion, and
  the relative illumination against cos⁴, from :mod:`camval.trace.analysis`;
- ``report.png``: a screenshot of a validation report page (``camval validate
  dgauss.50mm`` at its defaults, then headless Chromium; skipped with a message if
  there is none).

The renders use the geometric model (real rays) at a small size and few samples,
without sensor noise, so that the whole script runs in a few minutes on 2 cores.
Run it from the repository root.
"""

from __future__ import annotations

import argparse
import io
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

LENSES = [
    "dgauss.50mm",
    "telephoto.250mm",
    "wide.22mm",
    "fisheye.10mm",
    "canon.ef50mm.f1.8",
    "canon.rf16mm.f2.8.stm",
]
PARTS = ("lenses", "renders", "curves", "report")

# The scene: a 60 x 40 square checkerboard of 50 mm squares (3 m x 2 m), centred
# on the optical axis, facing the camera 1.5 m from the entrance pupil; a
# full-frame sensor (36 x 24 mm) of 360 x 240 pixels of 100 µm.
BOARD_DISTANCE_MM = 1500.0
SQUARE_MM = 50.0
INNER_CORNERS = (59, 39)
SIZE_PX = (360, 240)
PIXEL_UM = 100.0


def _save_png(img: object, path: Path, colors: int | None = None) -> None:
    """Write a PIL image as an optimised PNG (palette of ``colors`` if given)."""
    from PIL import Image

    assert isinstance(img, Image.Image)
    if colors is not None:
        img = img.convert("RGB").quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
    tmp = path.with_suffix(".tmp.png")
    img.save(tmp, optimize=True)
    tmp.replace(path)


def _figure_png(fig: object, path: Path, colors: int = 64) -> None:
    """Save a matplotlib figure through PIL, quantised to keep it small."""
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, metadata={"Software": None})  # type: ignore[attr-defined]
    buf.seek(0)
    _save_png(Image.open(buf), path, colors=colors)


def make_lenses(out: Path, numbers: dict) -> None:
    """Draw each lens (meridional section, three ray fans) at its file's defaults."""
    from PIL import Image

    from camval import load_lens, paraxial_analysis
    from camval.trace.draw import draw_lens

    for name in LENSES:
        lens = load_lens(name)
        par = paraxial_analysis(lens)
        with tempfile.TemporaryDirectory() as tmp:
            f = draw_lens(lens, Path(tmp) / "lens.png")
            img = Image.open(f).convert("RGB")
            img.load()
        # crop the figure's white border (keep 8 px), then scale to 500 px wide
        dark = img.convert("L").point(lambda v: 255 if v < 250 else 0)
        x0, y0, x1, y1 = dark.getbbox() or (0, 0, img.width, img.height)
        img = img.crop(
            (max(x0 - 8, 0), max(y0 - 8, 0), min(x1 + 8, img.width), min(y1 + 8, img.height))
        )
        w = 500
        img = img.resize((w, round(img.height * w / img.width)), Image.Resampling.LANCZOS)
        _save_png(img, out / f"lens_{name}.png", colors=48)
        numbers.setdefault(name, {}).update(
            efl_mm=round(par.efl_mm, 3),
            f_number=round(par.f_number, 2),
            elements=sum(1 for s in lens.surfaces if not s.material.is_air),
        )


def make_renders(out: Path, numbers: dict, spp: int) -> None:
    """Render the same board through each lens, focused on it, at its file's f-number."""
    from PIL import Image

    from camval import load_lens
    from camval.sensor.spec import SensorModel
    from camval.targets.definitions import Checkerboard
    from camval.targets.poses import Pose

    try:
        from camval.scene.views import focus_for_distance, render_views
    except ImportError:  # before the scene layer existed
        from camval.render.views import focus_for_distance, render_views  # type: ignore[no-redef]

    cols, rows = INNER_CORNERS
    board = Checkerboard(
        name="gallery_wall",
        inner_corners=INNER_CORNERS,
        square_size_mm=SQUARE_MM,
        margin_mm=0.0,
    )
    T = np.eye(4)
    # board frame origin at the first inner corner: centre the board on the axis
    T[:3, 3] = [-(cols - 1) / 2 * SQUARE_MM, -(rows - 1) / 2 * SQUARE_MM, BOARD_DISTANCE_MM]
    sensor = SensorModel(width_px=SIZE_PX[0], height_px=SIZE_PX[1], pixel_pitch_um=PIXEL_UM)
    for name in LENSES:
        lens = load_lens(name)
        t0 = time.perf_counter()
        rs = render_views(
            lens,
            board,
            sensor=sensor,
            poses=[Pose(T)],
            model="geometric",
            spp=spp,
            noise=False,
            focus_mm=focus_for_distance(lens, BOARD_DISTANCE_MM),
            seed=0,
        )
        seconds = time.perf_counter() - t0
        e = rs.views[0].irradiance_W_m2
        # one scale for all lenses would hide the slow ones' images; each image is
        # scaled to its own brightest 0.5 %, then gamma-encoded for display
        top = float(np.percentile(e, 99.5))
        img = np.clip(e / top, 0.0, 1.0) ** (1 / 2.2) if top > 0 else np.zeros_like(e)
        _save_png(Image.fromarray((img * 255 + 0.5).astype(np.uint8)), out / f"render_{name}.png")
        numbers.setdefault(name, {}).update(
            render_seconds=round(seconds, 1),
            render_f_number=round(rs.paraxial.f_number, 2),
            focus_mm=round(rs.paraxial.focus_mm, 1),
        )
        print(f"rendered {name} in {seconds:.1f} s", file=sys.stderr)


def make_curves(out: Path, numbers: dict) -> None:
    """Distortion against field, and relative illumination against cos⁴."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from camval import load_lens
    from camval.trace.analysis import distortion_curve, relative_illumination

    fig_d, axes_d = plt.subplots(2, 3, figsize=(12, 6.4), constrained_layout=True)
    fig_v, axes_v = plt.subplots(2, 3, figsize=(12, 6.4), constrained_layout=True)
    for name, ax_d, ax_v in zip(LENSES, axes_d.ravel(), axes_v.ravel(), strict=True):
        lens = load_lens(name)
        d = distortion_curve(lens, fields=41)
        fisheye = d.field_deg[-1] > 60
        ax_d.plot(d.field_deg[1:], d.distortion_pct[1:], color="tab:blue", label="from f tan θ")
        if fisheye:
            ax_d.plot(
                d.field_deg[1:],
                d.equidistant_distortion_pct[1:],
                color="tab:orange",
                label="from f θ (equidistant)",
            )
            ax_d.set_ylim(-100, 10)
            ax_d.legend(fontsize=8)
        ax_d.axhline(0, color="0.6", lw=0.8)
        ax_d.set_title(name, fontsize=10)
        ax_d.set_xlabel("field angle (°)")
        ax_d.set_ylabel("distortion (%)")
        ax_d.grid(alpha=0.3)

        ri = relative_illumination(lens, heights=21, samples=64)
        ax_v.plot(ri.image_height_mm, ri.relative_illumination, color="tab:blue", label="traced RI")
        ax_v.plot(ri.image_height_mm, ri.cos4, color="tab:orange", ls="--", label="cos⁴θ'")
        ax_v.set_ylim(0, 1.05)
        ax_v.set_title(name, fontsize=10)
        ax_v.set_xlabel("image height (mm)")
        ax_v.set_ylabel("E(h) / E(0)")
        ax_v.grid(alpha=0.3)
        ax_v.legend(fontsize=8, loc="lower left")
        entry = numbers.setdefault(name, {})
        entry.update(
            full_field_deg=round(float(d.field_deg[-1]), 2),
            full_field_height_mm=round(float(d.image_height_mm[-1]), 3),
            distortion_full_field_pct=round(float(d.distortion_pct[-1]), 3),
            ri_full_field=round(float(ri.relative_illumination[-1]), 3),
            cos4_full_field=round(float(ri.cos4[-1]), 3),
        )
        if fisheye:
            entry["equidistant_distortion_full_field_pct"] = round(
                float(d.equidistant_distortion_pct[-1]), 3
            )
    fig_d.suptitle("Distortion of the real chief ray (focus at infinity)")
    fig_v.suptitle("Relative illumination against cos⁴ (lens file's f-number, focus at infinity)")
    _figure_png(fig_d, out / "distortion.png")
    _figure_png(fig_v, out / "illumination.png")
    plt.close("all")


def make_report(out: Path, numbers: dict, lens: str = "dgauss.50mm") -> None:
    """Validate one lens at validate's defaults and screenshot its report page."""
    from PIL import Image

    browser = next(
        (b for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None
    )
    if browser is None:
        print(
            "no headless browser (apt-get install -y chromium): report.png not made",
            file=sys.stderr,
        )
        return
    from camval.verdicts import EXIT_CODES

    args: list[str] = []  # validate's defaults: designed views of 1280 x 960 at 16 spp
    with tempfile.TemporaryDirectory() as tmp:
        rep = Path(tmp) / "rep"
        cmd = [sys.executable, "-m", "camval", "validate", lens, *args, "-o", "rep"]
        run = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=tmp)
        # a verdict's exit code (pass, fail, inconclusive) is a report; others are errors
        if run.returncode not in EXIT_CODES.values():
            raise SystemExit(f"camval validate failed:\n{run.stderr}")
        doc = json.loads((rep / "report.json").read_text())
        shot = Path(tmp) / "shot.png"
        subprocess.run(
            [
                browser,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                f"--screenshot={shot}",
                "--window-size=1280,2000",
                (rep / "index.html").as_uri(),
            ],
            capture_output=True,
            check=True,
        )
        img = Image.open(shot)
        img.load()
    # the verdict and the comparison table: the top of the page
    # the page's column: 1100 px wide and centred, plus its 1em padding
    img = img.crop((70, 0, 1210, 1000))
    img = img.resize((848, 744), Image.Resampling.LANCZOS)
    _save_png(img, out / "report.png", colors=96)
    comparisons = doc["lenses"][0]["comparisons"]
    numbers["report"] = {
        "command": "camval validate " + " ".join([lens, *args]),
        "exit_code": run.returncode,
        "verdict": doc["verdict"],
        "comparisons": len(comparisons),
        # every comparison that did not pass, with its verdict and σ
        "not_passed": {
            c["name"]: {
                "verdict": c["verdict"],
                "value": round(c["value"], 4),
                "sigma": None if c["sigma"] is None else round(c["sigma"], 4),
                "tolerance": round(c["tolerance"], 4),
            }
            for c in comparisons
            if c["verdict"] != "pass"
        },
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=PARTS, default=list(PARTS))
    parser.add_argument("--out", type=Path, default=Path("docs/images"))
    parser.add_argument("--spp", type=int, default=32, help="samples per pixel of the renders")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    jpath = args.out / "gallery.json"
    numbers = json.loads(jpath.read_text()) if jpath.exists() else {}
    numbers["scene"] = {
        "board": f"{INNER_CORNERS[0] + 1} x {INNER_CORNERS[1] + 1} squares of {SQUARE_MM:g} mm",
        "board_distance_mm": BOARD_DISTANCE_MM,
        "sensor": f"{SIZE_PX[0]} x {SIZE_PX[1]} pixels of {PIXEL_UM:g} µm",
        "model": "geometric",
        "spp": args.spp,
    }
    t0 = time.perf_counter()
    if "lenses" in args.only:
        make_lenses(args.out, numbers)
    if "renders" in args.only:
        make_renders(args.out, numbers, args.spp)
    if "curves" in args.only:
        make_curves(args.out, numbers)
    if "report" in args.only:
        make_report(args.out, numbers)
    jpath.write_text(json.dumps(numbers, indent=1, ensure_ascii=False) + "\n")
    total = sum(p.stat().st_size for p in args.out.glob("*.png"))
    print(
        f"wrote {args.out}/ ({total / 1024:.0f} KB of PNG) in {time.perf_counter() - t0:.0f} s",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
