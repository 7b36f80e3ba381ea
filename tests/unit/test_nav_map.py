"""The obstacle map: exact clearance to circles, polygons and walls; the conservative grid."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nav.map import ObstacleMap, Polygon, build_grid
from swarm.config import ArenaSection

SQUARE = Polygon(np.array([[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]]))
# An L shape, clockwise on purpose (the map normalises the winding).
ELL = Polygon(np.array([[3.0, 3.0], [3.0, 4.0], [3.5, 4.0], [3.5, 3.5], [4.0, 3.5], [4.0, 3.0]]))
MAP = ObstacleMap(0.0, 5.0, 0.0, 5.0, np.array([[4.0, 1.0, 0.5]]), (SQUARE, ELL))

coords = st.floats(0.0, 5.0, allow_nan=False)
points = st.tuples(coords, coords)


def test_from_arena_takes_every_obstacle() -> None:
    arena = ArenaSection.model_validate(
        {
            "x_min": -1,
            "x_max": 1,
            "y_min": -2,
            "y_max": 2,
            "circles": [{"center": [0.5, 0.0], "radius_m": 0.1}],
            "polygons": [{"points": [[-0.5, 0.5], [-0.2, 0.5], [-0.2, 0.8]]}],
        }
    )
    m = ObstacleMap.from_arena(arena)
    assert m.obstacle_count == 2
    assert m.clearance(np.array([[0.5, 0.3]]))[0] == pytest.approx(0.2)
    # The wall x_max is the nearest thing to (0.9, -1.5).
    assert m.clearance(np.array([[0.9, -1.5]]))[0] == pytest.approx(0.1)


def test_point_clearance_known_values() -> None:
    c = MAP.clearance(np.array([[1.5, 1.5], [1.5, 0.5], [2.5, 2.5], [4.0, 1.0], [0.1, 4.0]]))
    assert c[0] == pytest.approx(-0.5)  # centre of the square, inside
    assert c[1] == pytest.approx(0.5)  # below the square, 0.5 from its edge and the wall
    assert c[2] == pytest.approx(math.hypot(0.5, 0.5))  # nearest the square's corner
    assert c[3] == pytest.approx(-0.5)  # centre of the circle
    assert c[4] == pytest.approx(0.1)  # wall
    # In the L's notch, the two inner sides are 0.3 away; outside the L's corner, 0.3 * sqrt 2.
    assert MAP.clearance(np.array([[3.8, 3.8]]))[0] == pytest.approx(0.3)
    assert MAP.clearance(np.array([[4.3, 3.8]]))[0] == pytest.approx(math.hypot(0.3, 0.3))


@given(points)
@settings(max_examples=200, deadline=None)
def test_clearance_is_signed_distance(p: tuple[float, float]) -> None:
    """Inside obstacles negative, and |clearance| equals the distance to a dense boundary."""
    c = float(MAP.clearance(np.array([p]))[0])
    boundary = [
        np.column_stack([4.0 + 0.5 * np.cos(a), 1.0 + 0.5 * np.sin(a)])
        for a in [np.linspace(0, 2 * np.pi, 4000)]
    ]
    for poly in (SQUARE, ELL):
        v = poly.vertices
        for i in range(len(v)):
            t = np.linspace(0, 1, 400)[:, None]
            boundary.append(v[i] + t * (v[(i + 1) % len(v)] - v[i]))
    dense = np.vstack(boundary)
    d_obstacle = float(np.min(np.hypot(*(dense - p).T)))
    d_wall = min(p[0], 5.0 - p[0], p[1], 5.0 - p[1])
    inside = math.hypot(p[0] - 4.0, p[1] - 1.0) < 0.5 or any(
        bool(q.contains(np.array([p]))[0]) for q in (SQUARE, ELL)
    )
    expected = -d_obstacle if inside else min(d_obstacle, d_wall)
    assert c == pytest.approx(expected, abs=2e-3)


@given(points, points)
@settings(max_examples=200, deadline=None)
def test_segment_clearance_matches_dense_sampling(
    a: tuple[float, float], b: tuple[float, float]
) -> None:
    """Exact where positive; <= 0 exactly when some point of the segment is not free."""
    got = float(MAP.segment_clearance(np.array([a]), np.array([b]))[0])
    t = np.linspace(0.0, 1.0, 2001)[:, None]
    samples = np.array(a) + t * (np.array(b) - np.array(a))
    sampled = float(MAP.clearance(samples).min())
    spacing = math.dist(a, b) / 2000
    if got > 0:
        assert got <= sampled + 1e-9
        assert got >= sampled - spacing - 1e-9
    else:
        assert sampled <= spacing + 1e-9


def test_repulsors_point_away_from_each_obstacle() -> None:
    d, away = MAP.repulsors(np.array([4.0, 1.8]))
    assert d[0] == pytest.approx(0.3)
    assert away[0] == pytest.approx([0.0, 1.0])
    assert len(d) == 1 + 2 + 4
    assert d[-1] == pytest.approx(5.0 - 1.8)  # wall y_max
    assert away[-1] == pytest.approx([0.0, -1.0])


def test_with_circles_adds_round_obstacles() -> None:
    m = MAP.with_circles([(2.5, 4.5)], 0.105)
    assert m.obstacle_count == MAP.obstacle_count + 1
    assert m.clearance(np.array([[2.5, 4.5]]))[0] == pytest.approx(-0.105)


def test_bad_input_is_refused_with_a_reason() -> None:
    with pytest.raises(ValueError, match="bounds"):
        ObstacleMap(1.0, 0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="radii"):
        ObstacleMap(0.0, 1.0, 0.0, 1.0, np.array([[0.5, 0.5, 0.0]]))
    with pytest.raises(ValueError, match="area"):
        Polygon(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]))
    with pytest.raises(ValueError, match="resolution"):
        build_grid(MAP, 0.0, 0.1)


@given(st.floats(0.02, 0.2), st.floats(0.0, 0.3))
@settings(max_examples=20, deadline=None)
def test_grid_is_conservative(resolution: float, inflation: float) -> None:
    """Every free cell centre keeps inflation + half a diagonal; every blocked one does not."""
    g = build_grid(MAP, resolution, inflation)
    rows, cols = g.shape
    centres = g.centres([(r, c) for r in range(rows) for c in range(cols)])
    c = MAP.clearance(centres).reshape(rows, cols)
    margin = inflation + resolution * math.sqrt(0.5)
    assert np.all(c[~g.blocked] >= margin)
    assert np.all(c[g.blocked] < margin)
    # The grid keeps each centre's clearance up to the blocking radius, exactly.
    assert g.clearance == pytest.approx(np.minimum(c, margin))
    x, y = g.centre(rows - 1, cols - 1)
    assert x <= MAP.x_max + 1e-9 and y <= MAP.y_max + 1e-9
    assert g.cell_of(x, y) == (rows - 1, cols - 1)


@given(st.lists(points, min_size=1, max_size=30), st.floats(0.0, 1.5))
@settings(max_examples=100, deadline=None)
def test_a_capped_query_is_the_exact_one_capped(pts: list[tuple[float, float]], cap: float) -> None:
    """`cap` only spares work: the answer is min(exact, cap), for points and segments."""
    p = np.array(pts)
    assert MAP.clearance(p, cap=cap) == pytest.approx(np.minimum(MAP.clearance(p), cap))
    a, b = p, np.roll(p, 1, axis=0)
    assert MAP.segment_clearance(a, b, cap=cap) == pytest.approx(
        np.minimum(MAP.segment_clearance(a, b), cap)
    )
