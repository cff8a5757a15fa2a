"""The offline robust design: from an airframe to one plain, JSON-serialisable `Design`.

airframe ─► linearise at hover ─► discretise ─► split ─► per subsystem: DARE K, Lyapunov P,
L = BᵀPĀ, γ_max, Theorem 1 margin, residual checks ─► Design.

With integral action on a subsystem (``integral`` in its tuning), the same steps run on the
augmented system [e; ξ], ξ the integral of the tracked output (z, ψ, x or y): built from the
continuous split (ξ̇ = e_out), discretised with the airframe's h and method, Q augmented by
the integral weight. Without it, every number is computed exactly as before.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from hexagen.codegen import GENERATOR, __version__, exact, failure, noise, px4
from hexagen.codegen.discretise import discretise
from hexagen.codegen.linearise import linearise_at_hover
from hexagen.codegen.riccati import (
    NotStabilising,
    dare_residual,
    dlqr,
    gamma_max,
    lyapunov_residual,
    riccati_difference,
    theorem1,
)
from hexagen.codegen.subsystems import split_subsystems
from hexagen.model.airframe import (
    ENVELOPE_DEFAULTS,
    FLOAT32_MAX,
    FLOAT32_RULE,
    Airframe,
    AirframeError,
    envelope_rules,
    float32_ok,
)
from hexagen.model.allocation import allocation_matrix, rotor_momentum_signs
from hexagen.model.design_model import STATE_NAMES, VIRTUAL_INPUTS
from hexagen.model.vocabulary import SUBSYSTEM_BY_NAME

RESIDUAL_TOL = 1e-9
"""Relative DARE / Lyapunov residual above which the design is rejected."""

PX4_SETPOINT_TIMEOUT_US = 500_000
"""A trajectory_setpoint older than 0.5 s is stale (PX4's offboard mode gives up after
COM_OF_LOSS_T = 1 s; half of it leaves the commander's failsafe the last word)."""

RICCATI_MAX_STEPS = 20_000
"""Steps of the backward Riccati difference equation the report runs before giving up."""

STABILITY_MARGIN = 1e-9
"""A closed loop counts as Schur when its spectral radius is below 1 - STABILITY_MARGIN."""


@dataclass(frozen=True)
class SubsystemDesign:
    name: str
    states: list[int]
    state_names: list[str]
    input: str
    A: list[list[float]]
    B: list[list[float]]
    Q: list[list[float]]
    R: list[list[float]]
    X: list[list[float]]  # DARE solution
    K: list[float]  # LQR gain, u = K e
    P: list[list[float]]  # Lyapunov solution for Ā = A + BK
    L: list[float]  # BᵀPĀ
    gamma: float
    gamma_max: float | None  # None: no finite bound up to 1e9
    gamma_limit: float  # largest float32 strictly below gamma_max (the C clamp)
    robust_gain: list[float]  # K - γL at the design γ
    eig_lqr: list[list[float]]  # eigenvalues of A + BK as [re, im]
    eig_robust: list[list[float]]  # eigenvalues of A + B(K - γL)
    rho_lqr: float
    rho_robust: float
    dare_residual: float
    lyapunov_residual: float
    riccati_iterations: int | None  # None: not converged within RICCATI_MAX_STEPS
    P_min_eigenvalue: float
    theorem1: dict
    integral: dict | None = None  # None: the paper's law; else the integrator (see `_integrator`)


INPUT_LIMITS = {
    "limit_position_m": 1.0e5,  # beyond this a position estimate is a fault, not a flight
    "limit_velocity_mps": 1.0e3,
    "limit_accel_mps2": 1.0e3,  # feed-forward
    "limit_angle_rad": 1.0e3,  # angles may wind up, a thousand radians cannot be an estimate
    "limit_rate_radps": 1.0e3,
    "limit_rotor_momentum_radps": 1.0e6,
    "mixer_input_limit": 1.0e6,  # N, N m: |thrust|, |torque| accepted by hexa_mixer_step
}
"""The documented input ranges of the generated C (beyond them a step returns HEXA_ERR_RANGE)."""

PITCH_SINGULAR_RAD = 1.0e-3
"""hexa_state_from_px4 refuses |cos(pitch)| below this (Euler-angle rates undefined)."""

QUAT_NORM2_RANGE = (0.81, 1.21)
"""hexa_state_from_px4_quat takes a quaternion of squared norm in this range (|q| within 10 % of
1, normalised first; PX4 publishes unit quaternions) and refuses others as no attitude."""

BISECTION_STEPS = np.finfo(np.float32).nmant + 1
"""Mixer roll/pitch bisection steps: 24 halvings of [0, 1] reach one float32 ulp of 1."""

C_NAMES = {
    "h": "HEXA_CONTROLLER_PERIOD_S",
    "mass": "HEXA_MASS_KG",
    "gravity": "HEXA_GRAVITY_MPS2",
    "inertia": ("HEXA_IX", "HEXA_IY", "HEXA_IZ"),
    "rotor_inertia": "HEXA_JP",
    "thrust_coefficient": "HEXA_THRUST_COEFF",
    "allocation_pinv": "HEXA_PINV",
    "rotor_channel_index": "HEXA_CHANNEL",
    "rotor_momentum_signs": "HEXA_MOMENTUM_SIGN",
}
"""C names of the Design fields that predate the naming rule. Every other number the C holds is
named HEXA_ + its Design field in capitals (rotor_thrust_min_n is HEXA_ROTOR_THRUST_MIN_N); per
subsystem S, K, L, gamma, gamma_limit are HEXA_K_S, HEXA_L_S, HEXA_GAMMA_S_DESIGN,
HEXA_GAMMA_S_LIMIT; with integral action HEXA_INTEGRAL_S (0 or 1: whether it has), and
HEXA_INTEGRAL_UPDATE_STATE_S, HEXA_INTEGRAL_UPDATE_INPUT_S, HEXA_INTEGRAL_LIMIT_S are
subsystems.S.integral.update_state, .update_input, .limit; thrust_model_factor is the `fac` of
hexa_command."""


@dataclass(frozen=True)
class Design:
    """Every number the generated C holds is one of these fields (units in the name or here).

    h s; mass kg; gravity m/s²; inertia (Ix, Iy, Iz) and rotor_inertia kg m²; thrust_coefficient
    N/(rad/s)²; thrust_model_factor 1 (PX4 THR_MDL_FAC)."""

    generator: str
    version: str
    generator_version: int  # version as MAJOR * 10000 + MINOR * 100 + PATCH
    airframe: dict  # name, path, sha256, description
    airframe_id: str  # first 32 bits of the airframe file's sha256, as a C hex literal
    h: float
    discretisation: str
    mass: float
    gravity: float
    inertia: list[float]
    rotor_inertia: float
    max_tilt_deg: float
    max_tilt_rad: float
    cos_max_tilt: float  # the tilt compensation's floor for cos(φ) cos(θ)
    thrust_coefficient: float
    rotor_thrust_min_n: float  # one rotor
    rotor_thrust_max_n: float  # one rotor
    rotor_omega_max_radps: float  # sqrt(rotor_thrust_max_n / thrust_coefficient)
    total_thrust_min_n: float  # six rotors: the controller's collective thrust range
    total_thrust_max_n: float
    hover_thrust_n: float  # m g, also the controller's safe output
    thrust_model_factor: float
    rotor_angles_deg: list[float]
    rotor_spins: list[str]
    rotor_channels: list[int]  # 1-based output channel (PX4 motor number) of each rotor
    rotor_channel_index: list[int]  # the same, 0-based (index into hexa_mixer_output_t.command)
    rotor_momentum_signs: list[float]
    allocation: list[list[float]]  # M, 4 x 6: [T, τx, τy, τz] = M f
    allocation_pinv: list[list[float]]  # M⁺, 6 x 4
    allocation_yaw: list[float]  # M's yaw row: yaw torque per newton of each rotor's thrust
    lost_rotor_pinv: list[list[list[float]]]  # per lost rotor: 6 x 4 [P₃ | n] (codegen/failure.py lost_rotor_mixer)
    lost_rotor_mixable: list[int]  # per lost rotor: 1 where its five-rotor mixer's thrust column loads every live rotor
    loss_direction: list[list[float]]  # per rotor: J⁻¹ [τx, τy, τz] of its thrust, rad/s² per N (failure.detector)
    loss_coupling: list[float]  # the design model's rate coupling: φ̈ += [0] θ̇ψ̇, θ̈ += [1] φ̇ψ̇, ψ̈ += [2] φ̇θ̇
    loss_lag_decay: float  # the motor lag over one period, exp(-h/τ)
    loss_lag_mean: float  # the period's mean thrust = command + (lagged - command) * this
    loss_filter_gain: float  # the detector residual's filter, 1 - exp(-h/τ_f)
    loss_fraction_min: float  # the least share of a rotor's thrust the residual must say is missing
    loss_cos_min: float  # the least cosine of the residual with the rotor's loss direction
    loss_periods: int  # steps in a row one rotor must explain the residual
    loss_tilt_cos_min: float  # cos of the largest tilt at which the residual is judged
    loss_rate_max: float  # rad/s: the largest Euler-rate norm at which the residual is judged
    loss_model_error: float  # share of the predicted angular acceleration the model may miss
    loss_timing_periods: int  # periods the prediction's timing may be off by
    loss_thrust_floor_n: float  # the least modelled thrust of a rotor judged
    torque_limit_nm: list[float]  # max |τx|, |τy|, |τz| any rotor thrusts within the limits can give
    limit_position_m: float
    limit_velocity_mps: float
    limit_accel_mps2: float
    limit_angle_rad: float
    limit_rate_radps: float
    limit_rotor_momentum_radps: float
    mixer_input_limit: float  # N, N m
    pitch_singular_rad: float
    quat_norm2_min: float  # a quaternion input whose squared norm is outside (min, max) is no attitude
    quat_norm2_max: float
    bisection_steps: int
    px4_torque_scale: list[float]  # PX4 allocator: normalised torque setpoint = τ_FRD (N m) * scale
    px4_thrust_scale: float  # PX4 allocator: normalised thrust setpoint z = -T (N) * scale
    px4_setpoint_timeout_us: int  # a trajectory_setpoint older than this is stale (the reference holds)
    px4_setpoint_ahead_us: int  # stamped more than this after PX4's clock (one period), a setpoint is refused
    px4_unallocated_eps: float  # |unallocated| (normalised) below this is not saturation (PX4: FLT_EPSILON)
    px4_shape: list[float]  # the layout's shape numbers [roll/pitch, yaw, thrust] (codegen/px4.py shape_numbers)
    px4_shape_tolerance: float  # relative deviation of a CA_ROTOR* layout's shape number the check accepts
    px4_max_rotors: int  # most CA_ROTOR* entries the geometry check takes (PX4's NUM_ROTORS_MAX)
    px4_gram_pivot_min: float  # the geometry check's rank guard (a Cholesky pivot / its diagonal entry)
    px4_mix_nonzero: float  # PX4: a roll / pitch entry of the mix matrix above this counts as non-zero
    px4_mix_nonzero_thrust: float  # PX4: a thrust entry above this counts as a rotor with thrust (FLT_EPSILON)
    px4_rotor_layout: list[list[float]]  # per output channel [x / r, y / r, spin] (codegen/px4.py rotor_layout)
    px4_rotor_tolerance: float  # how far a CA_ROTOR* entry may be from the design's (hexa_px4_check_rotors)
    position_error_limit_m: float  # norm of the horizontal position error the law sees (m); 0: off
    position_hold_speed_mps: float  # x, y integrators held while limited and closing at least this fast; 0: off
    position_error_step: dict | None  # far-step analysis of that limit (`position_error_analysis`)
    envelope_tilt_max_rad: float  # the airframe's envelope ([envelope], PX4's defaults where silent)
    envelope_speed_xy_mps: float
    envelope_speed_up_mps: float
    envelope_speed_down_mps: float
    envelope_accel_xy_mps2: float
    envelope_accel_up_mps2: float
    envelope_accel_down_mps2: float
    envelope_jerk_mps3: float
    envelope_thrust_min: float  # fraction of total_thrust_max_n (PX4's normalised collective)
    envelope_thrust_max: float
    envelope_tilt_floor_rad: float  # what hexa_envelope_check admits (model/airframe.py envelope_rules)
    envelope_tilt_ceiling_rad: float
    envelope_speed_floor_mps: float
    envelope_speed_ceiling_mps: float
    envelope_accel_floor_mps2: float
    envelope_accel_ceiling_mps2: float
    envelope_jerk_floor_mps3: float
    envelope_jerk_ceiling_mps3: float
    envelope_thrust_floor: float
    envelope_thrust_min_ceiling: float
    envelope_thrust_max_floor: float
    shaper_tilt_share: float  # share of the tilt limit the shaped reference's acceleration may use
    shaper_speed_share: float  # share of the speed limits the shaped reference may use
    shaper_thrust_share: float  # share of the vertical thrust margin it may use
    shaper_braking: float  # fraction of the acceleration limit the braking curve assumes
    shaper_bandwidth_radps: float  # the approach's bandwidth (critically damped)
    shaper_velocity_band_m: float  # how far a climb-rate setpoint's reference may lead the estimate
    shaper_tilt_per_m: float  # steady tilt (rad) per metre of horizontal position error, the stiffer loop's
    A_continuous: list[list[float]]
    B_continuous: list[list[float]]
    subsystems: list[SubsystemDesign]
    noise_prediction: dict | None = None  # codegen/noise.py `predict` of the airframe's [noise]; None without one
    rotor_failures: dict | None = None  # codegen/failure.py `analyse`: what each single-rotor failure leaves

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=False, allow_nan=False) + "\n"

    def subsystem(self, name: str) -> SubsystemDesign:
        return next(s for s in self.subsystems if s.name == name)


