"""The project's one vocabulary: the decoupled subsystems and the discretisation methods.

Every module that names a subsystem (the airframe file's tables, the split of the linear
model, the report, the generated C's enum, the float64 reference) takes it from here.
"""

from __future__ import annotations

from dataclasses import dataclass

STATE_NAMES = ("x", "vx", "y", "vy", "z", "vz", "theta", "theta_dot",
               "phi", "phi_dot", "psi", "psi_dot")
"""The paper's state x1..x12 (0-based indices below)."""

VIRTUAL_INPUTS = ("v", "a_theta", "a_phi", "a_psi")
"""Inputs after feedback linearisation: vertical acceleration and angular accelerations."""


@dataclass(frozen=True)
class Subsystem:
    name: str  # as in the airframe file ([controller.NAME]), design.json and HEXA_SUBSYSTEM_NAME
    states: tuple[int, ...]  # indices into STATE_NAMES, ascending
    input: str  # the one virtual input that drives it (an entry of VIRTUAL_INPUTS)
    title: str  # for people: the report, the C comments

    @property
    def size(self) -> int:
        return len(self.states)

    @property
    def state_names(self) -> list[str]:
        return [STATE_NAMES[i] for i in self.states]


SUBSYSTEMS: tuple[Subsystem, ...] = (
    Subsystem("z", (4, 5), "v", "z (altitude)"),
    Subsystem("psi", (10, 11), "a_psi", "psi (yaw)"),
    Subsystem("theta", (0, 1, 6, 7), "a_theta", "x-theta"),
    Subsystem("phi", (2, 3, 8, 9), "a_phi", "y-phi"),
)
"""The paper's z, ψ, x-θ, y-φ subsystems, in the order of the C's hexa_subsystem_t."""

SUBSYSTEM_NAMES: tuple[str, ...] = tuple(s.name for s in SUBSYSTEMS)
SUBSYSTEM_BY_NAME: dict[str, Subsystem] = {s.name: s for s in SUBSYSTEMS}
SUBSYSTEM_OF_INPUT: dict[str, str] = {s.input: s.name for s in SUBSYSTEMS}

DISCRETISATIONS: dict[str, str] = {
    "euler": "forward Euler, Ad = I + h A, Bd = h B (paper eq 9)",
    "zoh": "exact zero-order hold, [[Ad, Bd], [0, I]] = expm(h [[A, B], [0, 0]])",
}
"""Discretisation methods of [controller] discretisation, with what each computes."""
