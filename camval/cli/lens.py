"""``camval lens ...``: list, inspect and convert lens prescriptions."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from camval.cli._output import dumps_json, format_table
from camval.cli.render import parse_size

__all__ = ["register"]


_DAT_CONVENTIONS = ["auto", "separation-after", "separation-before"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``lens`` command group."""
    lens = sub.add_parser("lens", help="lens prescriptions: list, info, convert")
    lsub = lens.add_subparsers(dest="lens_command", metavar="SUBCOMMAND")
    lsub.required = True
    for add in (
        _add_list,
        _add_info,
        _add_distortion,
        _add_vignetting,
        _add_spot,
        _add_draw,
        _add_convert,
        _add_camera_models,
        _add_export_camera,
    ):
        add(lsub)


def _add_dat_convention(p: argparse.ArgumentParser) -> None:
    """Add ``--dat-convention`` (the thickness column of a pbrt table)."""
    p.add_argument(
        "--dat-convention",
        choices=_DAT_CONVENTIONS,
        default="auto",
        help="thickness column of a pbrt .dat table",
    )


def _add_sensor(p: argparse.ArgumentParser) -> None:
    """Add ``--size WxH`` and ``--pixel-um`` (the sensor of a camera-model fit)."""
    p.add_argument("--size", default="1280x960", metavar="WxH", help="sensor size, px")
    p.add_argument("--pixel-um", type=float, default=20.0, help="pixel pitch, µm")


