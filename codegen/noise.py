"""Control effort caused by the estimate's noise, predicted at design time (docs/design.md, "Noise").

The estimate the law acts on is the state plus noise: per state a first-order Gauss-Markov process
ν⁺ = a ν + σ √(1 - a²) w, a = exp(-h/τ), w white with unit variance (τ = 0: white, a = 0), with
standard deviation σ and correlation time τ. Per subsystem (the split of the design, each linear
and decoupled at hover) the loop as it flies, with the noise's shaping filter, is one linear system

    p⁺ = A p + B u,                      u = G (x + ν) + k ξ      (k ξ: the integral action)
    ξ⁺ = ξ + a_ξ · (x + ν) + b_ξ u       (the augmented design's integrator row, as the C runs it)
    ν⁺ = Φ ν + Γ w

where p is the subsystem's continuous chain (x) and, with a motor time constant τ_m, the lagged
virtual input (u̇_a = (u - u_a)/τ_m: the motors' first-order lag, linearised at hover), both held
over a period and discretised exactly (zero-order hold): the vehicle, not the design model (without
the 20 ms lag the thrust σ of s550-integral comes out 28 % low). Driven by
white noise, its stationary covariance Σ solves one discrete Lyapunov equation Σ = F Σ Fᵀ + Γ Γᵀ
(in extended precision, `exact.stationary_covariance`: the same numbers on every machine). From Σ:
the standard deviation of the virtual input u, of each state's true tracking error (what the
vehicle does, not what the estimate says) and, through the feedback linearisation at hover
(T = m (v + g), τx = Ix u_φ, τy = Iy u_θ, τz = Iz u_ψ), of the thrust and each torque.

What it leaves out: the couplings the split drops (the heading rotation, the tilt compensation's
second order, gyroscopic terms), the clamps, the truth plant's drag. The compiled loop against the
truth plant checks it (tests/test_noise.py).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from hexagen.codegen import exact
from hexagen.model.airframe import NOISE_SLOTS, Airframe, AirframeError

TORQUE_OF = {"phi": 0, "theta": 1, "psi": 2}
"""The torque axis (x, y, z) each attitude subsystem's virtual input drives."""


def state_noise(af: Airframe, state: int) -> tuple[float, float]:
    """(σ, τ) of the estimate's noise on the paper's state `state` (0..11)."""
    kind, axis = NOISE_SLOTS[state]
    return af.noise[f"{kind}_std"][axis], af.noise[f"{kind}_tau"][axis]


def gauss_markov(sigma: float, tau: float, h: float) -> tuple[float, float]:
    """(a, b) of ν⁺ = a ν + b w with unit white w: a = exp(-h/τ) (0 for τ = 0), b = σ √(1 - a²), so
    that the stationary standard deviation is σ."""
    a = math.exp(-h / tau) if tau > 0 else 0.0
    return a, sigma * math.sqrt(1.0 - a * a)


def flown_plant(Ac, Bc, h: float, tau_motor: float, Ec=None):
    """(A, B, E) of the subsystem's continuous chain (Ac, Bc: n x n, n x 1), with the motors' lag as
    one more state when tau_motor > 0, over one period of held inputs (zero-order hold,
    `exact.expm`); E: the same for a disturbance entering as Ec (n,), None without one.

    The exact exponential is slow (mpmath) and `hexagen tune` asks for the same few plants for every
    candidate gain, so results are kept by the exact bytes of the inputs (fresh copies returned)."""
    Ac, Bc = np.asarray(Ac, dtype=float), np.asarray(Bc, dtype=float).reshape(-1, 1)
    n = Ac.shape[0]
    Ec = np.zeros(n) if Ec is None else np.asarray(Ec, dtype=float).reshape(n)
    A, B, E = _flown_plant(Ac.tobytes(), n, Bc.tobytes(), float(h), float(tau_motor), Ec.tobytes())
    return A.copy(), B.copy(), E.copy()


