"""`hexagen tune`: per subsystem the Q scale and γ with the least predicted tracking error inside a
noise budget (issue: control effort a real vehicle tolerates).

What it optimises, per subsystem (they are decoupled: the thrust noise is z's, each torque's one
attitude loop's): over Q scales (Q and the integral weight times c, R kept: a softer or stiffer LQR)
and γ in [0, GAMMA_MARGIN γ_max) of each, the loop as it flies (codegen/noise.py: the chain, the
motors' lag, zero-order hold) with the airframe's [noise] gives the σ of the wrench it drives; the
tracking error is the σ of the true tracked output (z, ψ, x, y) under that noise and, for x and y,
the wind-gusts scenario's gusts (Dryden u at its altitude and W20, as an acceleration: the body's
and the rotors' drag slope at its mean wind times the gust's σ over the mass, correlation time L_u/V).
It keeps the candidates whose flown loop is Schur and whose effort is inside the budget and picks
the least tracking error; the wind-gusts scenario itself is then flown with the result (`--check`).

The robustness margins kept: γ below GAMMA_MARGIN γ_max; Schur at every corner of the campaign's
uncertainty (`robust`); Theorem 1's admissible uncertainty no smaller than the airframe's own; and,
for x-theta and y-phi, the far step's peak tilt (`far_step_tilt`, at the campaign's corners) no
larger than the airframe's own. The position error limit is then the airframe's, or lower where the
far step's tilt on top of the tilt the wind-gusts scenario's mean wind needs would pass max_tilt_deg
(`position_limit`).

The budget: `thrust=0.63N,torque=0.42/0.22/0.0079` (N, N m per axis x/y/z; a single torque value
for all three). One the search cannot meet is one line, exit 2.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hexagen.codegen import noise as N
from hexagen.codegen.design import TILT_STATE, build_design
from hexagen.codegen.riccati import admissible_uncertainty, guarantee_range
from hexagen.model.airframe import Airframe, AirframeError

Q_SCALES = (0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0)
GAMMA_POINTS = 12
GAMMA_MARGIN = 0.9
"""γ stays below this fraction of each design's γ_max (the robustness margin kept)."""
DRIVES = {"z": "thrust", "phi": "torque x", "theta": "torque y", "psi": "torque z"}
ROBUST_LAGS = (0.01, 0.05)
"""s: the motor time constants a tuned loop must stay stable over (the circle-gusts campaign's range)."""
ROBUST_GAINS = (1 / 1.2, 1 / 0.8)
"""Input gain factors it must stay stable over: inertia ±20 % (the campaign's), 1/I on the attitude
loops; for z the thrust constant's -10..+5 % lies inside."""
ROBUST_RHO = 1.0
"""The loop must stay Schur (spectral radius below this) at every corner, with one period of delay or none."""
GUST_AXIS = {"theta": 0, "phi": 1}  # the drag area (body x, y) each horizontal loop's gust acts through


class TuneError(ValueError):
    """A budget or airframe the tuning cannot use, or a budget it cannot meet (one line)."""


def parse_budget(text: str) -> dict[str, float]:
    """'thrust=0.63N,torque=0.42/0.22/0.0079' -> {'thrust': 0.63, 'torque x': 0.42, ...}."""
    out = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, _, value = part.partition("=")
        key = key.strip()
        unit = {"thrust": "N", "torque": "Nm"}.get(key)
        if unit is None:
            raise TuneError(f"--budget: {part!r}: unknown key {key!r} (thrust=..N, torque=..Nm or x/y/z)")
        nums = value.replace(" ", "").removesuffix("Nm").removesuffix("N m").removesuffix("N").split("/")
        try:
            vals = [float(v) for v in nums]
        except ValueError:
            raise TuneError(f"--budget: {part!r}: not a number") from None
        if not all(v > 0 and math.isfinite(v) for v in vals):
            raise TuneError(f"--budget: {part!r}: must be > 0")
        if key == "thrust":
            if len(vals) != 1:
                raise TuneError(f"--budget: {part!r}: thrust takes one value")
            out["thrust"] = vals[0]
        else:
            if len(vals) not in (1, 3):
                raise TuneError(f"--budget: {part!r}: torque takes one value or three (x/y/z)")
            for ax, v in zip("xyz", vals * 3 if len(vals) == 1 else vals, strict=False):
                out[f"torque {ax}"] = v
    if not out:
        raise TuneError("--budget: empty (thrust=..N, torque=..Nm)")
    return out


