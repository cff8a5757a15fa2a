"""The ``hexagen`` command (also ``python -m hexagen``): every subcommand, in this one module.

Each subcommand is a thin layer: it parses and checks its arguments, calls one library function
(the one the tests call directly: `build_design`, `generate`, `run_scenario`, `all_results`,
`execute`, `run_study`, `fly_run`, `install`, `sitl_campaign`, `analyse`, `target_figures`, the
mutation gate's `main`), prints, and maps errors to exit codes (2: bad input, 3: a run failed).
Sections: the design stage (design, generate), verification (verify, scenarios, fly, bench,
px4, report, mutation) and campaigns (campaign, study, fly --campaign)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import hexagen
from hexagen import __version__
from hexagen.model.airframe import AirframeError, envelope_rules, load_airframe

EXIT_BAD_INPUT = 2
EXIT_RUN_FAILED = 3


def _error(message: str, code: int = EXIT_BAD_INPUT) -> int:
    """Print one `error: ...` line on stderr and return the exit code (2: bad input, 3: a run failed)."""
    print(f"error: {message}", file=sys.stderr)
    return code


DESCRIPTION = """\
hexagen turns a hexacopter airframe file into a robust discrete-time controller and mixer in
float32 C, and proves that C in closed loop against a compiled nonlinear truth plant.

  hexagen design   --airframe F            the offline design (gains, gamma range, margins)
  hexagen generate --airframe F --out DIR  render the C, PX4 files and design.json into DIR
  hexagen verify                           every check: golden, equivalence, plant, scenarios
  hexagen scenarios                        fly every scenario, one table
  hexagen scenarios --spread wind-gusts    a gust scenario over 20 other seeds: its thresholds' source
  hexagen fly      --scenario NAME         fly one scenario and print its metrics
  hexagen bench                            timing, code size, stack and campaign throughput
  hexagen campaign FILE --runs N --seed S  a Monte-Carlo campaign on Dask: table and report
  hexagen fly      --campaign F --run I    re-fly one run of a campaign alone
  hexagen study    FILE --gamma z          sweep gamma (or a Q scale): the robustness trade-off
  hexagen tune     --airframe F --budget B Q scale and gamma inside a noise budget: a tuned airframe
  hexagen px4      install|sitl|analyse|noise  put the module into a PX4 tree; fly it in SIH; measure EKF2
  hexagen report                           the README's Cortex-M4F figures (QEMU)
  hexagen mutation                         the mutation gate: every seeded fault must be caught