@functools.lru_cache(maxsize=256)
def _flown_plant(ac: bytes, n: int, bc: bytes, h: float, tau_motor: float, ec: bytes):
    Ac = np.frombuffer(ac, dtype=float).reshape(n, n)
    Bc = np.frombuffer(bc, dtype=float).reshape(n, 1)
    Ec = np.frombuffer(ec, dtype=float)
    if tau_motor > 0:
        A2 = np.zeros((n + 1, n + 1))
        A2[:n, :n], A2[:n, n:] = Ac, Bc
        A2[n, n] = -1.0 / tau_motor
        B2 = np.zeros((n + 1, 1))
        B2[n, 0] = 1.0 / tau_motor
        Ac, Bc, Ec = A2, B2, np.concatenate([Ec, [0.0]])
    q = Ac.shape[0]
    M = np.zeros((q + 2, q + 2))
    M[:q, :q], M[:q, q], M[:q, q + 1] = Ac, Bc[:, 0], Ec
    E = exact.expm(h * M)
    return E[:q, :q], E[:q, q], E[:q, q + 1]


def closed_loop_with_noise(sub, A: np.ndarray, B: np.ndarray, noise: list[tuple[float, float]], h: float,
                           gain=None, disturbance=None):
    """(F, W, c_u) of one subsystem flown on plant (A, B) (`flown_plant`: its first n states are the
    subsystem's, the estimate's): the state [p; ξ; ν; d] (ξ only with integral action, d only with a
    disturbance), its update F, the covariance W of its white drive, and the row c_u with
    u = c_u · state. gain: the robust gain K - γL (default the design's); disturbance: (E, σ, τ), a
    Gauss-Markov process d entering the plant as E d (`flown_plant`'s E)."""
    n = len(sub.states)
    q = A.shape[0]
    G = np.asarray(sub.robust_gain if gain is None else gain, dtype=float)
    Gp, k = G[:n], (G[n] if sub.integral else None)
    m = q + (1 if sub.integral else 0)
    N = m + n + (1 if disturbance else 0)
    F = np.zeros((N, N))
    c_u = np.zeros(N)
    c_u[:n], c_u[m:m + n] = Gp, Gp
    if sub.integral:
        c_u[q] = k
    F[:q, :] = np.outer(B, c_u)
    F[:q, :q] += A
    if sub.integral:
        a_xi = np.asarray(sub.integral["update_state"], dtype=float)
        b_xi = float(sub.integral["update_input"])
        F[q, :] = b_xi * c_u
        F[q, :n] += a_xi
        F[q, q] += 1.0
        F[q, m:m + n] += a_xi
    W = np.zeros((N, N))
    for i, (sigma, tau) in enumerate(noise):
        a, b = gauss_markov(sigma, tau, h)
        F[m + i, m + i] = a
        W[m + i, m + i] = b * b
    if disturbance:
        E, sigma, tau = disturbance
        a, b = gauss_markov(sigma, tau, h)
        F[:q, N - 1] = E
        F[N - 1, N - 1] = a
        W[N - 1, N - 1] = b * b
    return F, W, c_u


def closed_loop_with_var(sub, A: np.ndarray, B: np.ndarray, lags, drive, gain=None):
    """(F, W, c_u) of one subsystem flown on plant (A, B) as `closed_loop_with_noise`, with the
    estimate's noise one vector autoregressive process over the subsystem's states instead of one
    Gauss-Markov process per state: ν⁺ = Σₗ lags[l] ν₋ₗ + w (l = 0 the latest), cov w = drive, so
    that the errors' cross-correlations at every lag (EKF2's position error moving with its velocity
    error, its tilt error with both) are carried. The state [p; ξ; ν; ν₋₁; ...] in companion form."""
    n = len(sub.states)
    lags = [np.asarray(L, dtype=float).reshape(n, n) for L in lags]
    drive = np.asarray(drive, dtype=float).reshape(n, n)
    F0, _, c0 = closed_loop_with_noise(sub, A, B, [(0.0, 0.0)] * n, 1.0, gain)
    m = F0.shape[0] - n  # [p; ξ] ahead of the noise
    order = len(lags)
    N = m + n * order
    F = np.zeros((N, N))
    F[:m, :m + n] = F0[:m, :m + n]
    for k, L in enumerate(lags):
        F[m:m + n, m + k * n:m + (k + 1) * n] = L
    for k in range(1, order):  # the older errors shift down
        F[m + k * n:m + (k + 1) * n, m + (k - 1) * n:m + k * n] = np.eye(n)
    W = np.zeros((N, N))
    W[m:m + n, m:m + n] = drive
    c_u = np.zeros(N)
    c_u[:m + n] = c0[:m + n]
    return F, W, c_u


