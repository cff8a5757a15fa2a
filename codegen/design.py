"""The offline robust design: from an airframe to one plain, JSON-serialisable `Design`.

airframe ─► linearise at hover ─► discretise ─► split ─► per subsystem: DARE K, Lyapunov P,
L = BᵀPĀ, γ_max, Theorem 1 margin, residual checks ─► Design.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from hexagen.codegen import GENERATOR, __version__
from hexagen.codegen.discretise import discretise
from hexagen.codegen.linearise import linearise_at_hover
from hexagen.codegen.riccati import (
    dare_residual,
    dlqr,
    gamma_max,
    lyapunov,
    lyapunov_residual,
    riccati_difference,
    spectral_radius,
    theorem1,
)
from hexagen.codegen.subsystems import split_subsystems
from hexagen.model.airframe import Airframe, AirframeError
from hexagen.model.allocation import allocation_matrix, rotor_momentum_signs
from hexagen.model.design_model import STATE_NAMES, VIRTUAL_INPUTS

RESIDUAL_TOL = 1e-9
"""Relative DARE / Lyapunov residual above which the design is rejected."""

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
    riccati_iterations: int
    P_min_eigenvalue: float
    theorem1: dict


@dataclass(frozen=True)
class Design:
    generator: str
    version: str
    airframe: dict  # name, path, sha256, description
    h: float
    discretisation: str
    mass: float
    gravity: float
    inertia: list[float]
    rotor_inertia: float
    max_tilt_rad: float
    thrust_coefficient: float
    thrust_min: float
    thrust_max: float
    thrust_model_factor: float
    rotor_angles_deg: list[float]
    rotor_spins: list[str]
    rotor_channels: list[int]
    rotor_momentum_signs: list[float]
    allocation: list[list[float]]  # M, 4 x 6: [T, τx, τy, τz] = M f
    allocation_pinv: list[list[float]]  # M⁺, 6 x 4
    torque_limit: list[float]  # max |τx|, |τy|, |τz| any rotor thrusts within the limits can give
    A_continuous: list[list[float]]
    B_continuous: list[list[float]]
    subsystems: list[SubsystemDesign]

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=False, allow_nan=False) + "\n"

    def subsystem(self, name: str) -> SubsystemDesign:
        return next(s for s in self.subsystems if s.name == name)


def display_path(path: str) -> str:
    """The airframe as named in generated files: its file name alone. The content is pinned by
    the sha256 beside it, so the same file generates the same bytes from any folder, on any
    machine, whether it is a shipped airframe or a copy of one."""
    return Path(path).name


def _eig(M: np.ndarray) -> list[list[float]]:
    ev = np.linalg.eigvals(M)
    ev = ev[np.lexsort((ev.imag, -np.abs(ev)))]
    return [[float(e.real), float(e.imag)] for e in ev]


def _float32_below(x: float) -> float:
    f = np.float32(x)
    if float(f) >= x:
        f = np.nextafter(f, np.float32(0))
    return float(f)


def design_subsystem(af: Airframe, name: str, A, B, states, input_name) -> SubsystemDesign:
    """K, P, L, γ range and checks for one subsystem; raises AirframeError on a bad tuning."""
    t = af.tunings[name]
    field = f"controller.{name}"
    try:
        K, X = dlqr(A, B, t.Q, t.R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise AirframeError(af.path, f"{field}.Q", f"DARE has no stabilising solution ({exc})") from None
    Abar = A + B @ K
    rho = spectral_radius(Abar)
    if not rho < 1 - STABILITY_MARGIN:
        raise AirframeError(af.path, f"{field}.Q",
                            f"tuning does not stabilise the subsystem (spectral radius of A + BK "
                            f"= {rho:.12f}): a mode on the unit circle carries no weight in Q")
    P = lyapunov(Abar, t.Q)
    L = B.T @ P @ Abar
    res_dare = dare_residual(A, B, t.Q, t.R, X)
    res_lyap = lyapunov_residual(Abar, t.Q, P)
    p_min = float(np.linalg.eigvalsh(P).min())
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
    Arob = A + B @ (K - t.gamma * L)
    iters = riccati_difference(A, B, t.Q, t.R, X)
    th = theorem1(t.Q, B, P, L, t.gamma)
    return SubsystemDesign(
        name=name, states=list(states), state_names=[STATE_NAMES[i] for i in states],
        input=input_name, A=A.tolist(), B=B.tolist(), Q=t.Q.tolist(), R=t.R.tolist(),
        X=X.tolist(), K=K[0].tolist(), P=P.tolist(), L=L[0].tolist(), gamma=t.gamma,
        gamma_max=None if math.isinf(gmax) else gmax,
        gamma_limit=_float32_below(gmax) if math.isfinite(gmax) else float(np.finfo(np.float32).max),
        robust_gain=(K - t.gamma * L)[0].tolist(), eig_lqr=_eig(Abar), eig_robust=_eig(Arob),
        rho_lqr=rho, rho_robust=spectral_radius(Arob), dare_residual=res_dare,
        lyapunov_residual=res_lyap, riccati_iterations=iters, P_min_eigenvalue=p_min,
        theorem1=asdict(th),
    )


def _torque_limit(af: Airframe, M: np.ndarray) -> list[float]:
    """max over f in [f_min, f_max]^6 of |M_a f| for each torque axis a (a box LP, closed form)."""
    lim = []
    for row in M[1:]:
        hi = np.where(row > 0, row * af.thrust_max, row * af.thrust_min).sum()
        lo = np.where(row > 0, row * af.thrust_min, row * af.thrust_max).sum()
        lim.append(float(max(hi, -lo)))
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


def build_design(af: Airframe) -> Design:
    """The whole offline design for one airframe (pure function of the airframe)."""
    M = allocation_matrix(af)
    Mp = np.linalg.pinv(M)
    Mp[np.abs(Mp) < 1e-12 * np.abs(Mp).max()] = 0.0  # round-off of the SVD, not geometry
    _check_thrust_direction(af, Mp)
    Ac, Bc = linearise_at_hover(af)
    Ad, Bd = discretise(Ac, Bc, af.h, af.discretisation)
    subs = []
    for sp in split_subsystems(Ac, Bc):
        idx = list(sp.states)
        subs.append(design_subsystem(af, sp.name, Ad[np.ix_(idx, idx)], Bd[np.ix_(idx, [sp.input])],
                                     idx, VIRTUAL_INPUTS[sp.input]))
    return Design(
        generator=GENERATOR, version=__version__,
        airframe={"name": af.name, "path": display_path(af.path), "sha256": af.sha256, "description": af.description},
        h=af.h, discretisation=af.discretisation, mass=af.mass, gravity=af.gravity,
        inertia=list(af.inertia), rotor_inertia=af.rotor_inertia,
        max_tilt_rad=math.radians(af.max_tilt_deg), thrust_coefficient=af.thrust_coefficient,
        thrust_min=af.thrust_min, thrust_max=af.thrust_max,
        thrust_model_factor=af.thrust_model_factor,
        rotor_angles_deg=[r.angle_deg for r in af.rotors],
        rotor_spins=[r.spin for r in af.rotors],
        rotor_channels=[r.channel for r in af.rotors],
        rotor_momentum_signs=rotor_momentum_signs(af).tolist(),
        allocation=M.tolist(), allocation_pinv=Mp.tolist(),
        torque_limit=_torque_limit(af, M),
        A_continuous=Ac.tolist(), B_continuous=Bc.tolist(), subsystems=subs,
    )
