"""The generated rotor-loss detector (hexa_loss_detector_step and hexa_loss_detector_command of
hexa_mixer.c) against the float64 reference of verify/oracle/loss_detector.py, and in the truth plant.

Equivalence. Seeded random sequences, each a short flight of a rigid body (Euler's equations on the
Euler-angle rates, a first-order motor lag, inertia and motor lag off the design by up to 15 % and
50 %, rate and attitude noise) under a damping attitude law, drawn per stratum (`STRATA`): hover,
a rotor lost or dropping out for a few periods, held near 45 deg of tilt, spinning near 220 deg/s,
thrusts about the thrust floor, and the edges (non-finite measurements and commands, a missing
command, the detector disabled, reset in flight, one-sample glitches). C and reference are fed the
same float32 inputs; at every step the channel found (latched), the candidate and its count must
be identical, and the filtered residual, predicted and measured accelerations and the allowance
equal within the reference's tolerance. Three airframes: the committed generated/ (s550, where the
mutation gate seeds its faults), s550-permuted (rotors on permuted channels) and typhoon-h480
(another geometry, Ix != Iy, another motor lag), both rendered fresh.

Tolerance (float32 rounding): |c - ref| <= 64 ε · magnitude, ε = 2⁻²⁴, the magnitude being the
largest of the terms the C has summed since the reset: the differenced rates (|ω_k| + |ω_k-1|)/h,
Σ |J⁻¹ M_i| (|c_i| + |f_i|) over the rotors and the rate coupling. A step's residual is a sum of
at most 12 such terms, each rounded once (≤ ε of its magnitude), through a filter and a motor lag
that contract (gain and decay in (0, 1): an error does not grow from step to step, it settles at
most at 1/gain = 2.5 times one step's) with constants rounded once to float32: < 32 ε ·
magnitude; 64 leaves a factor two (and room for a compiler's contraction to fma). The allowance
adds model_error of an acceleration's error and a change of one (two of them): ALLOWANCE_TOL. A
comparison of the rule (tilt and rate gates, thrust floor, cosine, missing share, the nearer of two
rotors) that lies within its tolerance of its threshold may go either way in float32: the reference
then says the step is undecided, and the sequence is compared up to it only. The draws put values
near thresholds, never on them, so this is rare (under 1 % of the steps; the quotas assert at least
97 % compared) and fixed by the seeds: nothing here is flaky.

Physics (the compiled truth plant, verify/flight/loop.py, flying s550 as the templates generate it):
each rotor lost in hover and never reported is found on its own output channel within
DETECT_WITHIN_S (verify/flight/scenarios.py); flights without a lost rotor (noise, delay, gusts,
uncertain vehicles) find nothing; and nothing is found above 45 deg of tilt or 220 deg/s, where the
same reference with its gates opened would have named a rotor, the wrong one among them (why the
gates exist).
"""

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from conftest import ROOT
from hexagen.codegen import failure
from hexagen.model.vocabulary import STATE_NAMES
from hexagen.verify.flight.scenarios import DETECT_WITHIN_S
from hexagen.verify.oracle.loss_detector import DetectorRule, LossDetectorReference

pytestmark = pytest.mark.verify  # part of `hexagen verify`

RULE = DetectorRule.from_constants(failure)
"""The rule's parameters: codegen/failure.py's DETECT_* (the spec's numbers; the oracle is handed them)."""

STEPS = 60
"""Control periods per equivalence sequence."""

STRATA = {"hover": 15, "loss": 25, "tilt": 25, "rate": 25, "floor": 20, "edges": 25}
"""Sequences per stratum (each airframe): hover (no rotor lost, settling on an attitude setpoint of up
to 10 deg from 3 deg off it); loss (a
rotor lost, or dropping out for 1-5 periods, a second one later in some); tilt (held at 41-49 deg
of tilt); rate (spinning at 0.92-1.08 of 220 deg/s); floor (a rotor or two commanded 0.1-1.4 N,
about the thrust floor); edges (non-finite measurements and commands, a period without a command,
the detector disabled for a while, reset in flight, one-sample glitches of the rates, which swing
the candidate from a rotor straight to another). Every stratum but hover loses a rotor."""

ALLOWANCE_TOL = 2.35
"""The allowance's tolerance in units of the residual's: model_error (0.35) times a filtered
acceleration's, plus the timing term's, the difference of two of its values (2)."""

