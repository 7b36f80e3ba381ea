"""Graph algebra for the communication topology: adjacency, degree, Laplacian, reachability.

Nodes are indices 0..n-1; the swarm file maps them to robot names. Graphs are undirected,
as the report's Erdős–Rényi topologies are.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Sequence

import numpy as np

from swarm.geometry import FloatArray


def adjacency(n: int, edges: Iterable[tuple[int, int]]) -> FloatArray:
    """Symmetric 0/1 adjacency matrix; self-loops are rejected."""
    a = np.zeros((n, n))
    for i, j in edges:
        if i == j:
            raise ValueError(f"self-loop on node {i}")
        if not (0 <= i < n and 0 <= j < n):
            raise ValueError(f"edge ({i}, {j}) outside 0..{n - 1}")
        a[i, j] = a[j, i] = 1.0
    return a


def degree(a: FloatArray) -> FloatArray:
    return np.asarray(a.sum(axis=1), dtype=np.float64)


def laplacian(a: FloatArray) -> FloatArray:
    return np.asarray(np.diag(degree(a)) - a, dtype=np.float64)


def neighbours(a: FloatArray, i: int) -> list[int]:
    return [int(j) for j in np.flatnonzero(a[i])]


def reachable(a: FloatArray, sources: Sequence[int]) -> set[int]:
    """Nodes with a path to any of `sources` (breadth first)."""
    seen = set(sources)
    queue = deque(sources)
    while queue:
        i = queue.popleft()
        for j in neighbours(a, i):
            if j not in seen:
                seen.add(j)
                queue.append(j)
    return seen


def is_connected(a: FloatArray) -> bool:
    n = a.shape[0]
    return bool(n == 0 or len(reachable(a, [0])) == n)


def algebraic_connectivity(a: FloatArray) -> float:
    """Second-smallest Laplacian eigenvalue (Fiedler value): 0 iff disconnected."""
    if a.shape[0] < 2:
        return 0.0
    eig = np.linalg.eigvalsh(laplacian(a))
    return float(eig[1])


def erdos_renyi(n: int, p: float, seed: int) -> list[tuple[int, int]]:
    """Random G(n, p) edges, as the report generated its topologies; deterministic per seed."""
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"edge probability {p} outside [0, 1]")
    rng = np.random.default_rng(seed)
    return [(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < p]
