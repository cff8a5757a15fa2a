"""The verification stage's subcommands: ``hexagen verify``, ``scenarios``, ``fly``, ``bench``, and
(from campaign_cli) ``campaign`` and ``study``."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import hexagen

TESTS = Path(hexagen.__file__).resolve().parent / "tests"
"""The test suite: present in a source checkout (editable install), not in a wheel."""


def add_commands(sub: argparse._SubParsersAction) -> None:
    v = sub.add_parser("verify", help="every check of `make verify`",
                       description="Run the tests marked `verify` (golden check of generated/, Python/C "
                                   "equivalence, truth-plant checks), then fly every scenario. In an "
                                   "installed wheel, which carries no tests, only the scenarios are flown.")
    v.set_defaults(run=_verify)
    sc = sub.add_parser("scenarios", help="fly every scenario, one table (non-zero exit on a failure)")
    sc.add_argument("--generated", help="folder of generated C (default: a fresh generation)")
    sc.add_argument("--markdown", action="store_true",
                    help="print the summary table of the README (Markdown) instead of the full table")
    sc.set_defaults(run=_scenarios_cmd)
    f = sub.add_parser("fly", help="fly one scenario and print its metrics",
                       description="Fly one scenario of the truth plant against the generated C.")
    f.add_argument("--airframe", help="airframe file or shipped name (default: the scenario's)")
    f.add_argument("--scenario", help="scenario name (see `hexagen scenarios`)")
    f.add_argument("--campaign", help="instead of --scenario: a campaign file (or shipped name), with --run")
    f.add_argument("--run", type=int, dest="run_index",
                   help="the campaign run to re-fly alone (the same figures as its row)")
    f.add_argument("--seed", type=int, help="the campaign's seed (default: the file's `seed`, else 0)")
    f.add_argument("--generated", help="folder of generated C for this airframe (default: a fresh generation)")
    f.add_argument("--plot", metavar="DIR", help="write figures like the paper's 4-11 (needs matplotlib)")
    f.set_defaults(run=_fly)
    b = sub.add_parser("bench", help="print timing, code size and stack figures, and campaign throughput")
    b.add_argument("--flights", type=int, default=24,
                   help="flights per core for the campaign throughput figures (default 24; 0 skips them)")
    b.set_defaults(run=_bench)
    p = sub.add_parser("px4", help="put the generated module into a PX4 tree; fly it in PX4's SIH",
                       description="install: copy the generated library, module and log message into a "
                                   "PX4-Autopilot tree (main 2026-03-02) and register them. sitl: install, "
                                   "build px4_sitl_default, fly hexagen's module (on ground truth and on EKF2) "
                                   "and PX4's stock controllers in SIH, print the figures.")
    p.add_argument("action", choices=["install", "sitl", "analyse"])
    p.add_argument("--tree", default=os.environ.get("HEXAGEN_PX4_DIR"),
                   help="PX4-Autopilot tree (default: $HEXAGEN_PX4_DIR)")
    p.add_argument("--airframe", default="s550", help="airframe file or shipped name (default: s550)")
    p.add_argument("--generated", help="generated folder for that airframe (default: a fresh generation)")
    p.add_argument("--laps", type=float, default=1.0, help="circle laps per flight (sitl)")
    p.add_argument("--ulog", help="analyse: the ULog of an earlier `hexagen px4 sitl` flight")
    p.add_argument("--record", metavar="JSON", help="write the figures to this file (sitl; the README's table)")
    p.set_defaults(run=_px4)

    from hexagen.verify import campaign_cli

    campaign_cli.add_commands(sub)
    rp = sub.add_parser("report", help="print the README's Cortex-M4F figures (size, instructions per step, CasADi)")
    rp.set_defaults(run=_report)
    m = sub.add_parser("mutation", help="the mutation gate: every seeded fault must be caught",
                       description="Apply each fault of verify/mutations.toml to a temporary copy of the "
                                   "project and run the tests meant to catch it; print a table; non-zero "
                                   "exit if any fault survives.")
    m.add_argument("--jobs", type=int, help="faults run in parallel (default: one per core)")
    m.set_defaults(run=_mutation)


def _scenarios(names=None, generated=None, markdown=False) -> int:
    from hexagen.verify.flight.fly import all_results, format_table, markdown_table

    results = all_results(names, generated)
    print(markdown_table(results) if markdown else format_table(results))
    failed = [f"{r.scenario.name} ({r.airframe})" for r in results if not r.passed]
    if not markdown:
        tail = f": {', '.join(failed)}" if failed else ""
        print(f"{len(results) - len(failed)} passed, {len(failed)} failed{tail}")
    return 1 if failed else 0


def _scenarios_cmd(args) -> int:
    return _scenarios(generated=args.generated, markdown=args.markdown)


def _verify(args) -> int:
    rc = 0
    if TESTS.is_dir():
        print("== tests marked `verify`: golden check, Python/C equivalence, truth plant", flush=True)
        r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "verify",
                            str(TESTS)], cwd=TESTS.parent)
        rc |= int(r.returncode != 0)
    else:
        print("== the test suite ships with the source, not the wheel: flying the scenarios only", flush=True)
    print("== scenarios", flush=True)
    rc |= _scenarios()
    print("hexagen verify: " + ("FAILED" if rc else "all checks passed"))
    return rc


def _fly(args) -> int:
    from hexagen.model.airframe import AirframeError
    from hexagen.verify.flight.fly import format_table, run_scenario
    from hexagen.verify.flight.scenarios import load_scenarios

    if args.campaign:
        from hexagen.verify.campaign_cli import refly

        return refly(args)
    known = load_scenarios()
    if args.scenario is None:
        print("error: give --scenario NAME, or --campaign FILE --run I", file=sys.stderr)
        return 2
    if args.scenario not in known:
        print(f"error: unknown scenario {args.scenario!r}; known: {', '.join(known)}", file=sys.stderr)
        return 2
    try:
        flight = run_scenario(args.scenario, airframe=args.airframe, generated=args.generated)
    except (AirframeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_table([flight]))
    if args.plot:
        from hexagen.verify.flight.plots import plot_flight

        for path in plot_flight(flight.flights[0], args.plot):
            print(f"wrote {path}")
    return 0 if flight.passed else 1


def _bench(args) -> int:
    from hexagen.verify.target.bench import main as bench

    return bench(args.flights)


def _px4(args) -> int:
    from hexagen.model.airframe import AirframeError, load_airframe
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.px4.sitl import SEGMENTS, PX4Error, analyse, format_results, install, judge, sitl_campaign

    if args.action == "analyse" and not args.ulog:
        print("error: --ulog: analyse needs the ULog of a `hexagen px4 sitl` flight", file=sys.stderr)
        return 2
    if not args.tree and args.action != "analyse":
        print("error: --tree: name a PX4-Autopilot tree (or set HEXAGEN_PX4_DIR)", file=sys.stderr)
        return 2
    try:
        af = load_airframe(args.airframe)
        gen = generated_for(args.airframe, args.generated)
        if args.action == "install":
            for path in install(gen, Path(args.tree)):
                print(f"installed {path}")
            print("now build: make px4_sitl_default (or your board), with CONFIG_MODULES_HEXA_ROBUST_CONTROL=y")
            return 0
        if args.action == "analyse":
            design = json.loads((gen / "design.json").read_text())
            results = analyse(Path(args.ulog), SEGMENTS, design["px4_torque_scale"], design["px4_thrust_scale"])
        else:
            results = sitl_campaign(Path(args.tree), gen, af, laps=args.laps,
                                    build_log=Path(args.tree) / "build" / "hexagen-px4-build.log")
    except (AirframeError, ValueError, PX4Error) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_results(results))
    if args.record:
        Path(args.record).write_text(json.dumps([asdict(r) | {"ulog": Path(r.ulog).name} for r in results],
                                                indent=2) + "\n")
    failures = judge(results)
    for f in failures:
        print(f"FAIL: {f}")
    return 1 if failures else 0


def _mutation(args) -> int:
    from hexagen.verify.mutation import main as mutation

    return mutation(args.jobs)


def _report(args) -> int:
    from hexagen.verify.target.report import main as report

    return report()
