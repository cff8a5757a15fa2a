"""Every number in the generated C is a design.json field (issue: Design as the single source).

The test reads the generated C as text, with no help from the templates: every ``#define`` with
a numeric value, every numeric table and every other float literal must be found in
design.json under the field its name maps to (HEXA_ + the field in capitals, the per-subsystem
names, or the few older names in `design.C_NAMES`), with the value the C holds equal to the
field rounded to float32. What is not a design number is listed here by name with its own
independent value: mathematical constants, the C API's flag bits, the structural sizes, and the
float literals of the formulas themselves (0, 1/2, 1, 2, 4).
"""

from __future__ import annotations

import json
import math
import re
from collections import Counter

import numpy as np
import pytest

from conftest import AIRFRAME_NAMES
from hexagen.codegen.design import C_NAMES

C_FILES = ("hexa_common.h", "hexa_controller.h", "hexa_controller.c", "hexa_envelope.h", "hexa_envelope.c",
           "hexa_mixer.h", "hexa_mixer.c", "hexa_px4.h",
           "hexa_px4.c")
NUMBER = r"[-+]?(?:0x[0-9a-fA-F]+|\d+\.?\d*(?:[eE][-+]?\d+)?)[fu]?"
FORMULA_LITERALS = {0.0, 0.5, 1.0, 2.0, 4.0}
"""Float literals of the control law's own formulas (v/2, 4 fac rel, clamps to [0, 1])."""

NOT_DESIGN = {
    "HEXA_FLOAT_MAX": float(np.finfo(np.float32).max),
    "HEXA_PI": math.pi,
    "HEXA_TWO_PI": 2 * math.pi,
    "HEXA_PX4_RAD_PER_DEG": math.pi / 180,
    "HEXA_SHAPE_VELOCITY_XY": 0x1, "HEXA_SHAPE_VELOCITY_Z": 0x2,  # the shaper's mode bits (docs/c-api.md)
    "HEXA_PX4_ENVELOPE_PARAMS": 10,  # PX4's MPC_* parameters of the envelope
    "HEXA_MIXER_SAT_ROLL_PITCH": 1, "HEXA_MIXER_SAT_THRUST": 2, "HEXA_MIXER_SAT_YAW": 4,
    "HEXA_MIXER_NO_LOST_MIXER": 0xFF,
    "HEXA_SAT_THRUST_HIGH": 0x8, "HEXA_SAT_THRUST_LOW": 0x10, "HEXA_SAT_ROLL_POS": 0x20, "HEXA_SAT_ROLL_NEG": 0x40,
    "HEXA_SAT_PITCH_POS": 0x80, "HEXA_SAT_PITCH_NEG": 0x100, "HEXA_SAT_YAW_POS": 0x200, "HEXA_SAT_YAW_NEG": 0x400,
    "HEXA_SAT_SHAPED": 0x800,
    "HEXA_ANTI_WINDUP": 1,  # the build switch's default (0 only for the windup scenario's comparison)
    # the PX4 hand-off's flag bits (docs/c-api.md), one bit each in the documented order
    **{f"HEXA_PX4_{n}": 1 << i for i, n in enumerate(
        ("REF_STALE", "REF_HOLD_XY", "REF_HOLD_Z", "REF_HOLD_YAW", "REF_VEL_XY", "REF_VEL_Z", "EST_NO_XY",
         "EST_NO_Z", "EST_NO_VXY", "EST_NO_VZ", "EST_RESET", "REF_GROUND", "EST_NONFINITE", "REF_AHEAD"))},
    "HEXA_PX4_GEOMETRY_AXES": 4,  # roll, pitch, yaw, thrust: the rows of PX4's effectiveness it compares
    "sign": [1, -1, -1],  # FLU to FRD torques: x kept, y and z reversed
    "first": [0, 2], "count": [2, 1],  # the setpoint's axis groups: {x, y} (from 0, two axes) and {z}
}
INDEXED = {
    **{f"HEXA_PX4_TORQUE_SCALE_{a}": ("px4_torque_scale", i) for i, a in enumerate(("ROLL", "PITCH", "YAW"))},
    **{f"HEXA_PX4_SHAPE_{a}": ("px4_shape", i) for i, a in enumerate(("ROLL_PITCH", "YAW", "THRUST"))},
}
"""C names of one entry of a design.json list."""


