"""What each single-rotor failure leaves: the attainable wrench, the hover margin, the axes kept.

With rotor i dead (no thrust) the five others, each within [thrust_min, thrust_max], reach the set
Ω = {M f : f_i = 0, f_j in the box} of wrenches [T, τx, τy, τz] (M the allocation matrix): a
zonotope, c + Σ_j [-1, 1] g_j with c = M (f_min + f_max) / 2 and g_j = M_j (f_max - f_min) / 2
over the live rotors. Whether the vehicle can still be held at hover, G = (m g, 0, 0, 0), is the
question of Du, Quan and Cai ("Controllability analysis and degraded control for a class of
hexacopters subject to rotor failures", arXiv:1307.0276): their available control authority index
(ACAI) is the distance from G to the boundary of Ω, positive when G is inside. Inside, every
direction of the wrench can be produced around hover; zero or below, some cannot, and the four
axes are not all controllable. The same with yaw released (Ω and G projected onto T, τx, τy)
says whether the vehicle can still hold its position and attitude if it lets its heading go,
their degraded mode. Their finding, which the tests check: the alternating-spin hexacopter
(PNPNPN) has ACAI 0 after any one failure but can hover with yaw released; other spin patterns
keep all four axes after some failures.

The distance is computed from the zonotope's facets (each normal orthogonal to n - 1 of its
generators, Du et al.'s algorithm), in exact rational arithmetic from the float64 allocation
matrix, with one square root per facet in mpmath at 40 digits and a single rounding to float64,
so that design.json is the same on every machine (docs/design.md, reproducible numbers). The
units are the wrench's own (N and N m together, as Du et al.'s): the sign decides, the size
compares failures of one airframe.
"""

from __future__ import annotations

import copy
from fractions import Fraction
from itertools import combinations

import mpmath
import numpy as np

from hexagen.codegen import exact

_DIGITS = 40


def _det(rows: list[list[Fraction]]) -> Fraction:
    """Determinant, exactly: (-1)^n times the constant term of det(zI - M) (exact.charpoly)."""
    return (-1) ** len(rows) * exact.charpoly(rows)[0]


def _normal(vectors: list[list[Fraction]]) -> list[Fraction]:
    """The vector orthogonal to n - 1 vectors of R^n (the generalised cross product: cofactors);
    zero when they are dependent."""
    n = len(vectors[0])
    return [(-1) ** k * _det([[v[j] for j in range(n) if j != k] for v in vectors]) for k in range(n)]


def _rank(vectors: list[list[Fraction]]) -> int:
    a = [v[:] for v in vectors]
    rank, cols = 0, len(a[0]) if a else 0
    for c in range(cols):
        p = next((i for i in range(rank, len(a)) if a[i][c] != 0), None)
        if p is None:
            continue
        a[rank], a[p] = a[p], a[rank]
        for i in range(len(a)):
            if i != rank and a[i][c] != 0:
                f = a[i][c] / a[rank][c]
                a[i] = [x - f * y for x, y in zip(a[i], a[rank], strict=True)]
        rank += 1
    return rank


def _dot(a, b) -> Fraction:
    return sum((x * y for x, y in zip(a, b, strict=True)), Fraction(0))


def acai(center, generators, point) -> tuple[float, list[float]]:
    """Signed distance from `point` to the boundary of the zonotope center + Σ [-1, 1] g (positive
    inside), and the unit normal of the nearest facet; 0 (and no normal) when the generators do not
    span the space (the set is flat: no interior). Inputs are float64 sequences, taken exactly."""
    c = [Fraction(x) for x in center]
    g = [[Fraction(x) for x in v] for v in generators]
    p = [Fraction(x) for x in point]
    n = len(c)
    if _rank(g) < n:
        return 0.0, []
    d = [pi - ci for pi, ci in zip(p, c, strict=True)]
    best, normal = None, None
    with mpmath.workdps(_DIGITS):
        for subset in combinations(range(len(g)), n - 1):
            xi = _normal([g[j] for j in subset])
            norm2 = _dot(xi, xi)
            if norm2 == 0:
                continue
            num = sum((abs(_dot(xi, gj)) for gj in g), Fraction(0)) - abs(_dot(xi, d))
            scale = mpmath.sqrt(mpmath.mpf(norm2.numerator) / norm2.denominator)
            value = mpmath.mpf(num.numerator) / num.denominator / scale
            if best is None or value < best:
                sign = 1 if _dot(xi, d) >= 0 else -1  # towards the nearer facet of the pair
                best, normal = value, [float(sign * mpmath.mpf(x.numerator) / x.denominator / scale) for x in xi]
        return float(best), normal


