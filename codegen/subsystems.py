"""Find the decoupled subsystems of (A, B) from its coupling structure."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexagen.model.vocabulary import (
    STATE_NAMES,
    SUBSYSTEM_BY_NAME,
    SUBSYSTEM_NAMES,
    SUBSYSTEM_OF_INPUT,
    VIRTUAL_INPUTS,
)


@dataclass(frozen=True)
class Split:
    name: str
    states: tuple[int, ...]  # indices into the paper's x1..x12 (0-based), ascending
    input: int  # index into VIRTUAL_INPUTS


def split_subsystems(A: np.ndarray, B: np.ndarray, tol: float = 0.0) -> list[Split]:
    """Connected components of the graph of states and inputs joined by nonzero A, B entries.

    States i, j are joined when A[i, j] or A[j, i] is nonzero (|·| > tol); state i and
    input k when B[i, k] is. Each component must hold exactly one input; a component is named
    after that input (vocabulary.SUBSYSTEM_OF_INPUT) and must have that subsystem's states.
    Returned in the vocabulary's order z, ψ, θ, φ.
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
    components = []
    for nodes in groups.values():
        states = tuple(sorted(v for v in nodes if v < n))
        inputs = [v - n for v in nodes if v >= n]
        if len(inputs) != 1:
            names = [STATE_NAMES[s] for s in states]
            raise ValueError(f"subsystem with states {names} has {len(inputs)} inputs; expected 1")
        components.append((states, inputs))
    splits = []
    for states, inputs in components:
        name = SUBSYSTEM_OF_INPUT[VIRTUAL_INPUTS[inputs[0]]]
        if states != SUBSYSTEM_BY_NAME[name].states:
            raise ValueError(f"subsystem {name} has states {[STATE_NAMES[s] for s in states]}; "
                             f"expected {SUBSYSTEM_BY_NAME[name].state_names}")
        splits.append(Split(name, states, inputs[0]))
    return sorted(splits, key=lambda s: SUBSYSTEM_NAMES.index(s.name))
