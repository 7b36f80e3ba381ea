"""The potential field: reaches the goal in open cases, says it is stuck in a U-trap."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from nav import potential
from nav.map import ObstacleMap, Polygon
from nav.potential import PotentialParams
from nav.scenario import parse_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "bench" / "scenarios"
RADIUS = 0.105
U_TRAP = Polygon(
    np.array(
        [
            [0.0, -0.8],
            [0.6, -0.8],
            [0.6, 0.8],
            [0.0, 0.8],
            [0.0, 0.6],
            [0.4, 0.6],
            [0.4, -0.6],
            [0.0, -0.6],
        ]
    )
)

coord = st.floats(-1.6, 1.6, allow_nan=False)


@given(st.tuples(coord, coord), st.tuples(coord, coord), st.tuples(coord, coord))
@settings(max_examples=30, deadline=None)
def test_reaches_the_goal_past_one_round_obstacle(
    start: tuple[float, float], goal: tuple[float, float], obstacle: tuple[float, float]
) -> None:
    """One convex obstacle away from the goal has no local minimum: it always arrives, and
    it never touches anything on the way."""
    m = ObstacleMap(-2.0, 2.0, -2.0, 2.0).with_circles([obstacle], 0.15)
    clear = m.clearance(np.array([start, goal]))
    # Start and goal out of the repulsion's reach of the obstacle (it would push a goal
    # at its edge away); the walls are far from the interior.
    assume(bool(np.all(clear >= RADIUS + 0.45)))
    # Start, obstacle and goal on one line (to a centimetre): there the attraction and the
    # repulsion are collinear and balance at a saddle in front of the obstacle, where a
    # gradient descent stays (the planner reports it as stuck). Off the line it slides past.
    a, b, c = np.array(start), np.array(obstacle), np.array(goal)
    line, to_obstacle = c - a, b - a
    cross = line[0] * to_obstacle[1] - line[1] * to_obstacle[0]
    offset = abs(float(cross)) / max(float(np.hypot(*line)), 1e-9)
    assume(offset > 0.01)
    result = potential.plan(m, start, goal, RADIUS)
    assert result.arrived, result.reason
    assert np.hypot(*(result.path[-1] - goal)) <= PotentialParams().goal_tolerance_m
    assert potential.min_clearance(m, result) >= RADIUS


def test_reports_the_u_trap_instead_of_oscillating() -> None:
    m = ObstacleMap(-2.0, 2.0, -2.0, 2.0, polygons=(U_TRAP,))
    params = PotentialParams()
    result = potential.plan(m, (-1.5, 0.0), (1.5, 0.0), RADIUS, params)
    assert result.status == "stuck"
    assert result.stuck_at is not None
    # Held inside the U's mouth, short of its bottom, well before the step budget.
    assert 0.0 <= result.stuck_at[0] <= 0.4 - RADIUS and abs(result.stuck_at[1]) < 0.1
    assert len(result.path) < params.max_steps / 4
    assert "polygon 0" in result.blocking
    assert "stuck at" in result.reason and "from the goal" in result.reason
    assert potential.min_clearance(m, result) >= RADIUS


def test_a_vanishing_force_is_a_local_minimum() -> None:
    """Two walls of obstacles either side of the straight line hold a symmetric robot."""
    m = ObstacleMap(-2.0, 2.0, -2.0, 2.0, polygons=(U_TRAP,))
    result = potential.plan(
        m, (-1.5, 0.0), (1.5, 0.0), RADIUS, PotentialParams(step_m=0.001, max_steps=20000)
    )
    assert result.status == "stuck"
    assert "local minimum" in result.reason


@pytest.mark.parametrize(
    "name", ["nav-potential-case1", "nav-potential-case2", "nav-potential-trap"]
)
def test_bench_scenarios(name: str) -> None:
    path = SCENARIOS / f"{name}.toml"
    s = parse_scenario(tomllib.loads(path.read_text()), path.name)
    m = s.obstacles()
    result = potential.plan(m, s.start_xy, s.goal_xy, RADIUS)
    assert result.status == ("arrived" if s.expect == "arrive" else "stuck"), result.reason
    assert potential.min_clearance(m, result) >= RADIUS


def test_the_moved_robot_changes_the_path() -> None:
    paths = []
    for name in ("nav-potential-case1", "nav-potential-case2"):
        path = SCENARIOS / f"{name}.toml"
        s = parse_scenario(tomllib.loads(path.read_text()), path.name)
        paths.append(potential.plan(s.obstacles(), s.start_xy, s.goal_xy, RADIUS).path)
    a, b = paths
    gap = np.min(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2), axis=1).max()
    assert gap > 0.05


def test_bad_parameters_name_the_field() -> None:
    with pytest.raises(ValueError, match="influence_m"):
        PotentialParams(influence_m=0.0)
