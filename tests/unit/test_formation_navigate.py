"""Formations that navigate: a path segment planned to a goal through the swarm file's map."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from leader.feasibility import Limits, kinematics, peaks
from leader.formation_file import FormationError, build_plan, parse_formation
from leader.shapes import moving_spacing
from nav.map import ObstacleMap
from swarm.config import ArenaSection, SafetySection, load_config
from swarm.geometry import BURGER

SCENARIOS = Path(__file__).resolve().parents[2] / "bench" / "scenarios"
ROBOTS = ["tb3_1", "tb3_2", "tb3_3", "tb3_4"]


def doorway(width: float) -> ArenaSection:
    """A 6 m x 4 m floor, a wall across it at x = 0 with a door `width` wide at y = 0."""
    h = width / 2
    return ArenaSection.model_validate(
        {
            "x_min": -3.0,
            "x_max": 3.0,
            "y_min": -2.0,
            "y_max": 2.0,
            "polygons": [
                {"points": [[-0.1, -2.0], [0.1, -2.0], [0.1, -h], [-0.1, -h]]},
                {"points": [[-0.1, h], [0.1, h], [0.1, 2.0], [-0.1, 2.0]]},
            ],
        }
    )


def formation(**segment: Any) -> dict[str, Any]:
    path = {"type": "path", "planner": "astar", "to": [2.0, 0.0], "speed_mps": 0.12}
    path.update(segment)
    return {
        "name": "door",
        "template": {"shape": "circle", "radius": 0.5},
        "start": {"x": -2.0, "y": 0.0},
        "segment": [path, {"type": "hold", "duration_s": 2.0}],
    }


def sampled(plan: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frame poses and every robot's target position over the plan, every 20 ms."""
    t = np.arange(0.0, plan.duration_s, 0.02)
    xi = np.array([plan.reference.sample(float(s)).xi for s in t])
    kin = kinematics(plan.reference, plan.offsets, plan.duration_s, step=0.02)
    return t, xi, kin.position  # position: (T, robots, 2)


def test_a_doorway_narrower_than_the_formation_shrinks_it_and_it_regrows() -> None:
    arena = doorway(1.0)
    plan = build_plan(parse_formation(formation(min_scale=0.5)), ROBOTS, arena=arena)
    _, xi, targets = sampled(plan)
    scale = xi[:, 3]
    # Full size at both ends, shrunk in between, never below min_scale.
    assert scale[0] == pytest.approx(1.0) and scale[-1] == pytest.approx(1.0)
    assert 0.5 <= scale.min() < 0.8
    # Smallest in the door, and full size again well clear of it on both sides.
    in_door = np.abs(xi[:, 0]) < 0.1
    assert in_door.any() and scale[in_door].max() == pytest.approx(scale.min(), abs=1e-6)
    assert np.all(scale[np.abs(xi[:, 0]) > 1.3] == pytest.approx(1.0))
    assert xi[-1, :2] == pytest.approx([2.0, 0.0], abs=1e-6)
    # Every robot's target keeps its disc clear of the walls and the door's jambs.
    m = ObstacleMap.from_arena(arena)
    body = m.clearance(targets.reshape(-1, 2)) - BURGER.robot_radius_m
    assert body.min() > 0.02
    # Retimed within the robots' limits like every other plan.
    p = peaks(plan.reference, plan.offsets, plan.duration_s)
    assert p.ratio(Limits()) <= Limits().margin + 1e-3
    assert any("passage narrower than the formation" in n for n in plan.notes)


def test_a_wide_door_leaves_the_scale_alone() -> None:
    plan = build_plan(parse_formation(formation(min_scale=0.5)), ROBOTS, arena=doorway(1.6))
    _, xi, _ = sampled(plan)
    assert np.all(xi[:, 3] == pytest.approx(1.0))
    assert not any("passage" in n for n in plan.notes)


def test_an_impossible_passage_is_refused_with_the_reason() -> None:
    spec = parse_formation(formation(min_scale=0.9))
    with pytest.raises(FormationError) as err:
        build_plan(spec, ROBOTS, arena=doorway(1.0))
    text = str(err.value)
    assert "segment 1 (path)" in text
    assert "no way to (2.000, 0.000) even at scale 0.900" in text and "no path" in text


