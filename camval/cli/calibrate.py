"""``camval calibrate`` and ``camval vignetting``: calibrate images, fit flat-field falloff."""

from __future__ import annotations

import argparse
from typing import Any

from camval.cli._output import dumps_json
from camval.cli.render import parse_size

__all__ = ["add_corners_arguments", "register"]


def add_corners_arguments(p: argparse.ArgumentParser, instead_of: str) -> None:
    """Add ``--corners FILE`` (corners found elsewhere, instead of ``instead_of``) and ``--size``."""
    p.add_argument(
        "--corners",
        default=None,
        metavar="FILE",
        help=f"corners found elsewhere instead of {instead_of}: a mrgingham / mrcal corners.vnl "
        "(with --size) or the detections.json camval calibrate writes",
    )
    p.add_argument(
        "--size",
        type=parse_size,
        default=None,
        metavar="WxH",
        help="image size, px, of the images the --corners were found in (a corners.vnl has none)",
    )


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``calibrate`` and ``vignetting`` commands."""
    p = sub.add_parser(
        "calibrate", help="calibrate a camera from board images, or from corners found elsewhere"
    )
    p.add_argument(
        "images", nargs="*", metavar="IMAGES", help="board images (or give --corners instead)"
    )
    add_corners_arguments(p, "images")
    p.add_argument("--target", required=True, help="shipped target name or a target .toml")
    p.add_argument(
        "--camera-model",
        choices=[
            "pinhole5",
            "rational8",
            "thinprism12",
            "fisheye",
            "omnidir",
            "ds",
            "eucm",
            "splined",
            "auto",
        ],
        default=None,
        help="default: the --guess file's model, else pinhole5; ds (double sphere), eucm and "
        "splined (mrcal's splined stereographic, see --spline-*) are fitted by the torch "
        "solver; auto: the family with the fewest parameters whose cross-validation agrees "
        "with its uncertainty and whose residuals show no structure over the image",
    )
    add_spline_arguments(p)
    p.add_argument(
        "--guess",
        default=None,
        metavar="FILE",
        help="start from this camera file (OpenCV YAML/XML, COLMAP cameras.txt, mrcal "
        ".cameramodel, Kalibr camchain YAML)",
    )
    p.add_argument(
        "--export",
        default="",
        metavar="FMT[,FMT]",
        help="also write the calibration as colmap (cameras.txt), mrcal "
        "(calibration.cameramodel), kalibr (camchain.yaml); opencv is calibration.yaml",
    )
    p.add_argument(
        "--solver",
        choices=["opencv", "torch"],
        default=None,
        help="OpenCV's calibrator or camval's torch/kornia one (default: opencv, torch for "
        "the models OpenCV lacks)",
    )
    p.add_argument(
        "--board-deformation",
        action="store_true",
        help="solve the board's bow too (mrcal's two-term calobject_warp, mm); needs --solver torch",
    )
    p.add_argument(
        "--reject-outliers",
        action="store_true",
        help="reject corners iteratively by the estimated noise: while one is beyond 5 sigma "
        "(x or y), reject all beyond 4 sigma and re-solve (mrcal's thresholds); rejected "
        "corners the next solve puts within 4 sigma are taken back",
    )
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
    _add_vignetting(sub)


def _add_vignetting(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``vignetting``."""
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
    from camval.calibrate.model_choice import residual_maps
    from camval.calibrate.opencv import CameraIntrinsics
    from camval.calibrate.projection_uncertainty import uncertainty_or_none
    from camval.calibrate.robust import calibrate_robust
    from camval.detect.corner_files import DETECTIONS_NAME, write_detections
    from camval.fileio import atomic_write_bytes
    from camval.models.camera_export import export_camera, read_camera
    from camval.report.calibration_page import render_calibration_html
    from camval.targets.definitions import load_target

    formats = _export_formats(args.export)
    guess_file = None if args.guess is None else read_camera(args.guess)
    model = _camera_model(args, guess_file)
    options = _solve_options(args)
    _check_request(model, guess_file, formats)
    target = load_target(args.target)
    detections, size = _detections(args, target)
    if model == "splined":
        model = _splined_model(args, detections, target, size)
    guess = _guess(args.guess, guess_file, size)
    extra: dict[str, Any] = {}
    how: dict[str, Any] = {"camera_model": model, "solver": args.solver, "device": args.device}
    chosen = choice = None
    if model == "auto":
        # the chosen model's fit and cross-validation (same options, same seed) are the choice's
        choice = _choose_family(args, detections, target, size, options)
        extra["camera_model_choice"] = choice.as_dict()
        chosen = choice.chosen_fit
        how["camera_model"], how["held_zero"] = chosen.family, chosen.held_zero
        if chosen.result is not None:
            how["solver"] = chosen.result.solver  # the torch solver's, for ds and eucm
        for fmt in formats:
            _check_exportable(fmt, chosen.family)
        result = chosen.result
    else:
        result = calibrate_robust(
            detections, target.corners_mm, size, guess=guess, **how, **options
        )
    if args.cross_validate:
        from camval.calibrate.crossval import cross_validate

        cv = chosen.cross_validation if chosen is not None else None
        if cv is None:
            cv = cross_validate(
                detections, target.corners_mm, size, seed=args.seed, **how, **options
            )
        extra["cross_validation"] = cv.as_dict()
    uncertainty = uncertainty_or_none(result, detections, target.corners_mm)
    if uncertainty is not None:
        extra["uncertainty"] = uncertainty.as_dict()
    extra["residual_maps"] = residual_maps(result, detections, target.corners_mm, choice)
    pitch = None if args.pixel_um is None else args.pixel_um / 1000.0
    extra.update(_provenance(args, guess_file))
    yaml_path, json_path = write_calibration(
        result, Path(args.output), pixel_pitch_mm=pitch, extra=extra
    )
    page = Path(args.output) / "report.html"  # from the JSON document alone
    atomic_write_bytes(page, render_calibration_html({**result.as_dict(), **extra}).encode())
    detections_path = write_detections(
        Path(args.output) / DETECTIONS_NAME, detections, target, size
    )
    cam = CameraIntrinsics(result.camera_model, result.K, result.dist, size, result.xi)
    exported = [
        export_camera(cam, size, fmt, Path(args.output) / _EXPORT_NAMES[fmt], pitch).path
        for fmt in formats
    ]
    written = [yaml_path, json_path, detections_path, page, *exported]
    if args.json:
        print(dumps_json({**result.as_dict(), **extra}))
    else:
        _print_calibration(result, extra, uncertainty, args.seed, written)
    return 0