def gust_disturbance(af: Airframe, name: str, scenario: str = "wind-gusts"):
    """(chain index, σ, τ) of the gust acceleration on a horizontal loop's velocity, else None."""
    if name not in GUST_AXIS:
        return None
    from hexagen.verify.flight.scenarios import load_scenarios
    from hexagen.verify.flight.wind import dryden_low_altitude

    sc = load_scenarios()[scenario]
    u_axis = dryden_low_altitude(sc.altitude, sc.turbulence_w20)[0]
    V = sc.wind_mean
    omega_hover = math.sqrt(af.mass * af.gravity / (6 * af.thrust_coefficient))
    slope = af.air_density * af.drag_area[GUST_AXIS[name]] * V + 6 * omega_hover * af.rotor_drag  # dF/dV, N s/m
    return 1, slope * u_axis.sigma / af.mass, u_axis.length / V


@dataclass(frozen=True)
class Candidate:
    q_scale: float
    gamma: float
    gamma_max: float | None
    effort: float  # σ of the wrench entry this subsystem drives (N or N m)
    tracking: float  # σ of the true tracked output (m or rad): noise, and gusts for x and y
    theorem1: float = 0.0  # Theorem 1's admissible uncertainty γ₁ at this γ (0: no guarantee)
    current: bool = False  # the airframe's own tuning
    gain: tuple = dataclasses.field(default=(), compare=False, repr=False)  # K - γL (with the integrator's)


def scaled(af: Airframe, q_scale: float) -> Airframe:
    """Every subsystem's Q (and integral weight) times q_scale, γ 0 (R kept)."""
    return dataclasses.replace(af, tunings={n: dataclasses.replace(t, Q=t.Q * q_scale, gamma=0.0,
                                                                 integral=t.integral * q_scale)
                                            for n, t in af.tunings.items()})


def robust(af: Airframe, sub, Ac, Bc, gain) -> bool:
    """Whether the flown loop with gain K - γL stays Schur (ρ < ROBUST_RHO) at every corner of the
    campaign's uncertainty: motor lag ROBUST_LAGS x input gain ROBUST_GAINS x no delay or one period
    of measurement delay (the estimate one period old). numpy's eigenvalues: a decision, not a
    published number (a candidate within 1e-12 of the bound is all it could flip)."""
    from hexagen.model.vocabulary import VIRTUAL_INPUTS

    idx = list(sub.states)
    n = len(idx)
    Ac, Bc = np.asarray(Ac, dtype=float), np.asarray(Bc, dtype=float)
    Acs, Bcs = Ac[np.ix_(idx, idx)], Bc[np.ix_(idx, [VIRTUAL_INPUTS.index(sub.input)])]
    G = np.asarray(gain, dtype=float)
    Gp = G[:n]
    k = G[n] if sub.integral else 0.0
    a_xi = np.asarray(sub.integral["update_state"]) if sub.integral else np.zeros(n)
    b_xi = float(sub.integral["update_input"]) if sub.integral else 0.0
    for lag in ROBUST_LAGS:
        for scale in ROBUST_GAINS:
            A, B, _ = N.flown_plant(Acs, Bcs * scale, af.h, lag)
            q = A.shape[0]
            for delay in (0, 1):
                # state [p (q); ξ (1); x_prev (n)]: the law acts on x (delay 0) or on last period's x
                M = np.zeros((q + 1 + n, q + 1 + n))
                sel = (slice(0, n) if delay == 0 else slice(q + 1, q + 1 + n))
                u = np.zeros(q + 1 + n)
                u[sel] = Gp
                u[q] = k
                M[:q, :] = np.outer(B, u)
                M[:q, :q] += A
                M[q, :] = b_xi * u
                M[q, sel] += a_xi
                M[q, q] += 1.0
                M[q + 1:, :n] = np.eye(n)  # x_prev <- x
                if not sub.integral:
                    M[q, :], M[:, q] = 0.0, 0.0
                if max(abs(np.linalg.eigvals(M))) >= ROBUST_RHO:
                    return False
    return True


