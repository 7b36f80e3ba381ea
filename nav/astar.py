"""A* on the inflated occupancy grid (report 3.3.3.2, eq. 3.24), then line of sight and fillets.

The search is 8-connected with exact move costs (1 and sqrt 2 cells) and the octile distance
as its heuristic, which is admissible and consistent, so the grid path is a shortest one.
It is written by hand with `heapq`: scipy has Dijkstra on sparse graphs but no A*, and no
grid A* package is among the project's dependencies.

The grid path is then shortened greedily (from each kept point, jump to the farthest later
point the robot can reach in a straight line with the inflation radius of exact clearance),
and its corners are filleted by `nav.paths.smooth` within the same clearance.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from nav.map import ObstacleMap, OccupancyGrid, build_grid
from nav.paths import PathSamples, polyline_length, smooth
from swarm.geometry import FloatArray

SQRT2 = math.sqrt(2.0)
# How far (cells) to look for a free cell next to a start or goal whose own cell is blocked
# only by the grid's half-diagonal margin.
_ATTACH_CELLS = 3


@dataclass(frozen=True)
class AStarResult:
    """A planned path, or why there is none (`reason`); `expanded` counts popped cells."""

    ok: bool
    reason: str
    grid_path: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))  # (n, 2) metres
    shortcut: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    path: PathSamples | None = None
    expanded: int = 0

    @property
    def length_m(self) -> float:
        return self.path.length_m if self.path is not None else math.inf


def search(
    grid: OccupancyGrid, start: tuple[int, int], goal: tuple[int, int]
) -> tuple[list[tuple[int, int]] | None, int]:
    """Cells from start to goal (both included) on free cells, or None; and the expansions."""
    rows, cols = grid.shape
    # A border of blocked cells spares every neighbour a bounds check.
    w = cols + 2
    free = np.zeros((rows + 2, w), dtype=bool)
    free[1:-1, 1:-1] = ~grid.blocked
    free_list = free.ravel().tolist()
    s = (start[0] + 1) * w + start[1] + 1
    g = (goal[0] + 1) * w + goal[1] + 1
    if not (free_list[s] and free_list[g]):
        return None, 0
    rr, cc = np.divmod(np.arange((rows + 2) * w), w)
    dr = np.abs(rr - (goal[0] + 1))
    dc = np.abs(cc - (goal[1] + 1))
    heuristic = ((dr + dc) + (SQRT2 - 2.0) * np.minimum(dr, dc)).tolist()
    moves = [
        (-1, 1.0),
        (1, 1.0),
        (-w, 1.0),
        (w, 1.0),
        (-w - 1, SQRT2),
        (-w + 1, SQRT2),
        (w - 1, SQRT2),
        (w + 1, SQRT2),
    ]
    # Blocked cells cost -1: no real cost is lower, so one comparison in the inner loop
    # rejects a blocked neighbour, an already settled one (the heuristic is consistent), and
    # a worse route alike.
    cost = np.where(free.ravel(), math.inf, -1.0).tolist()
    parent = [-1] * len(free_list)
    closed = bytearray(len(free_list))
    cost[s] = 0.0
    # Ties on f go to the smaller h: the search then runs straight at the goal in the open.
    heap: list[tuple[float, float, int]] = [(heuristic[s], heuristic[s], s)]
    expanded = 0
    push, pop = heapq.heappush, heapq.heappop
    while heap:
        _, _, node = pop(heap)
        if closed[node]:
            continue
        closed[node] = 1
        expanded += 1
        if node == g:
            break
        base = cost[node]
        for step, length in moves:
            nxt = node + step
            c = base + length
            if c < cost[nxt]:
                cost[nxt] = c
                parent[nxt] = node
                h = heuristic[nxt]
                push(heap, (c + h, h, nxt))
    if not closed[g]:
        return None, expanded
    cells: list[tuple[int, int]] = []
    node = g
    while node != -1:
        r, c = divmod(node, w)
        cells.append((r - 1, c - 1))
        node = parent[node]
    cells.reverse()
    return cells, expanded


def shortcut(points: FloatArray, obstacles: ObstacleMap, clearance_m: float) -> FloatArray:
    """Greedy line of sight: keep a point only where the straight line must bend."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) <= 2:
        return p
    kept = [0]
    i = 0
    while i < len(p) - 1:
        later = p[i + 1 :]
        ok = obstacles.segment_clearance(np.repeat(p[i : i + 1], len(later), axis=0), later)
        visible = np.flatnonzero(ok >= clearance_m - 1e-9)
        # The next grid point is always reachable (the grid is conservative); the farthest
        # visible one wins.
        j = i + 1 + (int(visible[-1]) if len(visible) else 0)
        kept.append(j)
        i = j
    return p[kept]


