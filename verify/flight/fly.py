"""Fly one scenario: the generated C for an airframe, in closed loop with the truth plant."""

from __future__ import annotations

import hashlib
import json
import math
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hexagen.codegen.design import build_design
from hexagen.codegen.render import render, write_tree
from hexagen.model.airframe import Airframe
from hexagen.verify.build import CACHE
from hexagen.verify.flight import metrics as M
from hexagen.verify.flight import scenarios as S
from hexagen.verify.flight.loop import ClosedLoop, Trajectory


def _value_key(af: Airframe) -> str:
    """A key for the airframe value itself: its file's sha256 names the file, but a value may be
    a modified copy (a study's scaled tunings), so memos key on the whole value."""
    return hashlib.sha256(pickle.dumps(af)).hexdigest()


def generated_for(af: Airframe, generated: str | Path | None = None) -> Path:
    """The folder of generated C for this airframe: `generated` if given (it must have been
    generated from this very file), else a fresh generation in the build cache, keyed by its
    content (the tests check that the committed generated/ is byte for byte such a generation)."""
    key = (_value_key(af), str(generated))
    if key not in _GENERATED:
        _GENERATED[key] = _generated_for(af, generated)
    return _GENERATED[key]


_GENERATED: dict[tuple[str, str], Path] = {}


def _generated_for(af: Airframe, generated: str | Path | None) -> Path:
    if generated:
        if not (Path(generated) / "design.json").exists():
            raise ValueError(f"{generated}: no design.json: not a folder written by hexagen generate")
        if not matches(generated, af):
            raise ValueError(f"{generated}: not generated from {af.path} (sha256 differs)")
        return Path(generated)
    files = render(build_design(af))  # keyed by content: a template change is a new folder
    key = hashlib.sha256("".join(files[k] for k in sorted(files)).encode()).hexdigest()[:16]
    folder = CACHE / f"gen-{key}"
    if not (folder / "design.json").exists():
        write_tree(files, folder)
    return folder


_LOOPS: dict[tuple[str, str | None, bool], ClosedLoop] = {}


def closed_loop(af: Airframe, generated: str | Path | None = None, anti_windup: bool = True) -> ClosedLoop:
    """The compiled loop of this airframe, built once per process and airframe content (the
    design and rendering behind `generated_for` cost far more than a flight); `anti_windup`
    False builds the same C with -DHEXA_ANTI_WINDUP=0 (a plain integrator, for the windup
    scenario's comparison)."""
    key = (_value_key(af), None if generated is None else str(generated), anti_windup)
    if key not in _LOOPS:
        _LOOPS[key] = ClosedLoop(af, generated_for(af, generated), anti_windup=anti_windup)
    return _LOOPS[key]


@dataclass
class Flight:
    scenario: S.Scenario
    airframe: Airframe
    trajectory: Trajectory
    metrics: M.Metrics
    failures: list[str]
    direction_deg: float = 0.0
    seed: int = 1
    anti_windup: bool = True
    predicted_offset: tuple | None = None  # m, x y: wind_offset scenarios, S.steady_wind_offset
    lost_channel: int | None = None  # rotor_failure scenarios: the output channel whose rotor was lost

    @property
    def passed(self) -> bool:
        return not self.failures


def fly(scenario: S.Scenario | str, airframe: Airframe | None = None, generated: str | Path | None = None,
        direction_deg: float | None = None, seed: int | None = None, anti_windup: bool = True,
        lost_channel: int | None = None) -> Flight:
    """One flight of a scenario (its first wind direction and seed unless given) on `airframe`
    (default: the scenario's own), judged by the thresholds for that airframe; a rotor_failure
    scenario loses the rotor on `lost_channel` (default: its first)."""
    sc = S.load_scenarios()[scenario] if isinstance(scenario, str) else scenario
    af = airframe or S.airframe(sc.airframe)
    d0, s0_ = sc.runs()[0]
    direction_deg = d0 if direction_deg is None else direction_deg
    seed = s0_ if seed is None else seed
    loop = closed_loop(af, generated, anti_windup)
    p = S.plant_params(af, sc)
    ref = S.reference(sc, af.h)
    s0, w0 = S.initial_state(af, sc, p)
    wind = S.wind(sc, ref.shape[0], af.h, direction_deg, seed)
    lost_channel = sc.failed_channels()[0] if lost_channel is None else lost_channel
    traj = loop.fly(p, s0, w0, ref, wind, S.noise(sc, ref.shape[0], af), sc.delay,
                    rotor_failure=sc.failure_of(lost_channel))
    m = M.compute(traj, sc.settle_time, sc.step, sc.step_time)
    th = sc.thresholds_for(af)
    pred = None
    if "wind_offset" in th:  # the law's gains from the generated design the loop flies (no second design)
        design = json.loads((generated_for(af, generated) / "design.json").read_text())
        pred = tuple(S.steady_wind_offset(af, sc, direction_deg, design).tolist())
    return Flight(sc, af, traj, m, M.judge(m, th, sc.report_only_for(af), pred), direction_deg, seed, anti_windup,
                  pred, lost_channel)