LIMIT_STEP = 0.01
"""m: the position error limit tune writes is a multiple of this (rounded down)."""
FAR_STEP_SETTLE = 1e-3
"""`far_step_tilt` ends a step once every state is below this, in limits (the peak comes long before)."""


def far_step_tilt(af: Airframe, sub, Ac, Bc, gain) -> float:
    """rad of peak tilt per metre of position error limit of a far step, the worst over the corners
    of `robust` (motor lag ROBUST_LAGS x input gain ROBUST_GAINS x no delay or one period) and the
    design's step sizes (POSITION_STEP_RATIOS limits): the flown loop (codegen/noise.py: the chain,
    the motors' lag, zero-order hold) with the law seeing the position error limited to ±1 and its
    integrator held while the vehicle closes at least at the hold speed, as the C does
    (codegen/design.py `clipped_step`, which flies the design model alone). The loop is positively
    homogeneous in (state, limit), so the peak per metre is the peak at a limit of 1. The hold
    speed is this loop's own half cruise speed; the C holds both loops at the slower one's
    (`position_hold_speed`), which the search cannot know before both are chosen (for s550-integral
    the two differ by 0.4 %, and halving or doubling the hold speed moves the peak by < 0.02 deg/m).
    math.inf where a step does not settle (that point is not admissible)."""
    from hexagen.codegen.design import POSITION_HOLD_FRACTION, POSITION_STEP_RATIOS, TILT_STATE
    from hexagen.model.vocabulary import VIRTUAL_INPUTS

    idx = list(sub.states)
    n = len(idx)
    ang = sub.state_names.index(TILT_STATE[sub.name])
    Ac, Bc = np.asarray(Ac, dtype=float), np.asarray(Bc, dtype=float)
    Acs, Bcs = Ac[np.ix_(idx, idx)], Bc[np.ix_(idx, [VIRTUAL_INPUTS.index(sub.input)])]
    G = np.asarray(gain, dtype=float)
    Gp, k = G[:n], (G[n] if sub.integral else 0.0)
    a_xi = np.asarray(sub.integral["update_state"], dtype=float) if sub.integral else np.zeros(n)
    b_xi = float(sub.integral["update_input"]) if sub.integral else 0.0
    hold = POSITION_HOLD_FRACTION * abs(Gp[0] / Gp[1])  # of the cruise speed per metre (design.cruise_speed)
    # every corner and step flown at once, one row each; a row stops where its step settles
    As, Bs, delayed, ratios = [], [], [], []
    for lag in ROBUST_LAGS:
        for scale in ROBUST_GAINS:
            A, B, _ = N.flown_plant(Acs, Bcs * scale, af.h, lag)
            for delay in (0, 1):
                for ratio in POSITION_STEP_RATIOS:
                    As.append(A)
                    Bs.append(np.ravel(B))
                    delayed.append(bool(delay))
                    ratios.append(ratio)
    A, B, delayed = np.array(As), np.array(Bs), np.array(delayed)
    p = np.zeros(B.shape)
    p[:, 0] = ratios
    prev, xi, worst = p[:, :n].copy(), np.zeros(len(B)), np.zeros(len(B))
    active = np.ones(len(B), dtype=bool)
    for _ in range(100_000):
        e = np.where(delayed[:, None], prev, p[:, :n])
        limited = np.abs(e[:, 0]) > 1.0
        held = limited & (-np.sign(e[:, 0]) * e[:, 1] >= hold)
        e[:, 0] = np.clip(e[:, 0], -1.0, 1.0)
        u = e @ Gp + k * xi
        xi_next = np.where(held, xi, xi + e @ a_xi + b_xi * u)
        p_next = np.einsum("cij,cj->ci", A, p) + B * u[:, None]
        prev = np.where(active[:, None], p[:, :n], prev)
        p = np.where(active[:, None], p_next, p)
        xi = np.where(active, xi_next, xi)
        worst = np.where(active, np.maximum(worst, np.abs(p[:, ang])), worst)
        active &= ~(np.maximum(np.abs(p).max(axis=1), np.abs(xi)) < FAR_STEP_SETTLE)
        if not active.any():
            return float(worst.max())
    return math.inf


