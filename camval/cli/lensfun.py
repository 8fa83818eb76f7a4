"""``camval lensfun ...``: lensfun profiles from lens prescriptions."""

from __future__ import annotations

import argparse
import math
from typing import Any

from camval.cli._output import dumps_json

__all__ = ["register"]

_DISTORTION_TARGET_MM = 0.01
_RI_TARGET = 0.02


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``lensfun`` command group."""
    lf = sub.add_parser("lensfun", help="lensfun profiles: export a prescription as lensfun XML")
    lsub = lf.add_subparsers(dest="lensfun_command", metavar="SUBCOMMAND")
    lsub.required = True

    p = lsub.add_parser(
        "export",
        help="fit lensfun's ptlens, poly3 TCA and pa vignetting to a prescription; write XML",
    )
    p.add_argument("lens", metavar="LENS", help="shipped lens name or a lens file")
    p.add_argument(
        "--crop", type=str, required=True, help="crop factor of the calibration sensor (3:2)"
    )
    p.add_argument(
        "--apertures", required=True, help="f-numbers of the vignetting entries, e.g. 2.8,4,8"
    )
    p.add_argument(
        "--distances",
        default="inf",
        help="focus distances from the image plane, m, e.g. 1,inf (default inf)",
    )
    p.add_argument(
        "--focals", default=None, help="nominal focal lengths to write, mm (default: the EFL)"
    )
    p.add_argument(
        "--distortion-fit",
        default=None,
        metavar="joint|farthest",
        help="joint: one distortion of the least largest error over every distance; "
        "farthest: the fit at the farthest (or --distortion-distance) only "
        "(default: joint when more than one distance is exported)",
    )
    p.add_argument(
        "--distortion-distance",
        default=None,
        help="which distance's TCA (and, fitting one distance, distortion) to write, m "
        "(default: the farthest; alone, it implies --distortion-fit farthest)",
    )
    p.add_argument(
        "--pixel-pitch",
        default=None,
        metavar="UM",
        help="pixel pitch, um: distortion residuals in pixels too",
    )
    p.add_argument("--maker", default="camval")
    p.add_argument("--model", default=None, help="lensfun model name (default: camval LENS)")
    p.add_argument("--mount", default="Generic")
    p.add_argument("--samples", type=int, default=192, help="pupil samples per axis (RI)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.xml")
    p.add_argument("--json", action="store_true", help="machine-readable summary")
    p.set_defaults(run=_export)


def _floats(option: str, text: str, *, allow_inf: bool = False) -> list[float]:
    from camval.lensfun.profile import LensfunError

    out = []
    for item in text.split(","):
        word = item.strip().lower()
        try:
            value = math.inf if allow_inf and word in ("inf", "infinity") else float(word)
        except ValueError:
            raise LensfunError(f"{option}: {item.strip()!r} is not a number") from None
        out.append(value)
    return out


def _export(args: argparse.Namespace) -> int:
    from camval.lensfun.export import check_writable, export_profile, write_lensfun_xml
    from camval.lensfun.profile import LensfunError
    from camval.optics import load_lens

    out = check_writable(args.output)
    (crop,) = _floats("--crop", args.crop)
    apertures = _floats("--apertures", args.apertures)
    distances = _floats("--distances", args.distances, allow_inf=True)
    focals = None if args.focals is None else _floats("--focals", args.focals)
    chosen = None
    if args.distortion_distance is not None:
        (chosen,) = _floats("--distortion-distance", args.distortion_distance, allow_inf=True)
    pitch = None
    if args.pixel_pitch is not None:
        (pitch,) = _floats("--pixel-pitch", args.pixel_pitch)
    fit = None if args.distortion_fit is None else args.distortion_fit.strip().lower()
    if args.samples < 8:
        raise LensfunError(f"--samples: {args.samples} is too few (at least 8)")
    lens = load_lens(args.lens)
    e = export_profile(
        lens,
        crop,
        apertures,
        distances,
        focals_mm=focals,
        maker=args.maker,
        model=args.model,
        mount=args.mount,
        distortion_distance_m=chosen,
        distortion_fit=fit,
        pixel_pitch_um=pitch,
        samples=args.samples,
        progress=not args.json,
    )
    write_lensfun_xml(e, out)
    if args.json:
        print(dumps_json(_summary(e, str(out))))
        return 0
    _print_report(e, str(out))
    return 0


def _print_report(e: Any, path: str) -> None:
    """Print the written profile's terms and residuals (the text form of :func:`_summary`)."""
    d = e.written_distortion
    a, b, c = d.ptlens
    print(f"Wrote {path}: {e.maker} / {e.model}, crop {e.crop_factor:g}, focal {e.focals_mm}")
    how = (
        "joint (minimax) fit over every distance"
        if e.distortion_fit == "joint"
        else f"fit at {_dist(d.distance_m)}"
    )
    print(
        f"distortion ptlens a={a:.6g} b={b:.6g} c={c:.6g}, {how} "
        f"(pinhole focal {d.ptlens_focal_mm:.4f} mm, f_eq {d.f_eq_mm:.4f} mm at "
        f"{_dist(d.distance_m)}; poly3 k1 {d.poly3_k1:.6g}, residual "
        f"{d.poly3_residual_mm * 1000:.2f} um)"
    )
    for f, r in zip(e.distortion, e.distortion_residuals, strict=True):
        note = "" if f.covers_sensor else "  (chief rays do not reach the corner)"
        px = "" if r.max_px is None else f" ({r.max_px:.3f} / {r.rms_px:.3f} px)"
        print(
            f"  {_dist(f.distance_m):>9}: written ptlens residual max {r.max_mm * 1000:7.2f} um, "
            f"RMS {r.rms_mm * 1000:6.2f} um{px} at pinhole focal {r.pinhole_focal_mm:.4f} mm "
            f"(own fit {f.ptlens_residual_mm * 1000:.2f} um){note}"
        )
    t = e.tca
    print(
        f"TCA poly3 ({t.red_nm:g}/{t.blue_nm:g} nm against {t.green_nm:g} nm): "
        f"red v={t.red[0]:.7f}, blue v={t.blue[0]:.7f}, residual {t.residual_mm * 1000:.2f} um"
    )
    print(
        f"{'f-number':>9} {'distance':>9} {'k1':>10} {'k2':>10} {'k3':>10} {'RI corner':>9} {'resid':>7}"
    )
    for v in e.vignetting:
        print(
            f"{v.f_number:9.3g} {_dist(v.distance_m):>9} {v.k[0]:10.5f} {v.k[1]:10.5f} "
            f"{v.k[2]:10.5f} {v.corner_ri:9.4f} {v.residual:7.4f}"
        )
    ok_d = e.max_distortion_residual_mm <= _DISTORTION_TARGET_MM
    ok_v = e.max_vignetting_residual <= _RI_TARGET
    print(
        f"max residuals: distortion {e.max_distortion_residual_mm * 1000:.2f} um "
        f"({'within' if ok_d else 'beyond'} {_DISTORTION_TARGET_MM * 1000:g} um), "
        f"RI {e.max_vignetting_residual:.4f} ({'within' if ok_v else 'beyond'} {_RI_TARGET:g})"
    )


