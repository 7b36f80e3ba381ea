"""The shortest collision-free path on a visibility graph: the reference A* is measured against.

The free space for a robot keeping `clearance_m` is the arena shrunk by it, minus every
obstacle grown by it. A shortest path in it is made of straight lines tangent to the grown
obstacles and of arcs around their convex corners. We approximate each arc by the sides of
a circumscribed regular polygon (`sides` per full turn): around each circle, and around each
convex polygon vertex over its exterior angle. Circumscribed vertices lie slightly outside
the grown obstacle, so the reference path is collision-free and at most 1/cos(pi/sides)
longer than the true one on its arcs (0.12 % with the default 64 sides); its straight parts
are exact. Edges between graph nodes are kept when the exact segment clearance
(`ObstacleMap.segment_clearance`) is at least `clearance_m`, and scipy's Dijkstra finds the
shortest path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from nav.map import ObstacleMap
from swarm.geometry import FloatArray

DEFAULT_SIDES = 64
# Nodes sit this much farther out than circumscribed, so a graph edge that is tangent to a
# grown obstacle is not lost to rounding.
_NODE_SLACK_M = 1e-7
_EDGE_TOLERANCE_M = 1e-9


@dataclass(frozen=True)
class VisibilityResult:
    ok: bool
    length_m: float
    points: FloatArray
    nodes: int


def _circle_nodes(cx: float, cy: float, radius: float, sides: int) -> FloatArray:
    r = radius / math.cos(math.pi / sides) + _NODE_SLACK_M
    a = np.arange(sides) * 2 * math.pi / sides + math.pi / sides
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])


def _corner_nodes(
    prev: FloatArray, v: FloatArray, nxt: FloatArray, clearance: float, sides: int
) -> FloatArray:
    """Circumscribed points around convex vertex v (counter-clockwise polygon), outside it."""
    e_in = v - prev
    e_out = nxt - v
    # Outward normals of a counter-clockwise polygon point to the right of each edge.
    a0 = math.atan2(e_in[1], e_in[0]) - math.pi / 2
    a1 = math.atan2(e_out[1], e_out[0]) - math.pi / 2
    sweep = (a1 - a0) % (2 * math.pi)
    step = 2 * math.pi / sides
    n = max(1, math.ceil(sweep / step - 1e-9))
    # n equal steps over the sweep; a point at each step's middle on the circumscribed
    # radius for that step, plus the two ends on the normals at the true radius.
    h = sweep / n
    r_mid = clearance / math.cos(h / 2) + _NODE_SLACK_M
    angles = a0 + h * (np.arange(n) + 0.5)
    mids = np.column_stack([v[0] + r_mid * np.cos(angles), v[1] + r_mid * np.sin(angles)])
    r_end = clearance + _NODE_SLACK_M
    ends = np.array(
        [
            [v[0] + r_end * math.cos(a0), v[1] + r_end * math.sin(a0)],
            [v[0] + r_end * math.cos(a0 + sweep), v[1] + r_end * math.sin(a0 + sweep)],
        ]
    )
    return np.vstack([ends[:1], mids, ends[1:]])


def graph_nodes(
    obstacles: ObstacleMap, clearance_m: float, sides: int = DEFAULT_SIDES
) -> FloatArray:
    """Candidate corners of shortest paths that lie in the free space."""
    parts: list[FloatArray] = [np.zeros((0, 2))]
    for cx, cy, r in obstacles.circles:
        parts.append(_circle_nodes(cx, cy, r + clearance_m, sides))
    for poly in obstacles.polygons:
        v = poly.vertices
        convex = poly.convex_vertices()
        for i in np.flatnonzero(convex):
            parts.append(_corner_nodes(v[i - 1], v[i], v[(i + 1) % len(v)], clearance_m, sides))
    nodes = np.vstack(parts)
    if len(nodes):
        nodes = nodes[
            obstacles.clearance(nodes, cap=clearance_m) >= clearance_m - _EDGE_TOLERANCE_M
        ]
    return nodes


def shortest_path(
    obstacles: ObstacleMap,
    start: tuple[float, float],
    goal: tuple[float, float],
    clearance_m: float,
    sides: int = DEFAULT_SIDES,
) -> VisibilityResult:
    nodes = np.vstack(
        [np.array([start, goal], dtype=np.float64), graph_nodes(obstacles, clearance_m, sides)]
    )
    n = len(nodes)
    i, j = np.triu_indices(n, k=1)
    ok = (
        obstacles.segment_clearance(nodes[i], nodes[j], cap=clearance_m)
        >= clearance_m - _EDGE_TOLERANCE_M
    )
    i, j = i[ok], j[ok]
    w = np.linalg.norm(nodes[i] - nodes[j], axis=1)
    graph = csr_matrix(
        (np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n)
    )
    dist, pred = dijkstra(graph, directed=False, indices=0, return_predecessors=True)
    if not math.isfinite(dist[1]):
        return VisibilityResult(False, math.inf, np.zeros((0, 2)), n)
    order = [1]
    while order[-1] != 0:
        order.append(int(pred[order[-1]]))
    return VisibilityResult(True, float(dist[1]), nodes[order[::-1]], n)