@dataclass
class Result:
    """A scenario on one airframe: every flight it asks for, and the verdict."""

    scenario: S.Scenario
    airframe: Airframe
    flights: list[Flight]
    failures: list[str]
    without_anti_windup: Flight | None = None  # windup scenarios: the same flight, plain integrator
    reference_rms_xy: float | None = None  # no_worse_than: the other airframe's rms_xy

    @property
    def passed(self) -> bool:
        return not self.failures

    def summary(self) -> dict:
        """Mean and worst of the flights' rms_xy, rms_z, max tilt."""
        ms = [f.metrics for f in self.flights]
        xy = [m.rms_xy for m in ms]
        z = [m.rms[2] for m in ms]
        return {"rms_xy_mean": float(np.mean(xy)), "rms_xy_worst": float(np.max(xy)),
                "rms_z_mean": float(np.mean(z)), "rms_z_worst": float(np.max(z)),
                "tilt_worst": float(max(m.max_tilt_deg for m in ms))}


def run_scenario(scenario: S.Scenario | str, airframe: Airframe | None = None,
                 generated: str | Path | None = None) -> Result:
    """Fly a scenario on one airframe (every wind direction and seed it names) and judge it:
    judge = "every": each flight by the thresholds; "mean": the mean rms_xy and rms_z over the
    flights (each must still stay bounded). Windup scenarios (overshoot_ratio) fly the same
    step without anti-windup; no_worse_than flies the named airframe for comparison."""
    sc = S.load_scenarios()[scenario] if isinstance(scenario, str) else scenario
    af = airframe or S.airframe(sc.airframe)
    th = sc.thresholds_for(af)
    flights = [fly(sc, af, generated, d, s, lost_channel=c) for c in sc.failed_channels() for d, s in sc.runs()]
    multi = len(flights) > 1
    fails = []
    if sc.judge == "every" or not multi:
        for f in flights:
            tag = f"{f.direction_deg:g} deg: " if len(sc.directions_deg) > 1 else (
                f"seed {f.seed}: " if len(sc.seeds) > 1 else "")
            tag = (f"rotor on channel {f.lost_channel} lost: " if f.lost_channel else "") + tag
            fails += [tag + x for x in f.failures]
    else:
        for f in flights:
            fails += [f"seed {f.seed}: {x}" for x in M.judge(f.metrics, th, True)]  # bounded
        res = Result(sc, af, flights, [])
        sm = res.summary()
        if not sc.report_only_for(af):
            if sm["rms_xy_mean"] >= th["rms_xy"]:
                fails.append(f"mean rms_xy {sm['rms_xy_mean']:.4f} m >= {th['rms_xy']} m")
            if sm["rms_z_mean"] >= th["rms_z"]:
                fails.append(f"mean rms_z {sm['rms_z_mean']:.4f} m >= {th['rms_z']} m")
            if sm["tilt_worst"] >= th["tilt_deg"]:
                fails.append(f"tilt {sm['tilt_worst']:.1f} deg >= {th['tilt_deg']} deg")
            if "wind_offset" in th:  # the flights' mean offset against the (one) steady prediction
                mean_xy = np.mean([f.metrics.mean_xy for f in flights], axis=0)
                fails += [f"mean of {len(flights)} flights: {x}"
                          for x in M.offset_failures(mean_xy, flights[0].predicted_offset, th["wind_offset"])]
    result = Result(sc, af, flights, fails)
    if "overshoot_ratio" in th:
        plain = fly(sc, af, generated, anti_windup=False)
        result.without_anti_windup = plain
        on, off = flights[0].metrics.overshoot, plain.metrics.overshoot
        if not on <= th["overshoot_ratio"] * off:
            fails.append(f"overshoot {on:.3f} m with anti-windup > {th['overshoot_ratio']} x {off:.3f} m without")
        rec_on, rec_off = flights[0].metrics.recovery_s, plain.metrics.recovery_s
        if not rec_on <= rec_off:
            fails.append(f"recovery {rec_on:.2f} s with anti-windup > {rec_off:.2f} s without")
    if "no_worse_than" in th:
        other = run_scenario(sc, S.airframe(th["no_worse_than"]))
        result.reference_rms_xy = other.summary()["rms_xy_worst"]
        mine = result.summary()["rms_xy_worst"]
        if mine > result.reference_rms_xy:
            fails.append(f"rms_xy {mine:.4f} m worse than {th['no_worse_than']}'s {result.reference_rms_xy:.4f} m")
    return result


