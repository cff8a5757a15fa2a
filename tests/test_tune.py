"""`hexagen tune` (verify/campaign/tune.py): the budget's parsing, the choice inside the budget,
the shipped tuned airframe reproduced by the command, and a budget that cannot be met."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from hexagen.codegen.design import build_design
from hexagen.model.airframe import load_airframe
from hexagen.verify.campaign import tune as T

SHIPPED = ROOT / "model" / "airframes" / "s550-tuned.toml"


def _shipped_budget() -> str:
    return SHIPPED.read_text().split("--budget ", 1)[1].split("`", 1)[0]


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """What `hexagen tune` computes for the shipped file: (airframe, budget, Tuned, text, flown)."""
    af = load_airframe("s550-integral")
    budget = T.parse_budget(_shipped_budget())
    try:  # a tuning that refuses is the tests' failure, not a fixture error
        t, text, flown = T.tune_and_fly(af, budget, _shipped_budget(), "s550-tuned", tmp_path_factory.mktemp("tune"))
    except T.TuneError as exc:
        return exc
    return af, budget, t, text, flown


def _ok(tuned):
    assert not isinstance(tuned, Exception), f"hexagen tune refused the shipped budget: {tuned}"
    return tuned


def test_budget_parses_and_refuses_in_one_line():
    assert T.parse_budget("thrust=0.63N,torque=0.42/0.22/0.0079") == {
        "thrust": 0.63, "torque x": 0.42, "torque y": 0.22, "torque z": 0.0079}
    assert T.parse_budget("torque=0.1Nm") == {"torque x": 0.1, "torque y": 0.1, "torque z": 0.1}
    for bad, why in (("thrust=-1N", "must be > 0"), ("speed=3", "unknown key"), ("thrust=abc", "not a number"),
                     ("torque=1/2", "one value or three"), ("", "empty")):
        with pytest.raises(T.TuneError, match=why) as e:
            T.parse_budget(bad)
        assert "\n" not in str(e.value)


SIH_MARGIN = 0.9
"""The shipped budget is the SIH rule times this: the prediction's error against SIH (the first boot
of the earlier tuning flew its yaw torque 8 % above the prediction, docs/px4.md)."""


def test_shipped_budget_is_the_rule_on_the_sih_record():
    """The shipped budget: SIH_MARGIN times the SIH criteria (thrust 1.5 x the stock cascade's σ,
    each torque 2 x the stock's or 2 % of that axis's torque limit, whichever is larger), the stock
    figures from the recorded SIH boot of s550-integral (docs/px4-sitl-s550-integral.json), two
    significant digits."""
    rec = next(r for r in json.loads((ROOT / "docs" / "px4-sitl-s550-integral.json").read_text())
               if r["controller"] == "stock")
    limit = build_design(load_airframe("s550-integral")).torque_limit_nm
    want = {"thrust": 1.5 * rec["thrust_std_n"],
            **{f"torque {a}": max(2 * rec["torque_std_nm"][i], 0.02 * limit[i]) for i, a in enumerate("xyz")}}
    got = T.parse_budget(_shipped_budget())
    assert set(got) == set(want)
    for k, v in want.items():
        assert got[k] == float(f"{SIH_MARGIN * v:.2g}"), (k, got[k], v)


def test_choice_is_the_least_tracking_error_inside_the_budget(tuned):
    """Per subsystem the least tracking error inside the budget it was chosen in (the budget, or where
    the compiled loop overshot it, the tightened one) among the points that keep Theorem 1's
    admissible uncertainty at least the airframe's own, and the compiled loop inside the budget."""
    _af, budget, t, _text, flown = _ok(tuned)
    cands = t.candidates
    for name, what in T.DRIVES.items():
        k = t.chosen[name]
        assert k.effort <= t.target[what] <= budget[what]
        assert flown[what] <= budget[what]
        keeps = t.current[name].theorem1
        inside = [c for c in cands[name] if c.effort <= t.target[what] and c.theorem1 >= keeps]
        if name in ("theta", "phi"):  # and the far step's tilt at the corners no larger than the airframe's own
            own = _far_step_tilt(name, t.current[name].gain)
            assert _far_step_tilt(name, k.gain) <= own + 1e-9, name
            better = [c for c in inside if c.tracking < k.tracking]
            assert all(_far_step_tilt(name, c.gain) > own for c in better), name
            inside = [c for c in inside if c.tracking >= k.tracking]  # (the min below then holds by construction)
        assert k.tracking == min(c.tracking for c in inside)
        assert k.theorem1 >= keeps
        assert k.gamma <= T.GAMMA_MARGIN * (k.gamma_max or math.inf)
        assert k in t.fronts[name] or k.current  # on the trade-off front


