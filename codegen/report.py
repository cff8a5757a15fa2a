"""A readable report of a `Design` (what ``hexagen design`` prints)."""

from __future__ import annotations

import numpy as np

from hexagen.codegen.design import RICCATI_MAX_STEPS, Design
from hexagen.model.vocabulary import SUBSYSTEM_BY_NAME


def _mat(M, indent: str = "    ") -> str:
    M = np.atleast_2d(np.asarray(M, dtype=float))
    return "\n".join(indent + "[" + "  ".join(f"{v: .9g}" for v in row) + "]" for row in M)


def _eigs(E) -> str:
    return ", ".join(f"{re:.6f}{im:+.6f}j" if abs(im) > 0 else f"{re:.6f}" for re, im in E)


def format_report(d: Design) -> str:
    a = d.airframe
    out = [
        f"hexagen {d.version} design for airframe {a['name']!r} ({a['path']})",
        f"  sha256 {a['sha256']}",
        f"  h = {d.h:g} s, discretisation: {d.discretisation}, mass {d.mass:g} kg, "
        f"inertia {d.inertia} kg m^2",
        "",
        "Allocation M ([T, tau_x, tau_y, tau_z] = M f, rotor order of the airframe file):",
        _mat(d.allocation),
        f"Torque limits (any rotor thrusts in [{d.rotor_thrust_min_n:g}, {d.rotor_thrust_max_n:g}] N): |tau_x| "
        f"{d.torque_limit_nm[0]:.4g}, |tau_y| {d.torque_limit_nm[1]:.4g}, |tau_z| {d.torque_limit_nm[2]:.4g} N m",
    ]
    for s in d.subsystems:
        gm = "inf" if s.gamma_max is None else f"{s.gamma_max:.9g}"
        th = s.theorem1
        out += [
            "",
            f"== subsystem {SUBSYSTEM_BY_NAME[s.name].title}: states {s.state_names}, input {s.input}",
            "  A =", _mat(s.A), "  B =", _mat(s.B),
            "  Q =", _mat(s.Q), f"  R = {s.R[0][0]:.9g}",
            "  K (u = K e, DARE) =", _mat([s.K]),
            "  P (Abar' P Abar - P + Q = 0) =", _mat(s.P),
            "  L = B' P Abar =", _mat([s.L]),
            f"  gamma = {s.gamma:.9g}   gamma_max = {gm}   (A + B(K - gamma L) Schur for gamma in [0, gamma_max))",
            "  K - gamma L =", _mat([s.robust_gain]),
            f"  eig(A + BK)            = {_eigs(s.eig_lqr)}   rho = {s.rho_lqr:.9f}",
            f"  eig(A + B(K - gamma L)) = {_eigs(s.eig_robust)}   rho = {s.rho_robust:.9f}",
            f"  residuals: DARE {s.dare_residual:.2e}, Lyapunov {s.lyapunov_residual:.2e}; "
            f"min eig P {s.P_min_eigenvalue:.6g}; Riccati difference eq. converged in "
            + (f"{s.riccati_iterations} steps" if s.riccati_iterations is not None
               else f"more than {RICCATI_MAX_STEPS} steps (not run further)"),
            f"  Theorem 1 (spectral norms, D = I): lambda_min(Q) {th['lambda_min_Q']:.6g}, "
            f"lambda_max(B'PB) {th['lambda_max_BPB']:.6g}, ||L|| {th['norm_L']:.6g}, "
            f"admissible uncertainty gamma_1 < {th['gamma1_max']:.6g}",
        ]
        if s.integral is not None:
            i = s.integral
            n = len(s.states)
            gain_int = s.K[n] - s.gamma * s.L[n]
            out += [
                f"  integral action on {i['output']} (augmented state {s.state_names[n]}, weight "
                f"{i['weight']:.9g}): {s.state_names[n]}+ = {s.state_names[n]} + "
                f"[{'  '.join(f'{v:.9g}' for v in i['update_state'])}] e + {i['update_input']:.9g} u",
                f"  integrator gain K_i - gamma L_i = {gain_int:.9g}; action limit "
                f"{i['limit_fraction']:g} x {i['authority']:.6g} {i['authority_unit']}"
                + (f" x |K - gamma L|_{s.state_names[i['tilt_state']]}" if i["tilt_state"] is not None else "")
                + f" = {i['limit_at_design_gamma']:.6g} at the design gamma",
            ]
    if d.position_error_step is not None:
        p = d.position_error_step
        out += ["", f"Position error limit {d.position_error_limit_m:g} m (norm of the horizontal error the law sees); "
                    f"while limited, the x and y integrators are held when closing at "
                    f"{d.position_hold_speed_mps:.4g} m/s or faster ({p['hold_fraction']:g} x the slower "
                    "cruise speed).",
                f"Far steps ({', '.join(f'{r:g}' for r in p['ratios'])} limits, linear loops):"]
        for name in ("theta", "phi"):
            q = p[name]
            out.append(f"  {SUBSYSTEM_BY_NAME[name].title}: peak tilt {q['peak_tilt_deg']:.2f} deg, peak speed "
                       f"{q['peak_speed_mps']:.3g} m/s, cruise {q['cruise_speed_mps']:.3g} m/s, holding tilt "
                       f"{q['holding_tilt_deg']:.2f} deg; the peak reaches max_tilt_deg at a limit of "
                       f"{q['admissible_limit_m']:.4g} m")
    out += noise_report(d)
    if d.rotor_failures is not None:
        from hexagen.codegen.failure import format_report as failure_report

        out += ["", failure_report(d.rotor_failures)]
    return "\n".join(out) + "\n"


def noise_report(d: Design) -> list[str]:
    """The predicted control effort and tracking error caused by the estimate's noise ([noise])."""
    if d.noise_prediction is None:
        return ["", "Noise: the airframe gives no [noise] table: no prediction."]
    p = d.noise_prediction
    w = p["wrench"]
    out = ["", "Noise (the airframe's [noise]: the estimate's error as Gauss-Markov processes), predicted "
               "standard deviations in steady state (linear loops at hover, codegen/noise.py):",
           f"  wrench: thrust {w['thrust_std_n']:.4g} N, torque x / y / z "
           + " / ".join(f"{t:.4g}" for t in w["torque_std_nm"]) + " N m"]
    for name, s in p["subsystems"].items():
        out.append(f"  {SUBSYSTEM_BY_NAME[name].title}: u {s['u_std']:.4g}; true error "
                   + ", ".join(f"{n} {e:.4g}" for n, e in zip(s["state_names"], s["error_std"], strict=True)))
    return out
