"""Float64 reference of the generated controller and mixer, written from the mathematics.

Nothing here is transcribed from the templates; each stage uses another formulation or
another library than the C:

- the four subsystem laws are one 4 x 12 gain matrix G (row s holds K_s - γ_s L_s on the
  states of subsystem s, each designed here, `own_design`: the chain model at hover, scipy's
  DARE and Lyapunov solvers, γ_max bisected on eigenvalues; the `Design`'s gains are compared
  with these in tests/test_equivalence.py, never used) applied to the state error
  e = T(ψ)(x - x_ref), where T(ψ) rotates the horizontal world-frame errors into the heading
  frame by a rotation matrix (scipy's `Rotation`), the attitude reference of the
  acceleration feed-forward comes from the hover linearisation (ẍ = g θ, ÿ = -g φ in that
  frame) and the yaw error is wrapped through the unit circle (the angle of e^{iΔψ});
- the feedback linearisation is the design model's own CasADi expression
  (`hexagen.model.design_model.feedback_linearisation`) evaluated numerically; the tilt limit
  is applied geometrically (cos tilt = R₃₃ of scipy's rotation; beyond the limit the
  expression is evaluated at an attitude tilted exactly by the limit);
- thrust and torque limits are linear programs over the rotor box (scipy's `linprog`);
- the allocation is rebuilt from the rotor geometry in NumPy (rᵢ × fᵢ ẑ and the spin
  torques) and inverted with scipy's pseudo-inverse;
- the mixer's priority desaturation is a sequence of linear programs: the largest
  roll/pitch fraction that some collective thrust can hold, then the collective thrust
  closest to the command, then the largest yaw fraction; the C uses bisection and closed
  forms, so agreement is evidence for both;
- the motor command inverts the thrust curve with the conjugate form of the quadratic's
  root, the rotor momentum signs come from the spin directions.

Each result carries a float32 tolerance (first-order error propagation: 64 ε times the
magnitudes the C's arithmetic works with; see tests/test_equivalence.py) and says which of its
flags are too close to a threshold for float32 to decide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.linalg import expm, null_space, pinv
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

from hexagen.model.airframe import Airframe
from hexagen.model.design_model import VIRTUAL_INPUTS, feedback_linearisation

EPS = 2.0**-24
"""float32 unit roundoff."""

TOL_FACTOR = 64
"""Tolerance = TOL_FACTOR ε times the magnitudes (the argument is in tests/test_equivalence.py)."""

SUBSYSTEM_ORDER = ("z", "psi", "theta", "phi")
"""Order of `virtual_input` and of the gains in the C (hexa_subsystem_t)."""

OK, SATURATED, ERR_NULL, ERR_NONFINITE, ERR_RANGE = 0, 1, -1, -2, -3
"""hexa_status_t (docs/design.md, C contract)."""

SAT_ROLL_PITCH, SAT_THRUST, SAT_YAW = 0x1, 0x2, 0x4
"""hexa_mixer_output_t.saturation summary flags (hexa_mixer.h)."""

SAT_THRUST_HIGH, SAT_THRUST_LOW = 0x8, 0x10
SAT_ROLL_POS, SAT_ROLL_NEG, SAT_PITCH_POS, SAT_PITCH_NEG = 0x20, 0x40, 0x80, 0x100
SAT_YAW_POS, SAT_YAW_NEG = 0x200, 0x400
SAT_SHAPED = 0x800
"""The caller's flag: the envelope shaped the reference; z, x and y hold in both directions."""
"""Directional flags (hexa_common.h): which output, in which direction, was not delivered."""


STATE_KINDS = ("position", "velocity") * 3 + ("angle", "rate") * 3
"""Kind of each state in the paper's order x1..x12."""

CONTROLLER_INPUTS = (
    [f"state.{n}" for n in ("x", "vx", "y", "vy", "z", "vz", "theta", "theta_dot", "phi", "phi_dot",
                            "psi", "psi_dot")]
    + [f"ref.position[{i}]" for i in range(3)] + [f"ref.velocity[{i}]" for i in range(3)]
    + [f"ref.acceleration[{i}]" for i in range(3)] + ["ref.yaw", "ref.yaw_rate", "rotor_momentum"]
)
"""The 24 scalar inputs of hexa_controller_step, in the order of `controller_inputs`."""

CONTROLLER_INPUT_KINDS = (*STATE_KINDS, *["position"] * 3, *["velocity"] * 3, *["accel"] * 3,
                          "angle", "rate", "rotor_momentum")

_LP_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}


def _lp(c, A_ub, b_ub, bounds):
    r = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs", options=_LP_OPTIONS)
    if r.status != 0:
        raise RuntimeError(f"reference LP failed: {r.message}")
    return r.x


def _input_status(values, limits) -> int:
    values = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(values)):
        return ERR_NONFINITE
    return ERR_RANGE if np.any(np.abs(values) > np.asarray(limits)) else OK


# ---------------------------------------------------------------- per-airframe constants


@dataclass(frozen=True)
class Law:
    """Everything the reference needs for one airframe, computed once."""

    af: Airframe
    gains: dict  # name -> (states, K, L, gamma_limit)
    fl: ca.Function  # design model's feedback linearisation (x, w, Omega) -> wrench
    fl_jac: ca.Function  # its Jacobian with respect to [x; w; Omega]
    M: np.ndarray  # 4 x 6 allocation from the geometry
    M_pinv: np.ndarray  # 6 x 4
    sigma: np.ndarray  # rotor momentum signs from the spins
    channel: np.ndarray  # 0-based output channel of each rotor
    thrust_range: tuple[float, float]  # collective thrust over the rotor box (LP)
    torque_limit: np.ndarray  # max |torque| per axis over the rotor box (LP)
    cos_max_tilt: float
    limits: dict  # documented input ranges by kind (HEXA_LIMIT_*, HEXA_MIXER_INPUT_LIMIT)
    position_error_limit: float  # m, radius of the disc the horizontal error is projected on; 0: off
    pitch_singular: float  # hexa_state_from_px4 refuses |cos pitch| below this
    quat_norm2: tuple[float, float]  # hexa_state_from_px4_quat: open range of the squared norm
    integral: dict = field(default_factory=dict)  # name -> IntegralLaw, subsystems with integral action
    hold_speed: float = 0.0  # m/s: x, y integrators held while limited and closing at least this fast


