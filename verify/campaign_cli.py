"""Subcommands ``hexagen campaign`` and ``hexagen study``, and ``hexagen fly --campaign``."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

EXIT_BAD_INPUT = 2
EXIT_RUN_FAILED = 3


def _cluster_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, help="campaign seed (default: the file's `seed`, else 0)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default: a local cluster, one worker process per core)")
    p.add_argument("--workers", type=int, help="worker processes of the local cluster (default: one per core); "
                                               "0 flies in this process without Dask")
    p.add_argument("--batch", type=int, help="flights per Dask task (default: the file's `batch`)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_commands(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser("campaign", help="fly a Monte-Carlo campaign on Dask and write its table and report",
                       description="Fly RUNS flights of a campaign file (a TOML naming a base scenario and a "
                                   "distribution per uncertain parameter; shipped: circle-gusts, circle-wind, "
                                   "gamma-study), "
                                   "in batches on a Dask cluster. Each finished batch is written to OUT/parts; "
                                   "rerunning the same command resumes. Writes OUT/results.parquet (one row per "
                                   "flight) and OUT/report.md with its figures.")
    c.add_argument("file", help="campaign TOML file, or the name of a shipped campaign")
    c.add_argument("--runs", type=int, required=True, help="number of flights")
    c.add_argument("--out", help="output folder (default: campaign-NAME-seedS)")
    _cluster_args(c)
    c.set_defaults(run=_campaign)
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
        print(f"error: {exc}", file=sys.stderr)
        return None
    over = {}
    if getattr(args, "seed", None) is not None:
        if args.seed < 0:
            print("error: --seed: must be >= 0", file=sys.stderr)
            return None
        over["seed"] = args.seed
    if getattr(args, "batch", None) is not None:
        if args.batch < 1:
            print("error: --batch: must be >= 1", file=sys.stderr)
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
        print("error: --runs: must be >= 1", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.workers is not None and args.workers < 0:
        print("error: --workers: must be >= 0", file=sys.stderr)
        return EXIT_BAD_INPUT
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
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    rate = f", {stats['flown'] / stats['seconds']:.1f} flights/s" if stats["flown"] else ""
    print(f"hexagen campaign: {stats['flown']} flights flown in {stats['seconds']:.1f} s{rate}, "
          f"{args.runs - stats['flown']} resumed from {out / 'parts'}")
    import pyarrow.parquet as pq

    report = write_report(job, pq.read_table(path))
    print(f"wrote {path} and {report}")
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
            print(f"error: --gamma: unknown subsystem {s!r} (known: {', '.join(SUBSYSTEM_NAMES)})", file=sys.stderr)
            return EXIT_BAD_INPUT
    try:
        qs = [float(q) for q in args.q_scale.split(",")] if args.q_scale else []
    except ValueError:
        print(f"error: --q-scale: must be comma-separated numbers, got {args.q_scale!r}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if any(not q > 0 for q in qs):
        print("error: --q-scale: every factor must be > 0", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not subs and not qs:
        print("error: nothing to sweep: give --gamma and/or --q-scale", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.points < 2 or args.runs < 1:
        print("error: --points must be >= 2 and --runs >= 1", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(args.out or f"study-{c.name}-seed{c.seed}")
    try:
        with _client(args) as client:
            report = run_study(c, subs, args.points, qs, args.runs, out, client, progress=not args.no_progress)
    except (RunnerError, StudyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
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
        print("error: --run: give the run index (>= 0) to re-fly", file=sys.stderr)
        return EXIT_BAD_INPUT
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