def thrust_range_on_axis(center, generators, fixed) -> tuple[float, float] | None:
    """The interval of collective thrust T for which (T, *fixed) lies in the zonotope (first
    coordinate T), or None when no T does: each facet pair |ξ·(y - c)| <= Σ|ξ·g| bounds T."""
    c = [Fraction(x) for x in center]
    g = [[Fraction(x) for x in v] for v in generators]
    rest = [Fraction(x) for x in fixed]
    n = len(c)
    lo, hi = None, None
    if _rank(g) < n:
        raise ValueError("flat set: thrust range on the axis is not defined by facets")
    size = sum(float(_dot(v, v)) ** 0.5 for v in g)
    for subset in combinations(range(len(g)), n - 1):
        xi = _normal([g[j] for j in subset])
        if all(x == 0 for x in xi):
            continue
        r = sum((abs(_dot(xi, gj)) for gj in g), Fraction(0))
        off = sum((xi[k] * (rest[k - 1] - c[k]) for k in range(1, n)), Fraction(0))  # ξ·(y - c) less its T term
        norm = float(_dot(xi, xi)) ** 0.5
        # A facet the exact geometry makes parallel to the thrust axis (ξ_T = 0), or one that holds the
        # axis in its plane, is so only up to the float64 allocation's rounding (sin 60 deg): within
        # 1e-9 relative such a facet bounds nothing, where taken exactly it would cut the axis at a
        # spurious thrust.
        if abs(float(xi[0])) <= 1e-9 * norm:
            if (float(abs(off) - r)) / norm > 1e-9 * size:
                return None
            continue
        a, b = (-r - off) / xi[0], (r - off) / xi[0]
        a, b = min(a, b), max(a, b)
        lo = c[0] + a if lo is None else max(lo, c[0] + a)
        hi = c[0] + b if hi is None else min(hi, c[0] + b)
    if lo is None or lo > hi:
        return None
    return float(lo), float(hi)


def yaw_range_at_hover(center, generators, thrust) -> tuple[float, float] | None:
    """The interval of yaw torque reachable at collective thrust `thrust` with no roll or pitch
    torque (the 4-D zonotope cut along τz), or None."""
    # the same facet bounds with the last coordinate free: reorder so that τz comes first
    order = [3, 0, 1, 2]
    c = [center[k] for k in order]
    g = [[v[k] for k in order] for v in generators]
    return thrust_range_on_axis(c, g, [thrust, 0.0, 0.0])


def zonotope(M, thrust_min: float, thrust_max: float, dead: int | None, rows=(0, 1, 2, 3)):
    """Center and generators of the wrench set (`rows` of M) with rotor `dead` (0-based) giving no
    thrust and the others within [thrust_min, thrust_max]."""
    mid, half = (Fraction(thrust_min) + Fraction(thrust_max)) / 2, (Fraction(thrust_max) - Fraction(thrust_min)) / 2
    live = [j for j in range(len(M[0])) if j != dead]
    center = [float(sum((Fraction(M[r][j]) * mid for j in live), Fraction(0))) for r in rows]
    gens = [[float(Fraction(M[r][j]) * half) for r in rows] for j in live]
    return center, gens


def analyse(M, thrust_min: float, thrust_max: float, weight_n: float, channels: list[int]) -> dict:
    """design.json's `rotor_failures`: the nominal airframe and each single-rotor failure. A pure
    function of its arguments' values, in exact arithmetic: remembered per process (a fresh copy
    each call), since every design of one airframe asks it again (`hexagen tune` builds a dozen)."""
    key = (tuple(tuple(float(x) for x in row) for row in M), float(thrust_min), float(thrust_max),
           float(weight_n), tuple(channels))
    if key not in _ANALYSED:
        _ANALYSED[key] = _analyse(M, thrust_min, thrust_max, weight_n, channels)
    return copy.deepcopy(_ANALYSED[key])