def _print_calibration(
    result: Any, extra: dict[str, Any], uncertainty: Any, seed: int, written: list[Any]
) -> None:
    """Print the calibration's summary: intrinsics, views left out, uncertainty, files."""
    if "camera_model_choice" in extra:
        _print_choice(extra["camera_model_choice"])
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
    if result.board_warp_mm is not None:
        print(_warp_line(result))
    if uncertainty is not None:
        print(uncertainty.summary())
    if "cross_validation" in extra:
        cvd = extra["cross_validation"]
        print(
            f"cross-validation ({len(cvd['views_a'])} + {len(cvd['views_b'])} views, seed "
            f"{seed}): the halves' models differ by {cvd['rms_px']:.3f} px RMS, "
            f"{cvd['max_px']:.3f} px max; their covariances predict {cvd['predicted_rms_px']:.3f} px RMS"
        )
        print(_cross_validation_line(cvd))
    print(f"Wrote {', '.join(str(q) for q in written)}")


def _choose_family(
    args: argparse.Namespace,
    detections: list[Any],
    target: Any,
    size: tuple[int, int],
    options: dict[str, Any],
) -> Any:
    """``--camera-model auto``: fit and test the models (a ``ModelChoice``)."""
    from camval.calibrate.model_choice import choose_photo_model

    return choose_photo_model(
        detections,
        target.corners_mm,
        size,
        solver=args.solver,
        device=args.device,
        seed=args.seed,
        **options,
    )


def _print_choice(choice: dict[str, Any]) -> None:
    """Print ``--camera-model auto``'s table and its choice."""

    def num(v: Any, fmt: str = ".3g") -> str:
        return "n/a" if v is None else format(v, fmt)

    print(
        "family        parameters  RMS px  cross-val px  predicted px  verdict       "
        "structure px  p       noise p"
    )
    for row in choice["table"]:
        print(
            f"{row['name']:13s} {row['parameters']:10d}  {num(row['rms_px']):>6}  "
            f"{num(row['cross_validation_rms_px']):>12}  {num(row['predicted_rms_px']):>12}  "
            f"{row['cross_validation_verdict']:12s}  {num(row['structured_residual_px']):>12}  "
            f"{num(row['structure_p_value'], '.2g'):7s} "
            f"{num(row['excess_residual_p_value'], '.2g')}"
        )
    print(f"chosen: {choice['reason']}")


