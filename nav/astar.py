"""A* on the inflated occupancy grid (report 3.3.3.2, eq. 3.24), then line of sight and fillets.

The search is 8-connected with exact move costs (1 and sqrt 2 cells) and the octile distance
h as its heuristic, which is admissible and consistent, so the grid path is a shortest one.
A* with a consistent heuristic is Dijkstra on the reduced costs w(u, v) - h(u) + h(v) >= 0:
it settles the cells in the same order, a cell v at reduced distance f(v) - h(start). So the
search runs scipy's compiled Dijkstra (`scipy.sparse.csgraph.dijkstra`) on the grid graph
with those costs, with a `limit` on the reduced distance: A* would stop at the goal, the
limit stops Dijkstra at f <= h(start) + limit, and the limit grows (doubling) until the
goal is inside it. A grid A* package would add a compiled dependency for no gain in
semantics (pyastar2d, for one, prices a move by the weight of the cell it enters, not by its
length), and the hand-written heapq A* this replaced took four times as long.

The grid path is then shortened greedily (from each kept point, jump to the farthest later
point the robot can reach in a straight line with the inflation radius of exact clearance),
and its corners are filleted by `nav.paths.smooth` within the same clearance.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from nav.map import ObstacleMap, OccupancyGrid, build_grid
from nav.paths import PathSamples, polyline_length, smooth
from swarm.geometry import FloatArray

IntArray = np.ndarray[tuple[int, ...], np.dtype[np.int32]]

SQRT2 = math.sqrt(2.0)
# How far (cells) to look for a free cell next to a start or goal whose own cell is blocked
# only by the grid's half-diagonal margin.
_ATTACH_CELLS = 3


@dataclass(frozen=True)
class AStarResult:
    """A planned path, or why there is none (`reason`); `expanded` counts settled cells."""

    ok: bool
    reason: str
    grid_path: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))  # (n, 2) metres
    shortcut: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    path: PathSamples | None = None
    expanded: int = 0

    @property
    def length_m(self) -> float:
        return self.path.length_m if self.path is not None else math.inf


# The 8 moves as (rows, cols, cost), in the order of each cell's edges in `_grid_graph`.
_MOVES = (
    (0, -1, 1.0),
    (0, 1, 1.0),
    (-1, 0, 1.0),
    (1, 0, 1.0),
    (-1, -1, SQRT2),
    (-1, 1, SQRT2),
    (1, -1, SQRT2),
    (1, 1, SQRT2),
)


@functools.lru_cache(maxsize=4)
def _grid_graph(rows: int, cols: int) -> tuple[IntArray, IntArray]:
    """The 8-connected graph's fixed structure (CSR indptr, indices) on a padded grid.

    The grid is padded by one cell on each side; every real cell has its 8 neighbours as
    edges, in `_MOVES` order, and the padding has none. Which edges are usable, and their
    costs, change with each search: an edge into or out of a blocked cell costs infinity,
    which Dijkstra never relaxes.
    """
    w = cols + 2
    n = (rows + 2) * w
    r, c = np.meshgrid(np.arange(1, rows + 1), np.arange(1, cols + 1), indexing="ij")
    inner = (r * w + c).ravel()
    offsets = np.array([dr * w + dc for dr, dc, _ in _MOVES])
    degree = np.zeros(n, dtype=np.int64)
    degree[inner] = len(_MOVES)
    indptr = np.concatenate([[0], np.cumsum(degree)]).astype(np.int32)
    indices = (inner[:, None] + offsets[None, :]).ravel().astype(np.int32)
    for array in (indptr, indices):
        array.flags.writeable = False
    return indptr, indices


def search(
    grid: OccupancyGrid, start: tuple[int, int], goal: tuple[int, int]
) -> tuple[list[tuple[int, int]] | None, int]:
    """Cells from start to goal (both included) on free cells, or None; and the settled cells."""
    rows, cols = grid.shape
    w = cols + 2
    free = np.zeros((rows + 2, w), dtype=bool)
    free[1:-1, 1:-1] = ~grid.blocked
    s = (start[0] + 1) * w + start[1] + 1
    g = (goal[0] + 1) * w + goal[1] + 1
    if not (free.flat[s] and free.flat[g]):
        return None, 0
    dr = np.abs(np.arange(rows + 2) - (goal[0] + 1))[:, None]
    dc = np.abs(np.arange(w) - (goal[1] + 1))[None, :]
    h = (dr + dc) + (SQRT2 - 2.0) * np.minimum(dr, dc)
    # The reduced cost of every edge, move by move on shifted views of the padded grid.
    here_h, here_free = h[1:-1, 1:-1], free[1:-1, 1:-1]
    reduced = np.empty((rows, cols, len(_MOVES)))
    for k, (mr, mc, cost) in enumerate(_MOVES):
        there = (slice(1 + mr, rows + 1 + mr), slice(1 + mc, cols + 1 + mc))
        usable = here_free & free[there]
        # Consistency makes each reduced cost >= 0; the clip only removes rounding below it.
        reduced[:, :, k] = np.where(usable, np.maximum(cost + h[there] - here_h, 0.0), np.inf)
    indptr, indices = _grid_graph(rows, cols)
    n = free.size
    graph = csr_matrix((reduced.ravel(), indices, indptr), shape=(n, n))
    # The first limit admits paths 5 % longer than the heuristic; past a bound on any path
    # in the grid (every free cell once, diagonally), search the whole component.
    limit = max(2.0, 0.05 * float(h.flat[s]))
    bound = SQRT2 * float(np.count_nonzero(here_free)) + float(h.flat[s])
    settled = 0
    while True:
        dist, pred = dijkstra(
            graph, indices=s, limit=limit if limit < bound else np.inf, return_predecessors=True
        )
        settled += int(np.count_nonzero(np.isfinite(dist)))
        if math.isfinite(dist[g]) or limit >= bound:
            break
        limit *= 2.0
    if not math.isfinite(dist[g]):
        return None, settled
    cells: list[tuple[int, int]] = []
    node = g
    while node >= 0:
        r, c = divmod(node, w)
        cells.append((r - 1, c - 1))
        node = int(pred[node])
    cells.reverse()
    return cells, settled


def shortcut(points: FloatArray, obstacles: ObstacleMap, clearance_m: float) -> FloatArray:
    """Greedy line of sight: keep a point only where the straight line must bend."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) <= 2:
        return p
    kept = [0]
    i = 0
    while i < len(p) - 1:
        later = p[i + 1 :]
        ok = obstacles.segment_clearance(
            np.repeat(p[i : i + 1], len(later), axis=0), later, cap=clearance_m
        )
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
    ok = obstacles.segment_clearance(here, centres, cap=clearance_m) >= clearance_m - 1e-9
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
    direct = obstacles.segment_clearance(np.array([start]), np.array([goal]), cap=inflation_m)[0]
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