_ANALYSED: dict = {}


def _analyse(M, thrust_min: float, thrust_max: float, weight_n: float, channels: list[int]) -> dict:

    def one(dead: int | None) -> dict:
        c4, g4 = zonotope(M, thrust_min, thrust_max, dead)
        c3, g3 = zonotope(M, thrust_min, thrust_max, dead, rows=(0, 1, 2))
        full, _ = acai(c4, g4, [weight_n, 0.0, 0.0, 0.0])
        yaw_free, _ = acai(c3, g3, [weight_n, 0.0, 0.0])
        level = thrust_range_on_axis(c3, g3, [0.0, 0.0])  # no roll or pitch torque, yaw free
        trimmed = thrust_range_on_axis(c4, g4, [0.0, 0.0, 0.0])  # no torque at all
        yaw = yaw_range_at_hover(c4, g4, weight_n) if level and level[1] >= weight_n else None
        scale = abs(weight_n)
        # an index within 1e-9 of the weight of zero is zero: the float64 allocation's rounding (an
        # irrational sin 60 deg) leaves ~1e-17 where the exact geometry has G on the boundary
        full = 0.0 if abs(full) <= 1e-9 * scale else full
        yaw_free = 0.0 if abs(yaw_free) <= 1e-9 * scale else yaw_free
        if yaw:
            yaw = tuple(0.0 if abs(v) <= 1e-9 * scale else v for v in yaw)
        keeps = ("all four axes" if full > 0 else
                 "thrust, roll and pitch (yaw released)" if yaw_free > 0 else
                 "cannot hover" if not level or level[1] < weight_n else "none around hover")
        out = {"rotor": None if dead is None else dead + 1, "channel": None if dead is None else channels[dead],
               "acai": full, "acai_yaw_released": yaw_free,
               "thrust_max_level_n": level[1] if level else 0.0,
               "thrust_max_trimmed_n": trimmed[1] if trimmed else 0.0,
               "hover_margin": (level[1] / weight_n) if level else 0.0,
               "yaw_torque_at_hover_nm": list(yaw) if yaw else None,
               "keeps": keeps}
        return out

    return {"nominal": one(None), "failures": [one(i) for i in range(len(M[0]))]}


def format_report(rf: dict) -> str:
    """`hexagen design`'s failure table."""
    lines = ["Rotor failures (one rotor without thrust; ACAI: Du, Quan and Cai's distance from hover to the "
             "boundary of the attainable wrench, N and N m; > 0 inside):",
             f"  {'rotor':<9} {'ACAI':>9} {'ACAI yaw released':>18} {'hover margin':>13} "
             f"{'yaw torque at hover (N m)':>26}  keeps"]
    for r in [rf["nominal"], *rf["failures"]]:
        name = "none" if r["rotor"] is None else f"{r['rotor']} (ch {r['channel']})"
        yaw = r["yaw_torque_at_hover_nm"]
        yaw_s = f"[{yaw[0]:+.3f}, {yaw[1]:+.3f}]" if yaw else "-"
        lines.append(f"  {name:<9} {r['acai']:>9.4g} {r['acai_yaw_released']:>18.4g} {r['hover_margin']:>12.2f}x "
                     f"{yaw_s:>26}  {r['keeps']}")
    return "\n".join(lines)