def allocation_from_geometry(af: Airframe) -> np.ndarray:
    """M with [T, τx, τy, τz] = M f: column i is (1, rᵢ × ẑ, sᵢ c) for rᵢ = l (cos αᵢ, sin αᵢ, 0)."""
    cols = []
    for rotor in af.rotors:
        a = math.radians(rotor.angle_deg)
        r = af.arm_length * np.array([math.cos(a), math.sin(a), 0.0])
        spin = 1.0 if rotor.spin == "cw" else -1.0  # a clockwise rotor's drag turns the body +z
        torque = np.cross(r, [0.0, 0.0, 1.0]) + np.array([0.0, 0.0, spin * af.yaw_coefficient])
        cols.append([1.0, *torque])
    return np.array(cols).T


def _box_range(af: Airframe, row: np.ndarray) -> tuple[float, float]:
    """min and max of row · f over the rotor box, each by linprog."""
    bounds = [(af.thrust_min, af.thrust_max)] * 6
    lo = row @ _lp(row, None, None, bounds)
    hi = row @ _lp(-row, None, None, bounds)
    return float(lo), float(hi)


@dataclass(frozen=True)
class OwnDesign:
    """One subsystem designed by the reference itself (`own_design`)."""

    states: list[int]  # indices into the paper's x1..x12 (the model's vocabulary)
    input: int  # index into VIRTUAL_INPUTS
    K: np.ndarray  # the whole row, the integral state's gain last where there is one
    L: np.ndarray
    gamma_max: float  # inf where A + B(K - γL) is Schur for every γ
    gamma_limit: float  # the C's clamp: the largest float32 strictly below gamma_max (FLT_MAX for inf)


def _float32_below(x: float) -> float:
    f = np.float32(x)
    while float(f) >= x:
        f = np.nextafter(f, np.float32(0))
    return float(f)


def own_design(af: Airframe) -> dict[str, OwnDesign]:
    """K, L and the γ clamp of each subsystem, designed here and not read from the `Design`: the chain
    model at hover after feedback linearisation (`chain_model`), discretised (forward Euler, or zero-
    order hold by scipy's matrix exponential), augmented with the integrator (`integrator_row`) where
    the airframe asks for integral action, scipy's DARE (`solve_discrete_are`, a Schur method; the
    design uses Newton's iteration in extended precision) for K = -(R + BᵀXB)⁻¹BᵀXA, scipy's
    discrete Lyapunov solver for ĀᵀPĀ - P + Q = 0, L = BᵀPĀ, and γ_max as the first γ where the
    spectral radius of Ā - γBL reaches 1, bracketed on a grid and bisected on numpy's eigenvalues
    (the design decides stability in rational arithmetic). States and inputs from the vocabulary."""
    from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

    from hexagen.model.vocabulary import SUBSYSTEMS

    out = {}
    for sub in SUBSYSTEMS:
        t = af.tunings[sub.name]
        n = sub.size
        A, B = chain_model(sub.name, n, af.gravity)
        if af.discretisation == "euler":
            Ad, Bd = np.eye(n) + af.h * A, af.h * B
        else:
            E = expm(af.h * np.block([[A, B], [np.zeros((1, n + 1))]]))
            Ad, Bd = E[:n, :n], E[:n, n:]
        Q = np.array(t.Q, dtype=float)
        if t.integral > 0:
            a, b = integrator_row(A, B, af.h, af.discretisation)
            Ad = np.block([[Ad, np.zeros((n, 1))], [a[None, :], np.ones((1, 1))]])
            Bd = np.vstack([Bd, [[b]]])
            Q = np.block([[Q, np.zeros((n, 1))], [np.zeros((1, n)), np.array([[t.integral]])]])
        R = np.atleast_2d(np.array(t.R, dtype=float))
        X = solve_discrete_are(Ad, Bd, Q, R)
        K = -np.linalg.solve(R + Bd.T @ X @ Bd, Bd.T @ X @ Ad)
        Abar = Ad + Bd @ K
        P = solve_discrete_lyapunov(Abar.T, Q)
        L = Bd.T @ P @ Abar

        def rho(g, Abar=Abar, Bd=Bd, L=L):
            return float(np.max(np.abs(np.linalg.eigvals(Abar - g * Bd @ L))))

        gmax = math.inf
        lo = 0.0
        for hi in (10.0 ** k for k in np.arange(-3.0, 9.01, 0.05)):
            if rho(hi) >= 1.0:
                for _ in range(200):
                    mid = 0.5 * (lo + hi)
                    if rho(mid) >= 1.0:
                        hi = mid
                    else:
                        lo = mid
                gmax = hi
                break
            lo = hi
        out[sub.name] = OwnDesign(list(sub.states), VIRTUAL_INPUTS.index(sub.input), K[0], L[0], gmax,
                                  _float32_below(gmax) if math.isfinite(gmax) else float(np.finfo(np.float32).max))
    return out