def _attach(
    grid: OccupancyGrid, obstacles: ObstacleMap, point: tuple[float, float], clearance_m: float
) -> tuple[int, int] | None:
    """The free cell nearest to `point` that a straight move from `point` reaches safely."""
    row, col = grid.cell_of(*point)
    if not grid.blocked[row, col]:
        return row, col
    rows, cols = grid.shape
    candidates = [
        (r, c)
        for r in range(max(0, row - _ATTACH_CELLS), min(rows, row + _ATTACH_CELLS + 1))
        for c in range(max(0, col - _ATTACH_CELLS), min(cols, col + _ATTACH_CELLS + 1))
        if not grid.blocked[r, c]
    ]
    if not candidates:
        return None
    centres = grid.centres(candidates)
    here = np.repeat(np.array([point], dtype=np.float64), len(centres), axis=0)
    ok = obstacles.segment_clearance(here, centres) >= clearance_m - 1e-9
    if not ok.any():
        return None
    dist = np.linalg.norm(centres - here, axis=1)
    k = int(np.argmin(np.where(ok, dist, np.inf)))
    return candidates[k]


def plan(
    obstacles: ObstacleMap,
    start: tuple[float, float],
    goal: tuple[float, float],
    inflation_m: float,
    resolution_m: float = 0.05,
    grid: OccupancyGrid | None = None,
    max_fillet_radius_m: float = 0.5,
) -> AStarResult:
    """A collision-free path keeping `inflation_m` (robot radius + margin) from everything."""
    if grid is None:
        grid = build_grid(obstacles, resolution_m, inflation_m)
    elif grid.inflation_m != inflation_m:
        raise ValueError("the grid was inflated by another radius")
    for name, point in (("start", start), ("goal", goal)):
        c = float(obstacles.clearance(np.array([point]))[0])
        if c < inflation_m:
            return AStarResult(
                False,
                f"the {name} ({point[0]:.3f}, {point[1]:.3f}) is {c:.3f} m from an obstacle or "
                f"wall, closer than the inflation radius {inflation_m:.3f} m",
            )
    direct = obstacles.segment_clearance(np.array([start]), np.array([goal]))[0]
    if direct >= inflation_m:
        pts = np.array([start, goal], dtype=np.float64)
        return AStarResult(True, "straight line", pts, pts, smooth(pts, obstacles, inflation_m))
    a = _attach(grid, obstacles, start, inflation_m)
    b = _attach(grid, obstacles, goal, inflation_m)
    if a is None or b is None:
        which = "start" if a is None else "goal"
        return AStarResult(False, f"no free grid cell reachable next to the {which}")
    cells, expanded = search(grid, a, b)
    if cells is None:
        return AStarResult(
            False,
            f"no path: the goal is not reachable with {inflation_m:.3f} m of clearance "
            f"({expanded} cells searched)",
            expanded=expanded,
        )
    pts = np.vstack([np.array([start]), grid.centres(cells), np.array([goal])])
    short = shortcut(pts, obstacles, inflation_m)
    path = smooth(short, obstacles, inflation_m, max_radius_m=max_fillet_radius_m)
    return AStarResult(True, "planned", pts, short, path, expanded)


def grid_path_length(result: AStarResult) -> float:
    return polyline_length(result.grid_path)
