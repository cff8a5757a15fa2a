"""The truth plant as C: CasADi's own code generator, in double precision.

Three functions are emitted into one C file: ``hexa_plant_step`` (one RK4 step of length
dt with the exact motor lag), ``hexa_plant_deriv`` (the continuous rigid-body dynamics, for
the tests) and ``hexa_plant_measure`` (plant state to the paper's x1..x12, Euler rates from
body rates).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import casadi as ca

from hexagen.model.airframe import Airframe
from hexagen.model.rotation import euler_rates
from hexagen.model.truth_plant import plant_step_function, truth_function

PLANT_DT = 1e-3
"""Plant integration step (1 kHz, docs/design.md section 3)."""


def measure_function() -> ca.Function:
    """``measure(s[12]) -> x[12]``: plant state in the paper's order with Euler-angle rates."""
    s = ca.SX.sym("s", 12)
    phd, thd, psd = euler_rates(s[6], s[7], s[9], s[10], s[11], ca.sin, ca.cos)
    x = ca.vertcat(s[0], s[3], s[1], s[4], s[2], s[5], s[7], thd, s[6], phd, s[8], psd)
    return ca.Function("hexa_plant_measure", [s], [x], ["s"], ["x"])


def plant_functions(af: Airframe, dt: float = PLANT_DT) -> list[ca.Function]:
    deriv = truth_function(af)
    deriv = ca.Function("hexa_plant_deriv", deriv.sx_in(), deriv.call(deriv.sx_in()),
                        deriv.name_in(), deriv.name_out())
    return [plant_step_function(af, dt), deriv, measure_function()]


def generate_plant_sources(af: Airframe, dt: float = PLANT_DT) -> dict[str, str]:
    """``{"hexa_plant.c": ..., "hexa_plant.h": ...}`` as CasADi's CodeGenerator writes them."""
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator("hexa_plant.c", {"with_header": True, "casadi_real": "double"})
        for f in plant_functions(af, dt):
            cg.add(f)
        cg.generate(tmp + "/")
        return {name: (Path(tmp) / name).read_text() for name in ("hexa_plant.c", "hexa_plant.h")}