def _row(name: str, airframe: Airframe, m: M.Metrics, verdict: str) -> str:
    return (f"{name:<24} {airframe.stem:<14} {m.rms[0]:7.4f} {m.rms[1]:7.4f} {m.rms[2]:7.4f} "
            f"{m.max_abs[0]:7.4f} {m.max_abs[1]:7.4f} {m.max_abs[2]:7.4f} {m.rms_xy:7.4f} "
            f"{m.max_tilt_deg:6.2f} {100 * m.saturated_fraction:6.2f}  {verdict}")


def _verdict(passed: bool, failures: list[str], report_only: bool) -> str:
    verdict = "PASS" if passed else "FAIL: " + "; ".join(failures)
    if passed and report_only:
        verdict = "PASS (bounded; tracking reported as measured)"
    return verdict


def flight_rows(r: Result) -> list[str]:
    sc = r.scenario
    rows = []
    for f in r.flights:
        name = sc.name
        if len(sc.directions_deg) > 1:
            name += f" {f.direction_deg:g}deg"
        elif len(sc.seeds) > 1:
            name += f" seed {f.seed}"
        if f.lost_channel:
            name += f" ch{f.lost_channel}"
        rows.append(_row(name, r.airframe, f.metrics, ""))
    if r.without_anti_windup is not None:
        rows.append(_row(sc.name + " no-aw", r.airframe, r.without_anti_windup.metrics, ""))
    return rows


def format_table(results: list) -> str:
    """One row per flight; a scenario's verdict on its last row (mean and worst for several)."""
    head = (f"{'scenario':<24} {'airframe':<14} {'rms x':>7} {'rms y':>7} {'rms z':>7} {'max x':>7} "
            f"{'max y':>7} {'max z':>7} {'rms xy':>7} {'tilt':>6} {'sat %':>6}  result")
    lines = [head, "-" * len(head)]
    for r in results:
        if isinstance(r, Flight):
            r = Result(r.scenario, r.airframe, [r], r.failures)
        rows = flight_rows(r)
        extra = []
        if len(r.flights) > 1:
            sm = r.summary()
            extra.append(f"rms xy mean {sm['rms_xy_mean']:.4f} worst {sm['rms_xy_worst']:.4f}")
        if r.without_anti_windup is not None:
            extra.append(f"overshoot {r.flights[0].metrics.overshoot:.3f} m (recovery "
                         f"{r.flights[0].metrics.recovery_s:.2f} s) vs {r.without_anti_windup.metrics.overshoot:.3f} m "
                         f"({r.without_anti_windup.metrics.recovery_s:.2f} s) without anti-windup")
        if "offset_z" in r.scenario.thresholds_for(r.airframe):
            extra.append(f"offset z {1000 * r.flights[0].metrics.offset_z:.2f} mm")
        th = r.scenario.thresholds_for(r.airframe)
        if "max_xy" in th or "touchdown_speed" in th:
            extra.append(f"largest xy error {max(f.metrics.max_xy for f in r.flights):.3f} m, touchdown "
                         f"{max(f.metrics.touchdown_speed for f in r.flights):.2f} m/s")
        if r.reference_rms_xy is not None:
            extra.append(f"{r.scenario.thresholds_for(r.airframe)['no_worse_than']} {r.reference_rms_xy:.4f}")
        rows[-1] += ("; ".join(extra) + "  " if extra else "") + _verdict(
            r.passed, r.failures, r.scenario.report_only_for(r.airframe))
        lines += rows
    lines.append("errors in m after each scenario's settle time; tilt in deg over the whole flight")
    return "\n".join(lines)


