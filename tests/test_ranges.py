"""Tolerances probed (issue 25 item 6): a value just outside each range is caught.

tests/test_airframe.py's BROKEN table shows each rule of the airframe reader (model/airframe.py)
rejecting a value, mostly far from its boundary, so a rule whose boundary had moved a little, or
whose ``<=`` had become ``<``, would still pass it. Here every range the reader enforces is
probed at its boundary: the nearest value inside must load, the nearest value outside must raise
`AirframeError` naming the field and the rule. "Nearest" is the nearest float the rules allow:
``math.nextafter`` of a closed boundary; the boundary itself for an open one (> 0, (0, 90),
< gamma_max); and at 0, where the float32 rule admits nothing between 0 and ±FLT_MIN, ±FLT_MIN
(a value closer to 0 would be caught by the float32 rule, not by the range). The boundaries are
the rules' stated meanings (90 deg, 360 deg, 1 s, 1000 m, 1, m g, the normal float32 range from
numpy), not the reader's constants; only the envelope's bounds are taken from `envelope_rules`,
and the test is that the reader applies that table at both ends of each key, and the generated
C's hexa_envelope_check the same ends in float32. γ < γ_max, the design's rule, is probed on
`build_design`.

The oracle's tolerance (verify/oracle/reference.py: TOL_FACTOR ε times the magnitudes the C's
arithmetic works with) is probed too: a C whose x-theta pitch-angle gain is off by 1e-4, a
relative error of 1678 ε, fails tests/test_equivalence.py's check at the shipped factor and would
pass it at a factor 100 times wider. So the factor is tight enough to matter.

Not probed, as no value just inside them exists on its own: motor.thrust_min < motor.thrust_max
(implied by 6 thrust_min < m g < 6 thrust_max), the float32 rule on m g from above (implied by
6 thrust_max > m g and 6 thrust_max <= FLT_MAX) and on cos(max_tilt_deg) (normal for every tilt
in (0, 90)).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import NamedTuple

import numpy as np
import pytest

from conftest import AIRFRAMES
from hexagen.model.airframe import AirframeError, envelope_rules, load_airframe

BASE = (AIRFRAMES / "s550.toml").read_text()
FLT_MIN = float(np.finfo(np.float32).tiny)  # the smallest normal float32
FLT_MAX = float(np.finfo(np.float32).max)


def up(x: float) -> float:
    return math.nextafter(x, math.inf)


def down(x: float) -> float:
    return math.nextafter(x, -math.inf)


def below(x: float) -> float:
    """The nearest number below x the float32 rule admits (-FLT_MIN below 0)."""
    return -FLT_MIN if x == 0 else down(x)


def last_false(pred, x: float) -> float:
    """The largest float near x where the monotone (false, then true) predicate is still false."""
    while pred(x):
        x = down(x)
    while not pred(up(x)):
        x = up(x)
    return x


def toml(v) -> str:
    return str(v) if isinstance(v, int) else repr(float(v))  # repr: the shortest text that round-trips


def write(tmp_path, edits, text: str = BASE, extra: str = ""):
    """s550.toml with each (old, new) of `edits` applied (old must occur once), plus `extra` appended."""
    for old, new in edits:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = tmp_path / "af.toml"
    path.write_text(text + extra)
    return path


def assert_caught(path, field: str, rule: str):
    with pytest.raises(AirframeError) as info:
        load_airframe(path)
    assert info.value.field == field and rule in info.value.rule, str(info.value)
    assert str(info.value).startswith(f"{path}: {field}: "), str(info.value)


# ----------------------------------------------------------------- the reader's ranges

class Probe(NamedTuple):
    id: str
    old: str  # text of s550.toml replaced ...
    new: str  # ... by this, {} the value
    field: str  # the field the error must name
    rule: str  # and a fragment of its rule
    inside: tuple  # values that must load
    outside: tuple  # values that must be caught
    also: tuple = ()  # further (old, new) edits the probe needs


_INTEGRAL = "gamma = 4.321\nintegral = 0.2\nintegral_limit = {}"  # integral action on y-phi, limit the value
_LIMIT = "max_tilt_deg = 35.0\nposition_error_limit = {}"

W = 1.7118 * 9.81  # s550's m g, as the reader computes it
T_LIFT = last_false(lambda x: 6 * x > W, W / 6)  # largest thrust_max that cannot lift: 6 thrust_max <= m g
T_IDLE = last_false(lambda x: 6 * x >= W, W / 6)  # largest thrust_min below hover: 6 thrust_min < m g
K_OMEGA = up(last_false(lambda k: 9.0 / k <= FLT_MAX, 9.0 / FLT_MAX))  # smallest k with f_max / k <= FLT_MAX
T_SIX = last_false(lambda x: 6 * x > FLT_MAX, FLT_MAX / 6)  # largest thrust_max with 6 thrust_max <= FLT_MAX

PROBES = [
    # "pos": > 0, so 0 is outside and FLT_MIN (the float32 rule's smallest) inside
    *[Probe(f"{f}-pos", f"{k} = {v}", f"{k} = {{}}", f"{s}.{k}", "must be > 0", (FLT_MIN,), (0.0, -FLT_MIN))
      for s, k, v, f in [("vehicle", "mass", "1.7118", "mass"), ("vehicle", "arm_length", "0.2675", "arm"),
                         ("vehicle", "gravity", "9.81", "gravity"), ("motor", "yaw_coefficient", "0.0147", "yaw-coef"),
                         ("controller", "h", "0.01", "h"), ("controller", "max_tilt_deg", "35.0", "max-tilt")]],
    Probe("thrust-max-pos", "thrust_max = 9.0", "thrust_max = {}", "motor.thrust_max", "must be > 0", (), (0.0,)),
    Probe("thrust-coef-pos", "thrust_coefficient = 1.07e-5", "thrust_coefficient = {}", "motor.thrust_coefficient",
          "must be > 0", (), (0.0,)),
    Probe("inertia-pos", "inertia = [0.0185, 0.0185, 0.0352]", "inertia = [0.0185, 0.0185, {}]",
          "vehicle.inertia[2]", "must be > 0", (FLT_MIN,), (0.0,)),
    Probe("position-limit-pos", "max_tilt_deg = 35.0", _LIMIT, "controller.position_error_limit", "must be > 0",
          (FLT_MIN,), (0.0,)),
    # "nonneg": >= 0, so 0 is inside and -FLT_MIN outside
    *[Probe(f"{k}-nonneg", f"{k} = {v}", f"{k} = {{}}", f"{s}.{k}", "must be >= 0", (0.0,), (-FLT_MIN,))
      for s, k, v in [("vehicle", "rotor_inertia", "6.0e-5"), ("motor", "thrust_min", "0.0"),
                      ("motor", "time_constant", "0.02"), ("aerodynamics", "air_density", "1.225"),
                      ("aerodynamics", "rotor_drag", "1.75e-4")]],
    Probe("drag-area-nonneg", "drag_area = [0.03,", "drag_area = [{},", "aerodynamics.drag_area[0]", "must be >= 0",
          (0.0,), (-FLT_MIN,)),
    *[Probe(f"noise-{k}", f"{k}{pad} = [{v},", f"{k}{pad} = [{{}},", f"noise.{k}[0]", "must be >= 0", (0.0,),
            (-FLT_MIN,))
      for k, pad, v in [("position_std", "", "0.053"), ("position_tau", "", "2.1"), ("velocity_std", "", "0.058"),
                        ("velocity_tau", "", "1.4"), ("angle_std", "   ", "0.013"), ("angle_tau", "   ", "1.8"),
                        ("rate_std", "    ", "0.079"), ("rate_tau", "    ", "0.0")]],
    # closed and open ranges
    Probe("thr-mdl-fac", "thrust_model_factor = 0.3", "thrust_model_factor = {}", "motor.thrust_model_factor",
          "must be in [0, 1]", (0.0, 1.0), (-FLT_MIN, up(1.0))),
    Probe("angle-deg", "angle_deg = 0.0", "angle_deg = {}", "rotor[4].angle_deg", "must be in [-360, 360]",
          (-360.0, 360.0), (down(-360.0), up(360.0))),
    Probe("channel-low", "channel = 1\n", "channel = {}\n", "rotor[1].channel", "must be an integer in 1..6",
          (1,), (0,)),
    Probe("channel-high", "channel = 6\n", "channel = {}\n", "rotor[6].channel", "must be an integer in 1..6",
          (6,), (7,)),
    Probe("h-max", "h = 0.01 ", "h = {} ", "controller.h", "must be <= 1 s", (1.0,), (up(1.0),)),
    Probe("max-tilt-90", "max_tilt_deg = 35.0", "max_tilt_deg = {}", "controller.max_tilt_deg", "must be in (0, 90)",
          (down(90.0),), (90.0,)),
    Probe("position-limit-max", "max_tilt_deg = 35.0", _LIMIT, "controller.position_error_limit",
          "must be <= 1000 m", (1000.0,), (up(1000.0),)),
    Probe("R-pos", "R = 0.1413", "R = {}", "controller.z.R", "must be > 0", (FLT_MIN,), (0.0,)),
    Probe("gamma-nonneg", "gamma = 11.93", "gamma = {}", "controller.psi.gamma", "must be >= 0", (0.0,), (-FLT_MIN,)),
    Probe("integral-pos", "gamma = 4.321", "gamma = 4.321\nintegral = {}\nintegral_limit = 0.5",
          "controller.phi.integral", "must be > 0", (FLT_MIN,), (0.0,)),
    Probe("integral-limit", "gamma = 4.321", _INTEGRAL, "controller.phi.integral_limit", "must be in (0, 1]",
          (FLT_MIN, 1.0), (0.0, up(1.0))),
    # rules that relate fields: the thrust range against the weight, the triangle inequality
    Probe("lift", "thrust_max = 9.0", "thrust_max = {}", "motor.thrust_max", "cannot lift the vehicle",
          (up(T_LIFT),), (T_LIFT,)),
    Probe("idle-below-hover", "thrust_min = 0.0", "thrust_min = {}", "motor.thrust_min",
          "already exceed the weight", (T_IDLE,), (up(T_IDLE),)),
    *[Probe(f"triangle-{axis}", "inertia = [0.0185, 0.0185, 0.0352]", f"inertia = {vec}", "vehicle.inertia",
            "triangle inequality", (0.0185 + 0.0352,), (up(0.0185 + 0.0352),))  # the largest = the sum of the others
      for axis, vec in [("x", "[{}, 0.0185, 0.0352]"), ("y", "[0.0185, {}, 0.0352]"), ("z", "[0.0185, 0.0352, {}]")]],
    # the float32 rule: 0 or FLT_MIN <= |x| <= FLT_MAX, on a number of the file ...
    Probe("f32-max", "air_density = 1.225", "air_density = {}", "aerodynamics.air_density", "normal float32",
          (FLT_MAX,), (up(FLT_MAX),)),
    Probe("f32-min", "air_density = 1.225", "air_density = {}", "aerodynamics.air_density", "normal float32",
          (FLT_MIN,), (down(FLT_MIN),)),
    Probe("f32-min-negative", "angle_deg = 0.0", "angle_deg = {}", "rotor[4].angle_deg", "normal float32",
          (-FLT_MIN,), (math.nextafter(-FLT_MIN, 0.0),)),
    # ... and on what the C computes from them
    Probe("f32-omega-max", "thrust_coefficient = 1.07e-5", "thrust_coefficient = {}", "motor.thrust_coefficient",
          "thrust_max / thrust_coefficient", (K_OMEGA,), (down(K_OMEGA),)),
    Probe("f32-six-thrust-max", "thrust_max = 9.0", "thrust_max = {}", "motor.thrust_max", "6 thrust_max",
          (T_SIX,), (up(T_SIX),), also=(("thrust_coefficient = 1.07e-5", "thrust_coefficient = 1.0"),)),
    Probe("f32-hover-min", "gravity = 9.81", "gravity = {}", "vehicle.mass", "mass * gravity",
          (1.0,), (down(1.0),), also=(("mass = 1.7118", f"mass = {FLT_MIN!r}"),)),
]


@pytest.mark.parametrize("probe", PROBES, ids=[p.id for p in PROBES])
def test_reader_range_boundary(tmp_path, probe):
    """The nearest value inside the rule loads; the nearest outside is caught, naming the field and rule."""
    for value in probe.inside:
        path = write(tmp_path, [(probe.old, probe.new.format(toml(value))), *probe.also])
        load_airframe(path)
    for value in probe.outside:
        path = write(tmp_path, [(probe.old, probe.new.format(toml(value))), *probe.also])
        assert_caught(path, probe.field, probe.rule)


def test_probes_cover_every_bounded_field():
    """Each number of the schema is probed at its bound (a new field needs a probe here)."""
    from hexagen.model.airframe import _SCHEMA, NOISE_KEYS

    probed = {p.field.split("[")[0] for p in PROBES}
    numbers = {f"{s}.{k}" for s, fields in _SCHEMA.items() for k, kind in fields.items()
               if kind not in ("str", "table")}
    numbers |= {"controller.position_error_limit", *(f"noise.{k}" for k in NOISE_KEYS)}
    assert numbers <= probed, numbers - probed


# ----------------------------------------------------------------- the envelope's table, both ends of each key

_IDLE = ("thrust_min = 0.0 ", "thrust_min = 0.9 ")  # an idle thrust: the collective's floor is then above 0
ENVELOPE_BASES = {"s550": [], "s550-idle": [_IDLE]}


def _rules(tmp_path, base: str) -> dict:
    af = load_airframe(write(tmp_path, ENVELOPE_BASES[base]))
    return envelope_rules(af.mass, af.gravity, af.thrust_min, af.thrust_max, af.max_tilt_deg)


ENVELOPE_KEYS = tuple(envelope_rules(1.0, 9.81, 0.0, 9.0, 35.0))


@pytest.mark.parametrize("base", ENVELOPE_BASES)
@pytest.mark.parametrize("key", ENVELOPE_KEYS)
def test_envelope_range_is_enforced_at_both_ends(tmp_path, key, base):
    """The reader admits each [envelope] key on its whole declared range [lo, hi] and nothing beyond."""
    lo, hi = _rules(tmp_path, base)[key]
    assert lo < hi, (key, lo, hi)
    for value in (lo, hi):
        af = load_airframe(write(tmp_path, ENVELOPE_BASES[base], extra=f"\n[envelope]\n{key} = {value!r}\n"))
        assert af.envelope[key] == value
    for value in (below(lo), up(hi)):
        path = write(tmp_path, ENVELOPE_BASES[base], extra=f"\n[envelope]\n{key} = {value!r}\n")
        assert_caught(path, f"envelope.{key}", "must be in [")


def test_envelope_keys_are_the_readers():
    from hexagen.model.airframe import ENVELOPE_DEFAULTS

    assert set(ENVELOPE_KEYS) == set(ENVELOPE_DEFAULTS)


@pytest.fixture(scope="module")
def s550():
    """s550's airframe and design."""
    from hexagen.codegen.design import build_design

    af = load_airframe(AIRFRAMES / "s550.toml")
    return af, build_design(af)


