"""Discretise a continuous linear system: forward Euler (paper eq 9) or exact zero-order hold."""

from __future__ import annotations

import numpy as np

from hexagen.codegen import exact
from hexagen.model.vocabulary import DISCRETISATIONS


def discretise(A: np.ndarray, B: np.ndarray, h: float, method: str) -> tuple[np.ndarray, np.ndarray]:
    """Discrete (Ad, Bd) for sample period h.

    ``euler``: Ad = I + h A, Bd = h B (paper eq 9, as used for eqs 12-15).
    ``zoh``:   [[Ad, Bd], [0, I]] = expm(h [[A, B], [0, 0]]) (exact for a held input), the
    exponential in extended precision and rounded once (`exact.expm`: scipy's differs between
    BLAS kernels in its last digits).
    """
    n, m = B.shape
    if method == "euler":
        return np.eye(n) + h * A, h * B
    if method == "zoh":
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = A, B
        E = exact.expm(h * M)
        return E[:n, :n], E[:n, n:]
    raise ValueError(f"unknown discretisation {method!r}; expected one of {tuple(DISCRETISATIONS)}")