`hexagen COMMAND --help` explains each."""


# == the design stage: design, generate

AIRFRAME_HELP = "airframe TOML file, or the name of a shipped airframe (paper-sim, s550, typhoon-h480)"


def _add_design_commands(sub: argparse._SubParsersAction) -> None:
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
        return _error(str(exc))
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
        return _error(str(exc))
    print(f"hexagen: wrote {len(files)} files to {args.out}")
    return 0


# == verification: verify, scenarios, fly, bench, px4, report, mutation

TESTS = Path(hexagen.__file__).resolve().parent / "tests"
"""The test suite: present in a source checkout (editable install), not in a wheel."""


def _add_verify_commands(sub: argparse._SubParsersAction) -> None:
    v = sub.add_parser("verify", help="every check of `make verify`",
                       description="Run the tests marked `verify` (golden check of generated/, Python/C "
                                   "equivalence, truth-plant checks), then fly every scenario. In an "
                                   "installed wheel, which carries no tests, only the scenarios are flown.")
    v.set_defaults(run=_verify)
    sc = sub.add_parser("scenarios", help="fly every scenario, one table (non-zero exit on a failure)")
    sc.add_argument("--generated", help="folder of generated C (default: a fresh generation)")
    sc.add_argument("--markdown", action="store_true",
                    help="print the summary table of the README (Markdown) instead of the full table")
    sc.add_argument("--spread", metavar="SCENARIO",
                    help="instead: fly SCENARIO over 20 other gust seeds and print each metric's mean, "
                         "sigma and the bounds its gust thresholds are taken from")
    sc.add_argument("--airframe", help="with --spread: the airframe (default: the scenario's)")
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
    e = sub.add_parser("envelope", help="fly the large setpoints through the flight envelope, one table "
                                        "(non-zero exit on a failure)",
                       description="Fly a 10 m step, a 5 m climb, a 3 m descent and a 15 m/s velocity setpoint "
                                   "through the generated shaper against the truth plant, with PX4's envelope "
                                   "parameters as given (the airframe's [envelope] for the rest), and the law "
                                   "without the shaper beside each.")
    e.add_argument("--airframe", default="s550-tuned", help="airframe file or shipped name (default: s550-tuned)")
    e.add_argument("--tilt", type=float, default=25.0, help="MPC_TILTMAX_AIR, deg (default 25)")
    e.add_argument("--speed-xy", type=float, default=3.0, help="MPC_XY_VEL_MAX, m/s (default 3)")
    e.add_argument("--generated", help="folder of generated C for this airframe (default: a fresh generation)")
    e.add_argument("--shaped-only", action="store_true", help="leave out the law without the shaper")
    e.set_defaults(run=_envelope)
    b = sub.add_parser("bench", help="print timing, code size and stack figures, and campaign throughput")
    b.add_argument("--flights", type=int, default=24,
                   help="flights per core for the campaign throughput figures (default 24; 0 skips them)")
    b.set_defaults(run=_bench)
    _add_px4_commands(sub)

    _add_campaign_commands(sub)
    rp = sub.add_parser("report", help="print the README's Cortex-M4F figures (size, instructions per step, CasADi)")
    rp.set_defaults(run=_report)
    m = sub.add_parser("mutation", help="the mutation gate: every seeded fault must be caught",
                       description="Apply each fault of verify/mutations.toml to a temporary copy of the "
                                   "project and run the tests meant to catch it; print a table; non-zero "
                                   "exit if any fault survives.")
    m.add_argument("--jobs", type=int, help="faults run in parallel (default: one per core)")
    m.add_argument("--only", metavar="TEXT", help="only the faults whose name contains TEXT")
    m.add_argument("--suite-junit", metavar="XML", type=Path,
                   help="this checkout's test-suite run (pytest --junitxml): the selections that passed "
                        "there are their own baseline and are not run again unmodified")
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
    if args.spread:
        from hexagen.verify.flight import scenarios as S
        from hexagen.verify.flight.fly import format_spread, seed_spread

        known = S.load_scenarios()
        if args.spread not in known:
            print(f"error: --spread: unknown scenario {args.spread!r}; one of {', '.join(known)}", file=sys.stderr)
            return 2
        sc = known[args.spread]
        af = S.airframe(args.airframe or sc.airframe)
        print(format_spread(sc.name, af, seed_spread(sc, af), len(sc.runs())))
        return 0
    return _scenarios(generated=args.generated, markdown=args.markdown)


def _envelope(args) -> int:
    from hexagen.verify.flight import envelope as E

    try:
        af = load_airframe(args.airframe)
        env = E.px4_envelope(af, tilt_deg=args.tilt, speed_xy=args.speed_xy)
        rules = envelope_rules(af.mass, af.gravity, af.thrust_min, af.thrust_max, af.max_tilt_deg)
        for flag, value, key in (("--tilt", args.tilt, "tilt_max_deg"), ("--speed-xy", args.speed_xy, "speed_xy")):
            lo, hi = rules[key]
            if not lo <= value <= hi:  # also NaN
                return _error(f"{flag}: must be in [{lo:g}, {hi:g}] for {af.path}, got {value:g}")
        text, ok = E.table(af, env, args.generated, with_law_alone=not args.shaped_only)
    except (AirframeError, ValueError) as exc:
        return _error(str(exc))
    print(text)
    print("every shaped manoeuvre kept the envelope" if ok else "FAILED: a shaped manoeuvre left the envelope")
    return 0 if ok else 1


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
    print("== the flight envelope (s550-tuned, MPC_TILTMAX_AIR 25, MPC_XY_VEL_MAX 3)", flush=True)
    rc |= _envelope(argparse.Namespace(airframe="s550-tuned", tilt=25.0, speed_xy=3.0, generated=None,
                                       shaped_only=True))
    print("hexagen verify: " + ("FAILED" if rc else "all checks passed"))
    return rc


def _fly(args) -> int:
    from hexagen.verify.flight.fly import format_table, run_scenario
    from hexagen.verify.flight.scenarios import load_scenarios

    if args.campaign:
        return refly(args)
    known = load_scenarios()
    if args.scenario is None:
        return _error("give --scenario NAME, or --campaign FILE --run I")
    if args.scenario not in known:
        return _error(f"unknown scenario {args.scenario!r}; known: {', '.join(known)}")
    try:
        af = load_airframe(args.airframe) if args.airframe else None  # read once, passed on as a value
        flight = run_scenario(args.scenario, airframe=af, generated=args.generated)
    except (AirframeError, ValueError) as exc:
        return _error(str(exc))
    print(format_table([flight]))
    if args.plot:
        from hexagen.verify.flight.plots import plot_flight

        for path in plot_flight(flight.flights[0], args.plot):
            print(f"wrote {path}")
    return 0 if flight.passed else 1


def _bench(args) -> int:
    from hexagen.verify.target.bench import main as bench

    return bench(args.flights)


PX4_VERBS = {
    "install": "copy the generated library, module, log message and PX4 airframe into a PX4-Autopilot tree "
               "(main 2026-03-02) and register them",
    "build": "build --board (default px4_sitl_default) in that tree",
    "size": "relink each --board built there and print the README's flash table",
    "sitl": "install, build px4_sitl_default, fly hexagen's module (on ground truth and on EKF2) and PX4's stock "
            "controllers in SIH, print the figures and judge them",
    "failsafe": "install, build, fly the module's failure paths in SIH and judge them",
    "analyse": "re-read the ULog of an earlier `hexagen px4 sitl` flight",
    "noise": "measure the estimate's error from SIH ULogs as an airframe's [noise] table",
    "boots": "the table of recorded boots (--record, repeated) with the design's predicted noise and each "
             "criterion's spread, judged",
    "winds": "the table of recorded wind boots (each sitl's wind record, repeated): SIH's wind checked, "
             "the paper's circle in it, hexagen against PX4's stock cascade, judged",
    "rotors": "the table of rotor losses in SIH boots (the failure boot's, the direct route's), hexagen against "
              "PX4's stock cascade, judged: measured from ULogs (--ulog, repeated; --write keeps the records) "
              "or read from records (--record)",
    "envelope": "the table of the flight envelope's manoeuvres in SIH boots (the MAVSDK boot's), judged: measured "
                "from ULogs (--ulog, repeated; --write keeps the records) or read from records (--record)",
}


def _add_px4_commands(sub) -> None:
    """`hexagen px4 VERB`: one parser per verb, so that `hexagen px4 VERB --help` tells that verb's
    options alone."""
    p = sub.add_parser("px4", help="put the generated module into a PX4 tree; fly it in PX4's SIH",
                       description="; ".join(f"{k}: {v}" for k, v in PX4_VERBS.items()) + ".")
    verbs = p.add_subparsers(dest="action", required=True, metavar="VERB")
    for verb, text in PX4_VERBS.items():
        v = verbs.add_parser(verb, help=text, description=text[0].upper() + text[1:] + ".")
        v.set_defaults(run=_px4, tree=None, board=None, laps=1.0, ulog=None, record=None, speed=None,
                       test_modules=False, airframe="s550", generated=None, wind=None, wind_seed=1, wind_record=None,
                       write=None)
        if verb in ("install", "build", "size", "sitl", "failsafe"):
            v.add_argument("--tree", default=os.environ.get("HEXAGEN_PX4_DIR"),
                           help="PX4-Autopilot tree (default: $HEXAGEN_PX4_DIR)")
        if verb not in ("noise", "rotors", "envelope"):
            v.add_argument("--airframe", default="s550", help="airframe file or shipped name (default: s550)")
            v.add_argument("--generated", help="generated folder for that airframe (default: a fresh generation)")
        if verb in ("install", "build", "size"):
            v.add_argument("--board", action="append",
                           help="the PX4 build target (default px4_sitl_default; e.g. px4_fmu-v6x_default, "
                                "px4_fmu-v5_default); repeat for several" + (": each a row of the table"
                                                                           if verb == "size" else ""))
        if verb == "install":
            v.add_argument("--test-modules", action="store_true",
                           help="also the SIH tests' own modules (reference generator, input relay) into "
                                "px4_sitl_default, as `sitl` and the PX4 tests install them: a tree built so "
                                "needs no re-configure (a whole rebuild) when they run (CI's)")
        if verb == "sitl":
            v.add_argument("--laps", type=float, default=1.0, help="circle laps per flight (default 1)")
        if verb in ("sitl", "analyse"):
            v.add_argument("--wind", type=float, metavar="DEG",
                           help="after the still-air flights, the paper's 5.9 m/s wind blowing toward DEG "
                                "(counter-clockwise from east): the stock Hold's lean, then the circle flown by "
                                "PX4's stock cascade and hexagen in it with Dryden gusts (verify/px4/sih_wind.py)")
            v.add_argument("--wind-seed", type=int, default=1, help="the gusts' seed (SIH_GUST_SEED; default 1)")
            v.add_argument("--wind-record", metavar="JSON", help="write the wind's figures to this file")
        if verb in ("sitl", "failsafe"):
            v.add_argument("--speed", type=float,
                           help="SIH's speed factor (PX4_SIM_SPEED_FACTOR; default $HEXAGEN_SIH_SPEED or 1): SIH "
                                "runs in lockstep, so the flights are the same in simulated time, only shorter "
                                "in wall time")
        if verb == "analyse":
            v.add_argument("--ulog", action="append", required=True, help="the ULog of a `hexagen px4 sitl` flight")
        if verb == "noise":
            v.add_argument("--ulog", action="append", required=True,
                           help="a SIH ULog (repeat to pool boots), whose estimate error is printed as an "
                                "airframe's [noise] table")
            v.add_argument("--predict", metavar="AIRFRAME",
                           help="also the wrench's σ AIRFRAME's loops make from the estimate's noise: with its "
                                "[noise] table (each state's error independent, as design.json predicts) and "
                                "with the logs' errors as one vector autoregressive process per subsystem "
                                "(their cross-correlations kept)")
            v.add_argument("--order", type=int, default=None,
                           help="lags of that autoregressive model (default 2)")
        if verb in ("sitl", "analyse"):
            v.add_argument("--record", metavar="JSON", action="append",
                           help="write the figures to this file (one boot's record)")
        if verb == "boots":
            v.add_argument("--record", metavar="JSON", action="append", required=True,
                           help="a record of `hexagen px4 sitl --record` (repeat, one per boot)")
        if verb == "winds":
            v.add_argument("--record", metavar="JSON", action="append", required=True,
                           help="a wind record of `hexagen px4 sitl` (repeat, one per boot)")
        if verb in ("rotors", "envelope"):
            given = v.add_mutually_exclusive_group(required=True)
            what = "rotor losses" if verb == "rotors" else "the envelope's manoeuvres"
            given.add_argument("--ulog", action="append", help=f"a SIH ULog with {what} (repeat, one per boot)")
            given.add_argument("--record", metavar="JSON", action="append",
                               help=f"a file of `{verb} --write` records (repeat)")
            v.add_argument("--write", metavar="JSON", help="with --ulog: write the boots' records to this file")


def _px4(args) -> int:
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.px4.sitl import (
        SEGMENTS,
        PX4Error,
        analyse,
        board_file,
        build,
        firmware_size,
        format_results,
        format_sizes,
        install,
        judge,
        judge_effort,
        sitl_campaign,
    )

    if args.action == "noise":
        from hexagen.verify.px4.noise import VAR_ORDER, errors, format_prediction, format_table, measure, var_prediction

        paths = [Path(u) for u in args.ulog]
        order = VAR_ORDER if args.order is None else args.order
        if not 1 <= order <= 10:
            return _error(f"--order {order}: the autoregressive model's lags must be 1 to 10")
        try:
            print(format_table(measure(paths), paths))
            if args.predict:
                from hexagen.codegen.design import build_design

                af = load_airframe(args.predict)
                design = build_design(af)
                if design.noise_prediction is None:
                    return _error(f"{af.path}: [noise]: --predict needs the airframe's [noise] table")
                var = var_prediction(af, design, [errors(p) for p in paths], order)
                print(format_prediction(design.noise_prediction["wrench"], var, order))
        except (OSError, PX4Error) as exc:
            return _error(str(exc))
        return 0
    if args.action == "boots":
        return _px4_boots(args)
    if args.action == "winds":
        return _px4_winds(args)
    if args.action == "rotors":
        return _px4_rotors(args)
    if args.action == "envelope":
        return _px4_envelope(args)
    if args.wind_record and args.wind is None:
        return _error("--wind-record: needs --wind DEG (the wind to fly)")
    if not args.tree and args.action not in ("analyse", "noise"):
        return _error("--tree: name a PX4-Autopilot tree (or set HEXAGEN_PX4_DIR)")
    try:
        af = load_airframe(args.airframe)  # read once, passed on as a value
        gen = generated_for(af, args.generated)
        boards = args.board or ["px4_sitl_default"]
        if args.action == "install":
            for board in boards:
                test = args.test_modules and board == "px4_sitl_default"
                for path in install(gen, Path(args.tree), test_reference=test, board=board):
                    print(f"installed {path}")
                print(f"enabled in {board_file(board)}; now build: make {board}")
            return 0
        if args.action == "build":
            for board in boards:
                build(Path(args.tree), board=board)
                print(f"built {board}")
            return 0
        if args.action == "size":
            print(format_sizes([firmware_size(Path(args.tree), board) for board in boards]))
            return 0
        if args.action == "failsafe":
            from hexagen.verify.px4.failsafe import failure_paths

            text, failures = failure_paths(Path(args.tree), gen, af, speed=args.speed)
            print(text)
            for f in failures:
                print(f"FAIL: {f}")
            return 1 if failures else 0
        design = json.loads((gen / "design.json").read_text())
        from hexagen.verify.px4 import sih_wind

        if args.action == "analyse":
            results = analyse(Path(args.ulog[0]), SEGMENTS, design["px4_torque_scale"], design["px4_thrust_scale"])
        else:
            windy = {}
            if args.wind is not None:
                north, east = sih_wind.toward(deg=args.wind)
                windy = {"boot_params": {"SDLOG_PROFILE": sih_wind.SDLOG_DEBUG},
                         "postflight": lambda px4: sih_wind.fly_wind(px4, af, north, east, seed=args.wind_seed)}
            results = sitl_campaign(Path(args.tree), gen, af, laps=args.laps,
                                    build_log=Path(args.tree) / "build" / "hexagen-px4-build.log", speed=args.speed,
                                    **windy)
    except (AirframeError, ValueError, PX4Error) as exc:
        return _error(str(exc))
    print(format_results(results))
    if args.record:
        Path(args.record[-1]).write_text(json.dumps([asdict(r) | {"ulog": Path(r.ulog).name} for r in results],
                                                indent=2) + "\n")
    failures = judge(results)
    if design.get("noise_prediction") is not None:  # a law with a predicted noise: its effort judged too
        failures += judge_effort(results, design["noise_prediction"]["wrench"], design["torque_limit_nm"])
    if args.wind is not None:  # (sitl and analyse: the other verbs returned above)
        try:
            record = sih_wind.wind_record(Path(results[0].ulog), af, design, args.wind, args.wind_seed)
        except PX4Error as exc:
            return _error(str(exc))
        print(sih_wind.format_winds([record]))
        if args.wind_record:
            Path(args.wind_record).write_text(json.dumps(record, indent=2) + "\n")
        failures += sih_wind.judge_record(record)
    for f in failures:
        print(f"FAIL: {f}")
    return 1 if failures else 0


def _px4_boots(args) -> int:
    """`hexagen px4 boots --airframe A --record R1 --record R2 ...`: docs/px4.md's table of SIH boots,
    each judged (tracking, and the control-effort criteria of a law for real motors)."""
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.px4.sitl import format_boots, format_spread, judge, judge_effort, pooled_effort

    if not args.record:
        return _error("--record: boots needs at least one record of `hexagen px4 sitl --record`")
    try:
        af = load_airframe(args.airframe)
        design = json.loads((generated_for(af, args.generated) / "design.json").read_text())
        records = [json.loads(Path(r).read_text()) for r in args.record]
    except (AirframeError, ValueError, OSError) as exc:
        return _error(str(exc))
    if design.get("noise_prediction") is None:
        return _error(f"{af.path}: noise: the airframe has no [noise] table, so no predicted σ to show")
    print(format_boots(records, design["noise_prediction"]))
    if len(records) >= 3:  # a spread needs a few boots
        print("\n" + format_spread(records, design))
    wrench, limit = design["noise_prediction"]["wrench"], design["torque_limit_nm"]
    failures = [f"{r}: {f}" for r, rec in zip(args.record, records, strict=True)
                for f in judge(rec) + judge_effort(rec, wrench, limit)] + pooled_effort(records, limit)
    for f in failures:
        print(f"FAIL: {f}")
    return 1 if failures else 0


def _px4_winds(args) -> int:
    """`hexagen px4 winds --record W1 --record W2 ...`: docs/px4.md's table of the wind boots, each
    judged, with the project's plant in the same wind beside them."""
    from hexagen.verify.px4 import sih_wind

    try:
        records = [json.loads(Path(r).read_text()) for r in args.record]
        af = load_airframe(args.airframe)
        print(sih_wind.format_winds(records, plant=sih_wind.plant_figures(af)))
    except (AirframeError, ValueError, OSError, KeyError) as exc:
        return _error(str(exc))
    failures = [f"{r}: {f}" for r, rec in zip(args.record, records, strict=True) for f in sih_wind.judge_record(rec)]
    for f in failures:
        print(f"FAIL: {f}")
    return 1 if failures else 0