def test_without_min_scale_the_formation_keeps_its_size_or_refuses() -> None:
    with pytest.raises(FormationError, match=r"even at scale 1\.000"):
        build_plan(parse_formation(formation()), ROBOTS, arena=doorway(1.0))


def test_the_driving_spacing_is_where_the_safety_filter_lets_a_robot_follow() -> None:
    """At moving_spacing(v) the barrier share of a robot driving at v straight at its
    neighbour is exactly met: 2 c v = gamma (c^2 - D^2) / 2."""
    safety = SafetySection()
    d = safety.min_distance_m + 2 * safety.look_ahead_m
    for v in (0.05, 0.12, 0.2):
        c = moving_spacing(v, safety)
        assert 2 * c * v == pytest.approx(safety.gamma * (c * c - d * d) / 2)
    assert moving_spacing(0.0, safety) == pytest.approx(d)
    assert moving_spacing(0.12, SafetySection(enabled=False)) == 0.0


def test_two_robots_never_shrink_closer_than_they_can_drive() -> None:
    # Two robots 0.5 m apart driving at 0.12 m/s need 0.4246 + 0.02 m: scale >= 0.889, which
    # a door 0.6 m wide (scale 0.58 at most) does not let through.
    spec = parse_formation(
        {
            **formation(min_scale=0.1),
            "template": {"shape": "line", "spacing": 0.5, "angle_deg": 90.0},
        }
    )
    with pytest.raises(FormationError) as err:
        build_plan(spec, ROBOTS[:2], arena=doorway(0.6))
    assert "even at scale 0.889 (not min_scale 0.1: two robots driving at 0.12 m/s need " in str(
        err.value
    )
    # Without the safety filter only the standing spacing (0.25 m) bounds it: scale 0.58.
    off = SafetySection(enabled=False)
    plan = build_plan(spec, ROBOTS[:2], arena=doorway(0.6), safety=off)
    _, xi, _ = sampled(plan)
    assert xi[:, 3].min() == pytest.approx(0.58, abs=0.01)
    with pytest.raises(FormationError, match=r"scale 0\.500 \(not min_scale 0\.1: two robots need"):
        build_plan(spec, ROBOTS[:2], arena=doorway(0.5), safety=off)


def test_a_planned_path_needs_a_map() -> None:
    with pytest.raises(FormationError, match=r"segment 1 \(path\).*no \[arena\]"):
        build_plan(parse_formation(formation(min_scale=0.5)), ROBOTS)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"points": [[1.0, 0.0]]}, "give either points, or planner and to"),
        ({"planner": None}, 'needs both planner (= "astar") and to'),
        ({"planner": "dijkstra"}, "segment.0.path.planner"),
    ],
)
def test_a_bad_planned_segment_names_the_field(change: dict[str, Any], message: str) -> None:
    data = copy.deepcopy(formation())
    for k, v in change.items():
        if v is None:
            data["segment"][0].pop(k)
        else:
            data["segment"][0][k] = v
    with pytest.raises(FormationError) as err:
        parse_formation(data, "door.toml")
    assert message in str(err.value) and "door.toml: segment.0" in str(err.value)


@pytest.mark.parametrize(
    ("formation_file", "swarm_file", "least"),
    [
        ("formation-doorway-4.toml", "doorway-swarm.toml", 0.690),
        ("formation-doorway-8.toml", "doorway-swarm-8.toml", 0.751),
    ],
)
def test_the_doorway_examples_plan_through_their_swarm_files(
    formation_file: str, swarm_file: str, least: float
) -> None:
    cfg = load_config(SCENARIOS / swarm_file)
    spec = parse_formation(tomllib.loads((SCENARIOS / formation_file).read_text()))
    plan = build_plan(spec, cfg.robot_names, arena=cfg.arena)
    _, xi, targets = sampled(plan)
    assert xi[:, 3].min() == pytest.approx(least, abs=2e-3) and xi[-1, 3] == pytest.approx(1.0)
    assert cfg.arena is not None
    body = ObstacleMap.from_arena(cfg.arena).clearance(targets.reshape(-1, 2))
    assert body.min() - BURGER.robot_radius_m > 0.02
    assert plan.min_separation_m >= 0.25
    assert math.isfinite(plan.duration_s or math.inf)
