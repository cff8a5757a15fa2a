"""Airframe loading: the shipped files load; broken files are rejected with one line naming
the file, the field and the rule, exit code 2 and no traceback."""

import re
import subprocess
import sys

import pytest

from conftest import AIRFRAMES, ROOT
from hexagen.model.airframe import AirframeError, load_airframe

BASE = (AIRFRAMES / "s550.toml").read_text()


def edit(old: str, new: str):
    def apply(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, 1)
    return apply


def drop_rotor(text: str) -> str:
    i = text.rindex("[[rotor]]")
    return text[:i]


def all_same_spin(text: str) -> str:
    return text.replace('spin = "ccw"', 'spin = "cw"')


# (id, transformation of s550.toml, field named, rule text)
BROKEN = [
    ("missing-key", edit("mass = 1.7118", "#"), "vehicle.mass", "missing required key"),
    ("unknown-key", edit("mass = 1.7118", "mass = 1.7118\nmas = 2"), "vehicle.mas", "unknown key"),
    ("unknown-section", edit("[vehicle]", "[extra]\na = 1\n[vehicle]"), "extra", "unknown key"),
    ("typo-tuning", edit("gamma = 38.9", "gama = 38.9"), "controller.z.gama", "unknown key"),
    ("wrong-type", edit("mass = 1.7118", 'mass = "heavy"'), "vehicle.mass", "must be a number"),
    ("bool-number", edit("mass = 1.7118", "mass = true"), "vehicle.mass", "must be a number"),
    ("nan", edit("mass = 1.7118", "mass = nan"), "vehicle.mass", "must be finite"),
    ("inf", edit("arm_length = 0.2675", "arm_length = inf"), "vehicle.arm_length", "must be finite"),
    ("mass-zero", edit("mass = 1.7118", "mass = 0.0"), "vehicle.mass", "must be > 0"),
    ("mass-negative", edit("mass = 1.7118", "mass = -1.0"), "vehicle.mass", "must be > 0"),
    ("inertia-len", edit("inertia = [0.0185, 0.0185, 0.0352]", "inertia = [0.0185, 0.0185]"),
     "vehicle.inertia", "list of 3"),
    ("inertia-triangle", edit("inertia = [0.0185, 0.0185, 0.0352]", "inertia = [0.01, 0.01, 0.05]"),
     "vehicle.inertia", "triangle inequality"),
    ("too-weak", edit("thrust_max = 9.0", "thrust_max = 2.0"), "motor.thrust_max", "cannot lift"),
    ("thrust-order", edit("thrust_min = 0.0", "thrust_min = 9.5"), "motor.thrust_min", "< motor.thrust_max"),
    ("thrust-equal", edit("thrust_min = 0.0", "thrust_min = 9.0"), "motor.thrust_min", "< motor.thrust_max"),
    ("thr-mdl-fac", edit("thrust_model_factor = 0.3", "thrust_model_factor = 1.5"),
     "motor.thrust_model_factor", "in [0, 1]"),
    ("five-rotors", drop_rotor, "rotor", "exactly 6"),
    ("same-spin", all_same_spin, "rotor", "rank 3 < 4"),
    ("colinear-rotors", lambda t: re.sub(r"angle_deg = [0-9.]+", "angle_deg = 0.0", t), "rotor", "rank"),
    ("bad-spin", edit('spin = "cw"', 'spin = "clockwise"'), "rotor[1].spin", 'must be "cw" or "ccw"'),
    ("dup-channel", edit("channel = 2", "channel = 1"), "rotor.channel", "each output channel 1..6 once"),
    ("channel-range", edit("channel = 2", "channel = 7"), "rotor[2].channel", "integer in 1..6"),
    ("noise-negative", edit("angle_std    = [0.013,", "angle_std    = [-0.013,"), "noise.angle_std[0]",
     "must be >= 0"),
    ("noise-unknown", edit("[noise]\n", "[noise]\nbias = [0.0, 0.0, 0.0]\n"), "noise.bias", "unknown key"),
    ("noise-missing", edit("rate_tau     = [0.0, 0.0, 0.0]", ""), "noise.rate_tau", "missing required key"),
    ("Q-not-symmetric", edit("Q = [57.31, 16.35]", "Q = [[57.31, 1.0], [0.0, 16.35]]"),
     "controller.z.Q", "symmetric"),
    ("Q-indefinite", edit("Q = [57.31, 16.35]", "Q = [57.31, -16.35]"), "controller.z.Q",
     "positive semi-definite"),
    ("Q-size", edit("Q = [57.31, 16.35]", "Q = [57.31, 16.35, 1.0]"), "controller.z.Q", "list of 2"),
    ("R-zero", edit("R = 0.1413", "R = 0.0"), "controller.z.R", "must be > 0"),
    ("R-negative", edit("R = 1.0314", "R = -1.0314"), "controller.psi.R", "must be > 0"),
    ("h-zero", edit("h = 0.01 ", "h = 0.0 "), "controller.h", "must be > 0"),
    ("h-negative", edit("h = 0.01 ", "h = -0.01 "), "controller.h", "must be > 0"),
    ("gamma-negative", edit("gamma = 2.79", "gamma = -2.79"), "controller.theta.gamma", "must be >= 0"),
    ("gamma-too-big", edit("gamma = 11.93", "gamma = 45.3"), "controller.psi.gamma",
     "must be < gamma_max = 45.29"),
    ("unstabilisable", edit("Q = [57.31, 16.35]", "Q = [0.0, 16.35]"), "controller.z.Q",
     "does not stabilise"),
    ("discretisation", edit('discretisation = "euler"', 'discretisation = "tustin"'),
     "controller.discretisation", "must be one of 'euler', 'zoh'"),
    ("tilt", edit("max_tilt_deg = 35.0", "max_tilt_deg = 90.0"), "controller.max_tilt_deg", "(0, 90)"),
    ("toml-syntax", edit("mass = 1.7118", "mass = = 1.7118"), "(syntax)", "invalid TOML"),
    ("not-a-table", edit("[controller.z]", "[controller.zz]\n[controller.z]"), "controller.zz",
     "unknown key"),
    # numbers the float32 C cannot hold (beyond FLT_MAX, or subnormal: up to 100 % rounding error)
    ("f32-overflow", edit("thrust_max = 9.0", "thrust_max = 1e39"), "motor.thrust_max", "normal float32"),
    ("f32-subnormal-k", edit("thrust_coefficient = 1.07e-5", "thrust_coefficient = 1e-45"),
     "motor.thrust_coefficient", "normal float32"),
    ("f32-subnormal-inertia", edit("inertia = [0.0185, 0.0185, 0.0352]", "inertia = [1e-40, 1e-40, 1e-40]"),
     "vehicle.inertia[0]", "normal float32"),
    ("f32-just-subnormal", edit("rotor_inertia = 6.0e-5", "rotor_inertia = 1.1e-38"), "vehicle.rotor_inertia",
     "normal float32"),
    ("f32-q-tiny", edit("Q = [57.31, 16.35]", "Q = [57.31, 1e-300]"), "controller.z.Q[1]", "normal float32"),
    # ... and numbers the C computes from them: f/k under the square root, the torques at the input limits
    ("f32-omega-max", edit("thrust_coefficient = 1.07e-5", "thrust_coefficient = 2.6e-38"),
     "motor.thrust_coefficient", "thrust_max / thrust_coefficient"),
    ("f32-torque-range", edit("inertia = [0.0185, 0.0185, 0.0352]", "inertia = [1e34, 1e34, 1.5e34]"),
     "vehicle.inertia", "roll torque reaches"),
    ("f32-gyro-range", edit("rotor_inertia = 6.0e-5", "rotor_inertia = 1e30"), "vehicle.inertia", "reaches 1e+39"),
    ("rotor-drag-negative", edit("rotor_drag = 1.75e-4", "rotor_drag = -1e-4"), "aerodynamics.rotor_drag",
     "must be >= 0"),
    ("rotor-drag-missing", edit("rotor_drag = 1.75e-4", "#"), "aerodynamics.rotor_drag", "missing required key"),
    ("integral-without-limit", edit("gamma = 38.9", "gamma = 38.9\nintegral = 5.0"),
     "controller.z.integral_limit", "missing required key"),
    ("limit-without-integral", edit("gamma = 11.93", "gamma = 11.93\nintegral_limit = 0.5"),
     "controller.psi.integral", "missing required key"),
    ("integral-zero", edit("gamma = 38.9", "gamma = 38.9\nintegral = 0.0\nintegral_limit = 0.5"),
     "controller.z.integral", "must be > 0"),
    ("integral-nan", edit("gamma = 2.79", "gamma = 2.79\nintegral = nan\nintegral_limit = 0.5"),
     "controller.theta.integral", "must be finite"),
    ("integral-limit-range", edit("gamma = 4.321", "gamma = 4.321\nintegral = 0.2\nintegral_limit = 1.5"),
     "controller.phi.integral_limit", "in (0, 1]"),
    ("integral-gamma-too-big", edit("gamma = 11.93", "gamma = 46.0\nintegral = 10.0\nintegral_limit = 0.5"),
     "controller.psi.gamma", "must be < gamma_max = 45.09"),
    ("position-limit-zero", edit("max_tilt_deg = 35.0", "max_tilt_deg = 35.0\nposition_error_limit = 0.0"),
     "controller.position_error_limit", "must be > 0"),
    ("position-limit-type", edit("max_tilt_deg = 35.0", 'max_tilt_deg = 35.0\nposition_error_limit = "far"'),
     "controller.position_error_limit", "must be a number"),
    ("position-limit-huge", edit("max_tilt_deg = 35.0", "max_tilt_deg = 35.0\nposition_error_limit = 5000.0"),
     "controller.position_error_limit", "must be <= 1000 m"),
    # s550's loops: 5.2 deg of far-step tilt per metre of limit (y-phi; x-theta 4.6), 35 deg at 6.69 m
    ("position-limit-tilts", edit("max_tilt_deg = 35.0", "max_tilt_deg = 35.0\nposition_error_limit = 10.0"),
     "controller.position_error_limit",
     "a far step would tilt 52.3 deg in the y-phi loop (linear), beyond max_tilt_deg = 35: must be < 6.69 m, got 10"),
]