def wind_tilt_deg(af: Airframe, scenario: str = "wind-gusts") -> float:
    """deg of tilt that holding against the scenario's mean wind needs: the body's drag (the larger
    of the x and y areas) and the rotors' drag at that wind, against the weight."""
    from hexagen.verify.flight.scenarios import load_scenarios

    V = load_scenarios()[scenario].wind_mean
    omega_hover = math.sqrt(af.mass * af.gravity / (6 * af.thrust_coefficient))
    force = 0.5 * af.air_density * max(af.drag_area[:2]) * V * V + 6 * omega_hover * af.rotor_drag * V
    return math.degrees(math.atan2(force, af.mass * af.gravity))


@dataclass(frozen=True)
class Limit:
    """The position error limit tune writes, and why."""
    limit: float  # m
    own: float  # m, the airframe's
    tilt_deg_per_m: float  # the chosen loops' far step at the campaign's corners (`far_step_tilt`), the worse
    wind_tilt_deg: float  # `wind_tilt_deg`
    holding_tilt_deg: float  # at `limit`: the tilt the limited error alone holds (the worse loop)


def position_limit(af: Airframe, tilt_deg_per_m: float, holding_deg_per_m: float) -> Limit:
    """The airframe's position error limit, or the largest multiple of LIMIT_STEP below it at which
    the far step's peak tilt at the campaign's corners plus the tilt the wind-gusts scenario's mean
    wind needs stays below max_tilt_deg (they add where the step is taken into the wind). The
    limited error alone must still hold more tilt than that wind needs (else the integrators alone
    would answer the wind): a limit that cannot is one line. It applies to the airframe's own
    horizontal loops too (a budget on thrust alone still gets the limit its loops leave room for)."""
    wind = wind_tilt_deg(af)
    own = af.position_error_limit
    room = af.max_tilt_deg - wind
    if not room > 0:
        raise TuneError(f"{af.path}: controller.max_tilt_deg: {af.max_tilt_deg:g} deg leaves no room above the "
                        f"{wind:.1f} deg the wind-gusts wind needs")
    if tilt_deg_per_m * own < room:
        limit = own
    else:
        limit = math.floor(room / tilt_deg_per_m / LIMIT_STEP) * LIMIT_STEP
        if not tilt_deg_per_m * limit < room:  # the floor met the bound exactly: one step below it
            limit -= LIMIT_STEP
        limit = round(limit, 6)
    if not limit >= LIMIT_STEP:
        raise TuneError(f"{af.path}: controller.position_error_limit: no limit of {LIMIT_STEP:g} m or more keeps a "
                        f"far step ({tilt_deg_per_m:.1f} deg per m) and the wind-gusts wind ({wind:.1f} deg) below "
                        f"max_tilt_deg = {af.max_tilt_deg:g}")
    if not holding_deg_per_m * limit > wind:
        raise TuneError(f"{af.path}: controller.position_error_limit: at {limit:g} m (a far step tilting "
                        f"{tilt_deg_per_m * limit:.1f} deg at the campaign's corners, plus {wind:.1f} deg for the "
                        f"wind-gusts wind, below max_tilt_deg = {af.max_tilt_deg:g}) the limited error holds only "
                        f"{holding_deg_per_m * limit:.1f} deg of tilt, not more than that wind needs")
    return Limit(limit, own, tilt_deg_per_m, wind, holding_deg_per_m * limit)