@pytest.fixture(scope="module")
def s550_c(s550, tmp_path_factory):
    """s550's generated C, compiled and loaded."""
    from hexagen.codegen.render import generate
    from hexagen.verify.flight.cbind import Generated

    folder = tmp_path_factory.mktemp("ranges-s550") / "out"
    generate(s550[1], folder)
    return Generated(folder)


C_ENVELOPE = {"tilt_max_rad": "tilt_max_deg", "speed_xy_mps": "speed_xy", "speed_up_mps": "speed_up",
              "speed_down_mps": "speed_down", "accel_xy_mps2": "accel_xy", "accel_up_mps2": "accel_up",
              "accel_down_mps2": "accel_down", "jerk_mps3": "jerk", "thrust_min": "thrust_min",
              "thrust_max": "thrust_max"}
"""hexa_envelope_t's fields (cbind.ENVELOPE_FIELDS) and the [envelope] key each holds (the bandwidth is
the C's constant, not a field)."""


@pytest.mark.parametrize("c_field", C_ENVELOPE)
def test_c_envelope_check_refuses_just_outside(s550, s550_c, c_field):
    """hexa_envelope_check admits the float32 of each end of the reader's range and clamps the next
    float32 beyond it back to that end (HEXA_SATURATED)."""
    from hexagen.verify.flight.cbind import ENVELOPE_FIELDS

    assert set(C_ENVELOPE) == set(ENVELOPE_FIELDS)
    af, g = s550[0], s550_c
    lo, hi = envelope_rules(af.mass, af.gravity, af.thrust_min, af.thrust_max, af.max_tilt_deg)[C_ENVELOPE[c_field]]
    if c_field == "tilt_max_rad":
        lo, hi = math.radians(lo), math.radians(hi)
    for end, direction in ((lo, -np.inf), (hi, np.inf)):
        inside = np.float32(end)
        outside = np.nextafter(inside, np.float32(direction))
        env = g.envelope(**{c_field: inside})
        assert g.lib.hexa_envelope_check(env) == 0 and getattr(env, c_field) == inside, (c_field, inside)
        env = g.envelope(**{c_field: outside})
        assert g.lib.hexa_envelope_check(env) == 1 and getattr(env, c_field) == inside, (c_field, outside)


