"""hexa_px4_check_geometry (hexa_px4.c): PX4's CA_ROTOR* layout against the design's shape.

The reference here is written from PX4's control allocator alone (ActuatorEffectivenessRotors
builds the effectiveness, ControlAllocationPseudoInverse its pseudo-inverse and the scales, as
codegen/px4.py's docstring describes them), in float64 with numpy's own pseudo-inverse; the
layouts are PX4's SIH hexacopter (Hexa-X) and each shipped airframe's rotors written as
CA_ROTOR* entries from its angles, spins, arm length and coefficients (not from hexagen's M).
"""

import ctypes as C
import json
import math

import numpy as np
import pytest

from conftest import AIRFRAME_NAMES
from hexagen.verify.flight.cbind import Generated

SIH_PX = [0.866, 0.0, -0.866, -0.866, 0.0, 0.866]
SIH_PY = [0.5, 1.0, 0.5, -0.5, -1.0, -0.5]
SIH_KM = [0.05, -0.05, 0.05, -0.05, 0.05, -0.05]
SIH_CT = [6.5] * 6
"""PX4's SIH hexacopter (Hexa-X): CA_ROTOR0..5_PX, _PY, _KM, _CT."""

OK, ERR_NULL, ERR_NONFINITE, ERR_RANGE = 0, -1, -2, -3


def px4_shape(px, py, km, ct):
    """PX4's scales of a CA_ROTOR* layout, times its units: [roll/pitch scale x mean CT x mean
    radius, yaw scale x mean CT x mean |KM|, thrust scale x mean CT]. Effectiveness per rotor
    (axis (0, 0, -1), FRD): moment CT (r x axis) - CT KM axis, force CT axis; mix = pinv(E);
    roll/pitch scale the larger of sqrt(|col|² / (n_nonzero / 2)) (entries above 1e-3), yaw the
    largest entry of its column, thrust the mean |entry| over entries above FLT_EPSILON; a
    column with no such entry has scale 1."""
    n = len(px)
    axis = np.array([0.0, 0.0, -1.0])
    E = np.zeros((6, n))
    for i in range(n):
        r = np.array([px[i], py[i], 0.0])
        E[0:3, i] = ct[i] * np.cross(r, axis) - ct[i] * km[i] * axis
        E[3:6, i] = ct[i] * axis
    mix = np.linalg.pinv(E)
    rp = []
    for j in (0, 1):
        nz = np.count_nonzero(np.abs(mix[:, j]) > 1e-3)
        rp.append(math.sqrt(np.sum(mix[:, j] ** 2) / (nz / 2)) if nz else 1.0)
    yaw = np.max(mix[:, 2])
    col = np.abs(mix[:, 5])
    nz = np.count_nonzero(col > np.finfo(np.float32).eps)
    thrust = col.sum() / nz if nz else 1.0
    ct_mean = np.mean(ct)
    return np.array([max(rp) * ct_mean * np.mean(np.hypot(px, py)), yaw * ct_mean * np.mean(np.abs(km)),
                     thrust * ct_mean])


def airframe_layout(af):
    """The airframe's rotors as CA_ROTOR* entries: FLU angle α from the nose, counter-clockwise,
    is FRD (L cos α, -L sin α); KM = +c for a CCW rotor, -c for a CW one; CT = f_max."""
    a = np.radians([r.angle_deg for r in af.rotors])
    km = [af.yaw_coefficient if r.spin == "ccw" else -af.yaw_coefficient for r in af.rotors]
    return (list(af.arm_length * np.cos(a)), list(-af.arm_length * np.sin(a)), km, [af.thrust_max] * len(a))


def turned(layout, deg):
    px, py, km, ct = layout
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return ([c * x - s * y for x, y in zip(px, py, strict=True)],
            [s * x + c * y for x, y in zip(px, py, strict=True)], km, ct)


SIH = (SIH_PX, SIH_PY, SIH_KM, SIH_CT)
REGULAR = [1 / math.sqrt(6), 1 / 6, 1 / 6]
"""A regular hexagon of alike rotors with alternating spins: roll/pitch 1 / (√6 L CT) (Σy² = 3 L²
over 4 or 6 rotors), yaw 1 / (6 CT |KM|), thrust 1 / (6 CT)."""


@pytest.fixture(scope="module")
def built(generated_dirs):
    return {n: Generated(folder) for n, folder in generated_dirs.items()}