def _dist(distance_m: float) -> str:
    return "inf" if math.isinf(distance_m) else f"{distance_m:g} m"


def _summary(e: Any, path: str) -> dict[str, Any]:
    d = e.written_distortion
    return {
        "output": path,
        "lens": e.lens_name,
        "maker": e.maker,
        "model": e.model,
        "mount": e.mount,
        "crop_factor": e.crop_factor,
        "focals_mm": list(e.focals_mm),
        "efl_mm": e.efl_mm,
        "distortion": {
            "model": "ptlens",
            "fit": e.distortion_fit,
            "terms": list(d.ptlens),
            "distance_m": d.distance_m,
            "pinhole_focal_mm": d.ptlens_focal_mm,
            "poly3_k1": d.poly3_k1,
            "poly3_residual_mm": d.poly3_residual_mm,
            "pixel_pitch_mm": e.pixel_pitch_mm,
            "per_distance": [
                {
                    "distance_m": f.distance_m,
                    "written_residual_mm": r.max_mm,
                    "written_rms_mm": r.rms_mm,
                    "written_residual_px": r.max_px,
                    "written_rms_px": r.rms_px,
                    "pinhole_focal_mm": r.pinhole_focal_mm,
                    "own_fit": list(f.ptlens),
                    "own_fit_residual_mm": f.ptlens_residual_mm,
                    "f_eq_mm": f.f_eq_mm,
                    "covers_sensor": f.covers_sensor,
                }
                for f, r in zip(e.distortion, e.distortion_residuals, strict=True)
            ],
        },
        "tca": {
            "model": "poly3",
            "red_vcb": list(e.tca.red),
            "blue_vcb": list(e.tca.blue),
            "wavelengths_nm": [e.tca.red_nm, e.tca.green_nm, e.tca.blue_nm],
            "residual_mm": e.tca.residual_mm,
        },
        "vignetting": [
            {
                "f_number": v.f_number,
                "distance_m": v.distance_m,
                "k": list(v.k),
                "residual": v.residual,
                "corner_ri": v.corner_ri,
            }
            for v in e.vignetting
        ],
        "max_distortion_residual_mm": e.max_distortion_residual_mm,
        "max_vignetting_residual": e.max_vignetting_residual,
    }
