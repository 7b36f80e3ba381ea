"""The arena in the simulated world: solid obstacles, contacts counted, drawn in paths.png."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import numpy as np
import pytest

from sim.metrics import Trace, obstacle_contacts, summarize
from sim.obstacles import Bumpers
from sim.rundir import write_figures
from swarm.config import ArenaSection

ARENA = ArenaSection.model_validate(
    {
        "x_min": -1.0,
        "x_max": 1.0,
        "y_min": -1.0,
        "y_max": 1.0,
        "circles": [{"center": [0.0, 0.0], "radius_m": 0.2}],
        "polygons": [{"points": [[0.5, 0.5], [0.8, 0.5], [0.8, 0.8]]}],
    }
)
RADIUS = 0.105
LOOP = {"ticks": 0, "period_p50_ms": 0.0, "period_p99_ms": 0.0, "tick_compute_p99_ms": 0.0}


def trace_of(xs: np.ndarray, ys: np.ndarray) -> Trace:
    """One robot along (xs, ys), sampled at 10 Hz."""
    n = len(xs)
    poses = np.zeros((n, 1, 3))
    poses[:, 0, 0], poses[:, 0, 1] = xs, ys
    return Trace(
        robots=["tb3_1"],
        t=np.arange(n) / 10.0,
        poses=poses,
        targets=poses[:, :, :2].copy(),
        errors=np.zeros((n, 1)),
        commands=np.zeros((n, 1, 2)),
        applied=np.zeros((n, 1, 2)),
    )


def test_a_robot_cannot_drive_into_an_obstacle() -> None:
    b = Bumpers(ARENA, RADIUS)
    before = np.array([[-0.31, 0.0, 0.0], [-0.6, 0.6, 0.0]])
    after = np.array([[-0.29, 0.0, 0.1], [-0.59, 0.6, 0.0]])  # the first would touch
    out = b.guard(before, after)
    assert out[0, :2] == pytest.approx(before[0, :2])
    assert out[0, 2] == pytest.approx(0.1)  # it may still turn
    assert out[1] == pytest.approx(after[1])
    assert b.contacts == 1
    # Pushing on counts no new contact; backing away is allowed and ends it.
    b.guard(out, after)
    assert b.contacts == 1
    away = b.guard(out, np.array([[-0.35, 0.0, 0.1], [-0.58, 0.6, 0.0]]))
    assert away[0, 0] == pytest.approx(-0.35)
    b.guard(away, after)
    assert b.contacts == 2


def test_leaving_the_arena_is_a_contact_and_is_stopped() -> None:
    b = Bumpers(ARENA, RADIUS)
    out = b.guard(np.array([[0.0, -0.88, 0.0]]), np.array([[0.0, -0.9, 0.0]]))
    assert out[0, 1] == pytest.approx(-0.88)
    assert b.contacts == 1


def test_a_robot_started_in_contact_can_leave() -> None:
    b = Bumpers(ARENA, RADIUS)
    out = b.guard(np.array([[0.25, 0.0, 0.0]]), np.array([[0.27, 0.0, 0.0]]))
    assert out[0, 0] == pytest.approx(0.27)


def test_metrics_count_episodes_and_the_smallest_clearance() -> None:
    # Towards the circle, touching it for a while, back out, then into the x_max wall.
    xs = np.concatenate(
        [np.linspace(-0.6, -0.25, 8), np.linspace(-0.25, -0.6, 8), np.linspace(0.5, 0.95, 6)]
    )
    ys = np.zeros(len(xs))
    ys[16:] = -0.3
    trace = trace_of(xs, ys)
    c = obstacle_contacts(trace, ARENA, RADIUS)
    assert len(c.episodes) == 2
    assert c.episodes[0][1] == "tb3_1" and c.episodes[0][2] < -0.2
    assert c.min_clearance == pytest.approx(-0.055)
    m = summarize(trace, "hold", 2.1, 50.0, 1.0, LOOP, arena=ARENA, robot_radius_m=RADIUS)
    json.dumps(m, allow_nan=False)
    assert m["summary"]["obstacle_collisions"] == 2
    assert m["summary"]["min_obstacle_clearance_m"] == pytest.approx(-0.055)
    assert m["per_robot"]["tb3_1"]["min_obstacle_clearance_m"] == pytest.approx(-0.055)


def test_no_arena_no_obstacle_fields() -> None:
    trace = trace_of(np.zeros(3), np.zeros(3))
    m = summarize(trace, "hold", 0.2, 50.0, 0.1, LOOP)
    assert "obstacle_collisions" not in m["summary"]


def test_paths_figure_draws_the_arena(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    trace = trace_of(np.linspace(-0.6, -0.25, 8), np.zeros(8))
    files = write_figures(tmp_path, trace, "arena", arena=ARENA, robot_radius_m=RADIUS)
    assert (tmp_path / "paths.png") in files
    assert (tmp_path / "paths.png").stat().st_size > 0


def test_the_world_stops_a_robot_at_an_obstacle() -> None:
    from sim.world import World
    from swarm.bus import MemoryBus
    from swarm.config import parse_config

    cfg = parse_config(
        {
            "robots": [{"name": "tb3_1"}],
            "graph": {"edges": [], "informed": ["tb3_1"]},
            "arena": ARENA.model_dump(),
        }
    )
    world = World(MemoryBus(), cfg, {"tb3_1": (-0.8, 0.0, 0.0)})
    world.plants.command("tb3_1", 0.2, 0.0)

    async def drive() -> None:
        # The world stamps its messages from the running loop's clock.
        for k in range(int(5.0 * 200)):
            world.tick(k / 200.0)

    asyncio.run(drive())
    x = float(world.plants.poses[0, 0])
    # Stopped with its disc against the circle of radius 0.2 at the origin.
    assert -0.2 - RADIUS - 0.002 <= x < -0.2 - RADIUS
    assert world.bumpers is not None and world.bumpers.contacts == 1
