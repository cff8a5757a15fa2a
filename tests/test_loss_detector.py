"""The generated rotor-loss detector (hexa_loss_detector_step and hexa_loss_detector_command of
hexa_mixer.c) against the float64 reference of verify/oracle/loss_detector.py, and in the truth plant.

Equivalence. Seeded random sequences, each a short flight of a rigid body (Euler's equations on the
Euler-angle rates, a first-order motor lag, inertia and motor lag off the design by up to 15 % and
50 %, rate and attitude noise) under a damping attitude law, drawn per stratum (`STRATA`): hover,
a rotor lost or dropping out for a few periods, held near 45 deg of tilt, spinning near 220 deg/s,
unstructured thrusts around the thrust floor, and the edges (non-finite measurements and commands,
a missing command, the detector disabled, reset in flight). C and reference are fed the same
float32 inputs; at every step the channel found (latched), the candidate and its count must be
identical, and the filtered residual, measured acceleration and allowance equal within the
reference's tolerance.

Tolerance (float32 rounding): |c - ref| <= 64 ε · magnitude, ε = 2⁻²⁴, the magnitude being the
largest of the terms the C has summed since the reset: the differenced rates (|ω_k| + |ω_k-1|)/h,
Σ |J⁻¹ M_i| (|c_i| + |f_i|) over the rotors and the rate coupling. A step's residual is a sum of
at most 12 such terms, each rounded once (≤ ε of its magnitude), through a filter and a motor lag
that contract (gain and decay in (0, 1): an error does not grow from step to step, it settles at
most at 1/gain = 2.5 times one step's) with constants rounded once to float32: < 32 ε ·
magnitude; 64 leaves a factor two (and room for a compiler's contraction to fma). A comparison
of the rule (tilt and rate gates, thrust floor, cosine, missing share, the nearer of two rotors)
that lies within that tolerance of its threshold may go either way in float32: the reference then
says the step is undecided, and the sequence is compared up to it only (never exact ties: the
draws put values near thresholds, not on them, and the quotas below assert that almost every
step is compared).

Physics (the compiled truth plant, verify/flight/loop.py, flying the committed generated/ s550):
each rotor lost in hover and never reported is found on its own output channel within
DETECT_WITHIN_S; flights without a lost rotor (noise, delay, gusts, an uncertain plant) find
nothing; and nothing is found above 45 deg of tilt or 220 deg/s, where the same reference with
its gates opened would have named a rotor, the wrong one among them (why the gates exist).
"""

import math
import re

import numpy as np
import pytest

from conftest import ROOT
from hexagen.codegen import failure
from hexagen.model.vocabulary import STATE_NAMES
from hexagen.verify.oracle.loss_detector import DetectorRule, LossDetectorReference

pytestmark = pytest.mark.verify  # part of `hexagen verify`

RULE = DetectorRule.from_constants(failure)
"""The rule's parameters: codegen/failure.py's DETECT_* (the spec's numbers; the oracle is handed them)."""

STEPS = 60
"""Control periods per equivalence sequence."""

STRATA = {"hover": 15, "loss": 25, "tilt": 25, "rate": 25, "floor": 20, "edges": 25}
"""Sequences per stratum (each airframe): hover (no rotor lost, a moving attitude setpoint); loss (a
rotor lost, or dropping out for 1-5 periods, a second one later in some); tilt (held at 41-49 deg
of tilt); rate (spinning at 0.92-1.08 of 220 deg/s); floor (a rotor or two commanded 0.1-1.4 N,
about the thrust floor); edges (non-finite measurements and commands, a period without a command,
the detector disabled for a while, reset in flight). Every stratum but hover loses a rotor."""

ALLOWANCE_TOL = 2.35
"""The allowance's tolerance in units of the residual's: model_error (0.35) times the filtered
measured acceleration's, plus the timing term's, a difference of two of its values (2)."""

DETECT_WITHIN_S = 0.1
"""s from a rotor's loss to the detector naming it (the scenarios' report delay: found no later than
PX4's failure detector would tell)."""