def var_sigma(af: Airframe, sub, Ac, Bc, lags, drive, gain=None) -> float:
    """σ of the virtual input u in steady state, the estimate's noise the VAR process (lags, drive)
    of `closed_loop_with_var` on the subsystem's states in their order; the plant as `subsystem_sigma`
    flies it (the motors' lag, held inputs)."""
    A, B, _ = subsystem_plant(af, sub, Ac, Bc)
    F, W, c_u = closed_loop_with_var(sub, A, B, lags, drive, gain)
    return _sigma_of(c_u, exact.stationary_covariance(F, W))


def subsystem_plant(af: Airframe, sub, Ac, Bc, Ec=None):
    """`flown_plant` of the subsystem's chain cut from the design's continuous 12-state model (Ac, Bc)."""
    from hexagen.model.vocabulary import VIRTUAL_INPUTS

    Ac, Bc = np.asarray(Ac, dtype=float), np.asarray(Bc, dtype=float)
    idx = list(sub.states)
    return flown_plant(Ac[np.ix_(idx, idx)], Bc[np.ix_(idx, [VIRTUAL_INPUTS.index(sub.input)])],
                       af.h, af.time_constant, Ec)


def _sigma_of(c: np.ndarray, S: np.ndarray) -> float:
    """√(cᵀ S c), products in a fixed order, summed exactly: the same on every machine."""
    N = len(c)
    return math.sqrt(max(math.fsum(c[i] * S[i, j] * c[j] for i in range(N) for j in range(N)), 0.0))


def subsystem_sigma(af: Airframe, sub, Ac, Bc, gain=None, disturbance=None) -> tuple[float, list[float]]:
    """(σ of the virtual input u, σ of each of the subsystem's true errors) in steady state, the
    estimate's noise the airframe's [noise]. Ac, Bc: the design's continuous 12-state model;
    gain: K - γL (default the design's); disturbance: (state index in the chain it accelerates,
    σ, τ) of a Gauss-Markov acceleration (a gust), or None."""
    n = len(sub.states)
    Ec = None
    if disturbance:
        Ec = np.zeros(n)
        Ec[disturbance[0]] = 1.0
    A, B, E = subsystem_plant(af, sub, Ac, Bc, Ec)
    noise = [state_noise(af, i) for i in sub.states]
    F, W, c_u = closed_loop_with_noise(sub, A, B, noise, af.h, gain,
                                       (E, disturbance[1], disturbance[2]) if disturbance else None)
    S = exact.stationary_covariance(F, W)
    return _sigma_of(c_u, S), [math.sqrt(max(S[i, i], 0.0)) for i in range(n)]


def effort(af: Airframe, name: str, u_std: float) -> float:
    """The wrench's σ a subsystem's σ of u makes at hover: thrust m σ (z), torque I σ (ψ, θ, φ)."""
    return af.mass * u_std if name == "z" else af.inertia[TORQUE_OF[name]] * u_std


def predict(af: Airframe, subsystems, Ac, Bc) -> dict:
    """The noise figures of `design.json` (`noise_prediction`): per subsystem the standard
    deviation of its virtual input and of each state's true tracking error, and of the wrench.
    Ac, Bc: the design's continuous 12-state model at hover (the subsystems' chains)."""
    out = {"subsystems": {}, "wrench": {}}
    torque = [0.0, 0.0, 0.0]
    thrust = 0.0
    for sub in subsystems:
        n = len(sub.states)
        try:
            u_std, err = subsystem_sigma(af, sub, Ac, Bc)
        except ValueError:  # the lagged loop has no stationary covariance (exact.stationary_covariance)
            raise AirframeError(af.path, f"controller.{sub.name}.gamma",
                                f"the loop flown with the motor lag (motor.time_constant = {af.time_constant:g} s) is "
                                f"not stable at gamma = {sub.gamma:g}, so [noise] has no prediction: lower gamma "
                                f"(gamma_max = {sub.gamma_max:g} is the design model's, without the lag)") from None
        out["subsystems"][sub.name] = {"u_std": u_std, "error_std": err, "state_names": sub.state_names[:n]}
        if sub.name == "z":
            thrust = effort(af, "z", u_std)
        else:
            torque[TORQUE_OF[sub.name]] = effort(af, sub.name, u_std)
    out["wrench"] = {"thrust_std_n": thrust, "torque_std_nm": torque}
    return out