# ----------------------------------------------------------------- gamma < gamma_max (the design's rule)

@pytest.mark.parametrize("sub, line", [("z", "gamma = 38.9"), ("psi", "gamma = 11.93"), ("theta", "gamma = 2.79"),
                                       ("phi", "gamma = 4.321")], ids=["z", "psi", "theta", "phi"])
def test_gamma_max_is_open(tmp_path, s550, sub, line):
    """γ < γ_max: γ = γ_max (1 - 1e-9) designs, γ = γ_max is refused naming the field. On s550 without its
    [noise] table: the noise prediction's loop (the vehicle with the motors' lag) is not Schur that close
    to the design model's γ_max (the next test)."""
    from hexagen.codegen.design import build_design

    text = BASE[:BASE.index("[noise]")]
    gmax = next(s.gamma_max for s in s550[1].subsystems if s.name == sub)
    inside = build_design(load_airframe(write(tmp_path, [(line, f"gamma = {gmax * (1 - 1e-9)!r}")], text)))
    assert next(s.gamma for s in inside.subsystems if s.name == sub) == gmax * (1 - 1e-9)
    with pytest.raises(AirframeError) as info:
        build_design(load_airframe(write(tmp_path, [(line, f"gamma = {gmax!r}")], text)))
    assert info.value.field == f"controller.{sub}.gamma" and info.value.rule.startswith(
        f"must be < gamma_max = {gmax:.6g}"), str(info.value)


