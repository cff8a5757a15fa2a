"""The estimate's noise as PX4's estimator makes it, measured from SIH ULogs (`hexagen px4 noise`).

SIH logs its ground truth beside EKF2's estimate (`vehicle_local_position_groundtruth`,
`vehicle_attitude_groundtruth`, `vehicle_angular_velocity_groundtruth`). The error of each of the
paper's twelve states (estimate minus truth, both resampled at the controller's 100 Hz, in flight:
more than 1 m up, from 5 s after take-off) is summarised as a first-order Gauss-Markov process:
its standard deviation about its mean over the flight (the mean, a bias, is no noise: it moves
the vehicle, it does not shake it) and its correlation time, where its autocorrelation first
falls below 1/e (below two samples: white, 0). Pooled over several boots: σ from the mean
variance, τ the median. Printed as the airframe's [noise] table (docs/airframes.md).

Axes as the laws see them: x, y, z of position and velocity in the heading frame (forward, left,
up: the x-θ and y-φ laws act on the heading-frame errors), roll, pitch, yaw the body's.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hexagen.model.airframe import NOISE_KEYS
from hexagen.verify.px4.sitl import PX4Error, ulog_topic

DT = 0.01
VAR_ORDER = 2
"""Lags of the vector autoregressive model of the estimate's error (`var_fit`). One lag cannot hold
an error whose position moves with its velocity and its tilt with both, which EKF2's errors do, and
in the SIH logs tried it predicted the thrust σ lowest; three or five lags came no nearer the effort
measured than two (docs/px4.md, "The estimate's noise, correlated")."""
VAR_MIN_SAMPLES = 500
AIRBORNE_M = 1.0
SETTLE_S = 5.0
KIND_NAMES = {"position": ("x", "y", "z"), "velocity": ("vx", "vy", "vz"), "angle": ("roll", "pitch", "yaw"),
              "rate": ("roll_rate", "pitch_rate", "yaw_rate")}
"""The error series' names (STATES) of each [noise] kind, per axis."""
STATES = ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "roll_rate", "pitch_rate", "yaw_rate")


def errors(ulog: Path, window: tuple[int, int] | None = None) -> dict[str, np.ndarray]:
    """Per state the estimate's error series (100 Hz, in flight) of one SIH ULog; `window` (us, PX4's
    clock): that part of the flight alone."""
    from pyulog import ULog
    from scipy.spatial.transform import Rotation

    u = ULog(str(ulog))

    def topic(name):
        return ulog_topic(u, name, ulog, "(a SIH log has its ground truth)")

    lp, lpg = topic("vehicle_local_position"), topic("vehicle_local_position_groundtruth")
    at, atg = topic("vehicle_attitude"), topic("vehicle_attitude_groundtruth")
    av, avg = topic("vehicle_angular_velocity"), topic("vehicle_angular_velocity_groundtruth")
    topics = (lp, lpg, at, atg, av, avg)
    t0, t1 = max(d["timestamp"][0] for d in topics), min(d["timestamp"][-1] for d in topics)
    t = np.arange(t0, t1, DT * 1e6)
    airborne = -np.interp(t, lpg["timestamp"], lpg["z"]) > AIRBORNE_M
    if not airborne.any():
        raise PX4Error(f"{ulog}: the vehicle never flew above {AIRBORNE_M} m")
    t = t[airborne & (t > t[airborne][0] + SETTLE_S * 1e6)]
    if window is not None:
        t = t[(t >= window[0]) & (t <= window[1])]
        if t.size < 2 * VAR_MIN_SAMPLES:
            raise PX4Error(f"{ulog}: {t.size} samples in flight in the window {window} us")

    def at_t(d, k):
        return np.interp(t, d["timestamp"], d[k])

    def euler(d):  # yaw, pitch, roll (ZYX) of the FRD body in NED
        return Rotation.from_quat(np.stack([at_t(d, f"q[{k}]") for k in (1, 2, 3, 0)], axis=1)).as_euler("ZYX")

    truth = euler(atg)
    # horizontal errors in the heading frame the x-θ and y-φ laws act in: forward (north at a
    # NED yaw of 0), left; NED's north-east rotated by the true heading
    c, s = np.cos(truth[:, 0]), np.sin(truth[:, 0])
    out = {}
    for pre in ("", "v"):
        dn = at_t(lp, pre + "x") - at_t(lpg, pre + "x")
        de_ = at_t(lp, pre + "y") - at_t(lpg, pre + "y")
        out[pre + "x"] = c * dn + s * de_  # forward
        out[pre + "y"] = -(-s * dn + c * de_)  # left (FRD's right, reversed)
        out[pre + "z"] = -(at_t(lp, pre + "z") - at_t(lpg, pre + "z"))  # up
    de = np.angle(np.exp(1j * (euler(at) - truth)))
    out["yaw"], out["pitch"], out["roll"] = de[:, 0], de[:, 1], de[:, 2]
    for name, k in (("roll_rate", 0), ("pitch_rate", 1), ("yaw_rate", 2)):
        out[name] = at_t(av, f"xyz[{k}]") - at_t(avg, f"xyz[{k}]")
    return {k: out[k] for k in STATES}