def law(af: Airframe, design: dict) -> Law:
    """The reference's constants for `af`: its gains of its own design (`own_design`; the `Design`, a
    dict from dataclasses.asdict, gives only the documented input ranges and thresholds)."""
    own = own_design(af)
    gains = {}
    for name, o in own.items():
        n = len(o.states)  # with integral action K and L carry the integral state's gain last
        gains[name] = (list(o.states), o.K[:n], o.L[:n], o.gamma_limit, o.input)
    x = ca.SX.sym("x", 12)
    w = ca.SX.sym("w", 4)
    om = ca.SX.sym("Omega")
    expr = feedback_linearisation(af, x, w, om)
    fl = ca.Function("fl", [x, w, om], [expr])
    fl_jac = ca.Function("fl_jac", [x, w, om], [ca.jacobian(expr, ca.vertcat(x, w, om))])
    M = allocation_from_geometry(af)
    M_pinv = pinv(M)
    torque_limit = np.array([max(abs(v) for v in _box_range(af, M[a])) for a in (1, 2, 3)])
    return Law(
        af=af, gains=gains, fl=fl, fl_jac=fl_jac, M=M, M_pinv=M_pinv,
        sigma=np.array([1.0 if r.spin == "ccw" else -1.0 for r in af.rotors]),
        channel=np.array([r.channel - 1 for r in af.rotors]),
        thrust_range=_box_range(af, M[0]), torque_limit=torque_limit,
        cos_max_tilt=math.cos(math.radians(af.max_tilt_deg)),
        limits={"position": design["limit_position_m"], "velocity": design["limit_velocity_mps"],
                "accel": design["limit_accel_mps2"], "angle": design["limit_angle_rad"],
                "rate": design["limit_rate_radps"], "rotor_momentum": design["limit_rotor_momentum_radps"],
                "mixer_input": design["mixer_input_limit"]},
        position_error_limit=af.position_error_limit,
        pitch_singular=design["pitch_singular_rad"],
        quat_norm2=(design["quat_norm2_min"], design["quat_norm2_max"]),
        integral=_integral_laws(af, own, _box_range(af, M[0]), torque_limit),
        hold_speed=_hold_speed(af, gains),
    )


# ---------------------------------------------------------------- controller


@dataclass
class ControllerResult:
    status: int
    wrench: np.ndarray  # [T, τx, τy, τz]
    virtual: np.ndarray  # u per subsystem, SUBSYSTEM_ORDER
    tol_wrench: np.ndarray
    tol_virtual: np.ndarray
    status_ambiguous: bool = False  # a clamp is within float32 rounding of its threshold
    clamps: dict = field(default_factory=dict)  # tilt, thrust_high, thrust_low, torque (3 bools)
    alternatives: list = field(default_factory=list)  # other admissible results (yaw error at ±π)
    error: np.ndarray | None = None  # the 12 errors the laws act on (heading frame, position limited)
    error_mag: np.ndarray | None = None  # their magnitudes (tolerance)
    raw_wrench: np.ndarray | None = None  # the wrench before the thrust and torque clamps
    tol_raw: np.ndarray | None = None
    closing: float | None = None  # m/s toward the setpoint while the position error is limited
    closing_mag: float = 0.0


def controller_inputs(x, ref: dict, omega: float) -> np.ndarray:
    """The 24 inputs of hexa_controller_step as one vector (`CONTROLLER_INPUTS` order)."""
    return np.array([*x, *ref["position"], *ref["velocity"], *ref["acceleration"], ref["yaw"],
                     ref["yaw_rate"], omega], dtype=float)


def gain_matrix(lw: Law, gamma) -> np.ndarray:
    """G (4 x 12): row s = K_s - γ_s L_s on the states of subsystem s (γ clamped to
    [0, γ_limit], NaN as 0, as hexa_controller_set_gamma documents)."""
    G = np.zeros((4, 12))
    for row, name in enumerate(SUBSYSTEM_ORDER):
        states, K, L, limit, _ = lw.gains[name]
        g = float(gamma[row])
        g = 0.0 if not g > 0 else min(g, limit)
        G[row, states] = K - g * L
    return G


def _heading_transform(psi: float) -> np.ndarray:
    """12 x 12: the world-frame horizontal position and velocity errors into the heading frame."""
    Rt = Rotation.from_euler("z", psi).inv().as_matrix()[:2, :2]
    T = np.eye(12)
    for idx in ((0, 2), (1, 3)):  # (x, y) and (vx, vy)
        T[np.ix_(idx, idx)] = Rt
    return T


def _safe_controller(lw: Law, status: int) -> ControllerResult:
    af = lw.af
    w = np.array([af.mass * af.gravity, 0.0, 0.0, 0.0])
    return ControllerResult(status, w, np.zeros(4), np.abs(w) * TOL_FACTOR * EPS, np.zeros(4))


def controller(lw: Law, gamma, x, ref: dict, omega: float, action=(0.0, 0.0, 0.0, 0.0)) -> ControllerResult:
    """What hexa_controller_step must output for integrator `action` (added to u of the
    subsystems with integral action; its update is `integrate`'s), with its
    float32 tolerance."""
    inputs = controller_inputs(x, ref, omega)
    limits = [lw.limits[k] for k in CONTROLLER_INPUT_KINDS]
    status = _input_status(inputs, limits)
    if status != OK:
        return _safe_controller(lw, status)
    x = np.asarray(x, dtype=float)
    dpsi = x[10] - ref["yaw"]
    e_psi = float(np.angle(np.exp(1j * dpsi)))
    res = _controller_at(lw, gamma, x, ref, omega, e_psi, action)
    # float32 may put a yaw error of almost ±π on the other side: both are admissible
    m_psi = abs(x[10]) + abs(ref["yaw"]) + 2 * math.pi
    if math.pi - abs(e_psi) <= 4 * TOL_FACTOR * EPS * m_psi:
        res.alternatives.append(_controller_at(lw, gamma, x, ref, omega, e_psi - math.copysign(2 * math.pi, e_psi),
                                               action))
    return res