def display_path(path: str) -> str:
    """The airframe as named in generated files: its file name alone. The content is pinned by
    the sha256 beside it, so the same file generates the same bytes from any folder, on any
    machine, whether it is a shipped airframe or a copy of one."""
    return Path(path).name


def _eig(ev: list[complex]) -> list[list[float]]:
    """Eigenvalues (`exact.spectrum`'s order: decreasing modulus) as design.json's [re, im] pairs."""
    return [[e.real, e.imag] for e in ev]


def _float32_below(x: float) -> float:
    f = np.float32(x)
    if float(f) >= x:
        f = np.nextafter(f, np.float32(0))
    return float(f)


TRACKED_OUTPUT = {"z": "z", "psi": "psi", "theta": "x", "phi": "y"}
"""The output each subsystem tracks, and integrates when integral action is on."""

TILT_STATE = {"theta": "theta", "phi": "phi"}
"""The angle through which the x-theta and y-phi integrators act in steady state."""


def augment(Ac, Bc, Ad, Bd, h: float, method: str, out: int):
    """Discrete augmented system of one subsystem: state [e; ξ] with ξ̇ = e[out].

    The continuous augmented pair [[A, 0], [c, 0]], [[B], [0]] (c = unit row of the tracked
    output) is discretised with the design's h and method; its integrator row is taken from
    that, the plant block is the subsystem's own discrete (Ad, Bd), so the plant part is
    unchanged by construction (for Euler the two are identical; for ZOH equal to round-off).
    """
    n = Ac.shape[0]
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = Ac
    Aa[n, out] = 1.0
    Ba = np.vstack([Bc, np.zeros((1, Bc.shape[1]))])
    Ada, Bda = discretise(Aa, Ba, h, method)
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = Ad
    A[n] = Ada[n]
    B = np.vstack([Bd, Bda[n:]])
    return A, B