@pytest.mark.parametrize("name", ["paper-sim", "s550", "typhoon-h480", "s550-integral"])
def test_shipped_airframes_load(name):
    af = load_airframe(AIRFRAMES / f"{name}.toml")
    assert len(af.rotors) == 6 and af.name == name


def _check(path, field, rule):
    from hexagen.codegen.design import build_design

    with pytest.raises(AirframeError) as info:
        build_design(load_airframe(path))
    msg = str(info.value)
    assert msg.startswith(f"{path}: {field}: "), msg
    assert rule in msg, msg
    assert "\n" not in msg


@pytest.mark.parametrize("case", BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_airframe_is_rejected(tmp_path, case):
    name, transform, field, rule = case
    path = tmp_path / f"{name}.toml"
    path.write_text(transform(BASE))
    _check(path, field, rule)


BORDERLINE = [
    edit("thrust_coefficient = 1.07e-5", "thrust_coefficient = 2.7e-38"),  # f_max / k = 3.33e38 < FLT_MAX
    edit("rotor_inertia = 6.0e-5", "rotor_inertia = 1.2e-38"),  # just above FLT_MIN = 1.17549435e-38
    edit("rotor_inertia = 6.0e-5", "rotor_inertia = 1e29"),  # gyroscopic torque 1e29 * 1e3 * 1e6 = 1e38
]


@pytest.mark.parametrize("i", range(len(BORDERLINE)))
def test_float32_borderline_passes_and_generates(tmp_path, i):
    """Just inside the float32 rule: the design passes and every constant is a finite float32."""
    import numpy as np

    from hexagen.codegen.design import build_design
    from hexagen.codegen.render import render

    path = tmp_path / "edge.toml"
    path.write_text(BORDERLINE[i](BASE))
    files = render(build_design(load_airframe(path)))
    for name in ("hexa_mixer.h", "hexa_controller.c"):
        for lit in re.findall(r"(?<![\w.])(\d+\.\d*(?:e[-+]?\d+)?)f\b", files[name]):
            x = np.float32(float(lit))
            assert np.isfinite(x) and (x == 0 or abs(x) >= np.finfo(np.float32).tiny), (name, lit)


def test_design_numbers_are_float32_checked(designs, airframes):
    """What the design computes (gains, limits) obeys the same rule as the file's numbers."""
    from dataclasses import replace

    from hexagen.codegen.design import _check_float32

    d, af = designs["s550"], airframes["s550"]
    _check_float32(af, d)
    for bad, field in [(replace(d, hover_thrust_n=1e39), "design.hover_thrust_n"),
                       (replace(d, allocation_pinv=[[1.0, 1e-40, 0.0, 0.0]] * 6), "design.allocation_pinv[1]"),
                       (replace(d, subsystems=[replace(d.subsystems[0], L=[1e-42, 1.0]), *d.subsystems[1:]]),
                        "design.subsystems.z.L[0]")]:
        with pytest.raises(AirframeError) as info:
            _check_float32(af, bad)
        assert str(info.value).startswith(f"{af.path}: {field}: must be 0 or a normal float32"), str(info.value)


def test_generate_rejects_overflow_in_one_line(tmp_path):
    bad = tmp_path / "big.toml"
    bad.write_text(BASE.replace("thrust_max = 9.0", "thrust_max = 1e39"))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "hexagen", "generate", "--airframe", str(bad), "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and r.stdout == "" and "Traceback" not in r.stderr
    assert r.stderr.startswith(f"error: {bad}: motor.thrust_max: must be 0 or a normal float32") and \
        r.stderr.count("\n") == 1
    assert not out.exists()


def test_missing_file(tmp_path):
    _check(tmp_path / "nope.toml", "(file)", "no such file")


def test_suite_is_large_enough():
    assert len(BROKEN) >= 20


@pytest.mark.parametrize("command", ["design", "generate"])
def test_cli_reports_one_line_and_exit_2(tmp_path, command):
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE.replace("mass = 1.7118", "mass = -3.0"))
    out = tmp_path / "out"
    args = ["--airframe", str(bad)] + (["--out", str(out)] if command == "generate" else [])
    r = subprocess.run([sys.executable, "-m", "hexagen", command, *args], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stdout == ""
    assert r.stderr == f"error: {bad}: vehicle.mass: must be > 0, got -3\n"
    assert "Traceback" not in r.stderr
    assert not out.exists()


def test_integral_limit_beyond_the_c_input_range_is_rejected(tmp_path):
    """s550-integral's x-theta action may reach 0.6 x 35 deg x |K - γL|_theta at γ up to γ_limit =
    886 m/s^2-equivalent; 0.7 would reach 1034, beyond HEXA_LIMIT_ACCEL_MPS2 = 1000, where the
    next step would refuse its own integrator."""
    path = tmp_path / "wide.toml"
    text = (AIRFRAMES / "s550-integral.toml").read_text()
    path.write_text(edit("integral_limit = 0.6", "integral_limit = 0.7")(text))
    _check(path, "controller.theta.integral_limit", "beyond the C's input range for it, HEXA_LIMIT_ACCEL_MPS2 = 1000")


def test_docs_count_the_broken_files():
    """docs/verification.md's count of broken airframe files is BROKEN's."""
    text = " ".join((ROOT / "docs" / "verification.md").read_text().split())
    m = re.search(r"- (\d+) broken airframe files \(`BROKEN` in `tests/test_airframe.py`\)", text)
    assert m, "docs/verification.md: the broken-files sentence is gone"
    assert int(m.group(1)) == len(BROKEN)