def _detections(args: argparse.Namespace, target: Any) -> tuple[list[Any], tuple[int, int]]:
    """Find the board in the images, or read the corners file: exactly one of them."""
    from camval.detect.corner_files import read_corners
    from camval.detect.images import detect_in_images
    from camval.errors import CamvalError

    if args.corners is not None:
        if args.images:
            raise CamvalError("give board images or --corners FILE, not both")
        return read_corners(args.corners, target, args.size)
    if not args.images:
        raise CamvalError(
            "give board images, or --corners FILE (with --size WxH for a corners.vnl)"
        )
    if args.size is not None:
        raise CamvalError("--size is for --corners: images carry their own size")
    return detect_in_images(args.images, target, method=args.detector, progress=not args.json)


def _cross_validation_line(cvd: dict[str, Any]) -> str:
    """Return the verdict line of ``--cross-validate`` (inside the boards' coverage).

    A failing cross-validation is reported, not an exit code: ``camval calibrate``
    measures and writes a calibration (exit 0, or 2 for bad input) and has no
    verdicts; ``camval validate`` and ``compare-real`` are the commands that judge.
    """

    def px(key: str) -> str:
        return "n/a" if cvd[key] is None else f"{cvd[key]:.3g} px"

    ratio = "n/a" if cvd["ratio"] is None else f"{cvd['ratio']:.2f}"
    return (
        f"cross-validation: measured {px('covered_rms_px')} RMS, predicted "
        f"{px('covered_predicted_rms_px')} (ratio {ratio}): {cvd['verdict'].upper()} — "
        f"{cvd['detail']}"
    )


def _check_request(model: str, guess_file: Any, formats: list[str]) -> None:
    """Refuse, before any work, auto with a guess and an export the family cannot be."""
    from camval.errors import CamvalError

    if model == "auto" and guess_file is not None:
        raise CamvalError(
            "--camera-model auto chooses the family, a --guess starts one: give one of them"
        )
    for fmt in formats:
        if model != "auto":
            _check_exportable(fmt, model)


def _provenance(args: argparse.Namespace, guess_file: Any) -> dict[str, Any]:
    """Return the JSON keys saying where the start and the corners came from."""
    out: dict[str, Any] = {}
    if guess_file is not None:
        out["guess"] = guess_file.as_dict()
    if args.corners is not None:
        out["corners_file"] = str(args.corners)
    return out


def _guess(path: str | None, guess_file: Any, size: tuple[int, int]) -> Any:
    """Return the ``--guess`` file's intrinsics as a start (``InitialIntrinsics``), or None."""
    from camval.calibrate.opencv import InitialIntrinsics
    from camval.errors import CamvalError

    if guess_file is None:
        return None
    cam = guess_file.camera
    if tuple(cam.image_size) != tuple(size):
        raise CamvalError(
            f"{path}: the guess is for {cam.image_size[0]} x {cam.image_size[1]} px "
            f"images, these are {size[0]} x {size[1]}: give a guess for this camera"
        )
    return InitialIntrinsics(cam.K, cam.dist, cam.xi)


def add_spline_arguments(p: argparse.ArgumentParser) -> None:
    """Add the splined model's options (mrcal's ``LENSMODEL_SPLINED_STEREOGRAPHIC``)."""
    p.add_argument(
        "--spline-order", type=int, choices=[2, 3], default=3, help="B-spline order (default 3)"
    )
    p.add_argument("--spline-nx", type=int, default=16, help="knots across the image (default 16)")
    p.add_argument(
        "--spline-ny",
        type=int,
        default=None,
        help="knots down the image (default: as many as reach the views' corners at the "
        "knots' spacing, with 10 %% to spare)",
    )
    p.add_argument(
        "--spline-fov-x-deg",
        type=float,
        default=None,
        help="horizontal field the knots span, degrees (default: twice the widest "
        "horizontal angle of a corner under a first EUCM fit, times 1.1)",
    )


