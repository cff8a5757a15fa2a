"""Discrete subsystem matrices against the paper's printed eqs (12)-(15), with docs/design.md erratum 2."""

import numpy as np
import pytest
import sympy as sp

from hexagen.codegen.discretise import discretise
from hexagen.codegen.linearise import linearise_at_hover
from hexagen.codegen.subsystems import split_subsystems


def paper_matrices(h: float, g: float) -> dict:
    """Eqs (12)-(15) typed from the paper; eq (15) as corrected by docs/design.md erratum 2."""
    return {
        "z": ([[1, h], [0, 1]], [[0], [h]]),  # eq (12)
        "psi": ([[1, h], [0, 1]], [[0], [h]]),  # eq (13)
        "theta": ([[1, h, 0, 0], [0, 1, h * g, 0], [0, 0, 1, h], [0, 0, 0, 1]], [[0], [0], [0], [h]]),  # (14)
        "phi": ([[1, h, 0, 0], [0, 1, -h * g, 0], [0, 0, 1, h], [0, 0, 0, 1]], [[0], [0], [0], [h]]),  # (15)
    }


def test_split_finds_the_papers_subsystems(airframes):
    A, B = linearise_at_hover(airframes["paper-sim"])
    got = {s.name: (s.states, s.input) for s in split_subsystems(A, B)}
    # x1..x12 0-based: z = (x5, x6), psi = (x11, x12), x-theta = (x1, x2, x7, x8), y-phi = (x3, x4, x9, x10)
    assert got == {"z": ((4, 5), 0), "psi": ((10, 11), 3), "theta": ((0, 1, 6, 7), 1),
                   "phi": ((2, 3, 8, 9), 2)}


def test_split_rejects_a_component_without_input():
    A = np.zeros((3, 3))
    A[0, 1] = 1
    B = np.zeros((3, 1))
    B[1, 0] = 1
    with pytest.raises(ValueError, match="0 inputs"):
        split_subsystems(A, B)


def test_split_rejects_states_the_vocabulary_does_not_give_that_subsystem(airframes):
    """Swap x and z in the state order: each component still has one input, but the one driven
    by v holds x and vz, not z and vz."""
    A, B = linearise_at_hover(airframes["paper-sim"])
    p = np.arange(12)
    p[[0, 4]] = p[[4, 0]]
    with pytest.raises(ValueError, match=r"subsystem z has states \['x', 'vz'\]; expected \['z', 'vz'\]"):
        split_subsystems(A[np.ix_(p, p)], B[p])


def test_euler_matches_paper_eqs_12_to_15(designs):
    d = designs["paper-sim"]
    ref = paper_matrices(d.h, d.gravity)
    for s in d.subsystems:
        A_ref, B_ref = ref[s.name]
        # Forward Euler of integer-coefficient matrices: exact up to one rounding of h g.
        np.testing.assert_allclose(s.A, A_ref, rtol=1e-15, atol=0, err_msg=s.name)
        np.testing.assert_allclose(s.B, B_ref, rtol=1e-15, atol=0, err_msg=s.name)


def test_zoh_matches_exact_exponential(airframes):
    """ZOH against sympy's exact matrix exponential of the (nilpotent) x-θ chain."""
    af = airframes["s550"]
    A, B = linearise_at_hover(af)
    Ad, Bd = discretise(A, B, af.h, "zoh")
    h, g, t = sp.Rational(1, 100), sp.Float(af.gravity, 17), sp.Symbol("t")
    Ac = sp.Matrix([[0, 1, 0, 0], [0, 0, g, 0], [0, 0, 0, 1], [0, 0, 0, 0]])
    Bc = sp.Matrix([0, 0, 0, 1])
    E = (Ac * h).exp()
    G = sp.integrate((Ac * t).exp(), (t, 0, h)) * Bc
    idx = [0, 1, 6, 7]
    np.testing.assert_allclose(Ad[np.ix_(idx, idx)], np.array(E, dtype=float), rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(Bd[idx, 1], np.array(G, dtype=float).ravel(), rtol=1e-13, atol=1e-16)
    # ZOH of x-θ: Bd = [g h^4/24, g h^3/6, h^2/2, h] (closed form).
    np.testing.assert_allclose(Bd[idx, 1], [af.gravity * 0.01**4 / 24, af.gravity * 0.01**3 / 6,
                                            0.01**2 / 2, 0.01], rtol=1e-12)


def test_unknown_method():
    with pytest.raises(ValueError, match="unknown discretisation"):
        discretise(np.eye(2), np.ones((2, 1)), 0.01, "tustin")