def candidates(af: Airframe) -> dict[str, list[Candidate]]:
    """Per subsystem every (Q scale, γ) point whose flown loop is Schur, with its effort and tracking."""
    if af.noise is None:
        raise TuneError(f"{af.path}: noise: the airframe has no [noise] table to tune against")
    out = {n: [] for n in DRIVES}
    base = build_design(af)
    designs = [(1.0, base, True)]
    for c in Q_SCALES:
        try:
            designs.append((c, build_design(scaled(af, c)), False))
        except AirframeError:
            continue  # that scale has no admissible design (e.g. the position limit's far step)
    for c, d, current in designs:
        for sub in d.subsystems:
            gmax = sub.gamma_max
            top = GAMMA_MARGIN * (gmax if gmax is not None else 4 * max(sub.gamma, 1.0))
            grid = [top * i / GAMMA_POINTS for i in range(GAMMA_POINTS)]
            # and as finely where Theorem 1 guarantees something (its invariants do not depend on γ)
            t1 = (sub.theorem1["lambda_min_Q"], sub.theorem1["lambda_max_BPB"], sub.theorem1["norm_L"])
            g_t = guarantee_range(*t1)
            grid += [g_t * i / GAMMA_POINTS for i in range(1, GAMMA_POINTS) if g_t * i / GAMMA_POINTS < top]
            if current:
                grid = [sub.gamma]
            dist = gust_disturbance(af, sub.name)
            K, L = np.asarray(sub.K), np.asarray(sub.L)
            for g in grid:
                if not current and not robust(af, sub, d.A_continuous, d.B_continuous, K - g * L):
                    continue  # unstable somewhere in the campaign's uncertainty
                try:
                    u, err = N.subsystem_sigma(af, sub, d.A_continuous, d.B_continuous, K - g * L, dist)
                except ValueError:
                    continue  # the flown loop (lag, hold) is not Schur at this γ
                out[sub.name].append(Candidate(c, g, gmax, N.effort(af, sub.name, u), err[0],
                                               admissible_uncertainty(*t1, g), current, tuple((K - g * L).tolist())))
    return out


def front(cands: list[Candidate]) -> list[Candidate]:
    """The trade-off front: no other candidate has both less effort and less tracking error."""
    pts = sorted(cands, key=lambda k: (k.effort, k.tracking))
    out, best = [], math.inf
    for k in pts:
        if k.tracking < best:
            out.append(k)
            best = k.tracking
    return out


@dataclass
class Tuned:
    chosen: dict[str, Candidate]
    current: dict[str, Candidate]
    fronts: dict[str, list[Candidate]]
    candidates: dict[str, list[Candidate]]
    target: dict[str, float]  # the budget the choice was made inside (tightened where a flight overshot)
    tilt: dict[str, dict]  # x-theta, y-phi: far_step_tilt (deg per m of limit) of the airframe's own and the choice
    limit: Limit | None  # the position error limit written (None: the airframe has none)


