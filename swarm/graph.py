"""Graph algebra for the communication topology: adjacency, degree, Laplacian, reachability.

Nodes are indices 0..n-1; the swarm file maps them to robot names. Graphs are undirected,
as the report's Erdős–Rényi topologies are.
"""

from __future__ import annotations

import itertools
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


# Generators that stay sparse in large swarms. The report's G(n, p) has about p n^2 / 2
# edges: at 32 robots and p = 0.3 an agent listens to nine others, at 1000 to three hundred.
# These keep each agent's degree bounded whatever the swarm's size.


def ring_lattice(n: int, k: int) -> list[tuple[int, int]]:
    """Nodes on a ring, each linked to its k nearest on either side (degree 2k, connected)."""
    if k < 1:
        raise ValueError(f"ring lattice needs k >= 1, got {k}")
    if n < 2:
        return []
    k = min(k, (n - 1) // 2) or 1
    edges = {tuple(sorted((i, (i + d) % n))) for i in range(n) for d in range(1, k + 1)}
    return sorted((a, b) for a, b in edges if a != b)


def _bridged(dist: FloatArray, edges: set[tuple[int, int]]) -> list[tuple[int, int]]:
    """Add the shortest edge between two components until the graph is connected; `dist` is
    the n x n matrix of distances between the nodes."""
    n = len(dist)
    while True:
        comp = np.full(n, -1)
        a = adjacency(n, edges)
        for start in range(n):
            if comp[start] < 0:
                comp[sorted(reachable(a, [start]))] = start
        if len(set(comp.tolist())) <= 1:
            return sorted(edges)
        inside = comp == comp[0]
        masked = np.where(inside[:, None] & ~inside[None, :], dist, np.inf)
        i, j = np.unravel_index(int(np.argmin(masked)), masked.shape)
        edges.add((int(min(i, j)), int(max(i, j))))


def k_nearest(points: FloatArray, k: int) -> list[tuple[int, int]]:
    """Each node linked to its k nearest in `points` (n x 2), made symmetric and connected.

    Clusters farther apart than any node's k-th neighbour would form separate components;
    the shortest links between them are added so that the result is always connected.
    """
    if k < 1:
        raise ValueError(f"k nearest needs k >= 1, got {k}")
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n = len(pts)
    if n < 2:
        return []
    dist = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
    np.fill_diagonal(dist, np.inf)
    nearest = np.argsort(dist, axis=1, kind="stable")[:, : min(k, n - 1)]
    edges = {(min(i, int(j)), max(i, int(j))) for i in range(n) for j in nearest[i]}
    return _bridged(dist, edges)


def delaunay(points: FloatArray) -> list[tuple[int, int]]:
    """Edges of the Delaunay triangulation of `points` (n x 2): planar, connected, degree ~6.

    Points on one line have no triangulation; they are chained in order along the line.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n = len(pts)
    centred = pts - pts.mean(axis=0)
    if n < 3 or np.linalg.matrix_rank(centred, tol=1e-9) < 2:
        direction = np.linalg.svd(centred)[2][0] if n > 1 else np.zeros(2)
        order = np.argsort(centred @ direction, kind="stable")
        return sorted(
            (min(int(a), int(b)), max(int(a), int(b))) for a, b in itertools.pairwise(order)
        )
    from scipy.spatial import Delaunay  # only the leader builds graphs: agents never load scipy

    edges: set[tuple[int, int]] = set()
    for tri in Delaunay(pts).simplices:
        for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[0], tri[2])):
            edges.add((int(min(a, b)), int(max(a, b))))
    return sorted(edges)