def _px4_records(args, record, format_records, judge_record) -> int:
    """A verb of SIH records (`rotors`, `envelope`): measured from `--ulog` ULogs (`record(path)`; `--write`
    keeps them) or read from `--record` files, printed as their docs table, each judged (exit 1 if one
    fails, 2 on a file that cannot be read)."""
    from hexagen.verify.px4.sitl import PX4Error

    try:
        if args.ulog:
            records = [record(Path(u)) for u in args.ulog]
            if args.write:
                Path(args.write).write_text(json.dumps(records, indent=1) + "\n")
        else:
            records = [r for path in args.record for r in json.loads(Path(path).read_text())]
        print(format_records(records))
    except (AirframeError, OSError, ValueError, KeyError, PX4Error) as exc:
        return _error(str(exc))
    failures = [f for rec in records for f in judge_record(rec)]
    for f in failures:
        print(f"FAIL: {f}")
    return 1 if failures else 0


def _px4_rotors(args) -> int:
    """`hexagen px4 rotors --ulog U1 --ulog U2 [--write JSON]` or `--record JSON ...`: docs/px4.md's table
    of the rotor losses flown in SIH, each boot judged (exit 1 if one fails)."""
    from hexagen.verify.px4 import rotor_loss

    return _px4_records(args, rotor_loss.record, rotor_loss.format_records, rotor_loss.judge_record)