def tune(af: Airframe, budget: dict[str, float], cands: dict | None = None) -> Tuned:
    """The least predicted tracking error inside `budget`, per subsystem (`cands`: `candidates(af)`),
    then the position error limit for the chosen horizontal loops (`position_limit`)."""
    cands = candidates(af) if cands is None else cands
    chosen, current, fronts, tilt = {}, {}, {}, {}
    limited = af.position_error_limit > 0
    base = []  # the airframe's design, built once when a far step is first flown

    def far_tilt(name: str, k: Candidate) -> float:  # deg per metre of limit, cached on what it depends on
        if not base:
            base.append(build_design(af))
        d = base[0]
        sub = d.subsystem(name)
        key = (name, k.gain, af.h, np.asarray(d.A_continuous).tobytes(), np.asarray(d.B_continuous).tobytes(),
               repr(sub.integral and (sub.integral["update_state"], sub.integral["update_input"])))
        if key not in _TILTS:
            _TILTS[key] = math.degrees(far_step_tilt(af, sub, d.A_continuous, d.B_continuous, k.gain))
        return _TILTS[key]

    for name, what in DRIVES.items():
        cur = next(k for k in cands[name] if k.current)
        current[name] = cur
        fronts[name] = front([k for k in cands[name] if not k.current])
        if what not in budget:
            chosen[name] = cur
            continue
        # the robustness margins kept: γ below GAMMA_MARGIN γ_max (the grid), Schur over the campaign's
        # uncertainty (`robust`), Theorem 1's admissible uncertainty no smaller than the airframe's own,
        # and for x-theta and y-phi the far step's tilt (`far_step_tilt`) no larger than the airframe's own
        ok = [k for k in cands[name] if k.effort <= budget[what] and k.theorem1 >= cur.theorem1]
        if not ok:
            least = min((k for k in cands[name] if k.theorem1 >= cur.theorem1), key=lambda k: k.effort)
            unit = "N" if what == "thrust" else "N m"
            raise TuneError(f"{af.path}: --budget {what} {budget[what]:g} {unit} cannot be met: the least predicted "
                            f"{what} sigma is {least.effort:.4g} {unit} (Q x {least.q_scale:g}, "
                            f"gamma {least.gamma:.4g})")
        ok.sort(key=lambda k: (k.tracking, k.effort))
        if limited and name in TILT_STATE:  # and the far step's tilt no larger than the airframe's own
            own = far_tilt(name, cur)
            if own == math.inf:
                raise TuneError(f"{af.path}: controller.{name}: the airframe's own far step does not settle at "
                                f"every corner of the campaign's uncertainty (motor lag {ROBUST_LAGS} s)")
            k = next((k for k in ok if k.current or far_tilt(name, k) <= own), None)  # in tracking order
            if k is None:
                raise TuneError(f"{af.path}: --budget {what} {budget[what]:g} N m cannot be met: no point inside it "
                                f"keeps the far step's tilt at most the airframe's own ({own:.2f} deg per m of "
                                f"position error limit)")
            ok = [k]
        chosen[name] = ok[0]
    limit = None
    if limited:
        tilt = {n: {"own": far_tilt(n, current[n]), "chosen": far_tilt(n, chosen[n])} for n in TILT_STATE}
        limit = position_limit(af, max(t["chosen"] for t in tilt.values()),
                               min(holding_tilt_deg_per_m(chosen[n], n) for n in TILT_STATE))
    return Tuned(chosen, current, fronts, cands, dict(budget), tilt, limit)


_TILTS: dict = {}
"""(subsystem, gain, and the plant it flies) -> far_step_tilt in deg per metre: the search and its rounds ask again."""


def holding_tilt_deg_per_m(k: Candidate, name: str) -> float:
    """deg of tilt the limited error alone holds per metre of limit: |G_x / G_angle|, as the design
    report's holding tilt (codegen/design.py `position_error_analysis`)."""
    from hexagen.model.vocabulary import SUBSYSTEM_BY_NAME

    return math.degrees(abs(k.gain[0] / k.gain[SUBSYSTEM_BY_NAME[name].state_names.index(TILT_STATE[name])]))


VERIFY_S = 600.0
"""s of noisy hover the tuned airframe's compiled C flies before it is accepted."""
ROUNDS = 4


def flown_efforts(af: Airframe) -> dict[str, float]:
    """σ of the thrust and each torque in VERIFY_S of hover (3 m, still air) of the airframe's compiled
    C on the truth plant with its [noise] (after 30 s)."""
    from hexagen.verify.flight import scenarios as S
    from hexagen.verify.flight.fly import fly

    sc = dataclasses.replace(S.load_scenarios()["hover"], airframe=af.stem, duration=VERIFY_S, settle_time=30.0,
                             noise_model="airframe")
    tr = fly(sc, af).trajectory
    w = tr.wrench[tr.t >= sc.settle_time].astype(float)
    return {"thrust": float(w[:, 0].std()), **{f"torque {a}": float(w[:, 1 + i].std()) for i, a in enumerate("xyz")}}