def _strip_comments(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r"//[^\n]*", " ", text)


def _value(lit: str):
    if lit.lower().startswith("0x"):  # only a u suffix: f is a hex digit (0x...dfu is ...df)
        return int(lit.removesuffix("u"), 16)
    lit = lit.rstrip("fu")
    return float(lit) if re.search(r"[.eE]", lit) else int(lit)


def _expected(name: str, d: dict):
    """The design.json value a C name stands for, or raise KeyError."""
    structural = {"HEXA_NUM_ROTORS": len(d["rotor_channels"]), "HEXA_NUM_STATES": len(d["A_continuous"])}
    if name in NOT_DESIGN:
        return NOT_DESIGN[name]
    if name in structural:
        return structural[name]
    if name in INDEXED:
        field, i = INDEXED[name]
        return d[field][i]
    subs = {s["name"].upper(): s for s in d["subsystems"]}
    m = re.fullmatch(r"HEXA_([KL])_([A-Z]+)", name)
    if m and m.group(2) in subs:
        return subs[m.group(2)][m.group(1)]
    m = re.fullmatch(r"HEXA_INTEGRAL_([A-Z]+)", name)
    if m and m.group(1) in subs:
        return int(subs[m.group(1)]["integral"] is not None)
    m = re.fullmatch(r"HEXA_INTEGRAL_(UPDATE_STATE|UPDATE_INPUT|LIMIT)_([A-Z]+)", name)
    if m and m.group(2) in subs and subs[m.group(2)]["integral"]:
        return subs[m.group(2)]["integral"][m.group(1).lower()]
    m = re.fullmatch(r"HEXA_GAMMA_([A-Z]+)_(DESIGN|LIMIT)", name)
    if m and m.group(1) in subs:
        return subs[m.group(1)]["gamma" if m.group(2) == "DESIGN" else "gamma_limit"]
    for field, cname in C_NAMES.items():
        if cname == name:
            return d[field]
        if isinstance(cname, tuple) and name in cname:
            return d[field][cname.index(name)]
    field = name.removeprefix("HEXA_").lower()
    if field in d:
        return int(d[field], 16) if field == "airframe_id" else d[field]
    raise KeyError(name)


def _same(c_value, expected) -> bool:
    if isinstance(c_value, int) and isinstance(expected, int):
        return c_value == expected
    return np.float32(c_value) == np.float32(expected)