def check(g, layout, n=None):
    status, shape = g.px4_check_geometry(*layout, n=n)
    return status, shape


# --- the design's numbers -------------------------------------------------------------------------

@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_design_shape_is_the_reference(designs, airframes, generated_dirs, name):
    """design.json px4_shape is the reference's shape of the airframe's own rotors, the header
    holds it as HEXA_PX4_SHAPE_* (float32), with the tolerance and the limits beside it."""
    d = designs[name]
    ref = px4_shape(*airframe_layout(airframes[name]))
    np.testing.assert_allclose(d.px4_shape, ref, rtol=1e-12)
    np.testing.assert_allclose(d.px4_shape, REGULAR, rtol=1e-12)  # every shipped airframe is a regular hexagon
    folder = generated_dirs[name]
    dj = json.loads((folder / "design.json").read_text())
    text = (folder / "hexa_px4.h").read_text()

    def define(macro):
        return text.split(f"#define {macro} ")[1].split()[0]

    for macro, v in (("HEXA_PX4_SHAPE_ROLL_PITCH", dj["px4_shape"][0]), ("HEXA_PX4_SHAPE_YAW", dj["px4_shape"][1]),
                     ("HEXA_PX4_SHAPE_THRUST", dj["px4_shape"][2]),
                     ("HEXA_PX4_SHAPE_TOLERANCE", dj["px4_shape_tolerance"]),
                     ("HEXA_PX4_GRAM_PIVOT_MIN", dj["px4_gram_pivot_min"]),
                     ("HEXA_PX4_MIX_NONZERO", dj["px4_mix_nonzero"]),
                     ("HEXA_PX4_MIX_NONZERO_THRUST", dj["px4_mix_nonzero_thrust"])):
        assert np.float32(float(define(macro).rstrip("f"))) == np.float32(v), macro
    assert define("HEXA_PX4_MAX_ROTORS") == f"{dj['px4_max_rotors']}u"
    assert dj["px4_shape_tolerance"] == 0.02 and dj["px4_max_rotors"] == 12
    assert dj["px4_mix_nonzero"] == 1e-3 and dj["px4_mix_nonzero_thrust"] == float(np.finfo(np.float32).eps)


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_px4_effectiveness_of_the_airframe_is_hexagens(designs, airframes, name):
    """The conventions agree: PX4's effectiveness (r x F, -CT KM axis) of the airframe's rotors as
    CA_ROTOR* entries is hexagen's effectiveness_frd of its allocation M, sign for sign, and
    codegen's own construction from CA_ROTOR* entries is PX4's."""
    from hexagen.codegen import px4

    lay = airframe_layout(airframes[name])
    d = designs[name]
    E = px4.effectiveness_frd(np.array(d.allocation), d.rotor_thrust_max_n)
    axis = np.array([0.0, 0.0, -1.0])
    ref = np.zeros((6, 6))
    for i, (x, y, k, c) in enumerate(zip(*lay, strict=True)):
        ref[0:3, i] = c * np.cross([x, y, 0.0], axis) - c * k * axis
        ref[3:6, i] = c * axis
    np.testing.assert_allclose(E, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    np.testing.assert_allclose(px4.effectiveness_from_rotors(*lay), ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    np.testing.assert_allclose(px4.rotors_from_effectiveness(E), lay, rtol=0, atol=1e-12)


def test_design_shape_numbers_of_px4_layouts():
    """codegen's shape_numbers (exact pseudo-inverse) on PX4's SIH layout and on a non-regular one
    is the reference's too: the definition, not only its value for a regular hexagon."""
    from hexagen.codegen import px4

    np.testing.assert_allclose(px4.shape_numbers(*SIH), px4_shape(*SIH), rtol=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(4, 13))
        lay = (rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.choice([-1, 1], n) * rng.uniform(0.01, 0.1, n),
               rng.uniform(2, 10, n))
        np.testing.assert_allclose(px4.shape_numbers(*lay), px4_shape(*lay), rtol=1e-9)


# --- layouts that are the design's ---------------------------------------------------------------

def accepts(g, layout):
    status, shape = check(g, layout)
    np.testing.assert_allclose(shape, px4_shape(*layout), rtol=2e-5)
    assert status == OK, shape
    return shape


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_px4_sih_hexa_x_passes(built, name):
    """SIH's Hexa-X for a Hexa-+ design: the same hexagon turned by 30 degrees, PX4's scales the same."""
    accepts(built[name], SIH)


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_airframe_own_layout_passes(built, airframes, name):
    lay = airframe_layout(airframes[name])
    shape = accepts(built[name], lay)
    np.testing.assert_allclose(shape, REGULAR, rtol=1e-5)
    accepts(built[name], turned(lay, 30.0))
    accepts(built[name], turned(lay, -90.0))


@pytest.mark.parametrize("scale_p, scale_ct, scale_km", [(2.0, 3.0, 1.0), (0.25, 0.5, 0.2), (2.0, 3.0, 0.3)])
def test_units_do_not_matter(built, scale_p, scale_ct, scale_km):
    """The same layout at another size, CT and |KM| (PX4's own units): the same shape, accepted."""
    px, py, km, ct = SIH
    lay = ([scale_p * v for v in px], [scale_p * v for v in py], [scale_km * v for v in km],
           [scale_ct * v for v in ct])
    shape = accepts(built["s550"], lay)
    np.testing.assert_allclose(shape, check(built["s550"], SIH)[1], rtol=1e-5)


# --- layouts that are not -------------------------------------------------------------------------

def refuses(g, layout, n=None):
    status, shape = check(g, layout, n)
    np.testing.assert_allclose(shape, px4_shape(*(list(a)[:n] for a in layout)), rtol=2e-5)
    assert status == ERR_RANGE, shape
    return shape


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_quad_x_fails(built, name):
    h = math.sqrt(0.5)
    refuses(built[name], ([h, -h, h, -h], [h, -h, -h, h], [0.05, 0.05, -0.05, -0.05], [6.5] * 4))


@pytest.mark.parametrize("name", ["s550", "typhoon-h480"])
@pytest.mark.parametrize("rotor", range(6))
def test_one_spin_reversed_fails(built, name, rotor):
    px, py, km, ct = SIH
    km = [-k if i == rotor else k for i, k in enumerate(km)]
    shape = refuses(built[name], (px, py, km, ct))
    assert abs(shape[1] / REGULAR[1] - 1) > 0.4  # yaw, far beyond the tolerance


@pytest.mark.parametrize("name", ["s550", "paper-sim"])
@pytest.mark.parametrize("rotor", range(6))
@pytest.mark.parametrize("deg", [20.0, -20.0])
def test_one_rotor_moved_fails(built, airframes, name, rotor, deg):
    for lay in (SIH, airframe_layout(airframes[name])):
        px, py, km, ct = lay
        r = math.hypot(px[rotor], py[rotor])
        a = math.atan2(py[rotor], px[rotor]) + math.radians(deg)
        px = [r * math.cos(a) if i == rotor else v for i, v in enumerate(px)]
        py = [r * math.sin(a) if i == rotor else v for i, v in enumerate(py)]
        refuses(built[name], (px, py, km, ct))


def test_every_spin_reversed_is_a_turned_hexagon(built):
    """A regular alternating hexagon with every spin reversed is the same hexagon turned by 60
    degrees: its scales are the design's, and the check (which fixes no orientation) accepts it."""
    px, py, km, ct = SIH
    accepts(built["s550"], (px, py, [-k for k in km], ct))
    np.testing.assert_allclose(px4_shape(px, py, [-k for k in km], ct), px4_shape(*turned(SIH, 60.0)), rtol=1e-3)


def test_twelve_rotor_layout_is_computed_and_refused(built):
    """n up to PX4's 12: the shape is computed (and PX4's); not the design's rotor count, so refused
    even where the shape happened to match."""
    a = np.radians(np.arange(12) * 30.0 + 15.0)
    lay = (list(np.cos(a)), list(np.sin(a)), [0.05 * (-1) ** i for i in range(12)], [6.5] * 12)
    refuses(built["s550"], lay)
    refuses(built["s550"], SIH, n=5)  # the first five of SIH's six


def test_random_layouts_match_the_reference(built):
    """Any layout of 4 to 12 rotors (positions, spins, CT and |KM| each its own): the float32
    shape is the reference's. Left out: layouts with a mix entry near PX4's 1e-3 threshold
    (float32 and float64 may count it differently, as PX4's float32 may) and nearly dependent
    ones (a Cholesky pivot of E Eᵀ below 1 % of its diagonal entry, where float32 keeps fewer
    digits; below HEXA_PX4_GRAM_PIVOT_MIN the check refuses them)."""
    rng = np.random.default_rng(5)
    g = built["s550"]
    tested = 0
    while tested < 300:
        n = int(rng.integers(4, 13))
        lay = (rng.uniform(-1.5, 1.5, n), rng.uniform(-1.5, 1.5, n),
               rng.choice([-1, 1], n) * rng.uniform(0.01, 0.1, n), rng.uniform(1, 20, n))
        E = np.vstack([-lay[3] * lay[1], lay[3] * lay[0], lay[3] * lay[2], -lay[3]])
        G = E @ E.T
        if np.min(np.diag(np.linalg.cholesky(G)) ** 2 / np.diag(G)) < 1e-2:
            continue
        mix = np.linalg.pinv(E)
        if np.any(np.abs(np.abs(mix[:, :2]) / 1e-3 - 1) < 0.01):
            continue
        status, shape = check(g, lay)
        assert status == ERR_RANGE  # no random layout is a regular hexagon
        np.testing.assert_allclose(shape, px4_shape(*lay), rtol=1e-4)
        tested += 1


# --- arguments -------------------------------------------------------------------------------------

@pytest.mark.parametrize("array", range(4))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_entry(built, array, bad):
    lay = [list(a) for a in SIH]
    lay[array][3] = bad
    status, shape = check(built["s550"], lay)
    assert status == ERR_NONFINITE and not np.any(shape)


def test_nonfinite_beyond_n_is_not_read(built):
    lay = [[*a, math.nan] for a in SIH]
    assert check(built["s550"], lay, n=6)[0] == OK


def test_null_pointers(built):
    lib = built["s550"].lib
    arrays = [(C.c_float * 6)(*a) for a in SIH]
    shape = (C.c_float * 3)(7.0, 7.0, 7.0)
    for k in range(5):
        args = [*arrays, shape]
        args[k] = None
        assert lib.hexa_px4_check_geometry(6, *args) == ERR_NULL, k
        assert list(shape) == [7.0, 7.0, 7.0]  # nothing written
    assert lib.hexa_px4_check_geometry(6, *arrays, shape) == OK


@pytest.mark.parametrize("what", ["n = 0", "n = 13", "CT 0", "CT < 0", "KM all 0", "positions all 0",
                                  "collinear", "two rotors"])
def test_degenerate_layouts_are_range_errors(built, what):
    px, py, km, ct = (list(a) for a in SIH)
    n = 6
    if what == "n = 0":
        n = 0
    elif what == "n = 13":
        px, py, km, ct = ([*a, *a, a[0]] for a in (px, py, km, ct))
        n = 13
    elif what == "CT 0":
        ct[2] = 0.0
    elif what == "CT < 0":
        ct[2] = -6.5
    elif what == "KM all 0":
        km = [0.0] * 6
    elif what == "positions all 0":
        px, py = [0.0] * 6, [0.0] * 6
    elif what == "collinear":  # on the y axis: no pitch torque
        px = [0.0] * 6
    elif what == "two rotors":
        px, py, km, ct = (a[:2] for a in (px, py, km, ct))
        n = 2
    status, shape = check(built["s550"], (px, py, km, ct), n=n)
    assert status == ERR_RANGE and not np.any(shape), shape


@pytest.mark.parametrize("scale", [(1e30, 1.0, 1.0), (1.0, 1e30, 1.0), (1e-30, 1.0, 1.0), (1.0, 1e-30, 1e-30),
                                   (1.0, 1.0, 1e30)])
def test_extreme_units_stay_finite(built, scale):
    """Finite entries far outside any airframe's units give a finite shape. Where PX4's absolute
    thresholds see the whole mix as zero (its entries below 1e-3: positions or CT of 1e30), PX4's
    scales are 1 and the shape is refused; where every entry stays above them the shape is PX4's."""
    sp, sc, sk = scale
    px, py, km, ct = SIH
    lay = ([sp * v for v in px], [sp * v for v in py], [sk * v for v in km], [sc * v for v in ct])
    status, shape = check(built["s550"], lay)
    assert status in (OK, ERR_RANGE) and np.all(np.isfinite(shape)), shape
    if sp * sc > 1e20:
        assert status == ERR_RANGE
    lay = (px, [v if i == 0 else 1e-19 * v for i, v in enumerate(py)], km, ct)  # roll from one rotor
    status, shape = check(built["s550"], lay)
    assert status == ERR_RANGE and np.all(np.isfinite(shape)), shape


# --- the PX4 airframe hexagen writes -------------------------------------------------------------

@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_px4_airframe_is_the_airframe_and_passes_the_check(built, airframes, designs, name):
    """generated px4/ROMFS/airframe: CA_ROTORn in output-channel order are the airframe's rotors
    (derived here from the airframe's angles and spins, the writer derives them from the
    allocation matrix), with THR_MDL_FAC and MPC_THR_HOVER of the airframe, HEXA_EN 1, and the
    module's own check accepts the layout it sets."""
    import re

    from hexagen.codegen.render import render

    af = airframes[name]
    text = render(designs[name])["px4/ROMFS/airframe"]
    params = dict(re.findall(r"^param set-default (\S+) (\S+)$", text, re.M))
    order = sorted(range(len(af.rotors)), key=lambda i: af.rotors[i].channel)
    px, py, km, ct = airframe_layout(af)
    assert int(params["CA_ROTOR_COUNT"]) == len(af.rotors)
    for n, i in enumerate(order):
        got = [float(params[f"CA_ROTOR{n}_{k}"]) for k in ("PX", "PY", "KM", "CT")]
        np.testing.assert_allclose(got, [px[i], py[i], km[i], ct[i]], atol=5e-5)  # written with 4 decimals
    assert float(params["THR_MDL_FAC"]) == pytest.approx(af.thrust_model_factor, abs=5e-5)
    assert float(params["MPC_THR_HOVER"]) == pytest.approx(af.mass * af.gravity / (6 * af.thrust_max), abs=5e-5)
    assert params["HEXA_EN"] == "1" and params["MAV_TYPE"] == "13"
    layout = tuple([float(params[f"CA_ROTOR{n}_{k}"]) for n in range(len(order))] for k in ("PX", "PY", "KM", "CT"))
    accepts(built[name], layout)


# --- the direct route's rotor check (hexa_px4_check_rotors) ----------------------------------------
# The reference: the airframe file's rotors (angle, spin, channel), as CA_ROTOR* entries in output
# channel order (CA_ROTORn drives Motor n + 1 = channel n + 1), written from the angles here, not
# from design.json's px4_rotor_layout.

def channel_layout(af, scale=1.0):
    """The airframe's rotors as CA_ROTOR* entries in channel order, positions times `scale`."""
    px, py, km, ct = airframe_layout(af)
    order = sorted(range(len(af.rotors)), key=lambda i: af.rotors[i].channel)
    return tuple([v[i] * (scale if v is px or v is py else 1.0) for i in order] for v in (px, py, km, ct))


def test_rotor_layout_is_the_airframes(designs, airframes):
    """design.json px4_rotor_layout is, channel by channel, the airframe's rotor direction (FRD over
    the arm) and spin (+1 CCW), from the airframe's angles; s550-permuted (no rotor on its own
    channel) among them, so that a layout in the file's rotor order is seen."""
    from conftest import ROOT
    from hexagen.codegen.design import build_design
    from hexagen.model.airframe import load_airframe

    permuted = load_airframe(str(ROOT / "tests/airframes/s550-permuted.toml"))
    for name, d in {**designs, "s550-permuted": build_design(permuted)}.items():
        af = airframes.get(name, permuted)
        for row, r in zip(d.px4_rotor_layout, sorted(af.rotors, key=lambda r: r.channel), strict=True):
            a = math.radians(r.angle_deg)
            assert row[0] == pytest.approx(math.cos(a), abs=1e-12) and row[1] == pytest.approx(-math.sin(a), abs=1e-12)
            assert row[2] == (1.0 if r.spin == "ccw" else -1.0)
        assert d.px4_rotor_tolerance == 0.05


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
@pytest.mark.parametrize("scale", [1.0, 1 / 0.275, 3.7])
def test_rotors_of_the_airframe_pass_in_any_units(built, airframes, name, scale):
    """The airframe's own rotors in channel order pass, at its arm length, at a unit arm (as PX4's
    airframes often write them) and at another size, and with PX4's 6-digit rounding."""
    px, py, km, ct = channel_layout(airframes[name], scale)
    rounded = tuple([float(f"{v:.6g}") for v in a] for a in (px, py, km, ct))
    for layout in ((px, py, km, ct), rounded):
        assert built[name].px4_check_rotors(*layout) == (OK, 6)


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_hexa_x_is_refused_though_its_shape_passes(built, airframes, name):
    """A Hexa-+ design's rotors turned by 30 degrees (PX4's SIH Hexa-X for s550): the shape check
    accepts it, the rotor check does not, from the first rotor."""
    layout = turned(channel_layout(airframes[name]), 30.0)
    assert built[name].px4_check_geometry(*layout)[0] == OK
    assert built[name].px4_check_rotors(*layout) == (ERR_RANGE, 0)


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
@pytest.mark.parametrize("pair", [(0, 1), (2, 5), (3, 4)])
def test_two_rotors_swapped_are_refused(built, airframes, name, pair):
    """Two entries exchanged (a motor order that is not the design's channels): same shape, refused
    at the first of the two."""
    layout = [list(v) for v in channel_layout(airframes[name])]
    a, b = pair
    for v in layout:
        v[a], v[b] = v[b], v[a]
    assert built[name].px4_check_geometry(*layout)[0] == OK
    assert built[name].px4_check_rotors(*layout) == (ERR_RANGE, a)


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_spins_exchanged_are_refused(built, airframes, name):
    """Two neighbours' spins exchanged (positions kept), and every spin reversed (the shape check
    takes it for the hexagon turned by 60 degrees): refused at the first rotor that differs."""
    px, py, km, ct = channel_layout(airframes[name])
    assert built[name].px4_check_rotors(px, py, [-k for k in km], ct) == (ERR_RANGE, 0)
    for i in range(6):
        flipped = list(km)
        flipped[i] = -flipped[i]
        assert built[name].px4_check_rotors(px, py, flipped, ct) == (ERR_RANGE, i)


@pytest.mark.parametrize("deg, refused", [(2.5, False), (3.0, True), (-3.0, True)])
def test_a_rotor_moved_by_its_tolerance(built, airframes, deg, refused):
    """One rotor turned about the centre: 0.05 of the radius in x or y is about 2.9 degrees, so 2.5
    passes and 3 is refused (in whichever direction)."""
    name = AIRFRAME_NAMES[0]
    px, py, km, ct = (list(v) for v in channel_layout(airframes[name]))
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    px[2], py[2] = c * px[2] - s * py[2], s * px[2] + c * py[2]
    assert built[name].px4_check_rotors(px, py, km, ct) == ((ERR_RANGE, 2) if refused else (OK, 6))


@pytest.mark.parametrize("what, factor, refused", [("ct", 1.04, False), ("ct", 1.07, True), ("km", 1.04, False),
                                                   ("km", 0.93, True)])
def test_one_rotors_coefficient(built, airframes, what, factor, refused):
    """One rotor's CT or |KM| off its mean: within 5 % passes (4 % off a rotor is 3.3 % off the new
    mean), beyond is refused at that rotor."""
    name = AIRFRAME_NAMES[0]
    layout = {k: list(v) for k, v in zip(("px", "py", "km", "ct"), channel_layout(airframes[name]), strict=True)}
    layout[what][4] *= factor
    got = built[name].px4_check_rotors(*layout.values())
    assert got == ((ERR_RANGE, 4) if refused else (OK, 6))


def test_rotor_check_counts_units_and_pointers(built, airframes):
    name = AIRFRAME_NAMES[0]
    g = built[name]
    px, py, km, ct = channel_layout(airframes[name])
    assert g.px4_check_rotors(px[:5], py[:5], km[:5], ct[:5]) == (ERR_RANGE, 5)
    assert g.px4_check_rotors([*px, 0.3], [*py, 0.0], [*km, 0.01], [*ct, 6.0]) == (ERR_RANGE, 7)
    assert g.px4_check_rotors(px, py, km, [*ct[:4], 0.0, *ct[5:]]) == (ERR_RANGE, 4)
    assert g.px4_check_rotors(px, py, [*km[:3], math.nan, *km[4:]], ct) == (ERR_NONFINITE, 3)
    assert g.px4_check_rotors([0.0] * 6, [0.0] * 6, km, ct) == (ERR_RANGE, 6)
    for i in range(4):
        args = [px, py, km, ct]
        args[i] = None
        assert g.px4_check_rotors(*args, n=6) == (ERR_NULL, 0xFFFFFFFF)
