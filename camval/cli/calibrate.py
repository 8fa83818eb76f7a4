"""``camval calibrate`` and ``camval vignetting``: calibrate images, fit flat-field falloff."""

from __future__ import annotations

import argparse

from camval.cli._output import dumps_json

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``calibrate`` and ``vignetting`` commands."""
    p = sub.add_parser("calibrate", help="calibrate a camera from board images")
    p.add_argument("images", nargs="+", metavar="IMAGES")
    p.add_argument("--target", required=True, help="shipped target name or a target .toml")
    p.add_argument(
        "--camera-model",
        choices=["pinhole5", "rational8", "thinprism12", "fisheye", "omnidir"],
        default="pinhole5",
    )
    p.add_argument("--solver", choices=["opencv", "torch"], default="opencv")
    p.add_argument("--detector", choices=["sb", "subpix"], default="sb", help="checkerboard finder")
    p.add_argument("--device", default="cpu", help="torch device for --solver torch")
    p.add_argument(
        "--pixel-um", type=float, default=None, help="pixel pitch, recorded in the output"
    )
    p.add_argument(
        "--cross-validate",
        action="store_true",
        help="also calibrate two halves of the views and compare their models over the image",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the --cross-validate split")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument(
        "-o", "--output", required=True, metavar="OUT", help="folder for calibration.yaml and .json"
    )
    p.set_defaults(run=_calibrate)

    p = sub.add_parser("vignetting", help="fit the vignetting falloff of flat-field images")
    p.add_argument("images", nargs="+", metavar="IMAGES")
    p.add_argument(
        "--black-level",
        type=float,
        default=None,
        help="for non-RAW images (RAW files carry theirs)",
    )
    p.add_argument("--json", action="store_true")
    p.add_argument(
        "-o", "--output", required=True, metavar="OUT", help="folder for vignetting.json"
    )
    p.set_defaults(run=_vignetting)


def _calibrate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from camval.calibrate.io import write_calibration
    from camval.calibrate.robust import calibrate_robust
    from camval.detect.images import detect_in_images
    from camval.targets.definitions import load_target

    target = load_target(args.target)
    detections, size = detect_in_images(args.images, target, method=args.detector)
    how = {"camera_model": args.camera_model, "solver": args.solver, "device": args.device}
    result = calibrate_robust(detections, target.corners_mm, size, **how)
    extra = {}
    if args.cross_validate:
        from camval.calibrate.crossval import cross_validate

        cv = cross_validate(detections, target.corners_mm, size, seed=args.seed, **how)
        extra["cross_validation"] = cv.as_dict()
    pitch = None if args.pixel_um is None else args.pixel_um / 1000.0
    yaml_path, json_path = write_calibration(
        result, Path(args.output), pixel_pitch_mm=pitch, extra=extra
    )
    if args.json:
        print(dumps_json({**result.as_dict(), **extra}))
    else:
        found = sum(v.found for v in result.views)
        print(
            f"{result.camera_model} ({result.solver}): fx {result.fx:.3f} fy {result.fy:.3f} cx {result.cx:.3f} "
            f"cy {result.cy:.3f} px, RMS {result.rms_px:.4f} px, {found}/{len(result.views)} views"
        )
        for v in result.views:
            if not v.found or (v.outlier and v.rms_px is not None):
                print(f"  {v.image}: {v.reason}")
        for note in result.notes:
            print(f"  {note}")
        if args.cross_validate:
            cvd = extra["cross_validation"]
            print(
                f"cross-validation ({len(cvd['views_a'])} + {len(cvd['views_b'])} views, seed "
                f"{args.seed}): the halves' models differ by {cvd['rms_px']:.3f} px RMS, "
                f"{cvd['max_px']:.3f} px max; their covariances predict {cvd['predicted_rms_px']:.3f} px RMS"
            )
        print(f"Wrote {yaml_path} and {json_path}")
    return 0


def _vignetting(args: argparse.Namespace) -> int:
    from pathlib import Path

    from camval.calibrate.vignetting import fit_vignetting, read_flat_field
    from camval.render.io import write_json

    flats = [read_flat_field(p, black_level=args.black_level) for p in args.images]
    result = fit_vignetting(flats)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    doc = result.as_dict()
    write_json(out / "vignetting.json", doc)
    if args.json:
        print(dumps_json(doc))
    else:
        k1, k2, k3 = result.coefficients
        flare = (
            "not measurable (no dark reference)"
            if result.flare_offset is None
            else f"{result.flare_offset:.4g}"
        )
        print(
            f"centre ({result.center_px[0]:.2f}, {result.center_px[1]:.2f}) px, k1 {k1:.5f} k2 {k2:.5f} k3 {k3:.5f} "
            f"(r / {result.radius_norm_px:.1f} px), flare offset {flare}"
        )
        print(f"Wrote {out / 'vignetting.json'}")
    return 0
