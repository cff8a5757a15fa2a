"""The verification stage's subcommands: ``hexagen verify``, ``scenarios``, ``fly``, ``bench``, and
(from campaign_cli) ``campaign`` and ``study``."""

from __future__ import annotations

import argparse
import subprocess
import sys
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
    from hexagen.verify import campaign_cli

    campaign_cli.add_commands(sub)


def _scenarios(names=None, generated=None) -> int:
    from hexagen.verify.fly import fly, format_table
    from hexagen.verify.scenarios import load_scenarios

    flights = [fly(n, generated=generated) for n in (names or load_scenarios())]
    print(format_table(flights))
    failed = [f.scenario.name for f in flights if not f.passed]
    print(f"{len(flights) - len(failed)} passed, {len(failed)} failed")
    return 1 if failed else 0


def _scenarios_cmd(args) -> int:
    return _scenarios(generated=args.generated)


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
    from hexagen.verify.fly import fly, format_table
    from hexagen.verify.scenarios import load_scenarios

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
        flight = fly(args.scenario, airframe=args.airframe, generated=args.generated)
    except (AirframeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_table([flight]))
    if args.plot:
        from hexagen.verify.plots import plot_flight

        for path in plot_flight(flight, args.plot):
            print(f"wrote {path}")
    return 0 if flight.passed else 1


def _bench(args) -> int:
    from hexagen.verify.bench import main as bench

    return bench(args.flights)
