"""Linearise the feedback-linearised design model at hover with CasADi's Jacobian."""

from __future__ import annotations

import casadi as ca
import numpy as np

from hexagen.model.airframe import Airframe
from hexagen.model.design_model import design_functions


def linearise_at_hover(af: Airframe) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A, B) of the closed loop design model + feedback linearisation.

    A = ∂f/∂x, B = ∂f/∂w at x = 0, w = 0, Ω = 0 (hover at the origin, paper section 2),
    where f(x, w) = design dynamics with the wrench of eq (7) and the torque inversion.
    """
    lin = design_functions(af)["linearised"]
    x = ca.SX.sym("x", 12)
    w = ca.SX.sym("w", 4)
    f = lin(x, w, 0)
    J = ca.Function("J", [x, w], [ca.jacobian(f, x), ca.jacobian(f, w)])
    A, B = J(np.zeros(12), np.zeros(4))
    return np.array(A), np.array(B)