ATT = [STATE_NAMES.index(n) for n in ("phi", "theta")]
RATES = [STATE_NAMES.index(n) for n in ("phi_dot", "theta_dot", "psi_dot")]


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
    elif stratum == "hover":  # a setpoint that moves: commanded torques the lag and timing allowances must take
        att_ref = np.radians(rng.uniform(-10, 10, 2))
    att = att_ref + np.radians(rng.uniform(-3, 3, 2))
    w = w_ref + rng.normal(0, 0.05, 3)
    f = np.full(n, hover)
    wobble = rng.uniform(0, 0.15) * hover * np.sin(rng.uniform(0.05, 0.6) * np.arange(STEPS)[:, None]
                                                   + rng.uniform(0, 2 * math.pi, n))
    lost = np.zeros((STEPS, n), bool)
    if stratum != "hover":
        i, k = int(rng.integers(n)), int(rng.integers(3, STEPS // 2))
        lost[k:k + (STEPS if rng.random() < 0.6 else int(rng.integers(1, 6))), i] = True
        if rng.random() < 0.3:  # another rotor later: the first finding stays latched
            j, k2 = int(rng.integers(n)), int(rng.integers(k + 10, STEPS))
            lost[k2:, i], lost[k2:, j] = False, True
    low = {int(rng.integers(n)): rng.uniform(0.3, 1.2) for _ in range(2)} if stratum == "floor" else {}
    rate_noise = rng.normal(0, rng.uniform(0, 0.03), (STEPS, 3))
    att_noise = rng.normal(0, math.radians(rng.uniform(0, 0.5)), (STEPS, 2))
    edge = rng.random((STEPS, 4)) if stratum == "edges" else np.ones((STEPS, 4))
    k_off = int(rng.integers(0, STEPS))
    off = range(k_off, k_off + int(rng.integers(3, 15))) if stratum == "edges" else range(0)
    calls = []
    for k in range(STEPS):
        att_m, rates_m = f32(att + att_noise[k]), f32(w + rate_noise[k])
        if edge[k, 0] < 0.04:
            (att_m if edge[k, 0] < 0.015 else rates_m)[k % 2] = (np.nan, np.inf, -np.inf)[k % 3]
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
"""s550: the committed generated/ (where the mutation gate seeds the C's faults); s550-permuted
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
    filtered residual, measured acceleration and allowance within 64 ε of the magnitudes summed (module
    docstring), up to a step the reference calls undecided. The strata's quotas are asserted (found,
    both sides of each gate, the floor, disabled, non-finite, a later rotor held off by the latch):
    agreement is not agreement on nothing."""
    af, lib = libraries[name]
    rng = np.random.default_rng(20260)
    seen = dict(steps=0, compared=0, found=0, tilt_shut=0, tilt_open=0, rate_shut=0, rate_open=0, floored=0,
                disabled=0, nonfinite=0, latched_over=0)
    worst = 0.0
    for stratum, count in STRATA.items():
        for s in range(count):
            ref = LossDetectorReference(af, RULE)
            calls = sequence(rng, ref, af, stratum)
            c, k, comparing, found, before = lib.loss_detector(), -1, True, False, {}
            for call in calls:
                if call[0] == "reset":
                    c.reset(), ref.reset()
                    continue
                if call[0] == "command":
                    c.command(call[1]), ref.command(call[1])
                    continue
                k += 1
                seen["steps"] += 1
                c.step(*call[1:]), ref.step(*call[1:])
                comparing = comparing and ref.decided
                if not comparing:
                    continue
                where = f"{name} {stratum} sequence {s} step {k}"
                assert state(c) == state(ref), f"{where}: C (found, candidate, count) {state(c)} != {state(ref)}"
                tol = ref.residual_tolerance
                for key, factor in (("residual", 1.0), ("measured", 1.0), ("allowance", ALLOWANCE_TOL)):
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
                seen["latched_over"] += bool(ref.detected) and ref.candidate not in (0, ref.detected) and \
                    ref.count >= RULE.periods
                found = found or bool(ref.detected)
                before = g
            seen["found"] += found
    print(f"{name}: {seen}; largest difference {worst:.3f} of its tolerance")
    assert seen["compared"] >= 0.97 * seen["steps"], seen
    assert seen["found"] >= 40 and seen["latched_over"] >= 1, seen
    assert min(seen[k] for k in ("tilt_shut", "tilt_open", "rate_shut", "rate_open")) >= 15, seen
    assert min(seen[k] for k in ("floored", "disabled", "nonfinite")) >= 20, seen


def test_binding_is_the_header_struct():
    """verify/flight/cbind.py's LossDetector lists hexa_loss_detector_t's fields in the header's order
    with their C types and sizes (ctypes reads the struct by offset: a field added or moved in the
    template would read every later one from the wrong bytes)."""
    from hexagen.verify.flight.cbind import LossDetector

    text = (ROOT / "generated" / "hexa_mixer.h").read_text()
    body = text[:text.index("} hexa_loss_detector_t;")].rsplit("typedef struct {", 1)[1]
    fields = re.findall(r"^\s*(float|uint32_t|bool)\s+(\w+)((?:\[\w+\])*);", body, re.M)
    sizes = {"HEXA_NUM_ROTORS": 6, "HEXA_LOSS_TIMING_PERIODS": RULE.timing_periods}
    ctype = {"float": "c_float", "uint32_t": "c_uint", "bool": "c_bool"}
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
