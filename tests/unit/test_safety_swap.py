"""Closed loop, pure numpy: robots crossing a circle under the safety filter.

The issue's acceptance in pure form: 8 robots swap to the antipodal points of a 1 m circle
with a plain go-to-goal controller; every pair stays >= 0.2 m apart and every robot arrives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from agent.safety import MotionTracker, Other, SafetyParams, safe_command
from swarm.config import default_config, parse_config
from swarm.geometry import BURGER, rot2, saturate_wheels, unicycle_step

SHIPPED = parse_config(default_config(8))
P = SafetyParams.from_config(SHIPPED)  # the filter a running agent gets from a default file
DT = 1.0 / SHIPPED.control.rate_hz
ARRIVED_M = 0.03


@dataclass
class Outcome:
    min_separation_m: float
    arrival_s: list[float | None]
    escapes: int
    relaxed: int
    paths: np.ndarray  # (steps, robots, 3)


def xyt(row: np.ndarray) -> tuple[float, float, float]:
    return float(row[0]), float(row[1]), float(row[2])


def go_to_goal(
    pose: np.ndarray, goal: np.ndarray, ahead: float, top_mps: float = 0.2
) -> tuple[float, float]:
    """Drive the look-ahead point to the goal, proportionally, at up to `top_mps`."""
    q = pose[:2] + ahead * np.array([math.cos(pose[2]), math.sin(pose[2])])
    u = 1.0 * (goal - q)
    s = float(np.hypot(*u))
    if s > top_mps:
        u *= top_mps / s
    z = rot2(float(pose[2])).T @ u
    return float(z[0]), float(z[1]) / ahead


def swap(
    starts: np.ndarray,
    goals: np.ndarray,
    duration_s: float,
    params: SafetyParams,
    pose_noise_m: float = 0.0,
    blind: frozenset[int] = frozenset(),
    blind_speed_mps: float = 0.2,
    seed: int = 0,
) -> Outcome:
    """Every robot filters its go-to-goal command, except the `blind` ones, which just drive.

    The others see the blind robots as non-cooperative, moving at the velocity a
    `MotionTracker` measures from their (noisy) poses.
    """
    rng = np.random.default_rng(seed)
    n = len(starts)
    poses = starts.astype(np.float64).copy()
    ahead = params.look_ahead_m
    tracker = MotionTracker(ahead)
    arrival: list[float | None] = [None] * n
    smallest = math.inf
    escapes = relaxed = 0
    path = []
    for step in range(int(duration_s / DT)):
        t = step * DT
        seen = poses.copy()
        if pose_noise_m:
            seen[:, :2] += rng.normal(0.0, pose_noise_m, (n, 2))
        for j in blind:
            tracker.observe(str(j), *xyt(seen[j]), t)
        others = [
            Other(
                str(j),
                *xyt(seen[j]),
                velocity=tracker.velocity(str(j), t) if j in blind else None,
                cooperative=j not in blind,
            )
            for j in range(n)
        ]
        cmds = np.zeros((n, 2))
        for i in range(n):
            nominal = go_to_goal(seen[i], goals[i], ahead, blind_speed_mps if i in blind else 0.2)
            if i in blind:
                cmds[i] = saturate_wheels(*nominal, params.limits)
                continue
            r = safe_command(seen[i], nominal, others[:i] + others[i + 1 :], params)
            cmds[i] = (r.v, r.w)
            escapes += r.escaping
            relaxed += r.relaxed
        for i in range(n):
            poses[i] = unicycle_step(*xyt(poses[i]), float(cmds[i, 0]), float(cmds[i, 1]), DT)
        path.append(poses.copy())
        d = np.hypot(*(poses[:, None, :2] - poses[None, :, :2]).transpose(2, 0, 1))
        smallest = min(smallest, float(d[np.triu_indices(n, 1)].min()))
        for i in range(n):
            q = poses[i, :2] + ahead * np.array([math.cos(poses[i, 2]), math.sin(poses[i, 2])])
            if arrival[i] is None and float(np.hypot(*(q - goals[i]))) < ARRIVED_M:
                arrival[i] = t
        if all(a is not None for a in arrival):
            break
    return Outcome(smallest, arrival, escapes, relaxed, np.array(path))


def antipodal(
    n: int, radius: float, jitter: float = 0.0, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = 2.0 * math.pi * np.arange(n) / n
    starts = np.column_stack([radius * np.cos(a), radius * np.sin(a), a + math.pi])
    starts[:, :2] += rng.normal(0.0, jitter, (n, 2))
    return starts, -starts[:, :2].copy()


@pytest.mark.parametrize(("jitter", "seed"), [(0.0, 0), (0.01, 1), (0.05, 2)])
def test_eight_robots_cross_the_circle_safely(jitter: float, seed: int) -> None:
    starts, goals = antipodal(8, 1.0, jitter, seed)
    out = swap(starts, goals, 60.0, P)
    assert out.min_separation_m >= 0.2
    assert all(a is not None for a in out.arrival_s), out.arrival_s
    # Standing still always satisfies the barriers of cooperative robots outside D.
    assert out.relaxed == 0


def test_eight_robots_with_noisy_poses() -> None:
    starts, goals = antipodal(8, 1.0, 0.01, seed=4)
    out = swap(starts, goals, 60.0, P, pose_noise_m=0.002, seed=5)
    assert out.min_separation_m >= 0.2
    assert all(a is not None for a in out.arrival_s), out.arrival_s


def test_a_blind_robot_crossing_the_swap_is_avoided() -> None:
    # Robot 0 runs no filter and drives straight through at 0.1 m/s; the seven others
    # treat it as non-cooperative and take its whole share, from its tracked velocity.
    starts, goals = antipodal(8, 1.0, 0.01, seed=6)
    out = swap(
        starts,
        goals,
        60.0,
        P,
        pose_noise_m=0.002,
        blind=frozenset({0}),
        blind_speed_mps=0.1,
        seed=7,
    )
    assert out.min_separation_m >= 0.2
    assert all(a is not None for a in out.arrival_s), out.arrival_s


def test_without_the_filter_they_would_collide() -> None:
    # The scenario is not trivially safe: the same controller unfiltered crashes.
    starts, goals = antipodal(8, 1.0)
    poses = starts.copy()
    smallest = math.inf
    for _ in range(int(12.0 / DT)):
        for i in range(8):
            v, w = saturate_wheels(*go_to_goal(poses[i], goals[i], 0.05), BURGER)
            poses[i] = unicycle_step(*xyt(poses[i]), v, w, DT)
        d = np.hypot(*(poses[:, None, :2] - poses[None, :, :2]).transpose(2, 0, 1))
        smallest = min(smallest, float(d[np.triu_indices(8, 1)].min()))
    assert smallest < 0.05


def test_head_on_pair_does_not_deadlock_and_keeps_right() -> None:
    starts = np.array([[-0.8, 0.0, 0.0], [0.8, 0.0, math.pi]])
    goals = np.array([[0.8, 0.0], [-0.8, 0.0]])
    out = swap(starts, goals, 30.0, P)
    assert out.min_separation_m >= 0.2
    assert all(a is not None for a in out.arrival_s), out.arrival_s
    assert out.escapes > 0
    # Where they pass (same x), robot 0, driving +x, is on its right (y < 0), robot 1 on its own.
    k = int(np.argmin(np.abs(out.paths[:, 0, 0] - out.paths[:, 1, 0])))
    assert out.paths[k, 0, 1] < out.paths[k, 1, 1]