def _px4_envelope(args) -> int:
    """`hexagen px4 envelope --ulog U1 ... [--write JSON]` or `--record JSON ...`: docs/envelope.md's table
    of the envelope's manoeuvres flown in SIH (the airframe the SIH tests fly), each boot judged (exit 1
    if one fails)."""
    from hexagen.verify.px4 import edges
    from hexagen.verify.px4.sitl import FLY_AIRFRAME

    af = load_airframe(FLY_AIRFRAME)
    return _px4_records(args, lambda u: edges.envelope_record(u, af),
                        lambda records: edges.format_envelope_records(records, af), edges.judge_envelope_record)


def _mutation(args) -> int:
    from hexagen.verify.mutation import main as mutation

    return mutation(args.jobs, args.only, args.suite_junit)


def _report(args) -> int:
    from hexagen.verify.target.report import main as report

    return report()


# == campaigns: campaign, study, fly --campaign


def _cluster_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, help="campaign seed (default: the file's `seed`, else 0)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default: a local cluster, one worker process per core)")
    p.add_argument("--workers", type=int, help="worker processes of the local cluster (default: one per core); "
                                               "0 flies in this process without Dask")
    p.add_argument("--batch", type=int, help="flights per Dask task (default: the file's `batch`)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_campaign_commands(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser("campaign", help="fly a Monte-Carlo campaign on Dask and write its table and report",
                       description="Fly RUNS flights of a campaign file (a TOML naming a base scenario and a "
                                   "distribution per uncertain parameter; shipped: circle-gusts, circle-gusts-tuned, "
                                   "circle-wind, gamma-study), "
                                   "in batches on a Dask cluster. Each finished batch is written to OUT/parts; "
                                   "rerunning the same command resumes. Writes OUT/results.parquet (one row per "
                                   "flight) and OUT/report.md with its figures.")
    c.add_argument("file", help="campaign TOML file, or the name of a shipped campaign")
    c.add_argument("--runs", type=int, required=True, help="number of flights")
    c.add_argument("--out", help="output folder (default: campaign-NAME-seedS)")
    _cluster_args(c)
    c.set_defaults(run=_campaign)
    t = sub.add_parser("tune", help="Q scale and gamma per subsystem: the least predicted tracking error inside a "
                                    "noise budget",
                       description="From the airframe's [noise], predict per subsystem (codegen/noise.py) the "
                                   "control effort and tracking error over Q scales and gamma; pick, inside the "
                                   "budget, the least tracking error; print the choice and the trade-off fronts; "
                                   "write the tuned airframe file (a comment per changed value). Exit 2 when the "
                                   "budget cannot be met.")
    t.add_argument("--airframe", required=True, help="airframe file or shipped name (with a [noise] table)")
    t.add_argument("--budget", required=True,
                   help="noise budget, e.g. thrust=0.63N,torque=0.42/0.22/0.0079 (N m, x/y/z; one value for all)")
    t.add_argument("--out", help="the tuned airframe file to write (default: print only)")
    t.add_argument("--name", help="the tuned airframe's name (default: the --out file's stem)")
    t.add_argument("--plot", metavar="PNG", help="save the trade-off fronts as a figure (needs matplotlib)")
    t.add_argument("--check", action="store_true",
                   help="then fly the wind-gusts scenario on the tuned airframe (mean of five seeds <= 10 cm)")
    t.set_defaults(run=_tune)
    s = sub.add_parser("study", help="sweep gamma per subsystem (and/or a Q scale): a small campaign per point",
                       description="Each point of the sweep is the campaign FILE with the swept value fixed; "
                                   "every point flies the same runs. Reports tracking RMS, tilt, saturation, "
                                   "spectral radius and the control effort's noise against gamma, the design's "
                                   "gamma marked.")
    s.add_argument("file", help="campaign TOML file, or the name of a shipped campaign")
    s.add_argument("--gamma", default="z", help="comma-separated subsystems to sweep, of z, psi, theta, phi "
                                                "(default: z; 'none' for none)")
    s.add_argument("--points", type=int, default=8, help="gamma values per subsystem over [0, gamma_max)")
    s.add_argument("--q-scale", help="comma-separated factors on every subsystem's Q (R fixed; gamma kept at the "
                                     "same fraction of the new gamma_max), e.g. 0.25,1,4")
    s.add_argument("--runs", type=int, default=10, help="flights per point")
    s.add_argument("--out", help="output folder (default: study-NAME-seedS)")
    _cluster_args(s)
    s.set_defaults(run=_study)