_NOT_STABILISING = ("tuning does not stabilise the subsystem (spectral radius of A + BK = {rho:.12f}): "
                    "a mode on the unit circle carries no weight in Q")


def design_subsystem(af: Airframe, name: str, A, B, states, input_name, Q=None,
                     state_names=None) -> SubsystemDesign:
    """K, P, L, γ range and checks for one subsystem; raises AirframeError on a bad tuning.

    Q defaults to the tuning's Q; the augmented design passes blockdiag(Q, integral)."""
    t = af.tunings[name]
    Q = t.Q if Q is None else Q
    field = f"controller.{name}"
    try:
        K, X = dlqr(A, B, Q, t.R)
    except NotStabilising as exc:
        raise AirframeError(af.path, f"{field}.Q", _NOT_STABILISING.format(rho=exc.rho)) from None
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise AirframeError(af.path, f"{field}.Q", f"DARE has no stabilising solution ({exc})") from None
    Abar_x = exact.closed_loop(A, B, K)  # Ā = A + BK of the published K, in extended precision
    Abar = exact.to_np(Abar_x)
    eig_lqr, rho = exact.spectrum(Abar_x)
    if not rho < 1 - STABILITY_MARGIN:
        raise AirframeError(af.path, f"{field}.Q", _NOT_STABILISING.format(rho=rho))
    P = exact.lyapunov(Abar_x, Q)
    L = exact.matmul(B.T, P, Abar_x)  # BᵀPĀ
    res_dare = dare_residual(A, B, Q, t.R, X)
    res_lyap = lyapunov_residual(Abar, Q, P)
    p_min = exact.eigvalsh(P)[0]
    for what, res in (("DARE", res_dare), ("Lyapunov", res_lyap)):
        if not res <= RESIDUAL_TOL:
            raise AirframeError(af.path, field, f"{what} residual {res:.3g} exceeds {RESIDUAL_TOL:g}")
    if not p_min > 0:
        raise AirframeError(af.path, f"{field}.Q",
                            f"Lyapunov solution P is not positive definite (min eigenvalue {p_min:.3g})")
    gmax = gamma_max(A, B, K, L)
    if not t.gamma < gmax:
        raise AirframeError(af.path, f"{field}.gamma",
                            f"must be < gamma_max = {gmax:.6g} (A + B(K - gamma L) is not Schur "
                            f"beyond it), got {t.gamma:g}")
    robust = K - t.gamma * L  # elementwise float64: the same on every machine
    eig_robust, rho_robust = exact.spectrum(exact.closed_loop(A, B, robust))
    try:  # a diagnostic: slow modes (a light integral weight) may need more steps than it is worth
        iters = riccati_difference(A, B, Q, t.R, X, max_iter=RICCATI_MAX_STEPS)
    except RuntimeError:
        iters = None
    th = theorem1(Q, B, P, L, t.gamma)
    return SubsystemDesign(
        name=name, states=list(states), state_names=state_names or [STATE_NAMES[i] for i in states],
        input=input_name, A=A.tolist(), B=B.tolist(), Q=Q.tolist(), R=t.R.tolist(),
        X=X.tolist(), K=K[0].tolist(), P=P.tolist(), L=L[0].tolist(), gamma=t.gamma,
        gamma_max=None if math.isinf(gmax) else gmax,
        gamma_limit=_float32_below(gmax) if math.isfinite(gmax) else float(np.finfo(np.float32).max),
        robust_gain=robust[0].tolist(), eig_lqr=_eig(eig_lqr), eig_robust=_eig(eig_robust),
        rho_lqr=rho, rho_robust=rho_robust, dare_residual=res_dare,
        lyapunov_residual=res_lyap, riccati_iterations=iters, P_min_eigenvalue=p_min,
        theorem1=asdict(th),
    )