def test_theorem1_rule_binds_where_the_tilt_rule_is_off(tuned):
    """Without a position error limit (no far-step rule) the x-theta and y-phi choice still keeps
    Theorem 1's admissible uncertainty at least the airframe's own, and the rule matters there: a
    point with less tracking error inside the budget breaks it. (For the shipped airframe the far
    step's tilt binds first, and s550-integral's own z and psi, at their high γ, have no bound.)"""
    af, budget, t, _text, _flown = _ok(tuned)
    import dataclasses

    t0 = T.tune(dataclasses.replace(af, position_error_limit=0.0), budget, t.candidates)
    assert t0.limit is None and not t0.tilt
    for name in ("theta", "phi"):
        what, k, own = T.DRIVES[name], t0.chosen[name], t0.current[name].theorem1
        inside = [c for c in t.candidates[name] if c.effort <= budget[what]]
        assert own > 0 and k.theorem1 >= own, name
        assert k.tracking == min(c.tracking for c in inside if c.theorem1 >= own), name
        assert min(c.tracking for c in inside) < k.tracking, name  # the rule is what kept it


def test_shipped_tuned_airframe_is_what_tune_writes(tuned):
    """`hexagen tune --airframe s550-integral --budget ... --out model/airframes/s550-tuned.toml`
    reproduces the shipped file byte for byte, and its design meets the budget and keeps Theorem 1's
    admissible uncertainty per subsystem."""
    _af, budget, _t, text, _flown = _ok(tuned)
    assert text == SHIPPED.read_text()
    tuned = build_design(load_airframe(SHIPPED))
    own = build_design(load_airframe("s550-integral"))
    for sub in tuned.subsystems:  # Theorem 1's admissible uncertainty kept (codegen/riccati.py, the design's own)
        assert sub.theorem1["gamma1_max"] >= own.subsystem(sub.name).theorem1["gamma1_max"], sub.name
    w = tuned.noise_prediction["wrench"]
    assert w["thrust_std_n"] <= budget["thrust"]
    for i, a in enumerate("xyz"):
        assert w["torque_std_nm"][i] <= budget[f"torque {a}"]


def test_a_budget_that_cannot_be_met_is_one_line_exit_2(tmp_path):
    out = tmp_path / "t.toml"
    r = subprocess.run([sys.executable, "-m", "hexagen", "tune", "--airframe", "s550-integral",
                        "--budget", "thrust=0.05N", "--out", str(out)], capture_output=True, text=True,
                       cwd=Path(ROOT))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "thrust 0.05 N cannot be met" in lines[0] and "least predicted" in lines[0]
    assert not out.exists()


def test_design_notes_quote_the_tuned_file():
    """docs/design.md quotes the tuned file's own comments (which the command reproduces)."""
    import re

    notes = " ".join((ROOT / "docs" / "design.md").read_text().split())
    quotes = re.findall(r'"(predicted [a-z ]+ sigma [\d.]+ -> [\d.]+)"', notes)
    assert len(quotes) == 2
    for q in quotes:
        assert q in SHIPPED.read_text(), q


def _corner_loop(sub, Ac, Bc, gain, h, lag, scale, delay):
    """The subsystem's loop at one corner of the campaign's uncertainty, assembled here from
    scipy's zero-order hold (scipy.signal.cont2discrete) of the chain with the motors' lag: state
    [plant and lag; integrator; last period's measured state]."""
    from scipy.signal import cont2discrete

    from hexagen.model.vocabulary import VIRTUAL_INPUTS

    idx = list(sub.states)
    n = len(idx)
    A = np.asarray(Ac, float)[np.ix_(idx, idx)]
    B = np.asarray(Bc, float)[np.ix_(idx, [VIRTUAL_INPUTS.index(sub.input)])] * scale
    Al = np.block([[A, B], [np.zeros((1, n)), np.array([[-1.0 / lag]])]])
    Bl = np.vstack([np.zeros((n, 1)), np.array([[1.0 / lag]])])
    Ad, Bd, *_ = cont2discrete((Al, Bl, np.eye(n + 1), np.zeros((n + 1, 1))), h, method="zoh")
    q = n + 1
    G = np.asarray(gain, float)
    k = G[n] if sub.integral else 0.0
    a = np.asarray(sub.integral["update_state"]) if sub.integral else np.zeros(n)
    b = float(sub.integral["update_input"]) if sub.integral else 0.0
    # u = G x_meas + k ξ, with x_meas the plant's first n states now (delay 0) or one period ago
    meas = np.zeros((n, q + 1 + n))
    if delay:
        meas[:, q + 1:] = np.eye(n)
    else:
        meas[:, :n] = np.eye(n)
    u = G[:n] @ meas
    u[q] += k
    M = np.zeros((q + 1 + n, q + 1 + n))
    M[:q] = Ad @ np.eye(q, q + 1 + n) + np.outer(Bd[:, 0], u)
    M[q] = (a @ meas) + b * u
    M[q, q] += 1.0
    M[q + 1:, :n] = np.eye(n)
    if not sub.integral:
        M[q], M[:, q] = 0.0, 0.0
    return M