def _load(args):
    from hexagen.verify.campaign.montecarlo import CampaignError, load_campaign

    try:
        c = load_campaign(getattr(args, "file", None) or args.campaign)
    except CampaignError as exc:
        _error(str(exc))
        return None
    over = {}
    if getattr(args, "seed", None) is not None:
        if args.seed < 0:
            _error("--seed: must be >= 0")
            return None
        over["seed"] = args.seed
    if getattr(args, "batch", None) is not None:
        if args.batch < 1:
            _error("--batch: must be >= 1")
            return None
        over["batch"] = args.batch
    return dataclasses.replace(c, **over) if over else c


def _client(args):
    from hexagen.verify.campaign.runner import dask_client

    if args.workers == 0 and not args.scheduler:
        from contextlib import nullcontext

        return nullcontext(None)
    return dask_client(args.scheduler, args.workers)


def _campaign(args) -> int:
    from hexagen.verify.campaign.report import write_report
    from hexagen.verify.campaign.runner import Job, RunnerError, execute, prepare, write_results

    c = _load(args)
    if c is None:
        return EXIT_BAD_INPUT
    if args.runs < 1:
        return _error("--runs: must be >= 1")
    if args.workers is not None and args.workers < 0:
        return _error("--workers: must be >= 0")
    out = Path(args.out or f"campaign-{c.name}-seed{c.seed}")
    job = Job(c, args.runs, out)
    try:
        if prepare(job):  # batches left to fly: start (or reach) the cluster
            with _client(args) as client:
                stats = execute([job], client, progress=not args.no_progress)
        else:
            stats = {"flown": 0, "seconds": 0.0}
        path = write_results(job)
    except RunnerError as exc:
        return _error(str(exc), EXIT_RUN_FAILED)
    rate = f", {stats['flown'] / stats['seconds']:.1f} flights/s" if stats["flown"] else ""
    print(f"hexagen campaign: {stats['flown']} flights flown in {stats['seconds']:.1f} s{rate}, "
          f"{args.runs - stats['flown']} resumed from {out / 'parts'}")
    import pyarrow.parquet as pq

    report = write_report(job, pq.read_table(path))
    print(f"wrote {path} and {report}")
    return 0