def integrator_authority(af: Airframe, name: str, torque_limit: list[float]) -> tuple[float, str]:
    """(authority, unit) behind the integrator limit of subsystem `name` (the documented rule).

    The integrator holds the trim against a steady disturbance; its action is limited to the
    largest steady disturbance the vehicle can balance, times the airframe's integral_limit:
    z: the vertical acceleration the rotors can add or remove at hover, the smaller of
    6 f_max / m - g and g - 6 f_min / m (m/s²); psi: the yaw torque limit over Iz (rad/s²);
    x-theta, y-phi: the maximum tilt (rad): in steady state u = 0 with only the angle error
    left, so the action that holds the vehicle at the tilt limit is |K - γL|_angle · max tilt
    (rad/s², evaluated at the γ in use).
    """
    if name == "z":
        up = 6 * af.thrust_max / af.mass - af.gravity
        down = af.gravity - 6 * af.thrust_min / af.mass
        return float(min(up, down)), "m/s^2"
    if name == "psi":
        return float(torque_limit[2] / af.inertia[2]), "rad/s^2"
    return float(math.radians(af.max_tilt_deg)), "rad (tilt)"


def _integral_subsystem(af: Airframe, name: str, Ac, Bc, Ad, Bd, idx, input_name,
                        torque_limit) -> SubsystemDesign:
    t = af.tunings[name]
    names = [STATE_NAMES[i] for i in idx]
    out = names.index(TRACKED_OUTPUT[name])
    A, B = augment(Ac, Bc, Ad, Bd, af.h, af.discretisation, out)
    n = len(idx)
    Q = np.zeros((n + 1, n + 1))
    Q[:n, :n] = t.Q
    Q[n, n] = t.integral
    sub = design_subsystem(af, name, A, B, idx, input_name, Q=Q,
                           state_names=[*names, f"int_{TRACKED_OUTPUT[name]}"])
    authority, unit = integrator_authority(af, name, torque_limit)
    tilt = names.index(TILT_STATE[name]) if name in TILT_STATE else None
    integ = {
        "output": TRACKED_OUTPUT[name],
        "weight": t.integral,
        "update_state": A[n, :n].tolist(),  # ξ⁺ = ξ + update_state · e + update_input · u
        "update_input": float(B[n, 0]),
        "authority": authority,
        "authority_unit": unit,
        "limit_fraction": t.integral_limit,
        "limit": t.integral_limit * authority,  # HEXA_INTEGRAL_LIMIT_S (x-theta, y-phi: times |K - γL|_angle)
        "tilt_state": tilt,  # index into e of the angle (x-theta, y-phi), else None
        "limit_at_design_gamma": t.integral_limit * authority * (
            abs(sub.robust_gain[tilt]) if tilt is not None else 1.0),
    }
    return SubsystemDesign(**{**asdict(sub), "integral": integ})


POSITION_STEP_RATIOS = (1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 30.0, 100.0)
"""Steps, in multiples of the position error limit, over which the far-step analysis takes its peaks."""

POSITION_STEP_SETTLE = 1e-6
"""The far-step simulation stops once every state is below this fraction of the step."""


POSITION_HOLD_FRACTION = 0.5
"""While the position error is limited, the x and y integrators are held as long as the vehicle
closes on its setpoint at least at this fraction of the limited loop's cruise speed."""


def cruise_speed(sub: SubsystemDesign) -> float:
    """Steady closing speed of a horizontal loop per metre of limited error: at rest in angle
    and rate, u = 0 needs (K - γL)_x ℓ + (K - γL)_v v = 0."""
    G = sub.robust_gain
    return abs(G[0] / G[1])