def tune_and_fly(af: Airframe, budget: dict[str, float], budget_text: str, name: str, workdir: Path):
    """(Tuned, the tuned file's text, its flown efforts): `tune`, then the tuned airframe's compiled C
    flown in noisy hover (`flown_efforts`). The prediction leaves out couplings the split drops (the
    attitude kinematics carry stiff roll and pitch loops into yaw); where a flown effort exceeds the
    budget, that entry is tightened by the excess and the choice made again, up to ROUNDS times."""
    from hexagen.model.airframe import load_airframe

    cands = candidates(af)
    target = dict(budget)
    drives = {v: k for k, v in DRIVES.items()}
    for _ in range(ROUNDS):
        t = tune(af, target, cands)
        text = tuned_text(af, t, budget_text, name)
        path = workdir / f"{name}.toml"
        path.write_text(text, encoding="utf-8")
        flown = flown_efforts(load_airframe(path))
        over = {w: flown[w] for w in budget if flown[w] > budget[w]}
        if not over:
            return t, text, flown
        for w, f in over.items():  # what the choice predicted, scaled by how far the flight overshot the budget
            target[w] = t.chosen[drives[w]].effort * budget[w] / f
    worst = ", ".join(f"{w} flown {flown[w]:.4g} > {budget[w]:g}" for w in over)
    raise TuneError(f"{af.path}: --budget: the tuned airframe's compiled loop stays over budget after {ROUNDS} "
                    f"rounds ({worst})")


def _fmt(x: float) -> str:
    """A TOML float with 6 significant digits (the file's own style: 200.0, 11.462, 0.0)."""
    return repr(float(f"{x:.6g}"))


def tuned_text(af: Airframe, t: Tuned, budget_text: str, out_name: str) -> str:
    """The airframe file with each changed Q, integral weight and γ, and the position error limit,
    replaced, a comment on each saying why (the comments above them stay the original's, as the
    header says)."""
    text = Path(af.path).read_text(encoding="utf-8")
    lines = text.split("\n")
    section = None
    for i, line in enumerate(lines):
        m = re.match(r"\s*\[([\w.]+)\]", line)
        if m:
            section = m.group(1)
            continue
        if section == "airframe" and re.match(r"\s*name\s*=", line):
            lines[i] = f'name = "{out_name}"  # tuned by `hexagen tune --budget {budget_text}` from "{af.name}"'
        if section == "airframe" and re.match(r"\s*description\s*=", line):
            lines[i] = f'description = "{af.description}; tuned to a noise budget by hexagen tune"'
        if section == "controller" and t.limit and t.limit.limit != t.limit.own and re.match(
                r"\s*position_error_limit\s*=", line):
            lm = t.limit
            lines[i] = (f"position_error_limit = {_fmt(lm.limit)}  # tuned: was {lm.own!r}; the far step tilts "
                        f"{lm.tilt_deg_per_m * lm.limit:.1f} deg at the campaign's corners, plus "
                        f"{lm.wind_tilt_deg:.1f} deg for the wind-gusts wind, below max_tilt_deg; the limited error "
                        f"holds {lm.holding_tilt_deg:.1f} deg")
        name = section.split(".", 1)[1] if section and section.startswith("controller.") else None
        if name not in t.chosen:
            continue
        k, cur = t.chosen[name], t.current[name]
        what = DRIVES[name]
        why = (f"predicted {what} sigma {cur.effort:.3g} -> {k.effort:.3g}, tracking sigma {cur.tracking:.3g} -> "
               f"{k.tracking:.3g}")
        key = re.match(r"\s*(\w+)\s*=", line)
        if not key:
            continue
        tuning = af.tunings[name]
        if key.group(1) == "gamma" and k.gamma != tuning.gamma:
            lines[i] = f"gamma = {_fmt(k.gamma)}  # tuned: was {tuning.gamma!r}; {why}"
        elif key.group(1) == "Q" and k.q_scale != 1.0:
            q = tuning.Q * k.q_scale
            diag = np.allclose(q, np.diag(np.diag(q)))
            body = (", ".join(_fmt(v) for v in np.diag(q)) if diag
                    else ", ".join("[" + ", ".join(_fmt(v) for v in row) + "]" for row in q))
            lines[i] = f"Q = [{body}]  # tuned: {k.q_scale:g} x the original; {why}"
        elif key.group(1) == "integral" and k.q_scale != 1.0:
            lines[i] = f"integral = {_fmt(tuning.integral * k.q_scale)}  # tuned: {k.q_scale:g} x the original (with Q)"
    head = (f"# Written by `hexagen tune --airframe {Path(af.path).name} --budget {budget_text}`: the Q, integral\n"
            f"# weight and gamma of each tuned subsystem, and the position error limit, say why they changed;\n"
            f"# every other line, and the comments below, are {Path(af.path).name}'s. Re-run the command rather\n"
            f"# than edit the tuned values.\n")
    return head + "\n".join(lines)