def _add_list(lsub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``lens list``."""
    p = lsub.add_parser("list", help="list the shipped lenses")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(run=_list)


def _add_info(lsub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``lens info``."""
    p = lsub.add_parser("info", help="paraxial summary of a lens")
    p.add_argument(
        "lens",
        metavar="LENS",
        help="shipped lens name (e.g. dgauss.50mm) or a .toml/.dat/.zmx file",
    )
    p.add_argument(
        "--focus-mm",
        type=float,
        default=None,
        help="object distance from the image plane, mm (default: infinity)",
    )
    p.add_argument(
        "--f-number", type=float, default=None, help="f-number setting (default: wide open)"
    )
    p.add_argument(
        "--wavelength-nm",
        type=float,
        default=None,
        help="wavelength, nm (default: the lens's reference)",
    )
    _add_dat_convention(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(run=_info)


def _add_distortion(lsub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``lens distortion``."""
    p = lsub.add_parser("distortion", help="real chief-ray distortion against field angle")
    p.add_argument("lens", metavar="LENS")
    p.add_argument("--focus-mm", type=float, default=None)
    p.add_argument("--wavelength-nm", type=float, default=None)
    p.add_argument(
        "--fields", type=int, default=23, help="number of fields from the axis to the full field"
    )
    p.add_argument("--max-field-deg", type=float, default=None, help="override the full field")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_distortion)


def _add_vignetting(lsub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``lens vignetting``."""
    p = lsub.add_parser("vignetting", help="relative illumination against image height")
    p.add_argument("lens", metavar="LENS")
    p.add_argument("--f-number", type=float, default=None)
    p.add_argument("--focus-mm", type=float, default=None)
    p.add_argument("--heights", type=int, default=21, help="number of image heights")
    p.add_argument("--samples", type=int, default=128, help="pupil samples per axis per height")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_vignetting)


def _add_spot(lsub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``lens spot``."""
    p = lsub.add_parser(
        "spot", help="spot centroid against the chief ray, and lateral colour, at a field"
    )
    p.add_argument("lens", metavar="LENS")
    p.add_argument("--field-deg", type=float, required=True)
    p.add_argument("--f-number", type=float, default=None)
    p.add_argument("--focus-mm", type=float, default=None)
    p.add_argument("--wavelength-nm", type=float, default=None)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_spot)


def _add_draw(lsub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``lens draw``."""
    p = lsub.add_parser("draw", help="draw the elements with traced ray fans")
    p.add_argument("lens", metavar="LENS")
    p.add_argument("-o", "--output", required=True, metavar="FILE.png")
    p.add_argument("--f-number", type=float, default=None)
    p.add_argument("--focus-mm", type=float, default=None)
    p.set_defaults(run=_draw)


def _add_convert(lsub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``lens convert``."""
    p = lsub.add_parser("convert", help="convert a .dat or .zmx lens to camval's TOML format")
    p.add_argument("input", metavar="IN")
    p.add_argument("output", metavar="OUT")
    _add_dat_convention(p)
    p.add_argument(
        "--abbe-from-catalog",
        action="store_true",
        help="give index-only glasses the Abbe number of the nearest catalog glass by n_d",
    )
    p.add_argument("--name", default=None, help="lens name written into the file")
    p.set_defaults(run=_convert)


def _add_camera_models(lsub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``lens camera-models``."""
    p = lsub.add_parser(
        "camera-models",
        help="fit camera-model families to the real chief-ray mapping; recommend the cheapest",
    )
    p.add_argument("lens", metavar="LENS")
    _add_sensor(p)
    p.add_argument("--focus-mm", type=float, default=None)
    p.add_argument(
        "--distance-mm",
        type=float,
        nargs="+",
        default=None,
        metavar="D",
        help="object distances from the entrance pupil, mm; one model fits all "
        "(default: the focused object plane)",
    )
    p.add_argument("--f-number", type=float, default=None)
    p.add_argument(
        "--tolerance-px",
        type=float,
        default=0.1,
        help="largest residual of a recommended model, px (default 0.1)",
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_camera_models)


def _add_export_camera(lsub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``lens export-camera``."""
    p = lsub.add_parser(
        "export-camera",
        help="write a fitted camera model as OpenCV YAML, COLMAP cameras.txt, mrcal or Kalibr",
    )
    p.add_argument("lens", metavar="LENS")
    p.add_argument(
        "--format",
        required=True,
        metavar="FMT",
        help="opencv, colmap, mrcal or kalibr",
    )
    p.add_argument(
        "--model",
        default=None,
        metavar="NAME",
        help="camera-model family (default: the one camera-models recommends)",
    )
    _add_sensor(p)
    p.add_argument("--focus-mm", type=float, default=None)
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="file to write")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_export_camera)


def _output_folder_problem(out: Path) -> str | None:
    """Return why ``out`` cannot be written for want of a folder; None when its folder exists."""
    parent = out.parent
    if parent.exists() and not parent.is_dir():
        return f"{parent} is a file, not a folder"
    if not parent.is_dir():
        return f"the folder {parent} does not exist"
    return None


def _list(args: argparse.Namespace) -> int:
    from camval.optics import list_lenses, load_lens, paraxial_analysis

    entries = []
    for path in list_lenses():
        p = load_lens(path)
        d = paraxial_analysis(p)
        entries.append(
            {
                "name": p.name,
                "title": p.title,
                "path": str(path),
                "efl_mm": d.efl_mm,
                "f_number": d.f_number,
                "source": p.source.get("citation", ""),
            }
        )
    if args.json:
        print(dumps_json(entries))
    else:
        width = max(len(e["name"]) for e in entries)
        for e in entries:
            print(
                f"{e['name']:<{width}}  EFL {e['efl_mm']:9.3f} mm  f/{e['f_number']:<6.3g} {e['title']}"
            )
    return 0


def info_dict(d: Any) -> dict[str, Any]:
    """Return the ``lens info --json`` document of a ParaxialData."""
    return {
        "name": d.name,
        "wavelength_nm": d.wavelength_nm,
        "efl_mm": d.efl_mm,
        "bfl_mm": d.bfl_mm,
        "ffl_mm": d.ffl_mm,
        "f_number": d.f_number,
        "f_number_wide_open": d.f_number_wide_open,
        "axial_clear_f_number": d.axial_clear_f_number,
        "working_f_number": d.working_f_number,
        "entrance_pupil": {
            "z_mm": d.entrance_pupil.z_mm,
            "diameter_mm": d.entrance_pupil.diameter_mm,
        },
        "exit_pupil": {"z_mm": d.exit_pupil.z_mm, "diameter_mm": d.exit_pupil.diameter_mm},
        "pupil_magnification": d.pupil_magnification,
        "principal_planes": {"front_mm": d.front_principal_mm, "rear_mm": d.rear_principal_mm},
        "nodal_points": {"front_mm": d.front_nodal_mm, "rear_mm": d.rear_nodal_mm},
        "stop_diameter_mm": 2 * d.stop_semi_diameter_mm,
        "focus_mm": d.focus_mm,
        "film_distance_mm": d.film_distance_mm,
        "total_track_mm": d.total_track_mm,
        "lens_length_mm": d.lens_length_mm,
        "magnification": d.magnification,
        "f_eq_mm": d.f_eq_mm,
        "lagrange_invariant": d.lagrange_invariant,
    }


def _info(args: argparse.Namespace) -> int:
    from camval.optics import load_lens, paraxial_analysis

    p = load_lens(args.lens, dat_convention=args.dat_convention)
    d = paraxial_analysis(
        p, wavelength_nm=args.wavelength_nm, focus_mm=args.focus_mm, f_number=args.f_number
    )
    doc = info_dict(d)
    if args.json:
        print(dumps_json(doc))
        return 0
    focus = "infinity" if math.isinf(d.focus_mm) else f"{d.focus_mm:.6g} mm"
    rows = [
        ("lens", f"{p.name}  {p.title}"),
        ("wavelength", f"{d.wavelength_nm:g} nm"),
        ("focus (from image plane)", focus),
        ("EFL", f"{d.efl_mm:.6f} mm"),
        ("BFL", f"{d.bfl_mm:.6f} mm"),
        ("FFL", f"{d.ffl_mm:.6f} mm"),
        (
            "principal planes",
            f"front {d.front_principal_mm:.4f} mm (from first vertex), rear {d.rear_principal_mm:.4f} mm (from last vertex)",
        ),
        (
            "entrance pupil",
            f"z {d.entrance_pupil.z_mm:.4f} mm from first vertex, diameter {d.entrance_pupil.diameter_mm:.4f} mm",
        ),
        (
            "exit pupil",
            f"z {d.exit_pupil.z_mm:.4f} mm from last vertex, diameter {d.exit_pupil.diameter_mm:.4f} mm",
        ),
        ("pupil magnification", f"{d.pupil_magnification:.5f}"),
        ("f-number (infinity)", f"{d.f_number:.4f} (wide open {d.f_number_wide_open:.4f})"),
        (
            "f-number, all apertures",
            f"{d.axial_clear_f_number:.4f} (limited by surface {d.limiting_surface})",
        ),
        ("working f-number", f"{d.working_f_number:.4f}"),
        ("magnification", f"{d.magnification:.6f}"),
        ("f_eq (pinhole-equivalent)", f"{d.f_eq_mm:.6f} mm"),
        ("film distance", f"{d.film_distance_mm:.4f} mm from last vertex"),
        ("total track", f"{d.total_track_mm:.4f} mm"),
    ]
    print(format_table(rows))
    return 0


def _convert(args: argparse.Namespace) -> int:
    from camval.errors import LensFileError
    from camval.optics import read_lens, write_lens_toml
    from camval.optics.pbrt import read_pbrt_dat

    src = Path(args.input)
    if src.suffix.lower() == ".dat":
        p = read_pbrt_dat(
            src,
            convention=args.dat_convention,
            abbe="nearest" if args.abbe_from_catalog else "none",
            name=args.name,
        )
    else:
        p = read_lens(src)
        if args.name:
            from dataclasses import replace

            p = replace(p, name=args.name)
    out = Path(args.output)
    if out.suffix.lower() != ".toml":
        raise LensFileError(out, "the output must be a .toml file")
    problem = _output_folder_problem(out)
    if problem is not None:
        raise LensFileError(out, problem)
    write_lens_toml(p, out)
    print(f"Wrote {out}")
    return 0


def _distortion(args: argparse.Namespace) -> int:
    from camval.optics import load_lens
    from camval.trace.analysis import distortion_curve

    p = load_lens(args.lens)
    c = distortion_curve(
        p,
        fields=args.fields,
        max_field_deg=args.max_field_deg,
        focus_mm=args.focus_mm,
        wavelength_nm=args.wavelength_nm,
    )
    rows = [
        {
            "field_deg": float(f),
            "image_height_mm": float(h),
            "ideal_height_mm": float(i),
            "distortion_pct": float(dd),
            "equidistant_height_mm": float(e),
            "equidistant_distortion_pct": float(de),
            "entrance_pupil_z_mm": float(z),
        }
        for f, h, i, dd, e, de, z in zip(
            c.field_deg,
            c.image_height_mm,
            c.ideal_height_mm,
            c.distortion_pct,
            c.equidistant_height_mm,
            c.equidistant_distortion_pct,
            c.entrance_pupil_z_mm,
            strict=True,
        )
    ]
    if args.json:
        print(dumps_json({"name": p.name, "f_eq_mm": c.f_eq_mm, "fields": rows}))
        return 0
    print(f"{p.name}: f_eq {c.f_eq_mm:.6f} mm; distortion against f_eq tan(θ) and f_eq θ")
    print(
        f"{'field deg':>10} {'height mm':>12} {'f tanθ mm':>12} {'dist %':>10} {'f θ mm':>10} {'dist(fθ) %':>11} {'EP z mm':>9}"
    )
    for r in rows:
        print(
            f"{r['field_deg']:10.3f} {r['image_height_mm']:12.6f} {r['ideal_height_mm']:12.6f} "
            f"{r['distortion_pct']:10.5f} {r['equidistant_height_mm']:10.5f} "
            f"{r['equidistant_distortion_pct']:11.5f} {r['entrance_pupil_z_mm']:9.4f}"
        )
    return 0


def _vignetting(args: argparse.Namespace) -> int:
    from camval.optics import load_lens
    from camval.trace.analysis import relative_illumination

    p = load_lens(args.lens)
    ri = relative_illumination(
        p,
        heights=args.heights,
        f_number=args.f_number,
        focus_mm=args.focus_mm,
        samples=args.samples,
        seed=args.seed,
    )
    rows = [
        {"image_height_mm": float(h), "relative_illumination": float(r), "cos4": float(c)}
        for h, r, c in zip(ri.image_height_mm, ri.relative_illumination, ri.cos4, strict=True)
    ]
    if args.json:
        print(dumps_json({"name": p.name, "samples": rows}))
        return 0
    print(f"{p.name}: relative illumination by pupil integration, and cos^4")
    print(f"{'height mm':>10} {'RI':>8} {'cos^4':>8}")
    for r in rows:
        print(f"{r['image_height_mm']:10.4f} {r['relative_illumination']:8.4f} {r['cos4']:8.4f}")
    return 0


def _draw(args: argparse.Namespace) -> int:
    from camval.errors import CamvalError
    from camval.optics import load_lens
    from camval.trace.draw import draw_lens

    out = Path(args.output)
    problem = _output_folder_problem(out)
    if problem is not None:
        raise CamvalError(f"{out}: {problem}")
    p = load_lens(args.lens)
    draw_lens(p, out, f_number=args.f_number, focus_mm=args.focus_mm)
    print(f"Wrote {out}")
    return 0


def _spot(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from camval.optics import load_lens
    from camval.trace.analysis import spot

    p = load_lens(args.lens)
    s = spot(
        p,
        args.field_deg,
        focus_mm=args.focus_mm,
        f_number=args.f_number,
        wavelength_nm=args.wavelength_nm,
    )
    doc = {"name": p.name, **asdict(s)}
    if args.json:
        print(dumps_json(doc))
        return 0
    rows = [
        ("field", f"{s.field_deg:g} deg"),
        ("chief-ray height", f"{s.chief_height_mm:.6f} mm"),
        ("spot centroid", f"({s.centroid_mm[0]:.6f}, {s.centroid_mm[1]:.6f}) mm"),
        ("centroid - chief", f"{s.centroid_minus_chief_mm * 1000:.3f} um"),
        ("RMS radius", f"{s.rms_radius_mm * 1000:.3f} um ({s.rays} rays)"),
        ("lateral colour (F - C)", f"{s.lateral_colour_mm * 1000:.3f} um"),
    ]
    print(format_table(rows))
    return 0


def _camera_models(args: argparse.Namespace) -> int:
    from camval.models.camera_fit import CameraFitError, fit_camera_models
    from camval.sensor.spec import SensorModel

    try:
        w, h = parse_size(args.size)
    except argparse.ArgumentTypeError as exc:
        raise CameraFitError(f"--{exc}") from None
    sensor = SensorModel(width_px=w, height_px=h, pixel_pitch_um=args.pixel_um)
    t = fit_camera_models(
        args.lens,
        sensor,
        distances_mm=args.distance_mm,
        focus_mm=args.focus_mm,
        f_number=args.f_number,
        tolerance_px=args.tolerance_px,
    )
    if args.json:
        print(dumps_json(t.as_dict()))
        return 0
    where = (
        "the focused object plane"
        if not t.distances_mm
        else ", ".join(f"{d:g}" for d in t.distances_mm) + " mm"
    )
    nc = "-" if t.non_centrality_px is None else f"{t.non_centrality_px:.3g} px"
    print(
        f"{t.lens_name} on {w}x{h} px of {t.pixel_pitch_um:g} µm: field to {t.max_field_deg:.1f}°, "
        f"lens covers {100 * t.covered_fraction:.0f} % of the grid; rays from {where}; "
        f"non-centrality {nc}"
    )
    print(f"{'model':<13} {'params':>6} {'max px':>10} {'rms px':>10} {'corner px':>10}  monotonic")
    for m in t.models:
        if not m.usable:
            print(f"{m.name:<13} {m.parameter_count:>6} {'-':>10} {'-':>10} {'-':>10}  -")
        else:
            print(
                f"{m.name:<13} {m.parameter_count:>6} {m.max_residual_px:>10.4f} "
                f"{m.rms_residual_px:>10.4f} {m.residual_at_corner_px:>10.4f}  "
                f"{'yes' if m.monotonic else 'NO'}"
            )
        for problem in m.problems:
            print(f"{'':<13} ! {problem}")
    print(f"recommended (tolerance {t.tolerance_px:g} px): {t.recommendation}")
    return 0


def _export_camera(args: argparse.Namespace) -> int:
    from camval.models.camera_export import EXPORT_FORMATS, CameraExportError, export_camera
    from camval.models.camera_fit import MODEL_FAMILIES, fit_camera_models
    from camval.sensor.spec import SensorModel

    # check what is cheap to check before the fit
    if args.format not in EXPORT_FORMATS:
        raise CameraExportError(
            f"unknown --format {args.format!r}; use one of {', '.join(EXPORT_FORMATS)}"
        )
    if args.model is not None and args.model not in MODEL_FAMILIES:
        raise CameraExportError(
            f"unknown --model {args.model!r}; use one of {', '.join(MODEL_FAMILIES)}"
        )
    out = Path(args.output)
    problem = _output_folder_problem(out)
    if problem is not None:
        raise CameraExportError(f"{out}: {problem}")
    try:
        w, h = parse_size(args.size)
    except argparse.ArgumentTypeError as exc:
        raise CameraExportError(f"--{exc}") from None
    sensor = SensorModel(width_px=w, height_px=h, pixel_pitch_um=args.pixel_um)
    table = fit_camera_models(
        args.lens,
        sensor,
        focus_mm=args.focus_mm,
        models=None if args.model is None else [args.model],
    )
    name = args.model or table.recommended
    if name is None:
        raise CameraExportError(f"{table.recommendation}; pick a family with --model")
    fitted = table.model(name)
    written = export_camera(fitted, (w, h), args.format, out, pixel_pitch_mm=sensor.pixel_pitch_mm)
    if args.json:
        doc = written.as_dict()
        doc["model"] = name
        doc["max_residual_px"] = fitted.max_residual_px
        print(dumps_json(doc))
        return 0
    print(
        f"Wrote {out}: {table.lens_name} {name} as {args.format} {written.native_model} "
        f"({w}x{h} px, largest residual {fitted.max_residual_px:.3g} px)"
    )
    return 0