CORNERS = [(lag, scale, delay) for lag in (0.01, 0.05) for scale in (1 / 1.2, 1 / 0.8) for delay in (0, 1)]
"""The circle-gusts campaign's corners: motor lag 10 and 50 ms, input gain 1/1.2 and 1/0.8 (inertia
+-20 %), no delay or one period."""
STEP_RATIOS = (1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 30.0, 100.0)
"""Far steps in limits: the design report's (docs/design.md)."""
_TILT_CACHE: dict = {}


def _far_step_tilt(name, gain) -> float:
    """deg of peak tilt per metre of position error limit of a far step of s550-integral's loop `name`
    with `gain` ([K - γL, integrator]), the worst over CORNERS and STEP_RATIOS: the chain with the
    motors' lag discretised by scipy's zero-order hold, the law seeing the error limited to one
    limit, its integrator (ξ += h e_x) held while the vehicle closes at half the limited cruise
    speed or faster (docs/design.md), simulated here until every state is below 1e-3 limits (at
    most 300 s: a step that does not settle fails)."""
    from scipy.signal import cont2discrete

    from hexagen.model.vocabulary import VIRTUAL_INPUTS

    key = (name, tuple(gain))
    if key in _TILT_CACHE:
        return _TILT_CACHE[key]
    af = load_airframe("s550-integral")
    d = build_design(af)
    sub = d.subsystem(name)
    idx = list(sub.states)
    A = np.asarray(d.A_continuous, float)[np.ix_(idx, idx)]
    G = np.asarray(gain, float)
    hold = 0.5 * abs(G[0] / G[1])
    Ads, Bds, delayed, x = [], [], [], []  # one row per corner and step, all flown together
    for lag, scale, delay in CORNERS:
        B = np.asarray(d.B_continuous, float)[np.ix_(idx, [VIRTUAL_INPUTS.index(sub.input)])] * scale
        Al = np.block([[A, B], [np.zeros((1, 4)), np.array([[-1.0 / lag]])]])
        Bl = np.vstack([np.zeros((4, 1)), np.array([[1.0 / lag]])])
        Ad, Bd, *_ = cont2discrete((Al, Bl, np.eye(5), np.zeros((5, 1))), af.h, method="zoh")
        for r in STEP_RATIOS:
            Ads.append(Ad)
            Bds.append(Bd[:, 0])
            delayed.append(delay)
            x.append([r, 0, 0, 0, 0.0])
    Ad, Bd, delayed, x = np.array(Ads), np.array(Bds), np.array(delayed, bool), np.array(x)
    xi, seen, peak = np.zeros(len(x)), x[:, :4].copy(), np.zeros(len(x))
    for _ in range(round(300 / af.h)):
        going = np.maximum(np.abs(x).max(axis=1), np.abs(xi)) >= 1e-3
        if not going.any():
            break
        m = np.where(delayed[:, None], seen, x[:, :4])
        held = (np.abs(m[:, 0]) > 1) & (-np.sign(m[:, 0]) * m[:, 1] >= hold)
        m[:, 0] = np.clip(m[:, 0], -1, 1)
        u = m @ G[:4] + G[4] * xi
        xi = np.where(going & ~held, xi + af.h * m[:, 0], xi)
        seen = np.where(going[:, None], x[:, :4], seen)
        x = np.where(going[:, None], np.einsum("rij,rj->ri", Ad, x) + Bd * u[:, None], x)
        peak = np.maximum(peak, np.where(going, np.abs(x[:, 2]), 0.0))
    else:
        raise AssertionError(f"{name}: a far step did not settle in 300 s at some corner")
    worst = float(peak.max())
    _TILT_CACHE[key] = math.degrees(worst)
    return _TILT_CACHE[key]


