"""The paper's design model and its exact feedback linearisation (CasADi SX).

State (paper order) x = [x, ẋ, y, ẏ, z, ż, θ, θ̇, φ, φ̇, ψ, ψ̇].
The paper's simplification is kept: Euler-angle rates are used as body rates.

Corrections to the paper applied (docs/design.md): translational dynamics from R = Rz(ψ)Ry(θ)Rx(φ) with thrust
along body +z (erratum 1), rotational dynamics and their inverse derived from first
principles (erratum 3).
"""

from __future__ import annotations

import casadi as ca

from hexagen.model.airframe import Airframe
from hexagen.model.rotation import rotation_zyx
from hexagen.model.vocabulary import STATE_NAMES, VIRTUAL_INPUTS  # noqa: F401  (re-exported)

WRENCH_NAMES = ("thrust", "tau_x", "tau_y", "tau_z")


def _unpack(x):
    return [x[i] for i in range(12)]


def design_dynamics(af: Airframe, x: ca.SX, wrench: ca.SX, Omega: ca.SX) -> ca.SX:
    """ẋ of the design model (paper eq 5 with docs/design.md errata 1 and 3).

    ẍ, ÿ, z̈ = R (0, 0, T)/m - g ẑ;  with p = φ̇, q = θ̇, r = ψ̇ (paper's simplification):
    Ix φ̈ = (Iy - Iz) θ̇ ψ̇ - Jp θ̇ Ω + τx,  Iy θ̈ = (Iz - Ix) φ̇ ψ̇ + Jp φ̇ Ω + τy,
    Iz ψ̈ = (Ix - Iy) φ̇ θ̇ + τz.   Ω = Σ(ccw) - Σ(cw) rotor speeds (paper's u5).
    """
    m, g, Jp = af.mass, af.gravity, af.rotor_inertia
    Ix, Iy, Iz = af.inertia
    _, vx, _, vy, _, vz, th, thd, ph, phd, ps, psd = _unpack(x)
    T, tx, ty, tz = (wrench[i] for i in range(4))
    R = rotation_zyx(ph, th, ps, ca.sin, ca.cos)
    acc = R @ ca.vertcat(0, 0, T) / m - ca.vertcat(0, 0, g)
    phdd = ((Iy - Iz) * thd * psd - Jp * thd * Omega + tx) / Ix
    thdd = ((Iz - Ix) * phd * psd + Jp * phd * Omega + ty) / Iy
    psdd = ((Ix - Iy) * phd * thd + tz) / Iz
    return ca.vertcat(vx, acc[0], vy, acc[1], vz, acc[2], thd, thdd, phd, phdd, psd, psdd)


def feedback_linearisation(af: Airframe, x: ca.SX, w: ca.SX, Omega: ca.SX) -> ca.SX:
    """Wrench that makes the design model's z, φ, θ, ψ channels pure double integrators.

    T = m (v + g) / (cos φ cos θ)  (paper eq 7);  torques invert the rotational dynamics of
    `design_dynamics` for commanded angular accelerations (a_θ, a_φ, a_ψ) (docs/design.md erratum 3).
    """
    m, g, Jp = af.mass, af.gravity, af.rotor_inertia
    Ix, Iy, Iz = af.inertia
    _, _, _, _, _, _, th, thd, ph, phd, _, psd = _unpack(x)
    v, a_th, a_ph, a_ps = (w[i] for i in range(4))
    T = m * (v + g) / (ca.cos(ph) * ca.cos(th))
    tx = Ix * a_ph - (Iy - Iz) * thd * psd + Jp * thd * Omega
    ty = Iy * a_th - (Iz - Ix) * phd * psd - Jp * phd * Omega
    tz = Iz * a_ps - (Ix - Iy) * phd * thd
    return ca.vertcat(T, tx, ty, tz)


def design_functions(af: Airframe) -> dict[str, ca.Function]:
    """CasADi Functions of the design model.

    ``dynamics(x, wrench, Omega) -> xdot``, ``feedback_linearisation(x, w, Omega) -> wrench``,
    ``linearised(x, w, Omega) -> xdot`` (the closed loop of the two, paper eq 8).
    """
    x = ca.SX.sym("x", 12)
    wrench = ca.SX.sym("wrench", 4)
    w = ca.SX.sym("w", 4)
    Om = ca.SX.sym("Omega")
    fl = feedback_linearisation(af, x, w, Om)
    return {
        "dynamics": ca.Function("dynamics", [x, wrench, Om],
                                [design_dynamics(af, x, wrench, Om)],
                                ["x", "wrench", "Omega"], ["xdot"]),
        "feedback_linearisation": ca.Function("feedback_linearisation", [x, w, Om], [fl],
                                              ["x", "w", "Omega"], ["wrench"]),
        "linearised": ca.Function("linearised", [x, w, Om], [design_dynamics(af, x, fl, Om)],
                                  ["x", "w", "Omega"], ["xdot"]),
    }