def test_a_gamma_the_lagged_loop_cannot_fly_is_refused_in_one_line(tmp_path, s550):
    """With [noise], a γ just below the design model's γ_max whose loop with the motors' lag is unstable
    (no stationary noise to predict): `hexagen design` says so in one line naming controller.theta.gamma,
    exit 2, no traceback (it raised a bare ValueError from the covariance's doubling)."""
    import subprocess
    import sys

    gmax = next(s.gamma_max for s in s550[1].subsystems if s.name == "theta")
    path = write(tmp_path, [("gamma = 2.79", f"gamma = {gmax * (1 - 1e-6)!r}")])
    r = subprocess.run([sys.executable, "-m", "hexagen", "design", "--airframe", str(path)], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "controller.theta.gamma: the loop flown with the motor lag" in lines[0], lines


# ----------------------------------------------------------------- the oracle's tolerance factor

GAIN_ERROR = 1e-4
"""The seeded fault: the x-theta law's pitch-angle gain K_theta[theta] scaled by 1 + GAIN_ERROR in the C
(1678 ε relative, ε = 2⁻²⁴: a constant off in its 5th digit). Of the 24 entries of K and L it is one of the
few whose error of 1e-4 the linear cases see: the magnitudes of a law's terms include the absolute
positions (up to 50 m), so an error of 1e-4 in a position, velocity or rate gain hides in them."""
WIDER = 100
"""The tolerance factor a looser oracle would use, times the shipped one."""
CASES = 400
"""Linear-region controller cases of tests/test_equivalence.py's generator (its first stratum)."""


def _wrong_gain_c(d, folder):
    from hexagen.codegen.render import generate
    from hexagen.verify.flight.cbind import Generated

    def scaled(s):
        if s.name != "theta":
            return s
        i = s.state_names.index("theta")
        return dataclasses.replace(s, K=[k * (1 + GAIN_ERROR) if j == i else k for j, k in enumerate(s.K)])

    generate(dataclasses.replace(d, subsystems=[scaled(s) for s in d.subsystems]), folder)
    return Generated(folder)


def _failures(g, lw, cases) -> int:
    """How many cases test_equivalence.check_controller refuses (the oracle's result recomputed, at the
    tolerance factor reference.TOL_FACTOR holds now)."""
    from hexagen.verify.oracle import reference as R
    from test_equivalence import check_controller

    cfg, failed = g.config(), 0
    for stratum, x, ref, om, gamma, _ in cases:
        for i, gm in enumerate(gamma):
            cfg.gamma[i] = gm
        status, out = g.controller(cfg, x, ref, om)
        try:
            check_controller(lw, R.controller(lw, gamma, x, ref, om), status,
                             np.array([out.wrench.thrust, *out.wrench.torque]), np.array(out.virtual_input),
                             stratum)
        except AssertionError:
            failed += 1
    return failed


def test_tolerance_factor_catches_a_gain_off_by_1e4(s550, s550_c, tmp_path_factory, monkeypatch):
    """At the shipped TOL_FACTOR the equivalence check passes the true C on every case and refuses the
    C with the wrong gain on some; at WIDER times the factor the wrong C passes every case (the
    tolerance then exceeds the fault: 6400 ε > GAIN_ERROR + the float32 rounding)."""
    from hexagen.verify.oracle import reference as R
    from test_equivalence import controller_cases

    af, d = s550[0], s550[1]
    lw = R.law(af, dataclasses.asdict(d))
    cases = list(itertools.islice(controller_cases(lw, 10), CASES))
    assert {c[0] for c in cases} == {"linear"}
    wrong = _wrong_gain_c(d, tmp_path_factory.mktemp("ranges-wrong-gain") / "out")

    assert _failures(s550_c, lw, cases) == 0  # the true C
    caught = _failures(wrong, lw, cases)
    assert caught > 0  # the fault is caught at the shipped factor (28 of the 400 cases)

    monkeypatch.setattr(R, "TOL_FACTOR", WIDER * R.TOL_FACTOR)
    assert _failures(wrong, lw, cases) == 0  # ... and would pass a 100 times wider one