def _wind_tilt_deg(af) -> float:
    """deg of tilt s550-tuned's truth plant (verify/flight's, not tune's drag algebra) trims at in
    the wind-gusts scenario's mean wind, the worse of along x and along y: scipy's fsolve on its
    acceleration."""
    from scipy.optimize import fsolve

    from hexagen.model.truth_plant import PARAM_NAMES, truth_function
    from hexagen.verify.flight.scenarios import load_scenarios, plant_params

    sc = load_scenarios()["wind-gusts"]
    p = plant_params(af, sc)
    P = dict(zip(PARAM_NAMES, p, strict=True))
    truth = truth_function(af)
    out = []
    for w in ([sc.wind_mean, 0.0, 0.0], [0.0, sc.wind_mean, 0.0]):
        def acc(z, w=w):
            s = np.zeros(12)
            s[6], s[7] = z[0], z[1]
            omega = np.full(6, math.sqrt(max(z[2], 0.0) / (6 * P["k"])))
            return np.array(truth(s, omega, np.array(w), p)).ravel()[3:6]

        (phi, theta, _), _i, ok, _m = fsolve(acc, [0.0, 0.0, P["mass"] * P["g"]], xtol=1e-13, full_output=True)
        assert ok == 1
        out.append(math.degrees(math.acos(math.cos(phi) * math.cos(theta))))
    return max(out)


def test_position_limit_leaves_the_wind_its_tilt(tuned):
    """The tuned airframe's position error limit is the largest (in 1-cm steps, at most the
    airframe's own) at which the far step's tilt at the campaign's corners (`_far_step_tilt`) plus the
    tilt the truth plant trims at in the wind-gusts wind stays below max_tilt_deg, and the limited
    error alone still holds more tilt than that wind needs (|G_x / G_angle| limit)."""
    af, _budget, t, _text, _flown = _ok(tuned)
    shipped = load_airframe(SHIPPED)
    limit = shipped.position_error_limit
    assert t.limit is not None and t.limit.limit == limit
    wind = _wind_tilt_deg(shipped)
    # tune's drag algebra (at level) against the trim (the tilted body meets the wind at an angle): 12.8 vs 12.6 deg
    assert abs(wind - t.limit.wind_tilt_deg) < 0.5, (wind, t.limit.wind_tilt_deg)
    d = build_design(shipped)  # the shipped file's own gains, not tune's
    per_m = max(_far_step_tilt(n, d.subsystem(n).robust_gain) for n in ("theta", "phi"))
    assert per_m * limit + wind < shipped.max_tilt_deg  # the truth plant's wind tilt: the limit is safe
    # and the largest by the rule's own wind figure (the 1-cm step above it is outside)
    assert limit == af.position_error_limit or per_m * (limit + 0.01) + t.limit.wind_tilt_deg >= shipped.max_tilt_deg
    for n in ("theta", "phi"):
        G = d.subsystem(n).robust_gain
        assert math.degrees(abs(G[0] / G[2])) * limit > wind, n


def test_every_candidate_is_stable_at_the_campaigns_corners(tuned):
    """Every point tune may choose settles at each corner of the circle-gusts campaign's uncertainty
    (motor lag 10 and 50 ms, input gain 1/1.2 and 1/0.8, no delay or one period): the corner's loop
    (assembled with scipy's zero-order hold, not tune's) run for 2^16 periods shrinks every initial
    state (the norm of its power, by repeated squaring, not its eigenvalues)."""
    _af, _budget, t, _text, _flown = _ok(tuned)
    af = load_airframe("s550-integral")
    designs = {1.0: build_design(af)}
    for name, cands in t.candidates.items():
        for c in cands:
            if c.current:
                continue
            if c.q_scale not in designs:
                designs[c.q_scale] = build_design(T.scaled(af, c.q_scale))
            d = designs[c.q_scale]
            sub = d.subsystem(name)
            gain = np.asarray(sub.K) - c.gamma * np.asarray(sub.L)
            for lag in (0.01, 0.05):
                for scale in (1 / 1.2, 1 / 0.8):
                    for delay in (0, 1):
                        M = _corner_loop(sub, d.A_continuous, d.B_continuous, gain, af.h, lag, scale, delay)
                        P = np.linalg.matrix_power(M, 2 ** 16)
                        assert np.linalg.norm(P, 2) < 1.0, (name, c.q_scale, c.gamma, lag, scale, delay)
