"""The design study: sweep γ per subsystem over [0, γ_max) (and/or a scale of Q), each point a
small campaign flying the same runs, and report the trade-off against γ with the design's γ
marked: tracking RMS, max tilt, saturation, the subsystem's spectral radius
ρ(A + B(K - γL)), and the price of robustness, the control effort's noise (std of thrust and
torques caused by the sensor noise alone: each run minus its noise-free twin).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hexagen.codegen.design import build_design
from hexagen.codegen.riccati import spectral_radius
from hexagen.model.vocabulary import SUBSYSTEM_NAMES
from hexagen.verify.campaign.montecarlo import Campaign, scaled_design
from hexagen.verify.campaign.report import _plt, success_rate
from hexagen.verify.campaign.runner import Job, execute, results, write_results


class StudyError(RuntimeError):
    pass


@dataclass
class Point:
    sweep: str  # "gamma_z", ..., or "q_scale"
    value: float
    design: bool  # the airframe's own value (the paper's γ, or Q scale 1)
    rho: float  # spectral radius of the swept subsystem (max over subsystems for q_scale)
    gamma_max: float
    job: Job


def rho_of(sub, gamma: float) -> float:
    A, B = np.array(sub.A), np.array(sub.B)
    K, L = np.array(sub.K)[None, :], np.array(sub.L)[None, :]
    return spectral_radius(A + B @ (K - gamma * L))


def gamma_grid(design_gamma: float, gamma_max: float | None, points: int) -> list[float]:
    """`points` values evenly over [0, γ_max) (over [0, 4 γ_design) when γ_max is infinite)."""
    top = gamma_max if gamma_max is not None else 4 * max(design_gamma, 1.0)
    return [top * i / points for i in range(points)]


def plan(c: Campaign, subs: list[str], points: int, q_scales: list[float], runs: int, out: Path) -> list[Point]:
    design = build_design(c.airframe)
    plan_ = []
    for s in subs:
        sub = design.subsystem(s)
        grid = gamma_grid(sub.gamma, sub.gamma_max, points)
        values = sorted({*grid, sub.gamma})
        for i, g in enumerate(values):
            pc = c.with_parameters({f"gamma_{s}": g}, f"gamma_{s} = {g:.4g}")
            plan_.append(Point(f"gamma_{s}", g, g == sub.gamma, rho_of(sub, g),
                               sub.gamma_max if sub.gamma_max is not None else math.inf,
                               Job(pc, runs, out / f"gamma_{s}" / f"point-{i:02d}")))
    for i, q in enumerate(sorted({*q_scales, 1.0}) if q_scales else []):
        d = scaled_design(c.airframe, q)[1]
        gam = tuple(d.subsystem(s).gamma for s in SUBSYSTEM_NAMES)
        lim = tuple(d.subsystem(s).gamma_limit for s in SUBSYSTEM_NAMES)
        pc = dataclasses.replace(c, q_scale=q, gamma_design=gam, gamma_limit=lim, name=f"{c.name} [Q x {q:g}]",
                                 overrides={**c.overrides, "q_scale": q})
        rho = max(s.rho_robust for s in d.subsystems)
        plan_.append(Point("q_scale", q, q == 1.0, rho, math.nan, Job(pc, runs, out / "q_scale" / f"point-{i:02d}")))
    return plan_


COLUMNS = ("value", "gamma/gamma_max", "rho", "success", "rms_xy p50", "rms_xy p90", "rms_z p50", "tilt p50",
           "sat %", "thrust noise", "tau_x noise", "tau_y noise", "tau_z noise")
"""The study table: tracking errors in m (medians and 90th percentiles over the runs), tilt in
deg, saturation as mean % of periods, effort noise as the median std in N and N m."""


def summarise(p: Point) -> dict:
    t = results(p.job)

    def col(n):
        return np.asarray(t.column(n).to_numpy(zero_copy_only=False), dtype=float)

    r = success_rate(int(col("success").sum()), t.num_rows)
    noise = {n: float(np.median(col(n))) for n in ("thrust_noise", "tau_x_noise", "tau_y_noise", "tau_z_noise")}
    return {"value": p.value, "gamma/gamma_max": p.value / p.gamma_max if p.sweep != "q_scale" else math.nan,
            "rho": p.rho, "success": r.rate, "rms_xy p50": float(np.median(col("rms_xy"))),
            "rms_xy p90": float(np.percentile(col("rms_xy"), 90)), "rms_z p50": float(np.median(col("rms_z"))),
            "tilt p50": float(np.median(col("tilt_deg"))), "sat %": 100 * float(np.mean(col("saturated"))),
            "thrust noise": noise["thrust_noise"], "tau_x noise": noise["tau_x_noise"],
            "tau_y noise": noise["tau_y_noise"], "tau_z noise": noise["tau_z_noise"]}


def format_table(sweep: str, rows: list[dict], design_flags: list[bool]) -> list[str]:
    head = "| " + " | ".join((sweep, *COLUMNS[1:])) + " |"
    lines = [head, "|" + "---|" * len(COLUMNS)]
    for row, mark in zip(rows, design_flags, strict=True):
        cells = [f"{row['value']:.4g}" + (" (design)" if mark else "")]
        for k in COLUMNS[1:]:
            v = row[k]
            cells.append("-" if isinstance(v, float) and math.isnan(v) else
                         f"{100 * v:.0f} %" if k == "success" else f"{v:.3g}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def run_study(c: Campaign, subs, points, q_scales, runs, out: Path, client, progress=True) -> Path:
    if not c.effort_noise:
        c = dataclasses.replace(c, effort_noise=True)
    pts = plan(c, subs, points, q_scales, runs, out)
    execute([p.job for p in pts], client, progress=progress)
    for p in pts:
        write_results(p.job)
    sweeps = list(dict.fromkeys(p.sweep for p in pts))
    lines = [f"# Study {c.name}: {runs} runs per point, seed {c.seed}", "",
             f"Each point flies runs 0..{runs - 1} of `{c.path}` (base scenario `{c.scenario.name}`, "
             f"{c.scenario.duration:g} s, metrics after {c.scenario.settle_time:g} s) with the swept value fixed "
             "and every other subsystem at its design gamma. Errors in m (median, 90th percentile over the runs), "
             "tilt in deg, saturation in % of controller periods; effort noise: median std of the thrust (N) and "
             "torques (N m) that the sensor noise alone causes (each run minus its noise-free twin). rho: "
             "spectral radius of A + B(K - gamma L) of the swept subsystem (for Q scale: the largest over "
             "the subsystems).", ""]
    plt = _plt()
    for sw in sweeps:
        sp = [p for p in pts if p.sweep == sw]
        rows = [summarise(p) for p in sp]
        lines += [f"## {sw}", "", *format_table(sw, rows, [p.design for p in sp]), ""]
        if plt is not None:
            fig = _figure(plt, c, sw, sp, rows, out)
            lines += [f"![{sw}]({fig.relative_to(out)})", ""]
    report = out / "study.md"
    report.write_text("\n".join(lines) + "\n")
    return report


def _figure(plt, c, sw, sp, rows, out: Path) -> Path:
    x = np.array([r["value"] for r in rows])
    design = next(p.value for p in sp if p.design)
    fig, ax = plt.subplots(2, 3, figsize=(13, 7))
    panels = [(ax[0, 0], ("rms_xy p50", "rms_xy p90"), "horizontal RMS error [m]"),
              (ax[0, 1], ("rms_z p50",), "vertical RMS error [m]"),
              (ax[0, 2], ("tilt p50",), "max tilt, median [deg]"),
              (ax[1, 0], ("sat %",), "saturated periods [%]"),
              (ax[1, 1], ("rho",), "spectral radius"),
              (ax[1, 2], ("thrust noise", "tau_x noise", "tau_y noise", "tau_z noise"), "effort noise std [N, N m]")]
    for a, keys, label in panels:
        for k in keys:
            a.plot(x, [r[k] for r in rows], "o-", ms=3, label=k)
        a.axvline(design, color="k", ls="--", lw=0.8, label="design")
        a.set_xlabel(sw)
        a.set_ylabel(label)
        if len(keys) > 1:
            a.legend(fontsize=7)
    ax[1, 2].set_yscale("log")
    fig.suptitle(f"{c.name}: trade-off against {sw} (design value dashed)")
    fig.tight_layout()
    path = out / f"study-{sw}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
