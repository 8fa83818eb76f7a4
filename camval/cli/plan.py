"""``camval plan LENS --target T [--views N]``: the board views to shoot for a real capture."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from camval.cli._output import dumps_json, format_columns
from camval.cli.render import parse_size

if TYPE_CHECKING:
    from camval.validate.plan import CapturePlan

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``plan`` command."""
    p = sub.add_parser(
        "plan",
        help="the board views to shoot for a lens, and the uncertainty they predict",
    )
    p.add_argument("lens", metavar="LENS", help="lens name or file")
    p.add_argument(
        "--target",
        default="auto",
        help="checkerboard target, or auto: the board validate would choose (default)",
    )
    p.add_argument(
        "--views",
        type=int,
        default=None,
        help="how many views (default: as many as resolve every comparison that can be, 8 to 40)",
    )
    p.add_argument("--size", type=parse_size, default=(1280, 960), metavar="WxH")
    p.add_argument("--pixel-um", type=float, default=20.0)
    p.add_argument("--f-number", type=float, default=None, help="default: the lens file's")
    p.add_argument("--focus-mm", type=float, default=None, help="default: focused on the boards")
    p.add_argument("--tolerances", default=None, help="tolerances file (TOML)")
    p.add_argument(
        "--corner-noise-px",
        type=float,
        default=None,
        help="corner noise per axis the detector leaves, px (default 0.1)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the candidate poses")
    p.add_argument("--json", action="store_true", help="print the plan as JSON")
    p.set_defaults(run=_plan)


def _plan(args: argparse.Namespace) -> int:
    from camval.validate.plan import plan_views
    from camval.validate.view_design import CORNER_NOISE_PX

    plan = plan_views(
        args.lens,
        target=args.target,
        views=args.views,
        size=args.size,
        pixel_um=args.pixel_um,
        f_number=args.f_number,
        focus_mm=args.focus_mm,
        tolerances=args.tolerances,
        corner_noise_px=CORNER_NOISE_PX if args.corner_noise_px is None else args.corner_noise_px,
        seed=args.seed,
    )
    if args.json:
        print(dumps_json(plan.as_dict()))
        return 0
    print(_summary(plan))
    return 0


def _summary(plan: CapturePlan) -> str:
    """Describe the plan as a photographer reads it: the views, then the predicted σ."""
    focus = "the boards" if plan.focus_mm is None else f"{plan.focus_mm:.0f} mm"
    held = f", {', '.join(plan.held_zero)} held at zero" if plan.held_zero else ""
    lines = [
        f"{plan.lens}: {len(plan.views)} views of {plan.target}, focused on {focus}; "
        f"calibrated as {plan.camera_model}{held}",
        format_columns(
            ["view", "distance mm", "tilt °", "toward °", "roll °", "centre at px"],
            [
                [
                    str(k + 1),
                    f"{v.distance_mm:.0f}",
                    f"{v.tilt_deg:.0f}",
                    f"{v.tilt_toward_deg:.0f}",
                    f"{v.roll_deg:.0f}",
                    f"({v.centre_px[0]:.0f}, {v.centre_px[1]:.0f})",
                ]
                for k, v in enumerate(plan.views)
            ],
        ),
        f"predicted with corner noise {plan.design.corner_noise_px:g} px per axis, and the "
        "views' own bias (the boards' spread in distance, where the lens is not central):",
        format_columns(
            ["comparison", "σ", "bias", "tolerance / 3", "resolves"],
            [
                [
                    p.name,
                    f"{p.sigma:.3g}",
                    f"{p.bias:.2g}",
                    f"{p.tolerance / 3:.3g}",
                    "yes" if p.ratio <= 1 else "no",
                ]
                for p in plan.design.predicted
            ],
        ),
    ]
    if plan.design.advice:
        lines.append(f"not resolved: {plan.design.advice}")
    return "\n".join(lines)