def lost_rotor_mixer(M, dead: int) -> tuple[list[list[float]], list[float], bool]:
    """The five-rotor mixer of rotor `dead` (0-based) lost, yaw given up first: rows [T, τx, τy] of
    the live rotors' allocation A₃ inverted (P₃ = A₃⁺, 5 x 3), and the yaw direction n, the yaw
    row m_ψ projected on the null space of A₃ and scaled to m_ψ · n = 1 (n moves yaw torque and
    nothing else). The mixer keeps thrust, roll and pitch exact with f = P₃ [T, τx, τy], then
    moves along n as far as the rotor limits let it toward the yaw torque asked for (the yaw the
    five rotors then make is a by-product of that thrust: Du et al.'s degraded mode, yaw
    released where it must be, held where it can be). Returned in all six rotors' rows (the dead
    rotor's zero) with whether P₃'s thrust column loads every live rotor (> 0), which the
    mixer's thrust interval needs; n is zero where the layout leaves yaw no null-space direction.
    Computed in extended precision (exact.pinv, exact.matmul), rounded once: the same numbers on
    every machine."""
    M = np.asarray(M, dtype=float)
    live = [j for j in range(M.shape[1]) if j != dead]
    A3 = M[:3][:, live]
    my = M[3, live]
    P3 = exact.pinv(A3)
    P3[np.abs(P3) < 1e-12 * np.abs(P3).max()] = 0.0  # round-off of the SVD, not geometry
    n = my - exact.matmul(P3, A3, my.reshape(-1, 1)).ravel()
    scale = exact.dot(my, n)
    if abs(scale) <= 1e-12 * exact.dot(my, my):
        n = np.zeros_like(n)
    else:
        n = n / scale
        n[np.abs(n) < 1e-12 * np.abs(n).max()] = 0.0
    pinv = np.zeros((M.shape[1], 3))
    yaw = np.zeros(M.shape[1])
    pinv[live] = P3
    yaw[live] = n
    return pinv.tolist(), yaw.tolist(), bool(np.all(P3[:, 0] > 1e-9))


# The loss detector (hexa_loss_detector_step): the law's own finding of a lost rotor, for a vehicle
# whose ESCs report nothing (PX4's failure_detector_status then says nothing: a motor failure is
# known to PX4 only from ESC telemetry). A rotor that stops leaves the torque it was making
# missing, M_i f_i in roll, pitch and yaw: the body's angular acceleration departs from what the
# commanded thrusts (through the motor lag) predict, along that rotor's own direction J^-1 M_i,
# which in a hexagon differs from every other rotor's by the arm angle (60 deg in roll and pitch).
# The residual is filtered, and a rotor is found lost when it explains the residual: at least
# DETECT_FRACTION_MIN of its modelled thrust missing, the residual within acos(DETECT_COS_MIN)
# of its direction (neighbours are 60 deg apart: 26 deg leaves them apart), for DETECT_PERIODS
# steps running, while it should be making at least DETECT_THRUST_FLOOR of its hover share (a
# rotor asked for little is not missed yet, and a rotor at idle cannot be told from a dead one).
DETECT_FILTER_S = 0.02
"""Time constant of the residual's first-order filter (s): the motor lag's order, so a stopped
rotor shows within two or three 10 ms steps while single-step noise of the differenced rates is
averaged over about four."""
DETECT_FRACTION_MIN = 0.5
"""The least share of a rotor's modelled thrust the residual must say is missing."""
DETECT_COS_MIN = 0.9
"""The least cosine between the residual and the rotor's loss direction (26 deg)."""
DETECT_PERIODS = 3
"""Steps in a row the same rotor must explain the residual."""
DETECT_THRUST_FLOOR = 0.25
"""The least modelled thrust, as a share of the hover thrust per rotor (m g / 6), for a rotor
to be judged."""
DETECT_TILT_MAX_DEG = 45.0
"""The largest tilt (deg) at which the residual is judged. The prediction is the design model's
rotational dynamics in Euler-angle rates, exact at hover and wrong by the Euler-rate map far from
it: flown without the shaper, a 15 m/s velocity step tips the law over, and past 50 deg of tilt
the residual pointed at a rotor that was turning (verify/flight/envelope.py's law-alone flights).
A rotor lost in hover or cruise is found in 40 ms, long before any tilt of this size."""
DETECT_MODEL_ERROR = 0.35
"""The share of the angular acceleration the design model may be wrong by, taken off the residual
before a rotor is judged: the body's angular acceleration is r = k_true / k times J / J_true of
the prediction, and over the campaigns' vehicles (inertia +-20 %, motor constant -10 .. +5 %,
verify/campaign/campaigns/circle-wind.toml) r spans 0.75 .. 1.31, so the residual |r - 1| of the
prediction is at most 0.35 of the smaller of the predicted and the measured acceleration (0.25 <=
0.35 x 0.75; 0.31 <= 0.35). Of the smaller: after a loss the prediction grows with what the law
asks of the dead rotor (in SIH the allowance on the prediction alone put off finding Motor 4 for
370 ms) and the measurement with the missing torque itself; without a loss they agree. Without
the allowance a large commanded torque on a vehicle heavier in inertia than modelled read as the
loss of the rotor asked for least (circle-gusts: 23 of 100 runs named a rotor in their first 0.25 s)."""
DETECT_TIMING_PERIODS = 3
"""Periods by which the prediction's timing may be off: a period of estimate delay (the
campaigns' delay draw) and a motor lag up to 50 ms where the model has 20 ms. The smaller of the
predicted and the measured acceleration's largest changes over that many periods is taken off the
residual too: a fast-changing torque command on a late estimate or a slow motor reads as a missing
torque while it changes (circle-gusts runs with one period of delay and 40-50 ms motors named a
rotor in their first 0.2 s). The smaller, for the same reason as DETECT_MODEL_ERROR's; it leaves
a step's change of the prediction uncovered for the one period the late measurement has not moved
yet, which the filter (a third of a step in one period) and DETECT_PERIODS in a row absorb: no
campaign run named a rotor (tests/test_scenarios.py)."""
DETECT_RATE_MAX_DEG_S = 220.0
"""The largest Euler-rate norm (deg/s) at which the residual is judged: PX4's own attitude
controller's rate limit (MC_ROLLRATE_MAX and MC_PITCHRATE_MAX default to 220 deg/s,
src/modules/mc_att_control/mc_att_control_params.c). Past it the vehicle is tumbling (the same
law-alone flight came back through 34 deg of tilt at 800 deg/s, and the residual named a rotor)."""


