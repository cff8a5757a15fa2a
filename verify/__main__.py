"""Command line of the verification stage.

python -m verify all                 golden check, equivalence, plant checks, every scenario, one table
python -m verify scenarios           every scenario, one table (non-zero exit on a failure)
python -m verify fly --airframe FILE --scenario NAME [--generated DIR] [--plot DIR]
python -m verify bench               timing, code size and stack figures
"""

from __future__ import annotations

import argparse
import subprocess
import sys

from verify.build import ROOT

CHECKS = (
    ("golden check of generated/", ["tests/test_render.py::test_committed_generated_is_a_fresh_generation"]),
    ("Python/C equivalence", ["tests/test_equivalence.py"]),
    ("truth plant checks", ["tests/test_plant.py", "tests/test_wind.py"]),
)


def _scenarios(names=None, generated=None) -> int:
    from verify.fly import fly, format_table
    from verify.scenarios import load_scenarios

    flights = [fly(n, generated=generated) for n in (names or load_scenarios())]
    print(format_table(flights))
    failed = [f.scenario.name for f in flights if not f.passed]
    print(f"{len(flights) - len(failed)} passed, {len(failed)} failed")
    return 1 if failed else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m verify", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("all", help="every check of `make verify`")
    sc = sub.add_parser("scenarios", help="fly every scenario")
    sc.add_argument("--generated", help="folder of generated C (default: generated/ or a fresh generation)")
    f = sub.add_parser("fly", help="fly one scenario and print its metrics")
    f.add_argument("--airframe", help="airframe file (default: the scenario's)")
    f.add_argument("--scenario", required=True)
    f.add_argument("--generated", help="folder of generated C for this airframe")
    f.add_argument("--plot", metavar="DIR", help="write figures like the paper's 4-11 (needs matplotlib)")
    sub.add_parser("bench", help="print timing, code size and stack figures")
    args = ap.parse_args(argv)

    if args.command == "all":
        rc = 0
        for title, targets in CHECKS:
            print(f"== {title}", flush=True)
            r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *targets], cwd=ROOT)
            rc |= int(r.returncode != 0)
        print("== scenarios", flush=True)
        rc |= _scenarios()
        print("make verify: " + ("FAILED" if rc else "all checks passed"))
        return rc
    if args.command == "scenarios":
        return _scenarios(generated=args.generated)
    if args.command == "fly":
        from model.airframe import AirframeError
        from verify.fly import fly, format_table
        from verify.scenarios import load_scenarios

        known = load_scenarios()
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
            from verify.plots import plot_flight

            for path in plot_flight(flight, args.plot):
                print(f"wrote {path}")
        return 0 if flight.passed else 1
    if args.command == "bench":
        from verify.bench import main as bench

        return bench()
    return 2


if __name__ == "__main__":
    sys.exit(main())