def matches(generated: str | Path | None, af: Airframe) -> bool:
    """Whether folder `generated` was written by hexagen generate from this airframe's file."""
    if not generated:
        return False
    meta = Path(generated) / "design.json"
    return meta.exists() and json.loads(meta.read_text())["airframe"]["sha256"] == af.sha256


def all_results(names=None, generated: str | Path | None = None) -> list[Result]:
    """Every scenario (or those named) on each of its airframes. `generated` flies for the
    airframe it was generated from; the others get a fresh generation."""
    scenarios = S.load_scenarios()
    out = []
    for name in names or scenarios:
        sc = scenarios[name]
        for name in sc.airframes():
            af = S.airframe(name)
            out.append(run_scenario(sc, af, generated if matches(generated, af) else None))
    return out


def _cm(x: float) -> str:
    return f"{100 * x:.2f} cm"


def _threshold_text(r: Result) -> str:
    th = r.scenario.thresholds_for(r.airframe)
    if r.scenario.report_only_for(r.airframe):
        return "bounded (reported)"
    parts = [f"{100 * th['rms_xy']:g} cm", f"{100 * th['rms_z']:g} cm", f"{th['tilt_deg']:g}°"]
    if "offset_z" in th:
        parts.append(f"offset {1000 * th['offset_z']:g} mm")
    if "wind_offset" in th:
        parts.append(f"mean offset within {100 * th['wind_offset']:g} % of the trim's")
    if "overshoot_ratio" in th:
        parts.append(f"overshoot ≤ {th['overshoot_ratio']:g} × and recovery ≤ without anti-windup")
    if "no_worse_than" in th:
        parts.append(f"≤ {th['no_worse_than']}")
    if r.scenario.judge == "mean" and len(r.flights) > 1:
        parts[0] = "mean " + parts[0]
    return ", ".join(parts)


def markdown_table(results: list[Result]) -> str:
    """The README's scenario table (`hexagen scenarios --markdown`): one row per scenario and
    airframe; several flights give mean / worst; windup gives the overshoot with and without
    anti-windup."""
    lines = ["| scenario | airframe | rms xy | rms z | max tilt | other | threshold | result |",
             "|---|---|---|---|---|---|---|---|"]
    for r in results:
        sm = r.summary()
        if len(r.flights) > 1:
            xy = f"{_cm(sm['rms_xy_mean'])} mean, {_cm(sm['rms_xy_worst'])} worst"
            z = _cm(sm["rms_z_worst"])
        else:
            xy, z = _cm(r.flights[0].metrics.rms_xy), _cm(r.flights[0].metrics.rms[2])
        m = r.flights[0].metrics
        other = []
        th = r.scenario.thresholds_for(r.airframe)
        if "offset_z" in th:
            other.append(f"offset z {1000 * m.offset_z:.2f} mm")
        if "wind_offset" in th:
            def rel(mean_xy, pred):
                off, size = M.offset_error(mean_xy, pred)
                return off / size

            size = sorted({round(math.hypot(*f.predicted_offset), 2) for f in r.flights})
            text = f"{size[0]:.2f}" + (f"-{size[-1]:.2f}" if len(size) > 1 else "")
            if r.scenario.judge == "mean" and len(r.flights) > 1:
                mean_xy = np.mean([f.metrics.mean_xy for f in r.flights], axis=0)
                flown = f"their mean within {100 * rel(mean_xy, r.flights[0].predicted_offset):.1f} %"
            else:
                flown = f"flown within {100 * max(rel(f.metrics.mean_xy, f.predicted_offset) for f in r.flights):.1f} %"
            other.append(f"offset predicted {text} m, {flown}")
        if r.without_anti_windup is not None:
            off = r.without_anti_windup.metrics
            other.append(f"overshoot {m.overshoot:.2f} m, recovery {m.recovery_s:.1f} s "
                         f"(no anti-windup: {off.overshoot:.2f} m, {off.recovery_s:.1f} s)")
        if r.reference_rms_xy is not None:
            other.append(f"{th['no_worse_than']}: {_cm(r.reference_rms_xy)}")
        if r.scenario.rotor_failure:
            chans = sorted({f.lost_channel for f in r.flights if f.lost_channel})
            other.append(f"rotor lost on channel {', '.join(map(str, chans))}: largest xy error "
                         f"{_cm(max(f.metrics.max_xy for f in r.flights))}, touchdown "
                         f"{max(f.metrics.touchdown_speed for f in r.flights):.2f} m/s")
        if len(r.scenario.directions_deg) > 1:
            other.append(f"{len(r.flights)} directions")
        elif len(r.scenario.seeds) > 1:
            other.append(f"{len(r.flights)} seeds")
        lines.append(f"| `{r.scenario.name}` | `{r.airframe.stem}` | {xy} | {z} | {sm['tilt_worst']:.1f}° | "
                     f"{'; '.join(other)} | {_threshold_text(r)} | {'pass' if r.passed else 'FAIL'} |")
    return "\n".join(lines)