ATT = [STATE_NAMES.index(n) for n in ("phi", "theta")]
RATES = [STATE_NAMES.index(n) for n in ("phi_dot", "theta_dot", "psi_dot")]

COMPARED = (("residual", 1.0), ("predicted", 1.0), ("measured", 1.0), ("allowance", ALLOWANCE_TOL))
"""The detector's internal values compared, each with its tolerance in units of the residual's."""


def f32(x):
    return np.asarray(x, dtype=np.float32).astype(np.float64)


# -- the sequences ---------------------------------------------------------------------------------

def sequence(rng, ref: LossDetectorReference, af, stratum: str) -> list[tuple]:
    """One drawn flight as the detector's calls, ("step", attitude, rates, enabled), ("command",
    thrust) and ("reset",), inputs rounded to float32 (what both are fed). The body: Euler's
    equations on the Euler-angle rates with an inertia 0.85-1.15 of the design's per axis, a motor
    lag 0.7-1.5 of the airframe's, the lost rotor making nothing; the law damps the rates toward
    w_ref and the attitude toward att_ref through the design's allocation, plus a wobble of each
    rotor's thrust; the measurements carry white noise."""
    n, h = ref.n, af.h
    hover = af.mass * af.gravity / n
    scale = rng.uniform(0.85, 1.15, 3)
    inertia, D = ref.inertia / scale, ref.direction * scale  # the body's, not the design's
    k_cpl = np.array([inertia[1] - inertia[2], inertia[2] - inertia[0], inertia[0] - inertia[1]]) / inertia
    decay = math.exp(-h / 4 / (af.time_constant * rng.uniform(0.7, 1.5) or 1e-9))
    alloc = np.linalg.pinv(ref.direction.T)  # angular acceleration -> rotor thrusts (the design's)
    att_ref, w_ref, gains = np.zeros(2), np.zeros(3), (12.0, 30.0)
    if stratum == "tilt":
        tilt, heading = math.radians(RULE.tilt_max_deg + rng.uniform(-4.0, 4.0)), rng.uniform(0, 2 * math.pi)
        phi = math.atan(math.tan(tilt) * math.sin(heading))  # cos(phi) cos(theta) = cos(tilt)
        att_ref = np.array([phi, math.atan(math.tan(tilt) * math.cos(heading) * math.cos(phi))])
    elif stratum == "rate":
        d = rng.standard_normal(3)
        w_ref, gains = d / np.linalg.norm(d) * math.radians(RULE.rate_max_deg_s) * rng.uniform(0.92, 1.08), (12.0, 0.0)
    elif stratum == "hover":  # settling on a setpoint: commanded torques the lag and timing allowances must take
        att_ref = np.radians(rng.uniform(-10, 10, 2))
    att = att_ref + np.radians(rng.uniform(-3, 3, 2))
    w = w_ref + rng.normal(0, 0.05, 3)
    f = np.full(n, hover)
    wobble = rng.uniform(0, 0.15) * hover * np.sin(rng.uniform(0.05, 0.6) * np.arange(STEPS)[:, None]
                                                   + rng.uniform(0, 2 * math.pi, n))
    lost = np.zeros((STEPS, n), bool)
    if stratum != "hover":
        i, k = int(rng.integers(n)), int(rng.integers(3, STEPS // 3))
        lost[k:k + (STEPS if rng.random() < 0.6 else int(rng.integers(1, 6))), i] = True
        if rng.random() < 0.5:  # another rotor later: the first finding stays latched
            j, k2 = int(rng.integers(n)), int(rng.integers(k + 10, STEPS))
            lost[k2:, i], lost[k2:, j] = False, True
    low = {int(rng.integers(n)): rng.uniform(0.3, 1.2) for _ in range(2)} if stratum == "floor" else {}
    rate_noise = rng.normal(0, rng.uniform(0, 0.03), (STEPS, 3))
    att_noise = rng.normal(0, math.radians(rng.uniform(0, 0.5)), (STEPS, 2))
    edge = rng.random((STEPS, 5)) if stratum == "edges" else np.ones((STEPS, 5))
    k_off = int(rng.integers(0, STEPS))
    off = range(k_off, k_off + int(rng.integers(3, 15))) if stratum == "edges" else range(0)
    spikes = {}
    if stratum == "edges":  # big enough that the swing back reads as the opposite rotor for a period or two
        size = RULE.fraction_min * hover * af.h / ref.filter_gain**2
        for k in rng.integers(2, STEPS, 2):
            i = int(rng.integers(n))
            spikes[int(k)] = -ref.direction[i] * size * rng.uniform(0.8, 2.0)
    calls = []
    for k in range(STEPS):
        att_m, rates_m = f32(att + att_noise[k]), f32(w + rate_noise[k])
        if edge[k, 0] < 0.04:
            (att_m if edge[k, 0] < 0.015 else rates_m)[k % 2] = (np.nan, np.inf, -np.inf)[k % 3]
        if k in spikes:  # a glitch of one sample (an estimator's reset) along a rotor's loss direction:
            rates_m = f32(rates_m + spikes[k])  # the residual swings to that rotor, then to the opposite one
        if edge[k, 1] < 0.015:
            calls.append(("reset",))
        calls.append(("step", att_m, rates_m, k not in off))
        a_des = -gains[0] * (w - w_ref) - gains[1] * np.r_[att - att_ref, 0.0]
        cmd = hover + alloc @ a_des + wobble[k]
        for i, v in low.items():
            cmd[i] = v + 0.2 * math.sin(0.3 * k)
        cmd = np.clip(cmd, af.thrust_min, af.thrust_max)
        cmd_in = f32(cmd)
        if edge[k, 2] < 0.04:
            cmd_in[k % n] = np.nan
        if edge[k, 3] >= 0.03:  # else a period without a command
            calls.append(("command", cmd_in))
        for _ in range(4):  # the body over the period
            f = cmd + (f - cmd) * decay
            alpha = k_cpl * np.array([w[1] * w[2], w[0] * w[2], w[0] * w[1]]) + np.where(lost[k], 0.0, f) @ D
            w = w + alpha * h / 4
            att = att + w[:2] * h / 4
    return calls


EQUIV = ("s550", "s550-permuted", "typhoon-h480")
"""s550: the committed generated/ (what ships; the mutation gate seeds the templates, which the
other two are rendered from); s550-permuted
(rotors on permuted channels: the channel a rotor is found on) and typhoon-h480 (another geometry,
an inertia with Ix != Iy, another motor lag) rendered fresh."""


@pytest.fixture(scope="module")
def libraries(equiv):
    """name -> (airframe, the generated library), each built on first use: the committed generated/
    for s550."""
    from conftest import Lazy
    from hexagen.verify.flight.cbind import Generated

    afs, _, dirs = equiv
    return Lazy(EQUIV, lambda n: (afs[n], Generated(ROOT / "generated" if n == "s550" else dirs[n])))


def state(d) -> tuple:
    return d.detected, d.candidate, d.count


@pytest.mark.parametrize("name", EQUIV)
def test_c_detector_matches_the_reference(libraries, name):
    """Every step of every sequence: the channel found, the candidate and its count identical; the
    filtered residual, predicted and measured accelerations and the allowance within 64 ε of the
    magnitudes summed (module docstring), up to a step the reference calls undecided. The strata's
    quotas are asserted (found, both sides of each gate, the floor, disabled, non-finite, a candidate
    swung straight to another rotor, a later rotor held off by the latch): agreement is not
    agreement on nothing."""
    af, lib = libraries[name]
    rng = np.random.default_rng(20260)
    seen = dict(steps=0, compared=0, found=0, switched=0, tilt_shut=0, tilt_open=0, rate_shut=0, rate_open=0, floored=0,
                disabled=0, nonfinite=0, latched_over=0)
    worst = 0.0
    for stratum, count in STRATA.items():
        for s in range(count):
            ref = LossDetectorReference(af, RULE)
            calls = sequence(rng, ref, af, stratum)
            c, k, comparing, found, before = lib.loss_detector(), -1, True, False, {}
            for call in calls:
                if call[0] in ("reset", "command"):
                    for d in (c, ref):
                        getattr(d, call[0])(*call[1:])
                    continue
                k += 1
                seen["steps"] += 1
                for d in (c, ref):
                    d.step(*call[1:])
                comparing = comparing and ref.decided
                if not comparing:
                    continue
                where = f"{name} {stratum} sequence {s} step {k}"
                assert state(c) == state(ref), f"{where}: C (found, candidate, count) {state(c)} != {state(ref)}"
                tol = ref.residual_tolerance
                for key, factor in COMPARED:
                    got, want = getattr(c, key), getattr(ref, key)
                    err = float(np.max(np.abs(got - want)))
                    assert err <= factor * tol, f"{where}: {key} C {got} reference {want} (tol {factor * tol:.3g})"
                    worst = max(worst, err / (factor * tol)) if tol > 0 else worst
                seen["compared"] += 1
                g = ref.gates
                seen["nonfinite"] += not g
                seen["disabled"] += g.get("enabled") is False
                for gate in ("tilt", "rate"):
                    seen[f"{gate}_shut"] += g.get(gate) is False
                    seen[f"{gate}_open"] += g.get("enabled") is True and g.get(gate) is True and \
                        before.get(gate) is False
                seen["floored"] += ref.floored > 0
                seen["switched"] += bool(ref.candidate) and before.get("candidate", 0) not in (0, ref.candidate)
                seen["latched_over"] += bool(ref.detected) and ref.candidate not in (0, ref.detected) and \
                    ref.count >= RULE.periods
                found = found or bool(ref.detected)
                before = dict(g, candidate=ref.candidate)
            seen["found"] += found
    print(f"{name}: {seen}; largest difference {worst:.3f} of its tolerance")
    assert seen["compared"] >= 0.97 * seen["steps"], seen
    assert seen["found"] >= 40 and seen["latched_over"] >= 1 and seen["switched"] >= 3, seen
    assert min(seen[k] for k in ("tilt_shut", "tilt_open", "rate_shut", "rate_open")) >= 15, seen
    assert min(seen[k] for k in ("floored", "disabled", "nonfinite")) >= 20, seen


def test_binding_is_the_header_struct():
    """verify/flight/cbind.py's LossDetector lists hexa_loss_detector_t's fields in the header's order
    with their C types and sizes (ctypes reads the struct by offset: a field added or moved in the
    template would read every later one from the wrong bytes)."""
    import ctypes

    from hexagen.verify.flight.cbind import LossDetector

    text = (ROOT / "generated" / "hexa_mixer.h").read_text()
    body = text[:text.index("} hexa_loss_detector_t;")].rsplit("typedef struct {", 1)[1]
    fields = re.findall(r"^\s*(float|uint32_t|bool)\s+(\w+)((?:\[\w+\])*);", body, re.M)
    sizes = {"HEXA_NUM_ROTORS": 6, "HEXA_LOSS_TIMING_PERIODS": RULE.timing_periods}
    ctype = {"float": ctypes.c_float.__name__, "uint32_t": ctypes.c_uint32.__name__, "bool": ctypes.c_bool.__name__}
    want = []
    for kind, name, dims in fields:
        n = math.prod(int(sizes.get(d, d)) for d in re.findall(r"\[(\w+)\]", dims))
        want.append((name, ctype[kind], n))
    got = []
    for name, t in LossDetector._fields_:
        n = 1
        while hasattr(t, "_length_"):
            n, t = n * t._length_, t._type_
        got.append((name, t.__name__, n))
    assert got == want


# -- in the truth plant ----------------------------------------------------------------------------

GENERATED = None
"""What the physics flights fly: s550's C generated from the templates as they are (verify/flight/
fly.py generated_for, byte for byte the committed generated/: tests/test_reproducible.py), so that
a fault seeded in a template is flown."""

T_FAIL = 2.0
"""s: when the rotor is lost in the hover flights (the vehicle started in hover, settled)."""


def _s550():
    from hexagen.verify.flight import scenarios as S

    return S.airframe("s550")


def tilt_and_rate(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per period, the tilt (deg: acos(cos φ cos θ)) and the Euler-rate norm (deg/s) the detector was handed."""
    cos = np.clip(np.cos(x[:, ATT[0]]) * np.cos(x[:, ATT[1]]), -1.0, 1.0)
    return np.degrees(np.arccos(cos)), np.degrees(np.linalg.norm(x[:, RATES], axis=1))


def replay(af, tr, rule: DetectorRule = RULE) -> tuple[np.ndarray, int]:
    """The reference fed what the flight's C detector was fed (the state the law saw, the mixer's
    thrusts after it): the channel found by each period, and how many periods it decided."""
    ref = LossDetectorReference(af, rule)
    found, decided = np.zeros(len(tr.t), dtype=np.uint32), len(tr.t)
    for k in range(len(tr.t)):
        found[k] = ref.step(tr.x[k, ATT], tr.x[k, RATES], True)
        ref.command(tr.rotor_thrust[k])
        if not ref.decided and decided == len(tr.t):
            decided = k
    return found, decided


def assert_found_only_within_the_gates(tr, what: str):
    """Where the detector latched a rotor, it had judged the last RULE.periods periods: none of them
    above the largest tilt or rate judged."""
    d = tr.detected
    if not np.any(d):
        return
    k = int(np.argmax(d != 0))
    tilt, rate = tilt_and_rate(tr.x[max(k - RULE.periods + 1, 0):k + 1])
    assert np.all(tilt <= RULE.tilt_max_deg * (1 + 1e-6)) and np.all(rate <= RULE.rate_max_deg_s * (1 + 1e-6)), \
        f"{what}: channel {d[k]} found at {tr.t[k]:.2f} s after {tilt.round(1)} deg, {rate.round(0)} deg/s"


def hover_loss(seed: int, noise_model: str):
    from hexagen.verify.flight import scenarios as S

    return replace(S.load_scenarios()["rotor-loss-hover-paper-law"], duration=T_FAIL + 0.5, descent_rate=0.0,
                   noise_model=noise_model, seed=seed,
                   rotor_failure=dict(channels=[1, 2, 3, 4, 5, 6], time=T_FAIL, reported=False, detect=True))


@pytest.mark.parametrize("seed, noise_model", [(1, "white"), (1, "airframe"), (2, "airframe")],
                         ids=["no-noise", "ekf-noise-1", "ekf-noise-2"])  # (the scenario's white noise is 0)
def test_each_rotor_lost_in_hover_is_found_on_its_own_channel(seed, noise_model):
    """s550 (as the templates generate it) in hover, each rotor lost in turn and never reported, without
    estimate noise and with the airframe's (EKF2's, [noise]): the detector names that rotor's own
    output channel within DETECT_WITHIN_S and holds it, names nothing before, never judges past the
    gates; and the reference, fed what the C was fed in the loop, finds the same at every period."""
    from hexagen.verify.flight.fly import fly

    af = _s550()
    for ch in range(1, 7):
        f = fly(hover_loss(seed, noise_model), af, GENERATED, lost_channel=ch)
        tr, what = f.trajectory, f"channel {ch} lost, {noise_model} noise seed {seed}"
        d, t = tr.detected, tr.t
        assert tr.completed and not np.any(d[t < T_FAIL - 1e-9]), what
        late = d[t >= T_FAIL + DETECT_WITHIN_S - 1e-9]
        assert late.size and np.all(late == ch), f"{what}: found {sorted(set(d.tolist()))}, " \
            f"{'first ' + format(t[np.argmax(d != 0)] - T_FAIL, '.2f') + ' s after the loss' if d.any() else 'never'}"
        assert_found_only_within_the_gates(tr, what)
        want, decided = replay(af, tr)
        np.testing.assert_array_equal(d[:decided], want[:decided], err_msg=what)
        assert decided > np.argmax(d != 0), what


NO_LOSS = ("hover", "noise-delay", "wind-gusts", "attitude-20deg", "inertia-plus-30", "inertia-minus-30",
           "motor-lag-50ms", "thrust-coeff-minus-10", "feedforward-circle")
"""s550 scenarios without a lost rotor: noise and a period of delay, gusts with rotor drag, a tilted
start, inertia, motor constant and motor lag off the design."""

UNCERTAIN = ({"Ix": 0.8, "Iy": 0.8, "Iz": 0.8, "k": 1.05, "tau_motor": 0.5},
             {"Ix": 1.2, "Iy": 1.2, "Iz": 1.2, "tau_motor": 2.5}, {"Ix": 0.8, "Iy": 0.8, "Iz": 0.8, "tau_motor": 2.5})
"""Vehicles at the corners of the campaigns' ranges (inertia +-20 %, motor constant -10..+5 %, motor
lag 10-50 ms: verify/campaign/campaigns/circle-gusts.toml), flown in wind-gusts with the airframe's
estimate noise (EKF2's) and a period of delay, gust seeds 1-4. A detector that named a rotor on one
residual step (persistence 1) names one in several of them."""


def test_nothing_is_found_where_no_rotor_is_lost():
    """The same detector in flights where every rotor turns (NO_LOSS; hover with the airframe's
    estimate noise; the UNCERTAIN vehicles in gusts, noise and delay): nothing named, ever."""
    from hexagen.verify.flight import scenarios as S
    from hexagen.verify.flight.fly import fly

    af, scenarios = _s550(), S.load_scenarios()
    flights = [(scenarios[n], None) for n in NO_LOSS]
    flights += [(replace(hover_loss(s, "airframe"), rotor_failure={}, duration=10.0), None) for s in (1, 2, 3)]
    flights += [(replace(scenarios["wind-gusts"], noise_model="airframe", plant=p, delay=1, seed=s, duration=30.0), s)
                for s in (1, 2, 3, 4) for p in UNCERTAIN]
    for sc, seed in flights:
        tr = fly(sc, af, GENERATED, seed=seed).trajectory
        assert tr.completed and not np.any(tr.detected), \
            f"{sc.name} {sc.plant} seed {seed}: channel {tr.detected.max()} named at " \
            f"{tr.t[np.argmax(tr.detected != 0)]:.2f} s"


TUMBLES = [((50.0, 0.0, 0.0), (0.0, 0.0, 0.0), 2), ((40.0, 40.0, 0.0), (0.0, 0.0, 0.0), 6),
           ((40.0, 40.0, 0.0), (0.0, 0.0, 0.0), 3), ((0.0, 60.0, 0.0), (0.0, 0.0, 0.0), 4),
           ((60.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1), ((30.0, -45.0, 0.0), (0.0, 0.0, 0.0), 1),
           ((0.0, 0.0, 0.0), (0.0, 0.0, 4.5), 4), ((0.0, 0.0, 0.0), (4.2, 0.0, 0.0), 4)]
"""(initial attitude deg, initial body rates rad/s, the channel lost at t = 0): s550 flights that
start tilted past 45 deg or turning past 220 deg/s with a rotor gone and never reported; on six
rotors' mixer the law cannot stop the tumble."""


def test_nothing_is_found_past_45_deg_or_220_deg_s():
    """In the TUMBLES (3 s each), the detector names a rotor only where the last RULE.periods
    periods it judged were within 45 deg of tilt and 220 deg/s. The gates are what hold it back:
    the reference fed the same, with its gates opened (tilt 90 deg, rate unbounded), names a rotor
    past them, past the tilt alone in one flight and past the rate alone in another, and in some a
    rotor that was turning."""
    from hexagen.model.truth_plant import default_params
    from hexagen.verify.flight.fly import closed_loop

    af = _s550()
    loop = closed_loop(af, GENERATED)
    p = default_params(af)
    p[-1] = 0.0  # no rotor drag (still air)
    n = 300
    ref = np.zeros((n, 11))
    ref[:, 2] = 3.0
    w0 = np.full(6, math.sqrt(af.mass * af.gravity / (6 * af.thrust_coefficient)))
    opened = replace(RULE, tilt_max_deg=90.0, rate_max_deg_s=1e9)
    past = {"tilt": 0, "rate": 0, "wrong": 0}
    for att, rates, ch in TUMBLES:
        s0 = np.zeros(12)
        s0[2], s0[6:9], s0[9:12] = 3.0, np.radians(att), rates
        tr = loop.fly(p, s0, w0, ref, np.zeros((n * 10, 3)), rotor_failure=(ch, 0.0, math.inf, True))
        what = f"start {att} deg, {rates} rad/s, channel {ch} lost"
        assert_found_only_within_the_gates(tr, what)
        found, _ = replay(af, tr, opened)
        if np.any(found):
            k = int(np.argmax(found != 0))
            tilt, rate = tilt_and_rate(tr.x[k - RULE.periods + 1:k + 1])
            over_tilt, over_rate = np.any(tilt > RULE.tilt_max_deg), np.any(rate > RULE.rate_max_deg_s)
            past["tilt"] += bool(over_tilt and not over_rate)
            past["rate"] += bool(over_rate and not over_tilt)
            past["wrong"] += bool((over_tilt or over_rate) and int(found[k]) != ch)
            print(f"{what}: ungated, channel {found[k]} after {tilt.round(1)} deg, {rate.round(0)} deg/s")
    assert past["tilt"] and past["rate"] and past["wrong"], past