def clipped_step(sub: SubsystemDesign, ratio: float, hold_speed: float, max_steps: int = 400_000) -> dict:
    """The linear closed loop of an x-theta or y-phi subsystem from rest at a position error of
    `ratio` times the position error limit (taken as 1), with the law seeing the error limited
    to ±1, as the C does: the integrator (if any) is held while the error is limited and the
    vehicle closes on the setpoint at `hold_speed` (per metre of limit) or faster, and integrates
    the limited error while it is limited and slower.

    The loop x⁺ = A x + B (K - γL) sat(x) is positively homogeneous in (x, limit): the response
    to a step D with limit ℓ is ℓ times the response to D/ℓ with limit 1, so the peaks returned
    per unit limit (angle in rad, speed in m/s) scale linearly with the limit.
    """
    A, B, G = sub.A, [row[0] for row in sub.B], sub.robust_gain  # Python floats: exact.dot below
    names = sub.state_names
    pos, vel = 0, 1  # [x, vx, angle, rate(, int_x)] (subsystems.py's order; checked below)
    ang = names.index(TILT_STATE[sub.name])
    if names[pos] != TRACKED_OUTPUT[sub.name] or names[vel] != "v" + TRACKED_OUTPUT[sub.name]:
        raise ValueError(f"unexpected state order {names} in subsystem {sub.name}")
    n = len(sub.states)
    integ = sub.integral is not None
    x = [0.0] * len(A)
    x[pos] = float(ratio)
    peak_angle = peak_speed = 0.0
    for k in range(max_steps):
        e = list(x)
        limited = abs(e[pos]) > 1.0
        held = limited and -math.copysign(1.0, e[pos]) * e[vel] >= hold_speed
        e[pos] = min(max(e[pos], -1.0), 1.0)
        u = exact.dot(G, e)
        nxt = [exact.dot(row, x) + b * u for row, b in zip(A, B, strict=True)]
        if integ:
            nxt[n] = x[n] if held else exact.dot(A[n], e) + B[n] * u
        x = nxt
        peak_angle = max(peak_angle, abs(x[ang]))
        peak_speed = max(peak_speed, abs(x[vel]))
        if k > 10 and max(abs(v) for v in x) < POSITION_STEP_SETTLE * ratio:
            return {"peak_angle": peak_angle, "peak_speed": peak_speed, "steps": k + 1}
    raise RuntimeError(f"subsystem {sub.name}: a clipped step of {ratio:g} limits did not settle in {max_steps} steps")


def position_hold_speed(af: Airframe, subs: list[SubsystemDesign]) -> float:
    """HEXA_POSITION_HOLD_SPEED_MPS: POSITION_HOLD_FRACTION of the slower horizontal loop's cruise
    speed at the airframe's limit (0 without a limit)."""
    if not af.position_error_limit > 0:
        return 0.0
    return POSITION_HOLD_FRACTION * af.position_error_limit * min(
        cruise_speed(s) for s in subs if s.name in TILT_STATE)


def position_error_analysis(af: Airframe, subs: list[SubsystemDesign], hold_speed_mps: float) -> dict | None:
    """What the airframe's position_error_limit means for the two horizontal loops (None when off).

    Per subsystem (x-theta, y-phi) the largest angle and speed of `clipped_step` over
    POSITION_STEP_RATIOS, per metre of limit and at the airframe's limit; the limit at which the
    peak angle would reach max_tilt_deg; and the holding tilt: the steady angle the limited error
    alone commands, |K - γL|_x ℓ / |K - γL|_angle, i.e. the largest steady push (g tan of it per
    unit mass) the limited error alone answers; beyond it the vehicle closes slower than the hold
    speed and the integrators take over (`hold_speed_mps`: `position_hold_speed`). Rejects a limit
    whose far step would tilt beyond max_tilt_deg."""
    limit = af.position_error_limit
    if not limit > 0:
        return None
    hold_speed = hold_speed_mps / limit
    out = {"ratios": list(POSITION_STEP_RATIOS), "hold_fraction": POSITION_HOLD_FRACTION}
    for sub in subs:
        if sub.name not in TILT_STATE:
            continue
        runs = [clipped_step(sub, r, hold_speed) for r in POSITION_STEP_RATIOS]
        angle = max(r["peak_angle"] for r in runs)
        speed = max(r["peak_speed"] for r in runs)
        G = sub.robust_gain
        hold = abs(G[0] / G[sub.state_names.index(TILT_STATE[sub.name])])  # steady: G_x ℓ + G_angle θ = 0
        out[sub.name] = {
            "peak_tilt_rad_per_m": angle, "peak_speed_mps_per_m": speed,
            "holding_tilt_deg": math.degrees(hold * limit),
            "cruise_speed_mps": cruise_speed(sub) * limit,
            "peak_tilt_deg": math.degrees(angle * limit), "peak_speed_mps": speed * limit,
            "admissible_limit_m": math.radians(af.max_tilt_deg) / angle,
        }
    worst = max(TILT_STATE, key=lambda k: out[k]["peak_tilt_deg"])
    if not out[worst]["peak_tilt_deg"] < af.max_tilt_deg:
        raise AirframeError(af.path, "controller.position_error_limit",
                            f"a far step would tilt {out[worst]['peak_tilt_deg']:.1f} deg in the "
                            f"{SUBSYSTEM_BY_NAME[worst].title} loop (linear), "
                            f"beyond max_tilt_deg = {af.max_tilt_deg:g}: must be < "
                            f"{out[worst]['admissible_limit_m']:.3g} m, got {limit:g}")
    return out