def constants(text: str):
    """(name, value or list of values) of every numeric #define and numeric table, and the
    remaining text (code) with those removed."""
    found = []
    code = _strip_comments(text)
    for m in re.finditer(rf"^#define\s+(HEXA_\w+)\s+({NUMBER})\s*$", code, flags=re.M):
        found.append((m.group(1), _value(m.group(2))))
    code = re.sub(rf"^#define\s+HEXA_\w+\s+{NUMBER}\s*$", " ", code, flags=re.M)
    table = re.compile(r"(?:static\s+)?const\s+\w+\s+(\w+)((?:\[\w*\])+)\s*=\s*\{(.*?)\};", re.S)
    numeric = []
    for m in table.finditer(code):
        items = [v.strip() for v in re.split(r"[,{}]", m.group(3)) if v.strip()]
        if all(re.fullmatch(NUMBER, v) for v in items):  # else a table of names or expressions: code
            found.append((m.group(1), [_value(v) for v in items]))
            numeric.append(m.group(0))
    for t in numeric:
        code = code.replace(t, " ")
    fac = re.search(rf"const float fac = ({NUMBER});", code)
    if fac:
        found.append(("fac", _value(fac.group(1))))
        code = code.replace(fac.group(0), " ")
    return found, code


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_every_c_constant_is_a_design_json_field(name, generated_dirs):
    out = generated_dirs[name]
    d = json.loads((out / "design.json").read_text())
    seen = set()
    for fname in C_FILES:
        found, code = constants((out / fname).read_text())
        for cname, value in found:
            seen.add(cname)
            if cname == "fac":
                expected = d["thrust_model_factor"]
            else:
                try:
                    expected = _expected(cname, d)
                except KeyError:
                    pytest.fail(f"{fname}: {cname} = {value}: no design.json field of that name")
            flat_c = np.ravel(value).tolist()
            flat_e = np.ravel(expected).tolist()
            assert len(flat_c) == len(flat_e), (fname, cname)
            assert all(_same(a, b) for a, b in zip(flat_c, flat_e, strict=True)), (fname, cname, value, expected)
        floats = {float(v.rstrip("f")) for v in re.findall(r"(?<![\w.])\d+\.\d*(?:[eE][-+]?\d+)?f", code)}
        assert floats <= FORMULA_LITERALS, f"{fname}: float literals not in design.json: {floats - FORMULA_LITERALS}"
    # the names the issue called out are there, each under its one name
    for must in ("HEXA_HOVER_THRUST_N", "HEXA_COS_MAX_TILT", "HEXA_ROTOR_OMEGA_MAX_RADPS", "HEXA_TOTAL_THRUST_MIN_N",
                 "HEXA_TOTAL_THRUST_MAX_N", "HEXA_ROTOR_THRUST_MIN_N", "HEXA_ROTOR_THRUST_MAX_N",
                 "HEXA_LIMIT_POSITION_M", "HEXA_MIXER_INPUT_LIMIT", "HEXA_BISECTION_STEPS", "HEXA_PINV",
                 "HEXA_TORQUE_LIMIT_NM", "HEXA_K_Z", "HEXA_GAMMA_PHI_LIMIT"):
        assert must in seen, must


def test_design_values_follow_from_the_airframe(designs, airframes):
    """The derived fields, recomputed here from the airframe's own numbers."""
    for name, d in designs.items():
        af = airframes[name]
        assert d.hover_thrust_n == pytest.approx(af.mass * af.gravity, rel=1e-15)
        assert d.total_thrust_max_n == pytest.approx(6 * af.thrust_max, rel=1e-15)
        assert d.total_thrust_min_n == pytest.approx(6 * af.thrust_min, rel=1e-15)
        assert d.rotor_omega_max_radps ** 2 * af.thrust_coefficient == pytest.approx(af.thrust_max, rel=1e-12)
        assert d.cos_max_tilt == pytest.approx(math.cos(af.max_tilt_deg * math.pi / 180), rel=1e-15)
        assert 0.5 ** d.bisection_steps == float(np.finfo(np.float32).eps) / 2


PX4_NOT_DESIGN = {
    "REQUEST_ID": 1,  # the module's arming-check request id (any value; the commander echoes it)
    "OUTPUT_MOTOR1": 101,  # PX4's output function Motor 1 (src/lib/mixer_module/output_functions.yaml)
    "OUTPUT_FUNCTIONS_MAX": 16,  # PX4's most outputs of one family (PWM_MAIN_FUNC1..16 on SITL)
    "IDLE_STATUS_INTERVAL_US": 1_000_000,  # hexa_control_status at 1 Hz while idle
    "MAV_TYPE": 13,  # MAVLink's MAV_TYPE_HEXAROTOR
    "HEXA_EN": 1,  # the airframe enables the module
}