def _limit_position_error(limit: float, e: np.ndarray, mag_e: np.ndarray):
    """The heading-frame horizontal position error (e[0], e[2]) replaced by its nearest point in
    the disc of radius `limit` (the metric projection; a rotation does not move the disc, so the
    world-frame and heading-frame projections agree). Returns (e, mag_e, limited, ambiguous):
    the magnitudes scale with the projection, plus the limit's own rounding; `ambiguous` when the
    error's norm is within float32 rounding of the limit."""
    if not limit > 0:
        return e, mag_e, False, False
    h = np.array([e[0], e[2]])
    norm = float(np.linalg.norm(h))
    ambiguous = abs(norm - limit) <= TOL_FACTOR * EPS * (mag_e[0] + mag_e[2] + limit)
    if norm <= limit:
        return e, mag_e, False, bool(ambiguous)
    e, mag_e = e.copy(), mag_e.copy()
    e[[0, 2]] = h * (limit / norm)
    mag_e[[0, 2]] = mag_e[[0, 2]] * (limit / norm) + limit
    return e, mag_e, True, bool(ambiguous)


def _controller_at(lw: Law, gamma, x, ref, omega, e_psi, action) -> ControllerResult:
    af = lw.af
    g = af.gravity
    psi = x[10]
    Rt = Rotation.from_euler("z", psi).inv().as_matrix()
    a_h = Rt @ np.asarray(ref["acceleration"], dtype=float)  # feed-forward in the heading frame
    x_ref = np.array([ref["position"][0], ref["velocity"][0], ref["position"][1], ref["velocity"][1],
                      ref["position"][2], ref["velocity"][2],
                      a_h[0] / g, 0.0,  # ẍ = g θ
                      -a_h[1] / g, 0.0,  # ÿ = -g φ
                      0.0, ref["yaw_rate"]])
    e = _heading_transform(psi) @ (x - x_ref)
    e[10] = e_psi
    G = gain_matrix(lw, gamma)

    # magnitudes the float32 arithmetic works with (for the tolerance only)
    mag_x = np.abs(x) + np.abs(x_ref)
    mag_x[6] = abs(x[6]) + np.abs(ref["acceleration"][:2]).sum() / g
    mag_x[8] = abs(x[8]) + np.abs(ref["acceleration"][:2]).sum() / g
    mag_e = np.abs(_heading_transform(psi)) @ mag_x
    mag_e[10] = abs(x[10]) + abs(ref["yaw"]) + 2 * math.pi
    e_full, mag_full = e, mag_e
    e, mag_e, limited, ambiguous = _limit_position_error(lw.position_error_limit, e, mag_e)
    u = G @ e + np.asarray(action, dtype=float)
    Gmag = np.zeros((4, 12))
    for row, name in enumerate(SUBSYSTEM_ORDER):
        states, K, L, limit, _ = lw.gains[name]
        gm = float(gamma[row])
        gm = 0.0 if not gm > 0 else min(gm, limit)
        Gmag[row, states] = np.abs(K) + gm * np.abs(L)
    mag_u = Gmag @ mag_e + np.abs(np.asarray(action, dtype=float))
    tol_u = TOL_FACTOR * EPS * mag_u

    # virtual inputs of the design model's feedback linearisation
    w = np.zeros(4)
    mag_w = np.zeros(4)
    for row, name in enumerate(SUBSYSTEM_ORDER):
        slot = lw.gains[name][4]
        w[slot] = u[row]
        mag_w[slot] = mag_u[row]
    w[0] += ref["acceleration"][2]
    mag_w[0] += abs(ref["acceleration"][2])

    R33 = Rotation.from_euler("ZYX", [psi, x[6], x[8]]).as_matrix()[2, 2]  # cos of the tilt
    clamps = {"tilt": bool(lw.cos_max_tilt > R33), "position": limited}
    xe = x.copy()
    if clamps["tilt"]:  # evaluate at an attitude tilted by exactly the limit
        xe[6], xe[8] = math.acos(lw.cos_max_tilt), 0.0
    wrench = np.array(lw.fl(xe, w, omega)).ravel()
    J = np.array(lw.fl_jac(xe, w, omega))
    mag_in = np.concatenate([np.abs(xe), mag_w, [abs(omega)]])
    mag_wrench = np.abs(wrench) + np.abs(J) @ mag_in
    mag_wrench[0] += af.mass * g / max(R33, lw.cos_max_tilt)  # g's own rounding in v + g
    tol = TOL_FACTOR * EPS * mag_wrench
    ambiguous |= abs(R33 - lw.cos_max_tilt) <= TOL_FACTOR * EPS * 4

    tmin, tmax = lw.thrust_range
    clamps["thrust_high"] = bool(wrench[0] > tmax)
    clamps["thrust_low"] = bool(wrench[0] < tmin)
    ambiguous |= min(abs(wrench[0] - tmax), abs(wrench[0] - tmin)) <= tol[0]
    out = wrench.copy()
    out[0] = min(max(wrench[0], tmin), tmax)
    lim = lw.torque_limit
    clamps["torque"] = [bool(abs(wrench[1 + i]) > lim[i]) for i in range(3)]
    ambiguous |= bool(np.any(np.abs(np.abs(wrench[1:]) - lim) <= tol[1:]))
    out[1:] = np.clip(wrench[1:], -lim, lim)
    for i, hit in enumerate([clamps["thrust_high"] or clamps["thrust_low"], *clamps["torque"]]):
        if hit:
            tol[i] = TOL_FACTOR * EPS * abs(out[i]) + tol[i] * (abs(abs(wrench[i]) - abs(out[i])) <= tol[i])
    saturated = (clamps["position"] or clamps["tilt"] or clamps["thrust_high"] or clamps["thrust_low"]
                 or any(clamps["torque"]))
    closing, closing_mag = None, 0.0
    if limited:  # the speed at which the horizontal error shrinks: -d|e|/dt = -(e · ė) / |e|
        h, hv = np.array([e_full[0], e_full[2]]), np.array([e_full[1], e_full[3]])
        closing = float(-(h @ hv) / np.linalg.norm(h))
        closing_mag = float(mag_full[1] + mag_full[3])
    return ControllerResult(SATURATED if saturated else OK, out, u, tol, tol_u, bool(ambiguous), clamps,
                            error=e, error_mag=mag_e, raw_wrench=wrench, tol_raw=TOL_FACTOR * EPS * mag_wrench,
                            closing=closing, closing_mag=closing_mag)


