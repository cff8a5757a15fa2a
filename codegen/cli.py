"""The design stage's subcommands: ``hexagen design`` and ``hexagen generate``."""

from __future__ import annotations

import argparse
import sys

from hexagen.model.airframe import AirframeError, load_airframe

AIRFRAME_HELP = "airframe TOML file, or the name of a shipped airframe (paper-sim, s550, typhoon-h480)"


def add_commands(sub: argparse._SubParsersAction) -> None:
    d = sub.add_parser("design", help="print the offline robust design of an airframe",
                       description="Linearise, discretise and split the airframe's model, solve the DARE and "
                                   "Lyapunov equations per subsystem and print the design (or its JSON).")
    d.add_argument("--airframe", required=True, help=AIRFRAME_HELP)
    d.add_argument("--json", action="store_true", help="print the Design as JSON (the same as design.json)")
    d.set_defaults(run=_design)
    g = sub.add_parser("generate", help="render the C controller, mixer and PX4 files into a folder",
                       description="Design and render the float32 C into OUT. OUT is replaced whole when it is "
                                   "new, empty or was written by hexagen; a folder holding other files is refused.")
    g.add_argument("--airframe", required=True, help=AIRFRAME_HELP)
    g.add_argument("--out", required=True, help="output folder")
    g.set_defaults(run=_generate)


def _design(args) -> int:
    from hexagen.codegen.design import build_design

    try:
        design = build_design(load_airframe(args.airframe))
    except AirframeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        sys.stdout.write(design.to_json())
    else:
        from hexagen.codegen.report import format_report

        sys.stdout.write(format_report(design))
    return 0


def _generate(args) -> int:
    from hexagen.codegen.design import build_design
    from hexagen.codegen.render import OutputError, generate

    try:
        files = generate(build_design(load_airframe(args.airframe)), args.out)
    except (AirframeError, OutputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"hexagen: wrote {len(files)} files to {args.out}")
    return 0
