"""A* on the inflated grid: never through inflated cells, clearance kept, near the shortest."""

from __future__ import annotations

import heapq
import itertools
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from nav import astar
from nav.map import ObstacleMap, OccupancyGrid, Polygon, build_grid
from nav.paths import polyline_length
from nav.scenario import parse_scenario
from nav.visibility import shortest_path

SCENARIOS = Path(__file__).resolve().parents[2] / "bench" / "scenarios"
INFLATION = 0.155
RESOLUTION = 0.05

coord = st.floats(-1.8, 1.8, allow_nan=False)
circle = st.tuples(coord, coord, st.floats(0.05, 0.4))
box = st.tuples(coord, coord, st.floats(0.1, 0.8), st.floats(0.1, 0.8))


def make_map(
    circles: list[tuple[float, float, float]], boxes: list[tuple[float, ...]]
) -> ObstacleMap:
    polys = tuple(
        Polygon(np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]])) for x, y, w, h in boxes
    )
    return ObstacleMap(-2.0, 2.0, -2.0, 2.0, np.array(circles).reshape(-1, 3), polys)


def bench_maps() -> list[Path]:
    return sorted(p for p in SCENARIOS.glob("nav-*.toml") if b'planner = "astar"' in p.read_bytes())


@given(
    st.lists(circle, max_size=4),
    st.lists(box, max_size=3),
    st.tuples(coord, coord),
    st.tuples(coord, coord),
)
@settings(max_examples=20, deadline=None)
def test_paths_keep_the_inflation_radius(
    circles: list[tuple[float, float, float]],
    boxes: list[tuple[float, ...]],
    start: tuple[float, float],
    goal: tuple[float, float],
) -> None:
    m = make_map(circles, boxes)
    clear = m.clearance(np.array([start, goal]))
    assume(bool(np.all(clear >= INFLATION)))
    grid = build_grid(m, RESOLUTION, INFLATION)
    result = astar.plan(m, start, goal, INFLATION, grid=grid)
    if not result.ok:
        # Only "no path" is acceptable here, and then the reference must agree (its
        # free space is the exact one, the grid's a conservative subset).
        assert "no path" in result.reason or "no free grid cell" in result.reason
        return
    assert result.path is not None
    # The grid path's interior points are free cell centres.
    inner = result.grid_path[1:-1]
    if len(inner):
        cells = [grid.cell_of(x, y) for x, y in inner]
        assert not any(grid.blocked[r, c] for r, c in cells)
    # The final path, densely sampled (1 cm), keeps the inflation radius everywhere.
    pts = result.path.points
    assert np.all(np.linalg.norm(np.diff(pts, axis=0), axis=1) <= 0.0101)
    assert float(m.clearance(pts).min()) >= INFLATION - 1e-9
    assert pts[0] == pytest.approx(start) and pts[-1] == pytest.approx(goal)
    # Never longer than the grid path it came from, never shorter than the true shortest.
    reference = shortest_path(m, start, goal, INFLATION)
    assert reference.ok
    assert result.path.length_m <= polyline_length(result.grid_path) + 1e-9
    assert result.path.length_m >= reference.length_m * (1 - 2e-3) - 1e-9


@pytest.mark.parametrize("path", bench_maps(), ids=lambda p: p.stem)
def test_bench_maps_within_five_percent_of_the_shortest(path: Path) -> None:
    s = parse_scenario(tomllib.loads(path.read_text()), path.name)
    m = s.obstacles()
    result = astar.plan(m, s.start_xy, s.goal_xy, s.inflation_m, resolution_m=s.resolution_m)
    assert result.ok, result.reason
    assert result.path is not None
    reference = shortest_path(m, s.start_xy, s.goal_xy, s.inflation_m)
    assert reference.ok
    assert result.path.length_m <= 1.05 * reference.length_m
    assert float(m.clearance(result.path.points).min()) >= s.inflation_m - 1e-9


def test_straight_line_when_nothing_is_in_the_way() -> None:
    m = make_map([(0.0, 1.5, 0.2)], [])
    r = astar.plan(m, (-1.0, -1.0), (1.0, -1.0), INFLATION)
    assert r.ok and r.reason == "straight line"
    assert r.length_m == pytest.approx(2.0)


def test_goes_around_a_wall_through_its_gap() -> None:
    # A wall across the arena with a 0.5 m gap at the top: the only way through.
    m = make_map([], [(-0.1, -2.0, 0.2, 3.5)])
    r = astar.plan(m, (-1.0, -1.5), (1.0, -1.5), INFLATION)
    assert r.ok
    assert r.path is not None
    assert float(r.path.y.max()) > 1.5 + INFLATION - 1e-6
    ref = shortest_path(m, (-1.0, -1.5), (1.0, -1.5), INFLATION)
    assert r.length_m <= 1.05 * ref.length_m


