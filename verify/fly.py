"""Fly one scenario: the generated C for an airframe, in closed loop with the truth plant."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from hexagen.codegen.design import build_design
from hexagen.codegen.render import render, write_tree
from hexagen.model.airframe import load_airframe
from hexagen.verify import metrics as M
from hexagen.verify import scenarios as S
from hexagen.verify.build import CACHE
from hexagen.verify.loop import ClosedLoop, Trajectory


@dataclass
class Flight:
    scenario: S.Scenario
    airframe: str
    trajectory: Trajectory
    metrics: M.Metrics
    failures: list[str]

    @property
    def passed(self) -> bool:
        return not self.failures


def generated_for(airframe_path: str, generated: str | Path | None = None) -> Path:
    """The folder of generated C for this airframe: `generated` if given (it must have been
    generated from this very file), else a fresh generation in the build cache, keyed by its
    content (the tests check that the committed generated/ is byte for byte such a generation)."""
    af = load_airframe(airframe_path)
    if generated:
        meta = Path(generated) / "design.json"
        if not meta.exists():
            raise ValueError(f"{generated}: no design.json: not a folder written by hexagen generate")
        if json.loads(meta.read_text())["airframe"]["sha256"] != af.sha256:
            raise ValueError(f"{generated}: not generated from {airframe_path} (sha256 differs)")
        return Path(generated)
    files = render(build_design(af))  # keyed by content: a template change is a new folder
    key = hashlib.sha256("".join(files[k] for k in sorted(files)).encode()).hexdigest()[:16]
    folder = CACHE / f"gen-{key}"
    if not (folder / "design.json").exists():
        write_tree(files, folder)
    return folder


_LOOPS: dict[tuple[str, str, str | None], ClosedLoop] = {}


def closed_loop(airframe_path: str, generated: str | Path | None = None) -> ClosedLoop:
    """The compiled loop of this airframe, built once per process and airframe content (the
    design and rendering behind `generated_for` cost far more than a flight)."""
    af = load_airframe(airframe_path)
    key = (airframe_path, af.sha256, None if generated is None else str(generated))
    if key not in _LOOPS:
        _LOOPS[key] = ClosedLoop(af, generated_for(airframe_path, generated))
    return _LOOPS[key]


def fly(scenario: S.Scenario | str, airframe: str | None = None,
        generated: str | Path | None = None) -> Flight:
    sc = S.load_scenarios()[scenario] if isinstance(scenario, str) else scenario
    af_path = airframe or sc.airframe
    loop = closed_loop(af_path, generated)
    af = loop.af
    p = S.plant_params(af, sc)
    ref = S.reference(sc, af.h)
    s0, w0 = S.initial_state(af, sc, p)
    traj = loop.fly(p, s0, w0, ref, S.wind(sc, ref.shape[0], af.h), S.noise(sc, ref.shape[0]), sc.delay)
    m = M.compute(traj, sc.settle_time)
    return Flight(sc, af_path, traj, m, M.judge(m, sc.thresholds, sc.report_only))


def format_table(flights: list[Flight]) -> str:
    head = (f"{'scenario':<18} {'airframe':<14} {'rms x':>7} {'rms y':>7} {'rms z':>7} {'max x':>7} "
            f"{'max y':>7} {'max z':>7} {'rms xy':>7} {'tilt':>6} {'sat %':>6}  result")
    lines = [head, "-" * len(head)]
    for f in flights:
        m = f.metrics
        verdict = ("PASS" if f.passed else "FAIL: " + "; ".join(f.failures))
        if f.passed and f.scenario.report_only:
            verdict = "PASS (bounded; tracking reported as measured)"
        lines.append(f"{f.scenario.name:<18} {Path(f.airframe).stem:<14} {m.rms[0]:7.4f} {m.rms[1]:7.4f} "
                     f"{m.rms[2]:7.4f} {m.max_abs[0]:7.4f} {m.max_abs[1]:7.4f} {m.max_abs[2]:7.4f} "
                     f"{m.rms_xy:7.4f} {m.max_tilt_deg:6.2f} {100 * m.saturated_fraction:6.2f}  {verdict}")
    lines.append("errors in m after each scenario's settle time; tilt in deg over the whole flight")
    return "\n".join(lines)