def _torque_limit(af: Airframe, M: np.ndarray) -> list[float]:
    """max over f in [f_min, f_max]^6 of |M_a f| for each torque axis a (a box LP, closed form)."""
    lim = []
    for row in M[1:]:
        hi = math.fsum(float(r) * (af.thrust_max if r > 0 else af.thrust_min) for r in row)
        lo = math.fsum(float(r) * (af.thrust_min if r > 0 else af.thrust_max) for r in row)
        lim.append(max(hi, -lo))
    return lim


def _check_thrust_direction(af: Airframe, Mp: np.ndarray) -> None:
    """d = M⁺ e_T (column 0 of the pseudo-inverse); the mixer needs every rotor to share
    collective thrust (dᵢ > 0) and the pure-thrust range [f_min/dᵢ, f_max/dᵢ] of all rotors
    to overlap."""
    d = Mp[:, 0]
    if not np.all(d > 1e-9):
        raise AirframeError(af.path, "rotor", "collective thrust must load every rotor (M⁺ e_T > 0)")
    if np.max(af.thrust_min / d) > np.min(af.thrust_max / d):
        raise AirframeError(af.path, "rotor", "pure collective thrust cannot keep every rotor inside its limits")


NOT_IN_C = {"generator", "version", "generator_version", "airframe", "airframe_id", "discretisation",
            "max_tilt_deg", "max_tilt_rad", "rotor_angles_deg", "rotor_spins", "rotor_channels", "allocation",
            "A_continuous", "B_continuous", "subsystems", "position_error_step", "noise_prediction",
            "rotor_failures"}
"""Design fields the C does not hold as numbers (names, comments, the design's own matrices)."""


def _check_float32(af: Airframe, d: Design) -> None:
    """Every number the C holds is 0 or a normal float32 (the airframe file's own numbers were
    checked at load; these are the ones the design computed from them)."""
    values = [(f"design.{f.name}", getattr(d, f.name)) for f in fields(d) if f.name not in NOT_IN_C]
    for s in d.subsystems:
        values += [(f"design.subsystems.{s.name}.{k}", getattr(s, k)) for k in ("K", "L", "gamma", "gamma_limit")]
        if s.integral is not None:
            values += [(f"design.subsystems.{s.name}.integral.{k}", s.integral[k])
                       for k in ("update_state", "update_input", "limit")]
    for field, value in values:
        for i, x in enumerate(np.ravel(value)):
            if not float32_ok(float(x)):
                at = f"[{i}]" if np.ndim(value) else ""
                raise AirframeError(af.path, field + at, f"{FLOAT32_RULE}, got {float(x):.9g}")


def _check_c_range(af: Airframe, d: Design) -> None:
    """What the C computes stays a finite float32 for any input within the documented limits
    (HEXA_LIMIT_*, HEXA_MIXER_INPUT_LIMIT): bounds of the error vector, the four laws, the
    thrust before its clamp, the torques and the mixer's thrust interval. γ is bounded by
    gamma_limit (by the design γ where gamma_max is infinite and the C's clamp is FLT_MAX)."""
    p, v, a = d.limit_position_m, d.limit_velocity_mps, d.limit_accel_mps2
    ang, r, mom = d.limit_angle_rad, d.limit_rate_radps, d.limit_rotor_momentum_radps
    e_max = np.array([4 * p, 4 * v, 4 * p, 4 * v, 2 * p, 2 * v, ang + 2 * a / d.gravity, r,
                      ang + 2 * a / d.gravity, r, math.pi, 2 * r])
    u = {}
    for s in d.subsystems:
        g = s.gamma_limit if s.gamma_max is not None else s.gamma
        n = len(s.states)  # with integral action K, L end with the integrator's gains
        u[s.name] = exact.dot(np.abs(s.K[:n]) + g * np.abs(s.L[:n]), e_max[s.states])
        if s.integral is not None:  # + the action (|action| <= HEXA_LIMIT_ACCEL_MPS2, checked on input)
            u[s.name] += a
    Ix, Iy, Iz = d.inertia
    Jp = d.rotor_inertia
    bounds = [(f"controller.{n}", f"virtual input u_{n}", b) for n, b in u.items()]
    bounds += [
        ("vehicle.mass", "thrust m (u_z + a_z + g) / cos(max_tilt) before its clamp",
         d.mass * (u["z"] + a + d.gravity) / d.cos_max_tilt),
        ("vehicle.inertia", "roll torque", Ix * u["phi"] + abs(Iy - Iz) * r * r + Jp * r * mom),
        ("vehicle.inertia", "pitch torque", Iy * u["theta"] + abs(Iz - Ix) * r * r + Jp * r * mom),
        ("vehicle.inertia", "yaw torque", Iz * u["psi"] + abs(Ix - Iy) * r * r),
    ]
    Mp = np.array(d.allocation_pinv)
    rp = (np.abs(Mp[:, 1]) + np.abs(Mp[:, 2])) * d.mixer_input_limit
    bounds.append(("rotor", "mixer thrust interval (f_max + |rp|) / d",
                   float(np.max((d.rotor_thrust_max_n + rp) / Mp[:, 0]))))
    for i, (P, ok) in enumerate(zip(d.lost_rotor_pinv, d.lost_rotor_mixable, strict=True)):
        P = np.delete(np.array(P), i, axis=0)
        if ok:
            rp = (np.abs(P[:, 1]) + np.abs(P[:, 2])) * d.mixer_input_limit
            bounds.append(("rotor", f"rotor {i + 1} lost: mixer thrust interval (f_max + |rp|) / d",
                           float(np.max((d.rotor_thrust_max_n + rp) / P[:, 0]))))
    for s in d.subsystems:  # the action the integrator may reach must be an input the next step accepts
        it = s.integral
        if it is None:
            continue
        g = s.gamma_limit if s.gamma_max is not None else s.gamma
        t = it["tilt_state"]
        # |K - γL| of the angle is linear in γ: over [0, g] it is largest at an end
        reach = it["limit"] * (max(abs(s.K[t]), abs(s.K[t] - g * s.L[t])) if t is not None else 1.0)
        if not reach <= a:
            raise AirframeError(af.path, f"controller.{s.name}.integral_limit",
                                f"the integral action may reach {reach:.6g} (at gamma up to its limit), beyond "
                                f"the C's input range for it, HEXA_LIMIT_ACCEL_MPS2 = {a:g}")
    for field, what, bound in bounds:
        if not bound <= FLOAT32_MAX:
            raise AirframeError(af.path, field, f"the C's {what} reaches {bound:.3g} at the documented input "
                                                f"limits, beyond the float32 range ({FLOAT32_MAX:.9g})")