# ---------------------------------------------------------------- integral action


@dataclass(frozen=True)
class IntegralLaw:
    """One subsystem's integrator, from the augmented system's mathematics (not from the Design's
    update vectors, which are checked against it)."""

    k: float  # K_ξ: the LQR gain of the integral state (the Design's, last entry)
    l: float  # L_ξ
    update_state: np.ndarray  # ξ⁺ - ξ = update_state · e + update_input · u, from the continuous chain
    update_input: float
    fraction: float  # the airframe's integral_limit
    authority: float  # the largest steady disturbance the vehicle balances (the documented rule)
    angle: int | None  # index, within the subsystem's states, of the angle (x-θ, y-φ): the limit's |K - γL|


def chain_model(name: str, n: int, g: float) -> tuple[np.ndarray, np.ndarray]:
    """The continuous subsystem after exact feedback linearisation, linearised at hover (the paper's
    eqs 10-11): a chain of integrators from the virtual input to the tracked output, z̈ = v, ψ̈ = u,
    and for the horizontal loops ẍ = g θ (x-θ) and ÿ = -g φ (y-φ) before θ̈ = u, φ̈ = u."""
    A = np.zeros((n, n))
    for k in range(n - 1):
        A[k, k + 1] = 1.0
    if n == 4:  # position, velocity, angle, rate: the velocity is driven by the angle
        A[1, 2] = g if name == "theta" else -g
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    return A, B


def integrator_row(A: np.ndarray, B: np.ndarray, h: float, method: str) -> tuple[np.ndarray, float]:
    """(a, b) of the discrete integral state ξ⁺ = ξ + a · e + b u, ξ̇ = e[0] (the tracked output is
    each chain's first state): forward Euler ξ⁺ = ξ + h e[0]; zero-order hold the exact integral
    ∫₀ʰ e[0](t) dt of the chain under a held u, from scipy's matrix exponential of the whole augmented
    system (the design uses its own extended-precision one)."""
    n = A.shape[0]
    if method == "euler":
        a = np.zeros(n)
        a[0] = h
        return a, 0.0
    if method != "zoh":
        raise ValueError(f"unknown discretisation {method!r}")
    M = np.zeros((n + 2, n + 2))  # [e; ξ; u]
    M[:n, :n], M[:n, n + 1:] = A, B
    M[n, 0] = 1.0
    E = expm(h * M)
    return E[n, :n].copy(), float(E[n, n + 1])


def _integral_laws(af: Airframe, own: dict, thrust_range, torque_limit) -> dict:
    out = {}
    for name, o in own.items():
        t = af.tunings[name]
        if not t.integral > 0:
            continue
        n = len(o.states)
        A, B = chain_model(name, n, af.gravity)
        a, b = integrator_row(A, B, af.h, af.discretisation)
        if name == "z":  # the vertical acceleration the rotors can add to or remove from hover
            authority = min(thrust_range[1] / af.mass - af.gravity, af.gravity - thrust_range[0] / af.mass)
        elif name == "psi":  # the yaw torque limit over Iz
            authority = torque_limit[2] / af.inertia[2]
        else:  # the tilt limit (times |K - γL| of the angle at the γ in use)
            authority = math.radians(af.max_tilt_deg)
        angle = 2 if n == 4 else None  # the chain [position, velocity, angle, rate] of a horizontal loop
        out[name] = IntegralLaw(float(o.K[n]), float(o.L[n]), a, b, float(t.integral_limit), float(authority),
                                angle)
    return out


def _hold_speed(af: Airframe, gains: dict) -> float:
    """Half the slower horizontal loop's cruise speed at the limit ℓ (docs/design.md, section 5): at rest
    in angle and rate, u = 0 needs |K - γL|_x ℓ = |K - γL|_v v, at the airframe's γ."""
    if not af.position_error_limit > 0:
        return 0.0
    speeds = []
    for name in ("theta", "phi"):
        _, K, L, _, _ = gains[name]
        G = K - af.tunings[name].gamma * L
        speeds.append(abs(G[0] / G[1]) * af.position_error_limit)
    return 0.5 * min(speeds)


@dataclass
class IntegralResult:
    action: np.ndarray  # the new integral action per subsystem (SUBSYSTEM_ORDER); untouched without one
    tol: np.ndarray
    branch: list  # per subsystem: "none", "integrate", "held_pos", "held_neg", "held_position", "limit"
    ambiguous: list  # per subsystem: float32 may take another branch (the deciding quantity is within rounding)
    limit: np.ndarray  # the action's limit at γ (0 without integral action)
    controller: ControllerResult


def integral_limit(lw: Law, name: str, gamma_s: float) -> float:
    it = lw.integral[name]
    lim = it.fraction * it.authority
    if it.angle is not None:
        _, K, L, _, _ = lw.gains[name]
        lim *= abs(K[it.angle] - gamma_s * L[it.angle])
    return float(lim)


def _clamped_gamma(lw: Law, name: str, g: float) -> float:
    return 0.0 if not g > 0 else min(float(g), lw.gains[name][3])


