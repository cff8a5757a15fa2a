"""Discretise a continuous linear system: forward Euler (paper eq 9) or exact zero-order hold."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from hexagen.model.vocabulary import DISCRETISATIONS


def discretise(A: np.ndarray, B: np.ndarray, h: float, method: str) -> tuple[np.ndarray, np.ndarray]:
    """Discrete (Ad, Bd) for sample period h.

    ``euler``: Ad = I + h A, Bd = h B (paper eq 9, as used for eqs 12-15).
    ``zoh``:   [[Ad, Bd], [0, I]] = expm(h [[A, B], [0, 0]]) (exact for a held input).
    """
    n, m = B.shape
    if method == "euler":
        return np.eye(n) + h * A, h * B
    if method == "zoh":
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = A, B
        E = expm(h * M)
        return E[:n, :n], E[:n, n:]
    raise ValueError(f"unknown discretisation {method!r}; expected one of {tuple(DISCRETISATIONS)}")