def format_tuned(t: Tuned, budget: dict[str, float]) -> str:
    rows = [f"{'subsystem':<9} {'drives':<9} {'budget':>9} {'Q x':>6} {'gamma':>9} {'effort':>10} {'tracking':>10}"
            f"   (was: Q x 1, gamma, effort, tracking)"]
    for name, what in DRIVES.items():
        k, c = t.chosen[name], t.current[name]
        b = f"{budget[what]:.4g}" if what in budget else "-"
        rows.append(f"{name:<9} {what:<9} {b:>9} {k.q_scale:>6g} {k.gamma:>9.4g} {k.effort:>10.4g} {k.tracking:>10.4g}"
                    f"   ({c.gamma:.4g}, {c.effort:.4g}, {c.tracking:.4g})")
    for name, tl in t.tilt.items():
        rows.append(f"{name}: far step at the campaign's corners {tl['chosen']:.2f} deg per m of position error limit "
                    f"(the airframe's own {tl['own']:.2f})")
    if t.limit:
        lm = t.limit
        rows.append(f"position error limit {lm.limit:g} m (was {lm.own:g}): far step "
                    f"{lm.tilt_deg_per_m * lm.limit:.2f} deg + wind-gusts wind {lm.wind_tilt_deg:.2f} deg < max tilt; "
                    f"the limited error holds {lm.holding_tilt_deg:.2f} deg")
    return "\n".join(rows)


def format_fronts(t: Tuned) -> str:
    rows = []
    for name, pts in t.fronts.items():
        rows.append(f"{name} ({DRIVES[name]} sigma vs tracking sigma), the trade-off front:")
        rows += [f"  Q x {k.q_scale:<5g} gamma {k.gamma:<10.4g} effort {k.effort:<10.4g} tracking {k.tracking:.4g}"
                 for k in pts]
    return "\n".join(rows)


def plot_fronts(t: Tuned, path: Path) -> None:
    from hexagen.verify.campaign.report import _plt

    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(16, 4))
    for ax, (name, pts) in zip(axes, t.fronts.items(), strict=True):
        ax.plot([k.effort for k in pts], [k.tracking for k in pts], "o-", label="front")
        c, k = t.current[name], t.chosen[name]
        ax.plot([c.effort], [c.tracking], "s", label="airframe")
        ax.plot([k.effort], [k.tracking], "*", markersize=12, label="tuned")
        ax.set_xscale("log")
        ax.set_xlabel(f"{DRIVES[name]} sigma [{'N' if name == 'z' else 'N m'}]")
        ax.set_ylabel(f"tracking sigma [{'rad' if name == 'psi' else 'm'}]")
        ax.set_title(name)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