def integrate(lw: Law, gamma, x, ref: dict, omega: float, action, mixer_saturation: int) -> IntegralResult:
    """What hexa_controller_step must leave in the integrator (docs/c-api.md, "Integral action"): the
    action grows by (K_ξ - γ L_ξ)(ξ⁺ - ξ) with ξ the integral of the tracked output's error,
    except toward an output saturated in that direction (the reference's own clamps: the thrust beyond
    the collective range of the rotor box, the tilt at its limit, a torque beyond its box limit, or the
    mixer's directional flag of the last step), or, for x and y, in either direction while the error is
    limited and the vehicle closes at the hold speed or faster, or, for z, x and y, in either direction
    when the caller's flags say the envelope shaped the reference; then kept within ±limit (or within the
    action itself where that is already beyond). On an input error nothing changes."""
    action = np.asarray(action, dtype=float)
    res = controller(lw, gamma, x, ref, omega, action)
    new, tol = action.copy(), np.zeros(4)
    branch, amb, limits = ["none"] * 4, [False] * 4, np.zeros(4)
    if res.status < 0:
        return IntegralResult(new, tol, ["error"] * 4, amb, limits, res)
    flags = int(mixer_saturation)
    for row, name in enumerate(SUBSYSTEM_ORDER):
        if name not in lw.integral:
            continue
        it = lw.integral[name]
        states = lw.gains[name][0]
        gm = _clamped_gamma(lw, name, gamma[row])
        k = it.k - gm * it.l
        e, me = res.error[states], res.error_mag[states]
        d_xi = float(it.update_state @ e + it.update_input * res.virtual[row])
        delta = k * d_xi
        mag_u = res.tol_virtual[row] / (TOL_FACTOR * EPS)
        mag_delta = (abs(it.k) + gm * abs(it.l)) * float(np.abs(it.update_state) @ me + abs(it.update_input) * mag_u)
        lim = integral_limit(lw, name, gm)
        limits[row] = lim
        # the output this subsystem drives, and in which direction a larger action pushes it: from the
        # Jacobian of the feedback linearisation (which wrench entry the virtual input moves)
        col = np.array(lw.fl_jac(np.asarray(x, float), np.zeros(4), omega))[:, 12 + lw.gains[name][4]]
        out_i = int(np.argmax(np.abs(col)))
        sign = math.copysign(1.0, col[out_i])
        w, tw = res.raw_wrench[out_i], res.tol_raw[out_i]
        if out_i == 0:
            hi, lo = lw.thrust_range[1], lw.thrust_range[0]
            up_sat = w > hi or res.clamps["tilt"] or bool(flags & SAT_THRUST_HIGH)
            down_sat = w < lo or bool(flags & SAT_THRUST_LOW)
            close = min(abs(w - hi), abs(w - lo)) <= tw
        else:
            L_ = lw.torque_limit[out_i - 1]
            pos_flag, neg_flag = {1: (SAT_ROLL_POS, SAT_ROLL_NEG), 2: (SAT_PITCH_POS, SAT_PITCH_NEG),
                                  3: (SAT_YAW_POS, SAT_YAW_NEG)}[out_i]
            up_sat = w > L_ or bool(flags & pos_flag)
            down_sat = w < -L_ or bool(flags & neg_flag)
            close = abs(abs(w) - L_) <= tw
        if sign < 0:
            up_sat, down_sat = down_sat, up_sat
        held_position = name in ("z", "theta", "phi") and bool(flags & SAT_SHAPED)
        if name in ("theta", "phi") and res.closing is not None and not held_position:
            held_position = res.closing >= lw.hold_speed
            close |= abs(res.closing - lw.hold_speed) <= TOL_FACTOR * EPS * (res.closing_mag + lw.hold_speed)
        a0 = float(action[row])
        tol_delta = TOL_FACTOR * EPS * mag_delta
        if held_position:
            branch[row] = "held_position"
        elif delta > 0 and up_sat:
            branch[row] = "held_pos"
        elif delta < 0 and down_sat:
            branch[row] = "held_neg"
        else:
            nxt = a0 + delta
            top, bottom = max(lim, a0), min(-lim, a0)
            new[row] = min(max(nxt, bottom), top)
            branch[row] = "limit" if (nxt > top or nxt < bottom) else "integrate"
        # float32 may decide otherwise where delta's sign or a threshold is within rounding
        amb[row] = bool((abs(delta) <= tol_delta and (up_sat or down_sat)) or close or res.status_ambiguous
                        or res.alternatives)
        tol[row] = TOL_FACTOR * EPS * (abs(a0) + mag_delta + lim)
    return IntegralResult(new, tol, branch, amb, limits, res)


# ---------------------------------------------------------------- mixer


@dataclass
class MixerResult:
    status: int
    thrust: np.ndarray  # rotor order
    omega: np.ndarray
    command: np.ndarray  # channel order
    thrust_normalised: np.ndarray  # f / f_max, channel order
    rotor_momentum: float
    saturation: int
    ambiguous: int  # flags float32 cannot decide (bit mask of SAT_*)
    tol_thrust: np.ndarray
    tol_omega: np.ndarray
    tol_command: np.ndarray
    tol_normalised: np.ndarray
    tol_momentum: float
    fractions: tuple = (1.0, 1.0)  # roll/pitch and yaw fractions kept


def command_of(lw: Law, rel) -> np.ndarray:
    """u in [0, 1] with rel = fac u² + (1 - fac) u, by the conjugate root 2 rel / (b + √(b² + 4 fac rel))."""
    fac = lw.af.thrust_model_factor
    b = 1.0 - fac
    rel = np.asarray(rel, dtype=float)
    den = b + np.sqrt(b * b + 4 * fac * rel)  # 0 only for fac = 1 and rel = 0, where u = 0
    return np.clip(2 * rel / np.where(den > 0, den, 1.0), 0.0, 1.0)