def _camera_model(args: argparse.Namespace, guess_file: Any) -> str:
    """Return the family asked (or the guess's); set ``args.solver`` where left to choose."""
    from camval.calibrate.central_models import is_central_model
    from camval.errors import CamvalError

    model = args.camera_model or (
        guess_file.camera.camera_model if guess_file is not None else "pinhole5"
    )
    central = model == "splined" or is_central_model(model)
    if args.solver is None:
        args.solver = "torch" if central else "opencv"
    elif central and args.solver != "torch":
        raise CamvalError(
            f"--camera-model {model} is fitted by camval's torch solver (OpenCV has no such "
            "model): drop --solver opencv"
        )
    return model


def _splined_model(
    args: argparse.Namespace, detections: list[Any], target: Any, size: tuple[int, int]
) -> str:
    """Name the splined model from ``--spline-*`` (field and rows from the views if not given)."""
    from camval.calibrate.central_models import splined_grid_for, splined_model_name

    fov, ny = args.spline_fov_x_deg, args.spline_ny
    if fov is None or ny is None:
        seen_fov, seen_ny = splined_grid_for(
            detections, target.corners_mm, size, args.spline_order, args.spline_nx
        )
        fov = seen_fov if fov is None else fov
        ny = seen_ny if ny is None else ny
    return splined_model_name(args.spline_order, args.spline_nx, ny, fov)


def _solve_options(args: argparse.Namespace) -> dict[str, Any]:
    """Return ``--board-deformation`` and ``--reject-outliers`` as solve options, or refuse."""
    from camval.errors import CamvalError

    if args.board_deformation and args.solver != "torch":
        raise CamvalError(
            "--board-deformation needs --solver torch (OpenCV's solver holds the board flat): "
            "add --solver torch"
        )
    return {"board_deformation": args.board_deformation, "reject_outliers": args.reject_outliers}


def _warp_line(result: Any) -> str:
    """Return the printed line of a solved board warp (mm, with σ)."""
    (wx, wy), (sx, sy) = result.board_warp_mm, result.board_warp_std_mm
    return (
        f"board warp: x {wx:.3f} +- {sx:.3f} mm, y {wy:.3f} +- {sy:.3f} mm (mrcal's calobject_warp)"
    )


# file names of --export in the output folder
_EXPORT_NAMES = {
    "colmap": "cameras.txt",
    "mrcal": "calibration.cameramodel",
    "kalibr": "camchain.yaml",
}
# calibrated families each format holds (a calibrated pinhole5 has k3, which Kalibr's
# pinhole-radtan lacks; mrcal's LENSMODEL_OPENCV* are Brown-Conrady only)
_EXPORTABLE = {
    "colmap": ("pinhole5", "rational8", "fisheye"),
    "mrcal": ("pinhole5", "rational8", "thinprism12", "splined"),
    "kalibr": ("fisheye", "omnidir", "ds", "eucm"),
}


def _export_formats(text: str) -> list[str]:
    """Return the formats of ``--export`` (``opencv`` is the calibration.yaml always written)."""
    from camval.errors import CamvalError

    out = []
    for fmt in (t.strip() for t in text.split(",") if t.strip()):
        if fmt not in (*_EXPORT_NAMES, "opencv"):
            raise CamvalError(
                f"--export: unknown format {fmt!r}; use opencv, {', '.join(_EXPORT_NAMES)}"
            )
        if fmt != "opencv" and fmt not in out:
            out.append(fmt)
    return out


def _check_exportable(fmt: str, camera_model: str) -> None:
    """Refuse, before any work, an export the calibrated family cannot be written as."""
    from camval.errors import CamvalError

    family = "splined" if camera_model.startswith("splined") else camera_model
    if family not in _EXPORTABLE[fmt]:
        raise CamvalError(
            f"--export {fmt}: {fmt} cannot hold a calibrated {camera_model} model; it holds "
            f"{', '.join(_EXPORTABLE[fmt])} (choose one with --camera-model)"
        )


def _vignetting(args: argparse.Namespace) -> int:
    from pathlib import Path

    from camval.calibrate.vignetting import fit_vignetting, read_flat_field
    from camval.fileio import write_json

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
