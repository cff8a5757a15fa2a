"""The ``hexagen`` command (also ``python -m hexagen``)."""

from __future__ import annotations

import argparse
import sys

from hexagen import __version__

DESCRIPTION = """\
hexagen turns a hexacopter airframe file into a robust discrete-time controller and mixer in
float32 C, and proves that C in closed loop against a compiled nonlinear truth plant.

  hexagen design   --airframe F            the offline design (gains, gamma range, margins)
  hexagen generate --airframe F --out DIR  render the C, PX4 files and design.json into DIR
  hexagen verify                           every check: golden, equivalence, plant, scenarios
  hexagen scenarios                        fly every scenario, one table
  hexagen fly      --scenario NAME         fly one scenario and print its metrics
  hexagen bench                            timing, code size, stack and campaign throughput
  hexagen campaign FILE --runs N --seed S  a Monte-Carlo campaign on Dask: table and report
  hexagen fly      --campaign F --run I    re-fly one run of a campaign alone
  hexagen study    FILE --gamma z          sweep gamma (or a Q scale): the robustness trade-off
  hexagen px4      install|sitl|analyse    put the module into a PX4 tree; fly it in PX4's SIH
  hexagen report                           the README's Cortex-M4F figures (QEMU)
  hexagen mutation                         the mutation gate: every seeded fault must be caught

`hexagen COMMAND --help` explains each."""


def build_parser() -> argparse.ArgumentParser:
    from hexagen.codegen import cli as codegen_cli
    from hexagen.verify import cli as verify_cli

    ap = argparse.ArgumentParser(prog="hexagen", description=DESCRIPTION,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"hexagen {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    codegen_cli.add_commands(sub)
    verify_cli.add_commands(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