def _float_literals(code: str) -> set[float]:
    return {float(v.rstrip("f")) for v in re.findall(r"(?<![\w.])\d+\.\d*(?:[eE][-+]?\d+)?f?(?![\w.])", code)}


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_every_generated_file_is_walked(name, generated_dirs):
    """Every file `make generate` writes, PX4's included, carries no number that is not a design.json
    field (or listed above with its own value): the C by test_every_c_constant_is_a_design_json_field,
    the rest here; a new kind of file fails until it is classified."""
    out = generated_dirs[name]
    d = json.loads((out / "design.json").read_text())
    subs = {s["name"].upper(): s for s in d["subsystems"]}
    walked, seen = set(), Counter()
    for path in sorted(p for p in out.rglob("*") if p.is_file()):
        rel = path.relative_to(out).as_posix()
        text = path.read_text()
        walked.add(rel)
        if rel in C_FILES or rel == "design.json":
            continue  # the C: the test above; design.json: the source itself
        if rel.endswith((".cpp", ".hpp")):
            code = _strip_comments(text)
            for cname, lit in re.findall(rf"constexpr\s+\w+\s+(\w+)\s*=\s*({NUMBER})\s*;", code):
                seen[cname] += 1
                want = round(d["h"] * 1e6) if cname == "PERIOD_US" else PX4_NOT_DESIGN.get(cname)
                assert want is not None and _value(lit) == want, (rel, cname, lit)
            prose = {round(d["h"] * 1e3, 3), round(d["px4_setpoint_timeout_us"] / 1e6, 3)}  # the module's docs
            assert _float_literals(code) <= FORMULA_LITERALS | prose, (rel, _float_literals(code) - FORMULA_LITERALS)
        elif rel.endswith(".yaml"):
            for sname, body in re.findall(r"^ {8}HEXA_GAMMA_([A-Z]+):\n((?: {12}.*\n)+)", text, flags=re.M):
                s = subs[sname]
                seen[f"gamma {sname}"] += 1
                fields = dict(re.findall(r"^ {12}(default|min|max): (\S+)$", body, flags=re.M))
                assert float(fields["default"]) == float(f"{s['gamma']:.6g}"), (rel, sname)
                assert float(fields["max"]) == float(f"{s['gamma_limit']:.6g}"), (rel, sname)
                assert float(fields["min"]) == 0.0
                prose = {float(f"{s['gamma']:.6g}"), float(f"{s['gamma_limit']:.6g}"), d["h"]}
                assert _float_literals(body) - {0.0} <= prose, (rel, sname)
            rest = re.sub(r"^ {8}HEXA_GAMMA_[A-Z]+:\n(?: {12}.*\n)+", "", text, flags=re.M)
            assert not _float_literals(re.sub(r"^#.*$", "", rest, flags=re.M)), rel  # else integers: enums, flags
        elif rel == "px4/ROMFS/airframe":
            params = dict(re.findall(r"^param set-default (\S+) (\S+)$", text, flags=re.M))
            seen["airframe params"] += len(params)
            for p, v in params.items():
                if re.fullmatch(r"CA_ROTOR\d+_(PX|PY|KM|CT)|CA_ROTOR_COUNT", p):
                    continue  # tests/test_px4_geometry.py: from the airframe's rotors
                if m := re.fullmatch(r"PWM_MAIN_FUNC(\d)", p):
                    assert int(v) == 100 + int(m.group(1)), p  # PX4's output function Motor n is 100 + n
                elif p == "THR_MDL_FAC":
                    assert float(v) == round(d["thrust_model_factor"], 4), p
                elif p == "MPC_THR_HOVER":  # PX4's collective thrust is linear in force: m g / (6 f_max)
                    assert float(v) == round(d["hover_thrust_n"] / d["total_thrust_max_n"], 4), p
                else:
                    assert int(v) == PX4_NOT_DESIGN[p], p
        elif rel == ".hexagen-manifest":  # the list of the files written (the folder is replaced whole)
            assert set(text.split()) <= {q.relative_to(out).as_posix() for q in out.rglob("*") if q.is_file()}, rel
        elif rel.endswith((".msg", "Kconfig", "CMakeLists.txt")):
            code = re.sub(r"cmake_minimum_required\(VERSION [\d.]+\)", "", re.sub(r"#.*$", "", text, flags=re.M))
            assert not _float_literals(code), rel  # (a CMake version is not a number of the design)
        else:
            pytest.fail(f"{rel}: a generated file no test walks")
    assert set(C_FILES) | {"design.json", "px4/ROMFS/airframe"} <= walked
    assert seen["PERIOD_US"] == 1 and all(seen[f"gamma {n}"] == 1 for n in subs) and seen["airframe params"] > 30, seen