def test_says_why_when_there_is_no_path() -> None:
    m = make_map([], [(-0.1, -2.0, 0.2, 4.0)])  # a wall from floor to ceiling
    r = astar.plan(m, (-1.0, 0.0), (1.0, 0.0), INFLATION)
    assert not r.ok
    assert "no path" in r.reason and "0.155 m of clearance" in r.reason
    assert not shortest_path(m, (-1.0, 0.0), (1.0, 0.0), INFLATION).ok


def test_refuses_a_goal_inside_an_inflated_obstacle() -> None:
    m = make_map([(1.0, 0.0, 0.3)], [])
    r = astar.plan(m, (-1.0, 0.0), (1.0, 0.4), INFLATION)
    assert not r.ok
    assert "goal (1.000, 0.400) is 0.100 m" in r.reason


def test_search_finds_an_optimal_grid_path() -> None:
    """On an empty grid the 8-connected optimum is the octile distance."""
    m = ObstacleMap(0.0, 2.0, 0.0, 2.0)
    grid = build_grid(m, 0.1, 0.0)
    cells, expanded = astar.search(grid, (1, 1), (15, 8))
    assert cells is not None
    length = sum(math.dist(a, b) for a, b in itertools.pairwise(cells))
    assert length == pytest.approx(7 * math.sqrt(2) + 7)
    # The heuristic focuses it: plain Dijkstra would settle every cell nearer than the goal.
    rows, cols = grid.shape
    r, c = np.meshgrid(np.arange(rows) - 1, np.arange(cols) - 1, indexing="ij")
    octile = np.abs(r) + np.abs(c) + (math.sqrt(2) - 2) * np.minimum(np.abs(r), np.abs(c))
    assert expanded < 0.5 * np.count_nonzero(octile <= length)


def _dijkstra_cost(blocked: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> float:
    """A plain heapq Dijkstra on the same 8-connected grid, as the reference."""
    rows, cols = blocked.shape
    best = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if (r, c) == goal:
            return d
        if d > best[(r, c)]:
            continue
        for dr, dc in itertools.product((-1, 0, 1), repeat=2):
            nr, nc = r + dr, c + dc
            if (dr or dc) and 0 <= nr < rows and 0 <= nc < cols and not blocked[nr, nc]:
                nd = d + math.hypot(dr, dc)
                if nd < best.get((nr, nc), math.inf):
                    best[(nr, nc)] = nd
                    heapq.heappush(heap, (nd, (nr, nc)))
    return math.inf


@given(st.integers(0, 2**32 - 1), st.floats(0.0, 0.45))
@settings(max_examples=40, deadline=None)
def test_search_is_optimal_on_random_grids(seed: int, density: float) -> None:
    """The search's path is 8-connected on free cells and as short as plain Dijkstra's;
    it finds none exactly when there is none."""
    rng = np.random.default_rng(seed)
    rows, cols = int(rng.integers(2, 30)), int(rng.integers(2, 30))
    blocked = rng.random((rows, cols)) < density
    start = (int(rng.integers(rows)), int(rng.integers(cols)))
    goal = (int(rng.integers(rows)), int(rng.integers(cols)))
    blocked[start] = blocked[goal] = False
    grid = OccupancyGrid((0.0, 0.0), 1.0, 0.0, np.zeros((rows, cols)), blocked)
    cells, _ = astar.search(grid, start, goal)
    expected = _dijkstra_cost(blocked, start, goal)
    if not math.isfinite(expected):
        assert cells is None
        return
    assert cells is not None
    assert cells[0] == start and cells[-1] == goal
    assert not any(blocked[r, c] for r, c in cells)
    assert all(max(abs(a[0] - b[0]), abs(a[1] - b[1])) == 1 for a, b in itertools.pairwise(cells))
    length = sum(math.dist(a, b) for a, b in itertools.pairwise(cells))
    assert length == pytest.approx(expected, abs=1e-9)


def test_a_bad_scenario_names_the_field() -> None:
    data = tomllib.loads((SCENARIOS / "nav-astar.toml").read_text())
    data["planner"] = "dijkstra"
    data["arena"]["x_max"] = -5.0
    with pytest.raises(ValueError) as err:
        parse_scenario(data, "nav-astar.toml")
    text = str(err.value)
    assert "nav-astar.toml: planner:" in text
    assert "nav-astar.toml: arena:" in text and "x_min < x_max" in text