def gauss_markov_fit(e: np.ndarray) -> tuple[float, float]:
    """(σ about the mean, τ where the autocorrelation first drops below 1/e; 0 below two samples)."""
    v = e - e.mean()
    n = v.size
    spec = np.fft.rfft(v, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec), 2 * n)[:n] / float(v @ v)
    below = np.flatnonzero(acf < math.exp(-1.0))
    lag = int(below[0]) if below.size else n
    return float(v.std()), (lag * DT if lag >= 2 else 0.0)


def measure(ulogs: list[Path]) -> dict[str, list[float]]:
    """The [noise] table (NOISE_KEYS -> three values) pooled over `ulogs`."""
    fits = {s: [] for s in STATES}
    for path in ulogs:
        for s, e in errors(path).items():
            fits[s].append(gauss_markov_fit(e))
    pooled = {s: (math.sqrt(float(np.mean([f[0] ** 2 for f in v]))), float(np.median([f[1] for f in v])))
              for s, v in fits.items()}
    table = {}
    for kind, names in KIND_NAMES.items():
        table[f"{kind}_std"] = [pooled[n][0] for n in names]
        table[f"{kind}_tau"] = [pooled[n][1] for n in names]
    assert set(table) == set(NOISE_KEYS)
    return table


def _g(x: float) -> str:
    return repr(float(f"{x:.2g}"))


def format_table(table: dict, sources: list[Path]) -> str:
    """The airframe's [noise] table, two significant digits."""
    units = {"position": "m", "velocity": "m/s", "angle": "rad", "rate": "rad/s"}
    lines = [f"[noise]  # `hexagen px4 noise` over {len(sources)} SIH boot(s): {', '.join(p.name for p in sources)}"]
    for key in NOISE_KEYS:
        kind, what = key.rsplit("_", 1)
        axes = "forward left up" if kind in ("position", "velocity") else "roll pitch yaw"
        unit = units[kind] if what == "std" else "s"
        lines.append(f"{key:<13}= [{', '.join(_g(v) for v in table[key])}]  # {unit}, {axes}")
    return "\n".join(lines)


def state_name(state: int) -> str:
    """The error series' name (STATES) of the paper's state `state` (0..11)."""
    from hexagen.model.airframe import NOISE_SLOTS

    kind, axis = NOISE_SLOTS[state]
    return KIND_NAMES[kind][axis]


