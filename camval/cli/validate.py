"""``camval validate``, ``camval check-model``, ``camval compare-real``, ``camval report``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from camval.cli._output import MARKS, WORDS, verdict_of
from camval.cli.calibrate import add_corners_arguments
from camval.cli.render import add_model_arguments, parse_size
from camval.verdicts import EXIT_CODES, overall_verdict

__all__ = ["register"]

_IMAGE_SUFFIXES = {
    ".png",
    ".tif",
    ".tiff",
    ".jpg",
    ".jpeg",
    ".npy",
    ".dng",
    ".cr2",
    ".cr3",
    ".nef",
    ".arw",
    ".orf",
    ".rw2",
    ".raf",
}


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the validation commands."""
    _add_validate(sub)
    _add_check_model(sub)
    _add_compare_real(sub)
    p = sub.add_parser("report", help="re-render index.html (and junit.xml) from a report.json")
    p.add_argument("json_path", metavar="JSON")
    p.set_defaults(run=_report)


def _add_calibration_choices(p: argparse.ArgumentParser) -> None:
    """Add ``--camera-model`` and ``--solver`` (how the captures are calibrated)."""
    p.add_argument(
        "--camera-model", choices=["auto", "pinhole5", "rational8", "fisheye"], default="auto"
    )
    p.add_argument("--solver", choices=["opencv", "torch"], default="opencv")


def _add_validate(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``validate``."""
    p = sub.add_parser(
        "validate", help="render, calibrate and compare a lens with its camera model"
    )
    p.add_argument(
        "lenses", nargs="+", metavar="LENS", help="lens names, files, or folders of lens files"
    )
    p.add_argument(
        "--target",
        default="auto",
        help="checkerboard target, or auto (default): the 9 x 6 board (20 mm squares, or 60 mm where boards must stand far off) or the 21 x 14 board, at the distance whose designed views resolve the comparisons",
    )
    p.add_argument(
        "--poses",
        type=int,
        default=None,
        help="board views to render (default: as many as the view design needs to resolve "
        "every comparison it can, 8 to 40)",
    )
    add_model_arguments(p)
    _add_calibration_choices(p)
    p.add_argument("--spp", type=int, default=16)
    p.add_argument("--size", type=parse_size, default=(1280, 960), metavar="WxH")
    p.add_argument("--pixel-um", type=float, default=20.0)
    p.add_argument(
        "--f-number",
        type=_numbers("--f-number"),
        default=[8.0],
        metavar="N[,N...]",
        help="f-number, or a comma-separated sweep such as 2.8,4,8 (default 8)",
    )
    p.add_argument(
        "--focus-mm",
        type=_numbers("--focus-mm"),
        default=[None],
        metavar="MM[,MM...]",
        help="focus distance in mm (inf: infinity), or a comma-separated sweep such as 1000,inf",
    )
    p.add_argument("--tolerances", default=None, metavar="FILE")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "-o",
        "--output",
        default=None,
        metavar="DIR",
        help="report folder (default reports/out/validate)",
    )
    _add_scale_arguments(p)
    p.set_defaults(run=_validate)


def _add_check_model(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``check-model``."""
    p = sub.add_parser(
        "check-model", help="compare a claimed camera model with the lens (no rendering)"
    )
    p.add_argument("lens", nargs="+", metavar="LENS", help="lens names, files, or folders")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--claimed",
        action="append",
        metavar="CAMERA.yaml",
        help="a claimed camera model; repeat it to check several",
    )
    what.add_argument(
        "--lensfun", metavar="MODEL", help="a lens of lensfun's database, by its model name"
    )
    p.add_argument("--lensfun-maker", default=None, metavar="MAKER")
    p.add_argument(
        "--lensfun-xml", default=None, metavar="FILE", help="read MODEL from this lensfun XML"
    )
    p.add_argument("--crop", type=float, default=None, help="crop factor of the lensfun entry")
    p.add_argument("--focal", type=float, default=None, metavar="MM", help="lensfun focal length")
    p.add_argument(
        "--distance-m", type=float, default=None, help="lensfun focus distance (default inf)"
    )
    p.add_argument("--pixel-um", type=float, default=None)
    p.add_argument(
        "--focus-mm",
        type=_numbers("--focus-mm"),
        default=[None],
        metavar="MM[,MM...]",
        help="focus distance in mm (inf: infinity), or a comma-separated sweep",
    )
    p.add_argument(
        "--f-number",
        type=_numbers("--f-number"),
        default=[None],
        metavar="N[,N...]",
        help="f-number, or a comma-separated sweep",
    )
    p.add_argument("--tolerances", default=None, metavar="FILE")
    p.add_argument("--json", action="store_true")
    p.add_argument("-o", "--output", default=None, metavar="DIR", help="also write a report folder")
    _add_scale_arguments(p)
    p.set_defaults(run=_check_model)