def _mixer_outputs(lw: Law, f: np.ndarray, tol_f: np.ndarray):
    af = lw.af
    omega = np.sqrt(f / af.thrust_coefficient)
    cmd = np.empty(6)
    cmd[lw.channel] = command_of(lw, f / af.thrust_max)
    tol_w = np.sqrt(tol_f / af.thrust_coefficient) + TOL_FACTOR * EPS * omega
    tol_u = np.empty(6)
    tol_u[lw.channel] = command_of(lw, tol_f / af.thrust_max) + TOL_FACTOR * EPS
    rel = np.empty(6)
    rel[lw.channel] = f / af.thrust_max
    tol_rel = np.empty(6)
    tol_rel[lw.channel] = tol_f / af.thrust_max + TOL_FACTOR * EPS
    return (omega, cmd, tol_w, tol_u, float(lw.sigma @ omega), float(tol_w.sum() + TOL_FACTOR * EPS * omega.sum()),
            rel, tol_rel)


def lost_rotor_table(lw: Law, dead: int) -> np.ndarray | None:
    """The reference's five-rotor mixer of rotor `dead` (0-based) lost, from its own allocation: the
    live rotors' [T, τx, τy] rows inverted (scipy's pinv), and the yaw direction as the projection
    of the yaw row on their null space (scipy's null_space), scaled to one N m per unit; 6 x 4, the
    dead rotor's row zero. None where the thrust column does not load every live rotor (no
    five-rotor mixer: the C then runs the six-rotor one)."""
    live = [j for j in range(6) if j != dead]
    A3, my = lw.M[:3, live], lw.M[3, live]
    P3 = pinv(A3)
    if not np.all(P3[:, 0] > 1e-9):
        return None
    N = null_space(A3)
    n = N @ (N.T @ my)
    n = n / (my @ n)
    P = np.zeros((6, 4))
    P[live, :3] = P3
    P[live, 3] = n
    return P


def mixer(lw: Law, wrench, lost_channel: int = 0) -> MixerResult:
    """What hexa_mixer_step (lost_channel 0) or hexa_mixer_step_lost must output for `wrench` =
    [T, τx, τy, τz], with tolerances."""
    af = lw.af
    w = np.asarray(wrench, dtype=float)
    status = _input_status(w, [lw.limits["mixer_input"]] * 4)
    if status == OK and not 0 <= lost_channel <= 6:
        status = ERR_RANGE
    fmin, fmax = af.thrust_min, af.thrust_max
    if status != OK:
        f = np.full(6, fmin)
        tol_f = np.full(6, TOL_FACTOR * EPS * fmax)
        omega, cmd, tol_w, tol_u, mom, tol_m, rel, tol_rel = _mixer_outputs(lw, f, tol_f)
        return MixerResult(status, f, omega, cmd, rel, mom, 0, 0, tol_f, tol_w, tol_u, tol_rel, tol_m)
    P, live, byproduct = lw.M_pinv, np.arange(6), False
    if lost_channel:
        dead = int(np.flatnonzero(lw.channel == lost_channel - 1)[0])
        table = lost_rotor_table(lw, dead)
        if table is not None:
            P, live, byproduct = table, np.array([j for j in range(6) if j != dead]), True
    nl = len(live)
    d = P[live, 0]
    rp = P[live, 1:3] @ w[1:3]
    tol_f = TOL_FACTOR * EPS * (np.abs(P) @ np.abs(w) + fmax)
    if byproduct:  # the yaw move is n (τz - b), b up to Σ|m_ψ| f_max
        tol_f += TOL_FACTOR * EPS * np.abs(P[:, 3]) * (np.abs(lw.M[3]).sum() * fmax)
    tol_t = float(np.max(tol_f[live] / d))
    box_A = lambda cols: np.vstack([cols, -cols])  # noqa: E731
    box_b = np.concatenate([np.full(nl, fmax), np.full(nl, -fmin)])

    # LP 1: the largest roll/pitch fraction s in [0, 1] that some collective thrust t holds
    _, s = _lp([0.0, -1.0], box_A(np.c_[d, rp]), box_b, [(None, None), (0.0, 1.0)])
    ambiguous = flags = 0
    if s < 1.0 - 1e-9:
        flags |= SAT_ROLL_PITCH
    # the margin of s = 1 in thrust units decides whether float32 can tell
    if s > 1.0 - 1e-3:
        A = np.vstack([np.c_[d, np.ones(nl)], np.c_[-d, np.ones(nl)]])
        b = np.concatenate([fmax - rp, rp - fmin])
        _, mu = _lp([0.0, -1.0], A, b, [(None, None), (None, None)])
        if abs(mu) <= 2 * tol_f.max():
            ambiguous |= SAT_ROLL_PITCH
    s = min(s, 1.0)

    # LP 2: with s fixed, the collective thrust closest to the command: min |t - T|
    A = np.vstack([np.c_[d, np.zeros(nl)], np.c_[-d, np.zeros(nl)], [[1.0, -1.0], [-1.0, -1.0]]])
    b = np.concatenate([fmax - s * rp + 1e-9, s * rp - fmin + 1e-9, [w[0], -w[0]]])
    t, _ = _lp([0.0, 1.0], A, b, [(None, None), (0.0, None)])
    f2 = t * d + s * rp
    if abs(t - w[0]) > tol_t:
        flags |= SAT_THRUST
    else:
        margin = np.min(np.minimum(f2 - fmin, fmax - f2) / d)
        if abs(t - w[0]) > 1e-9 * (1 + abs(w[0])) or margin <= tol_t:
            ambiguous |= SAT_THRUST

    # LP 3: with s and t fixed, the largest yaw fraction y in [0, 1] that fits; with a rotor lost,
    # from the yaw the live rotors' thrusts make (b) toward the command
    f_all = np.zeros(6)
    f_all[live] = f2
    yaw_asked = w[3] - (float(lw.M[3] @ f_all) if byproduct else 0.0)
    yv = P[live, 3] * yaw_asked
    (y,) = _lp([-1.0], np.concatenate([yv, -yv])[:, None], np.concatenate([fmax - f2, f2 - fmin]) + 1e-9,
               [(0.0, 1.0)])
    f_live = f2 + y * yv
    if (1.0 - y) * np.max(np.abs(yv)) > 2 * tol_f.max():
        flags |= SAT_YAW
    elif y < 1.0 - 1e-9 or np.min(np.minimum(f_live - fmin, fmax - f_live)) <= 2 * tol_f.max():
        ambiguous |= SAT_YAW
    if flags & SAT_ROLL_PITCH:  # roll/pitch at its limit: thrust and yaw are pinned, no margin
        ambiguous |= (SAT_THRUST | SAT_YAW) & ~flags
    # directions: roll/pitch scaled toward zero (the sign of each command), thrust moved up
    # (LOW: delivered above the command) or down (HIGH), yaw reduced (the sign of what was asked)
    if flags & SAT_ROLL_PITCH:
        flags |= (SAT_ROLL_POS if w[1] > 0 else SAT_ROLL_NEG if w[1] < 0 else 0)
        flags |= (SAT_PITCH_POS if w[2] > 0 else SAT_PITCH_NEG if w[2] < 0 else 0)
    if flags & SAT_THRUST:
        flags |= SAT_THRUST_LOW if t > w[0] else SAT_THRUST_HIGH
    if flags & SAT_YAW:
        flags |= SAT_YAW_POS if yaw_asked > 0 else SAT_YAW_NEG
    if ambiguous & SAT_ROLL_PITCH:
        ambiguous |= SAT_ROLL_POS | SAT_ROLL_NEG | SAT_PITCH_POS | SAT_PITCH_NEG
    if ambiguous & SAT_THRUST:
        ambiguous |= SAT_THRUST_HIGH | SAT_THRUST_LOW
    if ambiguous & SAT_YAW:
        ambiguous |= SAT_YAW_POS | SAT_YAW_NEG
    f = np.zeros(6)
    f[live] = f_live
    f = np.clip(f, fmin, fmax)
    omega, cmd, tol_w, tol_u, mom, tol_m, rel, tol_rel = _mixer_outputs(lw, f, tol_f)
    status = SATURATED if flags else OK
    return MixerResult(status, f, omega, cmd, rel, mom, flags, ambiguous, tol_f, tol_w, tol_u, tol_rel, tol_m, (s, y))


