"""A campaign's report: OUT/report.md (Markdown; opens in a browser or any viewer, no server)
with figures in OUT/figures/*.png.

Success rate with its 95 % Clopper-Pearson ("exact") and Wilson score intervals (scipy's
binomtest), percentiles of the errors, the worst runs with the command that re-flies each,
and figures: error against a chosen parameter (default: the mean wind), the success envelope
over two parameters, histograms.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
from scipy.stats import binomtest

from hexagen.verify.campaign.montecarlo import NOISE_SHARE_MARGIN, refly_command

PERCENTILES = (50, 90, 95, 99)
WORST = 10
CONFIDENCE = 0.95


@dataclass(frozen=True)
class Rate:
    successes: int
    n: int
    exact: tuple[float, float]  # Clopper-Pearson
    wilson: tuple[float, float]

    @property
    def rate(self) -> float:
        return self.successes / self.n if self.n else float("nan")


def success_rate(successes: int, n: int, confidence: float = CONFIDENCE) -> Rate:
    t = binomtest(successes, n)
    cp = t.proportion_ci(confidence, method="exact")
    w = t.proportion_ci(confidence, method="wilson")
    return Rate(successes, n, (float(cp.low), float(cp.high)), (float(w.low), float(w.high)))


METRICS = (("rms_xy", "horizontal RMS error", "m"), ("rms_z", "vertical RMS error", "m"),
           ("tilt_deg", "max tilt", "deg"), ("saturated", "saturated fraction", ""),
           ("thrust_std", "thrust std after settle", "N"))
FAILURE_METRICS = (("max_xy", "largest horizontal error", "m"), ("touchdown_speed", "touchdown speed", "m/s"))
"""Rotor-failure campaigns' further metrics (the rotor-loss scenarios' rules)."""


def _plt():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # optional extra: the report is written without figures
        return None
    return plt


def _col(table: pa.Table, name: str) -> np.ndarray:
    return np.asarray(table.column(name).to_numpy(zero_copy_only=False))


def write_report(job, table: pa.Table) -> Path:
    c = job.campaign
    out = job.out
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    ok = _col(table, "success").astype(bool)
    r = success_rate(int(ok.sum()), len(ok))
    lines = [f"# Campaign {c.name}: {r.n} flights, seed {c.seed}", "",
             f"{c.description}", "",
             f"Campaign file `{c.path}` (sha256 {c.sha256[:16]}), base scenario `{c.scenario.name}` on "
             f"`{Path(c.airframe.path).name}`, {c.scenario.duration:g} s per flight, "
             f"metrics after {c.scenario.settle_time:g} s.",
             "", "## Success", "",
             f"A flight succeeds when it stays bounded and rms_xy < {c.success['rms_xy']:g} m, "
             f"rms_z < {c.success['rms_z']:g} m, max tilt < {c.success['tilt_deg']:g} deg"
             + (f", the largest horizontal error after settling <= {c.success['max_xy']:g} m"
                if "max_xy" in c.success else "")
             + (f", touchdown at <= {c.success['touchdown_speed']:g} m/s" if "touchdown_speed" in c.success else "")
             + (f". The sensor noise is the airframe's [noise] (Gauss-Markov, EKF2's): the rms limits judge the "
                "wind's share of the error (the run's noise-free twin), and the noise's share (the run's error minus "
                f"the twin's) must stay within {NOISE_SHARE_MARGIN:g} x the design's prediction at the run's "
                "noise_scale "
                f"({100 * c.noise_error[0]:.1f} cm horizontally, {100 * c.noise_error[1]:.1f} cm vertically at 1)."
                if c.noise_model == "airframe" else "."), "",
             f"**Success rate {100 * r.rate:.2f} %** ({r.successes} of {r.n}); 95 % interval "
             f"{100 * r.exact[0]:.2f}-{100 * r.exact[1]:.2f} % (Clopper-Pearson), "
             f"{100 * r.wilson[0]:.2f}-{100 * r.wilson[1]:.2f} % (Wilson). "
             f"Diverged: {int(_col(table, 'diverged').sum())}.", "",
             "## Parameters", "", "| parameter | distribution |", "|---|---|"]
    lines += [f"| {k} | {d.describe()} |" for k, d in c.parameters.items()]
    lines += ["", "## Percentiles", "",
              "| metric | " + " | ".join(f"p{p}" for p in PERCENTILES) + " | max |",
              "|---|" + "---|" * (len(PERCENTILES) + 1)]
    for name, label, unit in METRICS + (FAILURE_METRICS if c.scenario.rotor_failure else ()):
        v = _col(table, name)
        q = np.nanpercentile(v, PERCENTILES) if len(v) else [np.nan] * len(PERCENTILES)
        lines.append(f"| {label} [{unit}] | " + " | ".join(f"{x:.4g}" for x in q) + f" | {np.nanmax(v):.4g} |")
    order = sorted(range(len(ok)), key=lambda i: (bool(ok[i]), -_col(table, "rms_xy")[i]))[:WORST]
    runs = _col(table, "run")
    lines += ["", f"## Worst {len(order)} runs", "", "failures first, then by horizontal RMS error", "",
              "| run | rms_xy [m] | rms_z [m] | tilt [deg] | verdict | re-fly |", "|---|---|---|---|---|---|"]
    fail = table.column("failure").to_pylist()
    for i in order:
        lines.append(f"| {runs[i]} | {_col(table, 'rms_xy')[i]:.4f} | {_col(table, 'rms_z')[i]:.4f} | "
                     f"{_col(table, 'tilt_deg')[i]:.2f} | {fail[i] or 'success'} | "
                     f"`{refly_command(c, int(runs[i]))}` |")
    plt = _plt()
    if plt is None:
        lines += ["", "(figures need matplotlib: pip install 'hexagen[plot]')"]
    else:
        lines += ["", "## Figures", ""]
        for title, path in _figures(plt, c, table, ok, figs):
            lines += [f"![{title}](figures/{path.name})", ""]
    path = out / "report.md"
    tmp = path.with_suffix(".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
    return path


def _numeric(c) -> list[str]:
    return [k for k, d in c.parameters.items() if d.kind != "constant"]


def _figures(plt, c, table, ok, figs: Path):
    out = []
    varied = _numeric(c)
    versus = c.versus or ("wind_mean" if "wind_mean" in varied else (varied[0] if varied else None))
    if versus:
        x = _col(table, versus)
        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        for a, m, lab in ((ax[0], "rms_xy", "horizontal RMS error [m]"), (ax[1], "rms_z", "vertical RMS error [m]")):
            y = _col(table, m)
            a.scatter(x[ok], y[ok], s=6, label="success", color="tab:blue")
            a.scatter(x[~ok], y[~ok], s=10, label="failure", color="tab:red", marker="x")
            a.axhline(c.success[m], color="k", lw=0.8, ls="--", label="success bound")
            a.set_xlabel(versus)
            a.set_ylabel(lab)
        ax[0].legend(loc="best", fontsize=8)
        fig.suptitle(f"{c.name}: error vs {versus}")
        fig.tight_layout()
        out.append((f"error vs {versus}", _save(plt, fig, figs / f"error-vs-{versus}.png")))
    env = c.envelope or (tuple(varied[:2]) if len(varied) >= 2 else None)
    if env:
        x, y = _col(table, env[0]), _col(table, env[1])
        fig, ax = plt.subplots(figsize=(6, 5))
        nb = max(3, min(12, int(np.sqrt(len(ok) / 8))))
        xe, ye = np.linspace(x.min(), x.max(), nb + 1), np.linspace(y.min(), y.max(), nb + 1)
        tot, _, _ = np.histogram2d(x, y, [xe, ye])
        win, _, _ = np.histogram2d(x[ok], y[ok], [xe, ye])
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(tot > 0, win / tot, np.nan)
        im = ax.pcolormesh(xe, ye, frac.T, cmap="RdYlGn", vmin=0, vmax=1, shading="flat")
        fig.colorbar(im, ax=ax, label="success rate")
        ax.scatter(x[~ok], y[~ok], s=8, color="k", marker="x", label="failed runs")
        ax.set_xlabel(env[0])
        ax.set_ylabel(env[1])
        ax.legend(loc="best", fontsize=8)
        ax.set_title(f"{c.name}: success envelope")
        fig.tight_layout()
        out.append(("success envelope", _save(plt, fig, figs / f"envelope-{env[0]}-{env[1]}.png")))
    fig, ax = plt.subplots(1, 4, figsize=(14, 3.5))
    for a, (m, label, unit) in zip(ax, METRICS[:3] + METRICS[4:], strict=True):
        v = _col(table, m)
        a.hist(v[np.isfinite(v)], bins=40, color="tab:blue")
        if m in c.success:
            a.axvline(c.success[m], color="k", ls="--", lw=0.8)
        a.set_xlabel(f"{label} [{unit}]")
    ax[0].set_ylabel("flights")
    fig.suptitle(f"{c.name}: distributions over {len(ok)} flights")
    fig.tight_layout()
    out.append(("histograms", _save(plt, fig, figs / "histograms.png")))
    return out


def _save(plt, fig, path: Path) -> Path:
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