def detector(M, inertia, h: float, time_constant: float, hover_n: float) -> dict:
    """The detector's numbers for the Design: per rotor its loss direction J^-1 [τx, τy, τz]_i
    (rad/s^2 per newton), the motor lag over one period (decay exp(-h/τ) and the period's mean
    weight τ/h (1 - exp(-h/τ)): thrust averaged over the period = command + (state - command)
    mean), the design model's rate coupling ((Iy - Iz)/Ix, (Iz - Ix)/Iy, (Ix - Iy)/Iz: φ̈ gets
    the first times θ̇ ψ̇, and so on, model/design_model.py), the filter's gain 1 - exp(-h/τ_f), the
    cosine of the largest tilt and the largest rate judged, and the rule's thresholds. exp in mpmath, rounded
    once: the same on every machine."""
    M = np.asarray(M, dtype=float)
    with mpmath.workdps(_DIGITS):
        if time_constant > 0:
            decay = mpmath.exp(-mpmath.mpf(h) / mpmath.mpf(time_constant))
            mean = mpmath.mpf(time_constant) / mpmath.mpf(h) * (1 - decay)
        else:
            decay = mean = mpmath.mpf(0)
        gain = 1 - mpmath.exp(-mpmath.mpf(h) / mpmath.mpf(DETECT_FILTER_S))
        tilt_cos = mpmath.cos(mpmath.radians(mpmath.mpf(DETECT_TILT_MAX_DEG)))
        rate_max = mpmath.radians(mpmath.mpf(DETECT_RATE_MAX_DEG_S))
        decay, mean, gain, tilt_cos, rate_max = (float(v) for v in (decay, mean, gain, tilt_cos, rate_max))
    direction = [[float(M[1 + a, i]) / float(inertia[a]) for a in range(3)] for i in range(M.shape[1])]
    Ix, Iy, Iz = (float(v) for v in inertia)
    coupling = [(Iy - Iz) / Ix, (Iz - Ix) / Iy, (Ix - Iy) / Iz]
    return dict(loss_direction=direction, loss_coupling=coupling, loss_lag_decay=decay, loss_lag_mean=mean,
                loss_filter_gain=gain,
                loss_fraction_min=DETECT_FRACTION_MIN, loss_cos_min=DETECT_COS_MIN, loss_periods=DETECT_PERIODS,
                loss_tilt_cos_min=tilt_cos, loss_rate_max=rate_max, loss_model_error=DETECT_MODEL_ERROR,
                loss_timing_periods=DETECT_TIMING_PERIODS,
                loss_thrust_floor_n=DETECT_THRUST_FLOOR * hover_n / M.shape[1])