SPREAD_SEEDS = tuple(range(101, 121))
"""The gust seeds a spread is measured over: twenty, none of them a seed a scenario is judged on (1-5)."""

SPREAD_SIGMAS = 4.0
"""A gust threshold is the measured mean plus this many standard deviations (of one flight, or of
the mean of a scenario's n flights: σ/√n); `test_gust_thresholds_follow_the_measured_spread`
keeps each between SPREAD_SIGMAS and SPREAD_SIGMAS + 1 of them, so that a change of the spread
shows up and no threshold is loosened unseen."""


def seed_spread(scenario: S.Scenario | str, airframe: Airframe | None = None, seeds=SPREAD_SEEDS) -> dict:
    """Per metric, the values over `seeds` of the scenario's first wind direction: rms_xy, rms_z (m),
    max tilt (deg) and, where the scenario has a mean wind, the mean horizontal error's distance from
    `steady_wind_offset` relative to its size (a steady wind's law-and-trim prediction)."""
    sc = S.load_scenarios()[scenario] if isinstance(scenario, str) else scenario
    af = airframe or S.airframe(sc.airframe)
    direction = sc.runs()[0][0]
    pred = S.steady_wind_offset(af, sc, direction) if sc.wind_mean > 0 else None
    out = {"rms_xy": [], "rms_z": [], "tilt_deg": [], "wind_offset": []}
    for seed in seeds:
        m = fly(sc, af, None, direction, seed).metrics
        out["rms_xy"].append(m.rms_xy)
        out["rms_z"].append(m.rms[2])
        out["tilt_deg"].append(m.max_tilt_deg)
        if pred is not None:
            off, size = M.offset_error(m.mean_xy, pred)
            out["wind_offset"].append(off / size)
    return {k: np.array(v) for k, v in out.items() if v}


def spread_bound(values: np.ndarray, n: int = 1, sigmas: float = SPREAD_SIGMAS) -> float:
    """mean + sigmas x the standard deviation of one flight (n = 1) or of the mean of n flights."""
    return float(np.mean(values) + sigmas * np.std(values, ddof=1) / math.sqrt(n))


def format_spread(name: str, af: Airframe, spread: dict, n: int) -> str:
    """The table `hexagen scenarios --spread` prints: per metric mean, σ, max, and the bounds."""
    lines = [f"{name} on {af.stem}: {len(next(iter(spread.values())))} gust seeds "
             f"({SPREAD_SEEDS[0]}-{SPREAD_SEEDS[-1]}); bounds: mean + {SPREAD_SIGMAS:g} and "
             f"{SPREAD_SIGMAS + 1:g} sigma, of one flight and of the mean of the scenario's {n}",
             f"{'metric':<12} {'mean':>10} {'sigma':>10} {'max':>10} {'bound 1':>10} {'bound 1+':>10} "
             f"{'bound n':>10} {'bound n+':>10}"]
    for k, v in spread.items():
        lines.append(f"{k:<12} {np.mean(v):10.4g} {np.std(v, ddof=1):10.4g} {np.max(v):10.4g} "
                     f"{spread_bound(v):10.4g} {spread_bound(v, 1, SPREAD_SIGMAS + 1):10.4g} "
                     f"{spread_bound(v, n):10.4g} {spread_bound(v, n, SPREAD_SIGMAS + 1):10.4g}")
    return "\n".join(lines)