def _tune(args) -> int:
    import tempfile

    from hexagen.verify.campaign import tune as T

    out = Path(args.out) if args.out else None
    try:
        af = load_airframe(args.airframe)
        budget = T.parse_budget(args.budget)
        with tempfile.TemporaryDirectory(prefix="hexagen-tune-") as work:
            # the tuned file is written to a scratch folder, loaded and flown there; only then does it
            # replace --out (nothing half-written)
            result, text, flown = T.tune_and_fly(af, budget, args.budget, args.name or (out.stem if out else "tuned"),
                                                 Path(work))
    except (AirframeError, T.TuneError) as exc:
        return _error(str(exc))
    print(T.format_tuned(result, budget))
    print("flown (the tuned airframe's compiled C, 600 s of noisy hover): "
          + ", ".join(f"{k} {v:.4g}" for k, v in flown.items()))
    print()
    print(T.format_fronts(result))
    if args.plot:
        T.plot_fronts(result, Path(args.plot))
        print(f"wrote {args.plot}")
    if out is None:
        return 0
    out.write_text(text, encoding="utf-8")
    print(f"wrote {out}")
    if args.check:
        from hexagen.verify.flight.fly import run_scenario

        r = run_scenario("wind-gusts", load_airframe(out))
        sm = r.summary()
        ok = sm["rms_xy_mean"] <= 0.10
        verdict = "ok" if ok else "FAIL (> 10 cm)"
        print(f"wind-gusts on {out.stem}: rms xy {100 * sm['rms_xy_mean']:.2f} cm mean, "
              f"{100 * sm['rms_xy_worst']:.2f} cm worst over {len(r.flights)} seeds: {verdict}")
        return 0 if ok else EXIT_RUN_FAILED
    return 0


