"""The safety filter keeps a robot clear of the arena's walls and static obstacles.

Closed loop in pure form: the agent's tracker chases a target, the filter (with the shipped
parameters and a swarm file's `[arena]`) corrects the command, a unicycle integrates it.
"""

from __future__ import annotations

import numpy as np
import pytest

from agent.deadlock import DeadlockState, steer
from agent.obstacles import StaticMap, static_halfplanes
from agent.safety import SafetyParams, safe_command
from agent.tracking import TrackerState, TrackGains, limit, track
from swarm.config import default_config, parse_config
from swarm.geometry import unicycle_step

RADIUS = 0.105  # the Burger's footprint


def drive(
    arena: dict[str, object], start: tuple[float, float, float], goal: tuple[float, float], t: float
) -> tuple[np.ndarray, SafetyParams]:
    """The robot's centre at every tick of `t` seconds chasing `goal` through the filter."""
    cfg = parse_config({**default_config(1), "arena": arena})
    p = SafetyParams.from_config(cfg)
    gains = TrackGains.from_config(cfg)
    dt = 1.0 / cfg.control.rate_hz
    lim = cfg.limits
    pose = np.array(start, dtype=np.float64)
    state, command = TrackerState(), (0.0, 0.0)
    zero = np.zeros(2)
    path = []
    deadlock, constrained = DeadlockState(), False
    for k in range(int(t / dt)):
        # As the agent does: boxed in for a while, it heads for a detour point to the right.
        detour, deadlock = steer(k * dt, pose, np.array(goal), constrained, deadlock)
        aim = np.array(goal) if detour is None else detour
        v, w, state = track(pose, aim, zero, zero, gains, state)
        v, w = limit(
            v, w, command, dt, p.limits, lim.max_linear_accel_mps2, lim.max_angular_accel_radps2
        )
        r = safe_command(pose, (v, w), [], p)
        command, constrained = (r.v, r.w), bool(r.active)
        pose = np.array(unicycle_step(*pose, r.v, r.w, dt))
        path.append(pose.copy())
    return np.array(path), p


BOX = {"x_min": -3.0, "x_max": 3.0, "y_min": -3.0, "y_max": 3.0}


def test_a_robot_sent_through_a_round_obstacle_goes_round_it_without_touching() -> None:
    arena = {**BOX, "circles": [{"center": [1.0, 0.0], "radius_m": 0.2}]}
    path, p = drive(arena, (0.0, 0.0, 0.0), (2.0, 0.0), 40.0)
    assert p.static is not None
    gap = np.hypot(path[:, 0] - 1.0, path[:, 1]) - 0.2  # centre to the obstacle's edge
    assert gap.min() >= RADIUS + 0.005  # the clearance, less what the look-ahead lets slip
    assert np.hypot(path[-1, 0] - 2.0, path[-1, 1]) < 0.05  # and it got past


def test_a_robot_sent_through_a_wall_of_the_arena_stops_inside() -> None:
    path, _ = drive(BOX, (2.0, 0.3, 0.0), (4.0, 0.3), 20.0)
    assert path[:, 0].max() <= 3.0 - RADIUS
    assert path[-1, 0] > 3.0 - RADIUS - 0.05  # it went as far as the wall lets it


def test_a_robot_sent_through_a_polygon_never_touches_it() -> None:
    # Head-on to a flat face wider than the detour, the chase has a local minimum: the
    # robot waits in front of the face. Going round it is the planners' work (swarm goto,
    # a formation's A* segment); the filter's is that nothing touches.
    square = [[0.8, -0.3], [1.2, -0.3], [1.2, 0.3], [0.8, 0.3]]
    arena = {**BOX, "polygons": [{"points": square}]}
    path, _ = drive(arena, (0.0, 0.05, 0.0), (2.0, 0.05), 40.0)
    # Distance from the centre to the square (0 inside it).
    dx = np.maximum(np.maximum(0.8 - path[:, 0], path[:, 0] - 1.2), 0.0)
    dy = np.maximum(np.maximum(-0.3 - path[:, 1], path[:, 1] - 0.3), 0.0)
    assert np.hypot(dx, dy).min() >= RADIUS + 0.005


def test_obstacles_out_of_range_or_no_arena_leave_the_command_alone() -> None:
    cfg = parse_config(default_config(1))
    assert SafetyParams.from_config(cfg).static is None
    smap = StaticMap(0.115, np.array([[5.0, 0.0, 0.2]]), (), (-10.0, 10.0, -10.0, 10.0))
    far = static_halfplanes((0.0, 0.0, 0.0), smap, 0.03, 2.0, 1.0)
    assert far.names == []
    p = SafetyParams(static=smap)
    r = safe_command((0.0, 0.0, 0.0), (0.2, 0.1), [], p)
    assert (r.v, r.w) == pytest.approx((0.2, 0.1)) and not r.modified


def test_inside_a_polygon_the_barrier_pushes_out() -> None:
    # A robot that finds itself inside (a pose error, a push) is driven out, never deeper.
    square = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    smap = StaticMap(0.115, polygons=(square,))
    bars = static_halfplanes((0.3, 0.0, 0.0), smap, 0.03, 2.0, 1.0)
    assert bars.names == ["obstacle:polygon0"]
    # Facing the near side (+x): the half-plane asks for speed forward, out of the square.
    assert bars.a[0] == pytest.approx((1.0, 0.0))
    assert bars.b[0] > 0.0
