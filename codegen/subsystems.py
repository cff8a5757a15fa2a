"""Find the decoupled subsystems of (A, B) from its coupling structure."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexagen.model.design_model import STATE_NAMES, VIRTUAL_INPUTS

SUBSYSTEM_OF_INPUT = {"v": "z", "a_psi": "psi", "a_theta": "theta", "a_phi": "phi"}
"""A subsystem is named after the one virtual input that drives it (paper: z, ψ, x-θ, y-φ)."""


@dataclass(frozen=True)
class Split:
    name: str
    states: tuple[int, ...]  # indices into the paper's x1..x12 (0-based), ascending
    input: int  # index into VIRTUAL_INPUTS


def split_subsystems(A: np.ndarray, B: np.ndarray, tol: float = 0.0) -> list[Split]:
    """Connected components of the graph of states and inputs joined by nonzero A, B entries.

    States i, j are joined when A[i, j] or A[j, i] is nonzero (|·| > tol); state i and
    input k when B[i, k] is. Each component must hold exactly one input. Returned in the
    order z, ψ, θ, φ.
    """
    n, m = B.shape
    parent = list(range(n + m))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    def union(a: int, b: int) -> None:
        parent[find(a)] = find(b)

    for i, j in zip(*np.nonzero(np.abs(A) > tol), strict=True):
        union(int(i), int(j))
    for i, k in zip(*np.nonzero(np.abs(B) > tol), strict=True):
        union(int(i), n + int(k))
    groups: dict[int, list[int]] = {}
    for node in range(n + m):
        groups.setdefault(find(node), []).append(node)
    splits = []
    for nodes in groups.values():
        states = tuple(sorted(v for v in nodes if v < n))
        inputs = [v - n for v in nodes if v >= n]
        if len(inputs) != 1:
            names = [STATE_NAMES[s] for s in states]
            raise ValueError(f"subsystem with states {names} has {len(inputs)} inputs; expected 1")
        splits.append(Split(SUBSYSTEM_OF_INPUT[VIRTUAL_INPUTS[inputs[0]]], states, inputs[0]))
    order = list(SUBSYSTEM_OF_INPUT.values())
    return sorted(splits, key=lambda s: order.index(s.name))
