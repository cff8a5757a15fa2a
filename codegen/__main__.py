"""Command line: ``python -m codegen design|generate --airframe FILE``."""

from __future__ import annotations

import argparse
import sys

from model.airframe import AirframeError, load_airframe


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m codegen", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    d = sub.add_parser("design", help="print the offline robust design of an airframe")
    d.add_argument("--airframe", required=True, help="airframe TOML file")
    d.add_argument("--json", action="store_true", help="print the Design as JSON")
    g = sub.add_parser("generate", help="render the C controller and mixer into a folder")
    g.add_argument("--airframe", required=True, help="airframe TOML file")
    g.add_argument("--out", required=True, help="output folder, replaced whole")
    args = ap.parse_args(argv)

    from codegen.design import build_design

    try:
        design = build_design(load_airframe(args.airframe))
        if args.command == "design":
            if args.json:
                sys.stdout.write(design.to_json())
            else:
                from codegen.report import format_report

                sys.stdout.write(format_report(design))
        else:
            from codegen.render import generate

            files = generate(design, args.out)
            print(f"hexagen: wrote {len(files)} files to {args.out}")
    except AirframeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
