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
    from camval.calibrate.opencv import calibrate_opencv
    from camval.detect.checkerboard import detect_charuco, detect_checkerboard, load_image
    from camval.errors import CamvalError
    from camval.targets.definitions import CharucoBoard, Checkerboard, load_target

    target = load_target(args.target)
    if not isinstance(target, Checkerboard | CharucoBoard):
        raise CamvalError(
            f"{target.name}: calibration needs a checkerboard or ChArUco target, not {target.kind}"
        )
    detections, size = [], None
    for path in args.images:
        img = load_image(path)
        this = (img.shape[1], img.shape[0])
        if size is not None and this != size:
            raise CamvalError(f"{path}: image size {this} differs from the first image's {size}")
        size = this
        if isinstance(target, CharucoBoard):
            detections.append(detect_charuco(img, target, name=Path(path).name))
        else:
            detections.append(
                detect_checkerboard(
                    img, target.inner_corners, name=Path(path).name, method=args.detector
                )
            )
    if args.solver == "torch":
        from camval.calibrate.torch_solver import calibrate_torch

        result = calibrate_torch(
            detections, target.corners_mm, size, camera_model=args.camera_model, device=args.device
        )
    else:
        result = calibrate_opencv(
            detections, target.corners_mm, size, camera_model=args.camera_model
        )
    pitch = None if args.pixel_um is None else args.pixel_um / 1000.0
    yaml_path, json_path = write_calibration(result, Path(args.output), pixel_pitch_mm=pitch)
    if args.json:
        print(dumps_json(result.as_dict()))
    else:
        found = sum(v.found for v in result.views)
        print(
            f"{result.camera_model} ({result.solver}): fx {result.fx:.3f} fy {result.fy:.3f} cx {result.cx:.3f} "
            f"cy {result.cy:.3f} px, RMS {result.rms_px:.4f} px, {found}/{len(result.views)} views"
        )
        for v in result.views:
            if not v.found or v.outlier:
                print(f"  {v.image}: {v.reason}")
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