# ---------------------------------------------------------------- PX4 state conversion


def state_from_px4(lw: Law, pos_ned, vel_ned, roll, pitch, yaw, rates_frd):
    """(status, state x1..x12) of hexa_state_from_px4 from rotation matrices.

    R_ENU←FLU = T R_NED←FRD F with the axis permutations T (ENU←NED) and F (FRD←FLU); the ZYX
    angles are read back from that matrix; the Euler-angle rates solve W(φ, θ) η̇ = ω_FLU, the
    kinematic relation between body rates and Euler-angle rates.
    """
    vals = np.array([*pos_ned, *vel_ned, roll, pitch, yaw, *rates_frd], dtype=float)
    kinds = ["position"] * 3 + ["velocity"] * 3 + ["angle"] * 3 + ["rate"] * 3
    status = _input_status(vals, [lw.limits[k] for k in kinds])
    if status == OK and abs(math.cos(pitch)) < lw.pitch_singular:
        status = ERR_RANGE
    if status != OK:
        return status, np.zeros(12)
    T = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])
    F = np.diag([1.0, -1.0, -1.0])
    R_ned = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    R = T @ R_ned @ F
    psi, theta, phi = Rotation.from_matrix(R).as_euler("ZYX")
    w_flu = F @ np.asarray(rates_frd, dtype=float)
    W = np.array([[1, 0, -math.sin(theta)],
                  [0, math.cos(phi), math.sin(phi) * math.cos(theta)],
                  [0, -math.sin(phi), math.cos(phi) * math.cos(theta)]])
    phd, thd, psd = np.linalg.solve(W, w_flu)
    psi = float(np.angle(np.exp(1j * psi)))
    p, v = np.asarray(pos_ned, dtype=float), np.asarray(vel_ned, dtype=float)
    return OK, np.array([p[1], v[1], p[0], v[0], -p[2], -v[2], theta, thd, phi, phd, psi, psd])


def state_from_px4_quat(lw: Law, pos_ned, vel_ned, q, rates_frd):
    """(status, state) of hexa_state_from_px4_quat: q = (w, x, y, z), FRD body to NED (Hamilton).

    The rotation comes from scipy (`Rotation.from_quat`, which normalises), its ZYX angles are
    read back, and the rest is `state_from_px4`. A quaternion with a non-finite entry gives
    HEXA_ERR_NONFINITE, one whose squared norm is outside the documented open range
    HEXA_ERR_RANGE."""
    q = np.asarray(q, dtype=float)
    if not np.all(np.isfinite(q)):
        return ERR_NONFINITE, np.zeros(12)
    n2 = float(q @ q)
    if not lw.quat_norm2[0] < n2 < lw.quat_norm2[1]:
        return ERR_RANGE, np.zeros(12)
    yaw, pitch, roll = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_euler("ZYX")
    return state_from_px4(lw, pos_ned, vel_ned, roll, pitch, yaw, rates_frd)