SHAPER_TILT_SHARE = 0.4
"""The shaped reference accelerates at most at g tan(0.4 tilt_max): the other 60 % of the tilt is the
feedback's, for the tracking error and gusts. At 0.7 the plant kept the envelope, but in PX4's SIH
the vehicle overshot the reference's speed by 0.4 m/s (3.46 m/s against MPC_XY_VEL_MAX 3) while the
attitude loop caught up with the reference's acceleration; at 0.5 (with the 0.9 speed share) it
still peaked at 3.09-3.26 m/s over four boots against 3.3 allowed; at 0.4, 2.77-3.10 over three (docs/envelope.md)."""
SHAPER_SPEED_SHARE = 0.9
"""The shaped reference moves at most at 0.9 of each speed limit: the vehicle catches up with a
reference that has just accelerated by overshooting its speed (in PX4's SIH 0.47 m/s over 3 m/s, the
attitude loop and EKF2 lagging the reference's acceleration), and the envelope's speed criterion
(the limit + 10 %) then still holds."""
SHAPER_THRUST_SHARE = 0.7
"""Likewise of the vertical thrust margin (thrust_max tilted at the limit above hover; hover above
thrust_min)."""
SHAPER_BRAKING = 0.7
"""The braking curve v = sqrt(2 b a d) assumes b = half the acceleration limit: the velocity loop's lag
behind the curve has the other half to catch up without overshoot."""


SHAPER_BAND_FACTOR = 1.5
SHAPER_BAND_MIN_M = 0.2


def shaper_velocity_band(af: Airframe, subs, thrust_min: float) -> float:
    """m: 1.5 x the height error at which the z law alone asks for thrust_min from hover,
    (g - thrust_min 6 f_max / m) / |K - γL| of z (at least 0.2 m): a climb-rate reference held that
    far below a vehicle the ground stops brings its thrust to the envelope's minimum, which PX4's land
    detector needs to see ground contact (MulticopterLandDetector: low throttle)."""
    z = next(s for s in subs if s.name == "z")
    gain = abs(z.K[0] - z.gamma * z.L[0])
    drop = af.gravity - thrust_min * 6 * af.thrust_max / af.mass
    return max(SHAPER_BAND_MIN_M, SHAPER_BAND_FACTOR * drop / gain)


def shaper_tilt_per_m(subs) -> float:
    """rad/m: the steady tilt the horizontal law holds per metre of position error, at rest in
    velocity and rate, |K - γL|_x / |K - γL|_angle, of the stiffer of x-theta and y-phi. A horizontal
    velocity setpoint's reference may lead the estimate by (1 - SHAPER_TILT_SHARE) tilt_max / this:
    the lead answers a steady push (drag, wind) the integrators do not while the shaper holds them,
    and never asks for more tilt than the shaper's acceleration leaves."""
    out = 0.0
    for s in subs:
        if s.name in TILT_STATE:
            G = s.robust_gain
            out = max(out, abs(G[0] / G[s.state_names.index(TILT_STATE[s.name])]))
    return out


def envelope_fields(af: Airframe, subs=None) -> dict:
    """The Design's envelope_* and shaper_* fields: the airframe's envelope (already filled with PX4's
    defaults and checked against `envelope_rules` by the airframe reader) and what the C admits."""
    env = af.envelope if af.envelope is not None else {
        k: min(max(v, lo), hi) for (k, v), (lo, hi) in zip(
            ENVELOPE_DEFAULTS.items(),
            envelope_rules(af.mass, af.gravity, af.thrust_min, af.thrust_max, af.max_tilt_deg).values(),
            strict=True)}
    rules = envelope_rules(af.mass, af.gravity, af.thrust_min, af.thrust_max, af.max_tilt_deg)
    return {
        "envelope_tilt_max_rad": math.radians(env["tilt_max_deg"]),
        "envelope_speed_xy_mps": env["speed_xy"], "envelope_speed_up_mps": env["speed_up"],
        "envelope_speed_down_mps": env["speed_down"], "envelope_accel_xy_mps2": env["accel_xy"],
        "envelope_accel_up_mps2": env["accel_up"], "envelope_accel_down_mps2": env["accel_down"],
        "envelope_jerk_mps3": env["jerk"], "envelope_jerk_floor_mps3": rules["jerk"][0],
        "envelope_jerk_ceiling_mps3": rules["jerk"][1],
        "envelope_thrust_min": env["thrust_min"], "envelope_thrust_max": env["thrust_max"],
        "envelope_tilt_floor_rad": math.radians(rules["tilt_max_deg"][0]),
        "envelope_tilt_ceiling_rad": math.radians(rules["tilt_max_deg"][1]),
        "envelope_speed_floor_mps": rules["speed_xy"][0], "envelope_speed_ceiling_mps": rules["speed_xy"][1],
        "envelope_accel_floor_mps2": rules["accel_xy"][0], "envelope_accel_ceiling_mps2": rules["accel_xy"][1],
        "envelope_thrust_floor": rules["thrust_min"][0], "envelope_thrust_min_ceiling": rules["thrust_min"][1],
        "envelope_thrust_max_floor": rules["thrust_max"][0],
        "shaper_tilt_share": SHAPER_TILT_SHARE, "shaper_speed_share": SHAPER_SPEED_SHARE,
        "shaper_thrust_share": SHAPER_THRUST_SHARE,
        "shaper_braking": SHAPER_BRAKING, "shaper_bandwidth_radps": env["bandwidth"],
        "shaper_velocity_band_m": shaper_velocity_band(af, subs, env["thrust_min"]) if subs else SHAPER_BAND_MIN_M,
        "shaper_tilt_per_m": shaper_tilt_per_m(subs) if subs else 1.0,
    }