def _add_compare_real(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``compare-real``."""
    p = sub.add_parser(
        "compare-real", help="calibrate real captures and compare them with the lens"
    )
    p.add_argument("lens", metavar="LENS")
    p.add_argument("--images", default=None, metavar="DIR", help="folder of board captures")
    add_corners_arguments(p, "--images")
    p.add_argument("--flatfield", default=None, metavar="DIR")
    p.add_argument("--target", required=True)
    p.add_argument("--pixel-um", type=float, required=True)
    _add_calibration_choices(p)
    p.add_argument("--focus-mm", type=float, default=None)
    p.add_argument("--f-number", type=float, default=None)
    p.add_argument("--tolerances", default=None, metavar="FILE")
    p.add_argument("-o", "--output", default=None, metavar="DIR")
    p.set_defaults(run=_compare_real)


def _numbers(option: str) -> Any:
    """Return an argparse type: one number or a comma-separated list (``inf`` allowed)."""

    def parse(text: str) -> list[float]:
        from camval.errors import CamvalError
        from camval.scale.tasks import parse_number_list

        try:
            return parse_number_list(text, name=option)
        except CamvalError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return parse


def _add_scale_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``--workers N | --scheduler ADDRESS`` and ``--resume DIR``."""
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="run the lenses on a local Dask cluster of N worker processes (pip install 'camval[dask]')",
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the lenses on a running Dask cluster (tcp://HOST:PORT of `dask scheduler`)",
    )
    p.add_argument(
        "--resume",
        default=None,
        metavar="DIR",
        help="write the report into DIR, keeping its entries already finished with the same inputs",
    )


def _scale_out(args: argparse.Namespace, default: str) -> Path:
    """Return the report folder: --resume DIR, else -o DIR, else the default."""
    from camval.errors import CamvalError

    if args.resume is not None:
        if args.output is not None and Path(args.output).resolve() != Path(args.resume).resolve():
            raise CamvalError(
                f"--resume {args.resume} writes its report there; drop -o {args.output} or give the same folder"
            )
        return Path(args.resume)
    return Path(args.output) if args.output else _default_out(default)


def _run_tasks(args: argparse.Namespace, tasks: list, out: Path, kind: str, *, quiet: bool) -> Any:
    """Run the tasks with the scale runner; Ctrl-C keeps the finished entries."""
    from camval.scale.runner import RunInterrupted, run_catalog

    try:
        return run_catalog(
            tasks,
            out,
            workers=args.workers,
            scheduler=args.scheduler,
            resume=args.resume is not None,
            kind=kind,
            command=["camval", *sys.argv[1:]],
            progress=not quiet,
        )
    except RunInterrupted as exc:
        print(f"camval: {exc}", file=sys.stderr)
        raise SystemExit(130) from None


def _entry_errors(entries: list[dict[str, Any]]) -> None:
    """One ``camval: error:`` line on stderr per entry that could not run."""
    for e in entries:
        if "error" in e:
            print(f"camval: error: {e['label']}: {e['error']['message']}", file=sys.stderr)


def _summary_entries(entries: list[dict[str, Any]], out_dir: Path, exit_code: int) -> int:
    """Print the verdicts of report entries (plain JSON) as :func:`_summary` does."""
    for e in entries:
        name = e["label"] if e.get("sweep") else e["lens"]
        if "error" in e:
            print(f"{name}: ERROR ({e['error']['message']})")
            continue
        print(f"{name}: {WORDS[verdict_of(e)]}")
        s = e["settings"]
        choice = s.get("model_choice")
        if choice:
            print(f"  lens model: {choice['model']} (auto: {choice['reason']})")
        for key in ("camera_model", "target"):
            if key in s:
                reason = s.get(f"{key}_reason", "")
                print(f"  {key.replace('_', ' ')}: {s[key]}" + (f" ({reason})" if reason else ""))
        for c in e["comparisons"]:
            value = "n/a" if c["value"] is None else f"{c['value']:.4g}"
            print(
                f"  {MARKS[verdict_of(c)]} {c['name']:34s} {value:>10} {c['unit']:3s} "
                f"(tolerance {c['tolerance']:.4g}{_sigma_text(c.get('sigma'))})  {c.get('detail', '')}"
            )
    print(f"Wrote {out_dir}/report.json, index.html, junit.xml")
    return exit_code


def _expand_lenses(items: list[str]) -> list[str]:
    out = []
    for item in items:
        path = Path(item)
        if path.is_dir():
            found = sorted(
                str(q) for q in path.iterdir() if q.suffix.lower() in (".toml", ".dat", ".zmx")
            )
            if not found:
                from camval.errors import CamvalError

                raise CamvalError(f"{path}: no lens files (.toml, .dat, .zmx) in this folder")
            out += found
        else:
            out.append(item)
    return out


def _summary(results: list, out_dir: Path) -> int:
    for r in results:
        print(f"{r.lens}: {WORDS[r.verdict]}")
        choice = r.settings.get("model_choice")
        if choice:
            print(f"  lens model: {choice['model']} (auto: {choice['reason']})")
        for key in ("camera_model", "target"):
            if key in r.settings:
                reason = r.settings.get(f"{key}_reason", "")
                print(
                    f"  {key.replace('_', ' ')}: {r.settings[key]}"
                    + (f" ({reason})" if reason else "")
                )
        for c in r.comparisons:
            value = "n/a" if c.value != c.value or c.value in (float("inf"),) else f"{c.value:.4g}"
            print(
                f"  {MARKS[c.verdict]} {c.name:34s} {value:>10} {c.unit:3s} "
                f"(tolerance {c.tolerance:.4g}{_sigma_text(c.sigma)})  {c.detail}"
            )
    print(f"Wrote {out_dir}/report.json, index.html, junit.xml")
    return EXIT_CODES[overall_verdict([r.verdict for r in results])]


def _sigma_text(sigma: float | None) -> str:
    """``, σ S`` where the value's 1σ is known."""
    return "" if sigma is None else f", σ {sigma:.3g}"


def _default_out(name: str) -> Path:
    from camval.resources import data_dir

    try:
        return data_dir("reports") / "out" / name
    except FileNotFoundError:
        return Path("reports") / "out" / name


def _validate(args: argparse.Namespace) -> int:
    from camval.scale.tasks import expand_tasks

    tasks = expand_tasks(
        _expand_lenses(args.lenses),
        f_numbers=args.f_number,
        focus_mms=args.focus_mm,
        options={
            "target": args.target,
            "poses": args.poses,
            "model": args.model,
            "tolerance_px": args.tolerance_px,
            "tolerance_ri": args.tolerance_ri,
            "camera_model": args.camera_model,
            "solver": args.solver,
            "spp": args.spp,
            "size": tuple(args.size),
            "pixel_um": args.pixel_um,
            "tolerances": args.tolerances,
            "seed": args.seed,
        },
    )
    out = _scale_out(args, "validate")
    run = _run_tasks(args, tasks, out, "validate", quiet=False)
    _entry_errors(run.entries)
    return _summary_entries(run.entries, out, run.exit_code)


def _check_model(args: argparse.Namespace) -> int:
    from camval.cli._output import dumps_json
    from camval.report.writer import build_report, write_report
    from camval.validate.run import check_model

    many = (
        len(args.lens) > 1
        or (args.claimed is not None and len(args.claimed) > 1)
        or len(args.f_number) > 1
        or len(args.focus_mm) > 1
        or args.workers is not None
        or args.scheduler is not None
        or args.resume is not None
    )
    if many:
        return _check_many(args)
    lens, (f_number,), (focus_mm,) = args.lens[0], args.f_number, args.focus_mm
    if args.lensfun is not None:
        from camval.lensfun.compare import check_lensfun

        r = check_lensfun(
            lens,
            args.lensfun,
            maker=args.lensfun_maker,
            crop_factor=args.crop,
            focal_mm=args.focal,
            f_number=f_number,
            distance_m=args.distance_m,
            xml_path=args.lensfun_xml,
            tolerances=args.tolerances,
        )
    else:
        r = check_model(
            lens,
            args.claimed[0],
            pixel_um=args.pixel_um,
            focus_mm=focus_mm,
            f_number=f_number,
            tolerances=args.tolerances,
        )
    report = build_report([r], command=["camval", *sys.argv[1:]], kind="check-model")
    if args.output:
        write_report(report, Path(args.output))
    if args.json:
        extra = {"lensfun": r.data["lensfun"]} if "lensfun" in r.data else {}
        print(
            dumps_json(
                {k: v for k, v in report.items() if k != "lenses"} | {"lens": r.lens} | extra
            )
        )
        return r.exit_code
    for c in r.comparisons:
        print(
            f"  {MARKS[c.verdict]} {c.name:30s} {c.value:10.4g} {c.unit:3s} (tolerance {c.tolerance:.4g})"
        )
    print(f"{r.lens}: {WORDS[r.verdict]}")
    return r.exit_code


def _check_many(args: argparse.Namespace) -> int:
    """check-model over many lenses, claimed models and settings (the scale runner)."""
    from camval.cli._output import dumps_json
    from camval.errors import CamvalError
    from camval.scale.tasks import expand_tasks

    if args.lensfun is not None:
        raise CamvalError(
            "--lensfun compares one lens at one setting; give one LENS and no "
            "--workers, --scheduler, --resume or sweep"
        )
    tasks = expand_tasks(
        _expand_lenses(args.lens),
        kind="check-model",
        claimed=args.claimed,
        f_numbers=args.f_number,
        focus_mms=args.focus_mm,
        options={"pixel_um": args.pixel_um, "tolerances": args.tolerances},
    )
    out = _scale_out(args, "check-model")
    run = _run_tasks(args, tasks, out, "check-model", quiet=args.json)
    _entry_errors(run.entries)
    if args.json:
        entries = [
            {
                k: e[k]
                for k in ("label", "lens", "verdict", "passed", "exit_code", "input_hash")
                if k in e
            }
            for e in run.entries
        ]
        print(
            dumps_json(
                {k: v for k, v in run.report.items() if k != "lenses"} | {"entries": entries}
            )
        )
        return run.exit_code
    for e in run.entries:
        for c in e["comparisons"]:
            value = "n/a" if c["value"] is None else f"{c['value']:10.4g}"
            print(
                f"  {MARKS[verdict_of(c)]} {c['name']:30s} {value:>10} {c['unit']:3s} (tolerance {c['tolerance']:.4g})"
            )
        print(f"{e['label']}: {'ERROR' if 'error' in e else WORDS[verdict_of(e)]}")
    print(f"Wrote {out}/report.json, index.html, junit.xml")
    return run.exit_code


def _compare_real(args: argparse.Namespace) -> int:
    from camval.errors import CamvalError
    from camval.report.writer import build_report, write_report
    from camval.validate.run import compare_real

    def files(folder: str) -> list[Path]:
        d = Path(folder)
        if not d.is_dir():
            raise CamvalError(f"{d}: not a folder of images")
        found = sorted(q for q in d.iterdir() if q.suffix.lower() in _IMAGE_SUFFIXES)
        if not found:
            raise CamvalError(f"{d}: no images (PNG, TIFF, JPEG, .npy, RAW) in this folder")
        return found

    if (args.images is None) == (args.corners is None):
        raise CamvalError("give --images DIR or --corners FILE, one of them")
    r = compare_real(
        args.lens,
        files(args.images) if args.images else None,
        target=args.target,
        pixel_um=args.pixel_um,
        corners=args.corners,
        size=args.size,
        flatfield=files(args.flatfield) if args.flatfield else None,
        camera_model=args.camera_model,
        solver=args.solver,
        focus_mm=args.focus_mm,
        f_number=args.f_number,
        tolerances=args.tolerances,
    )
    out = Path(args.output) if args.output else _default_out("compare-real")
    write_report(build_report([r], command=["camval", *sys.argv[1:]], kind="compare-real"), out)
    return _summary([r], out)


def _report(args: argparse.Namespace) -> int:
    import json

    from camval.errors import CamvalError
    from camval.fileio import atomic_write_bytes
    from camval.report.writer import REPORT_SCHEMA, render_html, render_junit

    path = Path(args.json_path)
    try:
        report = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise CamvalError(f"{path}: cannot read the report ({exc})") from None
    if report.get("schema") != REPORT_SCHEMA:
        raise CamvalError(
            f"{path}: not a camval report (schema {report.get('schema')!r}, expected {REPORT_SCHEMA!r})"
        )
    atomic_write_bytes(path.with_name("index.html"), render_html(report).encode())
    atomic_write_bytes(path.with_name("junit.xml"), render_junit(report).encode())
    print(f"Wrote {path.with_name('index.html')} and {path.with_name('junit.xml')}")
    return 0