def var_fit(series: list[np.ndarray], order: int = VAR_ORDER) -> tuple[list[np.ndarray], np.ndarray]:
    """(lags, drive) of ν⁺ = Σₗ lags[l] ν₋ₗ + w, cov w = drive, least squares over every boot's
    series (each (T, n), its mean removed: a bias is no noise), the lags within each boot only."""
    X, Y = [], []
    for M in series:
        M = np.asarray(M, dtype=float)
        M = M - M.mean(axis=0)
        T = M.shape[0]
        if T < VAR_MIN_SAMPLES:
            raise PX4Error(f"var_fit: {T} samples in a series, at least {VAR_MIN_SAMPLES} needed")
        X.append(np.hstack([M[order - 1 - k:T - 1 - k] for k in range(order)]))
        Y.append(M[order:])
    X, Y = np.vstack(X), np.vstack(Y)
    coef = np.linalg.lstsq(X, Y, rcond=None)[0].T  # n x (n order)
    resid = Y - X @ coef.T
    n = Y.shape[1]
    drive = resid.T @ resid / (resid.shape[0] - n * order)
    return [coef[:, k * n:(k + 1) * n] for k in range(order)], 0.5 * (drive + drive.T)


def var_prediction(af, design, error_sets: list[dict], order: int = VAR_ORDER) -> dict:
    """The wrench's σ (design.json's noise_prediction["wrench"] layout) with the estimate's noise per
    subsystem the VAR model `var_fit` of the error series `error_sets` (one `errors` dict per boot or
    window), flown through each subsystem's loop as the design predicts it (`noise.var_sigma`)."""
    from hexagen.codegen import noise as N

    torque = [0.0, 0.0, 0.0]
    thrust = 0.0
    for sub in design.subsystems:
        names = [state_name(i) for i in sub.states]
        lags, drive = var_fit([np.column_stack([e[k] for k in names]) for e in error_sets], order)
        sigma = N.effort(af, sub.name, N.var_sigma(af, sub, design.A_continuous, design.B_continuous, lags, drive))
        if sub.name == "z":
            thrust = sigma
        else:
            torque[N.TORQUE_OF[sub.name]] = sigma
    return {"thrust_std_n": thrust, "torque_std_nm": torque}


def format_prediction(independent: dict, var: dict, order: int = VAR_ORDER) -> str:
    """The wrench's σ predicted from the airframe's [noise] table (each state's error independent) and
    from the errors' VAR model, side by side."""
    rows = [("thrust (N)", independent["thrust_std_n"], var["thrust_std_n"])]
    rows += [(f"torque {a} (N m)", independent["torque_std_nm"][i], var["torque_std_nm"][i])
             for i, a in enumerate("xyz")]
    lines = [f"{'predicted σ':<16} {'[noise] table':>14} {f'VAR({order}) of the logs':>20}"]
    lines += [f"{name:<16} {a:>14.4g} {b:>20.4g}" for name, a, b in rows]
    return "\n".join(lines)


VAR_WITHIN = 0.25
"""How near the effort a hover's own estimate errors predict (`var_prediction` of that window) must be
to what the law made of them, on every axis: measured in two SIH boots of s550-tuned at 0.90-0.96 x
on all four (the [noise] table's independent prediction 0.89-1.58 x), so 25 % leaves the
boot-to-boot spread room; and on roll and pitch it must be nearer than the table's."""


def effort_explained(var: dict, table: dict, thrust: float, torque: list[float]) -> list[str]:
    """Why the correlated model `var` does not explain the measured effort (thrust, torque: σ in N and
    N m over the window it was fitted on), against the [noise] table's prediction `table` (empty: it
    does)."""
    out = []
    axes = [("thrust", var["thrust_std_n"], table["thrust_std_n"], thrust)]
    axes += [(f"torque {a}", var["torque_std_nm"][i], table["torque_std_nm"][i], torque[i])
             for i, a in enumerate("xyz")]
    for name, v, t, m in axes:
        if not abs(v / m - 1.0) <= VAR_WITHIN:
            out.append(f"{name}: the correlated model predicts {v:.4g}, measured {m:.4g} (within {VAR_WITHIN:.0%})")
        if name in ("torque x", "torque y") and not abs(v - m) < abs(t - m):
            out.append(f"{name}: the correlated model ({v:.4g}) no nearer the measured {m:.4g} "
                       f"than the table ({t:.4g})")
    return out