def build_design(af: Airframe) -> Design:
    """The whole offline design for one airframe (pure function of the airframe)."""
    M = allocation_matrix(af)
    Mp = exact.pinv(M)
    Mp[np.abs(Mp) < 1e-12 * np.abs(Mp).max()] = 0.0  # round-off of the SVD, not geometry
    _check_thrust_direction(af, Mp)
    px4_scales = px4.allocator_scales(M, af.thrust_max)
    Ac, Bc = linearise_at_hover(af)
    Ad, Bd = discretise(Ac, Bc, af.h, af.discretisation)
    subs = []
    torque_limit = _torque_limit(af, M)
    for sp in split_subsystems(Ac, Bc):
        idx = list(sp.states)
        A, B = Ad[np.ix_(idx, idx)], Bd[np.ix_(idx, [sp.input])]
        if af.tunings[sp.name].integral > 0:
            subs.append(_integral_subsystem(af, sp.name, Ac[np.ix_(idx, idx)], Bc[np.ix_(idx, [sp.input])],
                                            A, B, idx, VIRTUAL_INPUTS[sp.input], torque_limit))
        else:
            subs.append(design_subsystem(af, sp.name, A, B, idx, VIRTUAL_INPUTS[sp.input]))
    hold_speed = position_hold_speed(af, subs)
    lost = [failure.lost_rotor_mixer(M, i) for i in range(M.shape[1])]
    major, minor, patch = (int(p) for p in __version__.split("."))
    max_tilt_rad = math.radians(af.max_tilt_deg)
    d = Design(
        generator=GENERATOR, version=__version__, generator_version=major * 10000 + minor * 100 + patch,
        airframe={"name": af.name, "path": display_path(af.path), "sha256": af.sha256, "description": af.description},
        airframe_id="0x" + af.sha256[:8],
        h=af.h, discretisation=af.discretisation, mass=af.mass, gravity=af.gravity,
        inertia=list(af.inertia), rotor_inertia=af.rotor_inertia,
        max_tilt_deg=af.max_tilt_deg, max_tilt_rad=max_tilt_rad, cos_max_tilt=math.cos(max_tilt_rad),
        thrust_coefficient=af.thrust_coefficient,
        rotor_thrust_min_n=af.thrust_min, rotor_thrust_max_n=af.thrust_max, rotor_omega_max_radps=af.omega_max,
        total_thrust_min_n=6 * af.thrust_min, total_thrust_max_n=6 * af.thrust_max,
        hover_thrust_n=af.mass * af.gravity,
        thrust_model_factor=af.thrust_model_factor,
        rotor_angles_deg=[r.angle_deg for r in af.rotors],
        rotor_spins=[r.spin for r in af.rotors],
        rotor_channels=[r.channel for r in af.rotors],
        rotor_channel_index=[r.channel - 1 for r in af.rotors],
        rotor_momentum_signs=rotor_momentum_signs(af).tolist(),
        allocation=M.tolist(), allocation_pinv=Mp.tolist(), allocation_yaw=M[3].tolist(),
        lost_rotor_pinv=[[[*p, n] for p, n in zip(m[0], m[1], strict=True)] for m in lost],
        lost_rotor_mixable=[int(m[2]) for m in lost],
        **failure.detector(M, af.inertia, af.h, af.time_constant, af.mass * af.gravity),
        torque_limit_nm=torque_limit,
        **INPUT_LIMITS, pitch_singular_rad=PITCH_SINGULAR_RAD, bisection_steps=int(BISECTION_STEPS),
        quat_norm2_min=QUAT_NORM2_RANGE[0], quat_norm2_max=QUAT_NORM2_RANGE[1],
        px4_torque_scale=px4_scales[0], px4_thrust_scale=px4_scales[1],
        px4_setpoint_timeout_us=PX4_SETPOINT_TIMEOUT_US, px4_setpoint_ahead_us=round(af.h * 1_000_000),
        px4_unallocated_eps=float(np.finfo(np.float32).eps),
        px4_shape=px4.design_shape(M, af.thrust_max), px4_shape_tolerance=px4.SHAPE_TOLERANCE,
        px4_max_rotors=px4.MAX_ROTORS, px4_gram_pivot_min=px4.GRAM_PIVOT_MIN,
        px4_mix_nonzero=px4.NONZERO, px4_mix_nonzero_thrust=px4.NONZERO_THRUST,
        px4_rotor_layout=px4.rotor_layout(M, af.thrust_max, [r.channel for r in af.rotors]),
        px4_rotor_tolerance=px4.ROTOR_TOLERANCE,
        position_error_limit_m=af.position_error_limit, position_hold_speed_mps=hold_speed,
        position_error_step=position_error_analysis(af, subs, hold_speed),
        **envelope_fields(af, subs),
        A_continuous=Ac.tolist(), B_continuous=Bc.tolist(), subsystems=subs,
        noise_prediction=noise.predict(af, subs, Ac, Bc) if af.noise else None,
        rotor_failures=failure.analyse(M.tolist(), af.thrust_min, af.thrust_max, af.mass * af.gravity,
                                       [r.channel for r in af.rotors]),
    )
    _check_float32(af, d)
    _check_c_range(af, d)
    return d