def _study(args) -> int:
    from hexagen.model.vocabulary import SUBSYSTEM_NAMES
    from hexagen.verify.campaign.runner import RunnerError
    from hexagen.verify.campaign.study import StudyError, run_study

    c = _load(args)
    if c is None:
        return EXIT_BAD_INPUT
    subs = [] if args.gamma in ("none", "") else args.gamma.split(",")
    for s in subs:
        if s not in SUBSYSTEM_NAMES:
            return _error(f"--gamma: unknown subsystem {s!r} (known: {', '.join(SUBSYSTEM_NAMES)})")
    try:
        qs = [float(q) for q in args.q_scale.split(",")] if args.q_scale else []
    except ValueError:
        return _error(f"--q-scale: must be comma-separated numbers, got {args.q_scale!r}")
    if any(not q > 0 for q in qs):
        return _error("--q-scale: every factor must be > 0")
    if not subs and not qs:
        return _error("nothing to sweep: give --gamma and/or --q-scale")
    if args.points < 2 or args.runs < 1:
        return _error("--points must be >= 2 and --runs >= 1")
    out = Path(args.out or f"study-{c.name}-seed{c.seed}")
    try:
        with _client(args) as client:
            report = run_study(c, subs, args.points, qs, args.runs, out, client, progress=not args.no_progress)
    except (RunnerError, StudyError) as exc:
        return _error(str(exc), EXIT_RUN_FAILED)
    print(report.read_text())
    print(f"wrote {report}")
    return 0


def refly(args) -> int:
    """``hexagen fly --campaign F --run I [--seed S]``: one run of a campaign, alone."""
    from hexagen.verify.campaign.montecarlo import columns, fly_run, refly_command

    c = _load(args)
    if c is None:
        return EXIT_BAD_INPUT
    if args.run_index is None or args.run_index < 0:
        return _error("--run: give the run index (>= 0) to re-fly")
    row, traj = fly_run(c, args.run_index)
    print(f"{refly_command(c, args.run_index)}")
    width = max(len(k) for k in row)
    for k in columns(c):
        v = row[k]
        print(f"  {k:<{width}} {v!r}" if isinstance(v, float) else f"  {k:<{width}} {v}")
    if args.plot:
        from types import SimpleNamespace

        from hexagen.verify.flight.plots import plot_flight

        flight = SimpleNamespace(trajectory=traj, scenario=SimpleNamespace(name=f"{c.name}-run{args.run_index}"))
        for path in plot_flight(flight, args.plot):
            print(f"wrote {path}")
    return 0 if row["success"] else 1


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hexagen", description=DESCRIPTION,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"hexagen {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_design_commands(sub)
    _add_verify_commands(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)

if __name__ == "__main__":
    sys.exit(main())
