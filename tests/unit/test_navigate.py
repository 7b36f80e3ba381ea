"""agent.navigate: goal intake, planning around obstacles and robots, re-planning, arrival."""

from __future__ import annotations

import math
import time

import numpy as np

from agent.formation import Target
from agent.navigate import ARRIVED, CANCELLED, DRIVING, FAILED, RELEASED, GoalFollower
from agent.tracking import TrackerState, TrackGains, limit, track
from swarm.config import SwarmConfig, parse_config
from swarm.protocol import Goal, encode

DT = 0.02
FORMATION = (1, 1)
EPOCH = 1_000


def config() -> SwarmConfig:
    return parse_config(
        {
            "robots": [{"name": "a"}, {"name": "b"}, {"name": "c"}],
            "graph": {"edges": [["a", "b"], ["b", "c"]], "informed": ["a"]},
            "arena": {
                "x_min": -1.0,
                "x_max": 3.0,
                "y_min": -1.5,
                "y_max": 1.5,
                "circles": [{"center": [1.0, 0.0], "radius_m": 0.3}],
            },
        }
    )


def goal(seq: int, x: float = 2.0, y: float = 0.0, **kw: object) -> bytes:
    return encode(Goal(robot="a", seq=seq, epoch=EPOCH, stamp=time.time(), x=x, y=y, **kw))  # type: ignore[arg-type]


class Robot:
    """A perfect unicycle under the agent's own tracker and limiter, at 50 Hz."""

    def __init__(self, cfg: SwarmConfig, x: float, y: float, theta: float = 0.0) -> None:
        self.cfg = cfg
        self.pose = np.array([x, y, theta])
        self.gains = TrackGains.from_config(cfg)
        self.state = TrackerState()
        self.command = (0.0, 0.0)
        self.trail = [self.pose[:2].copy()]
        self.slot = np.array([x, y])  # its formation slot: where it started

    def step(self, nav: GoalFollower, now: float, others: dict[str, tuple[float, float]]) -> None:
        tgt = nav.step(now, self.pose, others, FORMATION, self.slot)
        if tgt is None:  # the formation slot, standing still
            tgt = Target(self.slot, np.zeros(2), np.zeros(2))
        if nav.turning is not None:
            v, w = 0.0, nav.turning
        else:
            v, w, self.state = track(
                self.pose, tgt.position, tgt.velocity, tgt.acceleration, self.gains, self.state
            )
        lim = self.cfg.limits
        v, w = limit(
            v,
            w,
            self.command,
            DT,
            lim.diff_drive(),
            lim.max_linear_accel_mps2,
            lim.max_angular_accel_radps2,
        )
        self.command = (v, w)
        th = self.pose[2]
        self.pose = self.pose + DT * np.array([v * math.cos(th), v * math.sin(th), w])
        self.trail.append(self.pose[:2].copy())


def run(
    nav: GoalFollower,
    robot: Robot,
    others: dict[str, tuple[float, float]],
    seconds: float,
    until: tuple[str, ...] = (ARRIVED, FAILED),
    t0: float = 0.0,
) -> float:
    now = t0
    while now < t0 + seconds and nav.state not in until:
        robot.step(nav, now, others)
        now += DT
    return now


def test_drives_around_a_circle_and_arrives_within_2_cm() -> None:
    cfg = config()
    nav = GoalFollower(cfg, "a")
    nav.offer("a", goal(1, theta=math.pi / 2), 0.0, time.time_ns())
    robot = Robot(cfg, -0.5, 0.0)
    run(nav, robot, {}, 60.0)
    assert nav.state == ARRIVED, nav.reason
    assert math.hypot(robot.pose[0] - 2.0, robot.pose[1]) <= 0.02
    assert abs(math.remainder(robot.pose[2] - math.pi / 2, 2 * math.pi)) <= 0.05
    trail = np.array(robot.trail)
    # It went round the obstacle, never into it (robot radius 0.105 m).
    gap = np.hypot(trail[:, 0] - 1.0, trail[:, 1]) - 0.3
    assert gap.min() > cfg.limits.robot_radius_m
    assert nav.status_fields()["goal_state"] == ARRIVED
    # Holding: the goal stays the target until cancelled.
    tgt = nav.step(100.0, robot.pose, {}, FORMATION, robot.slot)
    assert tgt is not None and np.allclose(tgt.position, (2.0, 0.0))


def test_plans_around_the_other_robots() -> None:
    cfg = config()
    nav = GoalFollower(cfg, "a")
    # No static obstacle on this line: robot b stands on it.
    nav.offer("a", goal(1, x=2.0, y=1.0), 0.0, time.time_ns())
    robot = Robot(cfg, -0.5, 1.0)
    others = {"b": (0.5, 1.0)}
    run(nav, robot, others, 60.0)
    assert nav.state == ARRIVED, nav.reason
    trail = np.array(robot.trail)
    assert np.hypot(trail[:, 0] - 0.5, trail[:, 1] - 1.0).min() > 0.22


def test_replans_when_a_robot_steps_into_the_path() -> None:
    cfg = config()
    nav = GoalFollower(cfg, "a")
    nav.offer("a", goal(1, x=2.5, y=1.0), 0.0, time.time_ns())
    robot = Robot(cfg, -0.5, 1.0)
    others = {"b": (1.0, -0.9)}  # out of the way at planning time
    now = run(nav, robot, others, 2.0, until=(FAILED,))
    assert nav.state == DRIVING and nav.counters.replans == 0
    others = {"b": (1.5, 1.0)}  # now right on the straight line ahead
    robot.step(nav, now, others)
    assert nav.counters.replans == 1
    assert nav.state == DRIVING and "b stepped into the path" in nav.reason
    run(nav, robot, others, 60.0, t0=now + DT)
    assert nav.state == ARRIVED, nav.reason
    trail = np.array(robot.trail)
    assert np.hypot(trail[:, 0] - 1.5, trail[:, 1] - 1.0).min() > 0.22


def test_a_goal_inside_an_obstacle_fails_with_the_reason() -> None:
    cfg = config()
    nav = GoalFollower(cfg, "a")
    nav.offer("a", goal(1, x=1.05, y=0.0), 0.0, time.time_ns())
    robot = Robot(cfg, -0.5, 0.0)
    robot.step(nav, 0.0, {})
    assert nav.state == FAILED
    assert "inside an obstacle" in nav.reason
    # It holds where it was told the goal failed.
    tgt = nav.step(1.0, robot.pose, {}, FORMATION, robot.slot)
    assert tgt is not None and np.allclose(tgt.position, robot.pose[:2], atol=1e-6)


def test_an_unreachable_goal_fails() -> None:
    cfg = parse_config(
        {
            "robots": [{"name": "a"}],
            "graph": {"edges": [], "informed": ["a"]},
            "arena": {
                "x_min": -1.0,
                "x_max": 3.0,
                "y_min": -1.0,
                "y_max": 1.0,
                # A wall across the whole arena.
                "polygons": [{"points": [[1.0, -1.0], [1.2, -1.0], [1.2, 1.0], [1.0, 1.0]]}],
            },
        }
    )
    nav = GoalFollower(cfg, "a")
    nav.offer("a", goal(1, x=2.0, y=0.0), 0.0, time.time_ns())
    Robot(cfg, 0.0, 0.0).step(nav, 0.0, {})
    assert nav.state == FAILED and "no path" in nav.reason


def test_a_goal_blocked_by_a_robot_waits_then_gives_up() -> None:
    cfg = config()
    nav = GoalFollower(cfg, "a")
    nav.offer("a", goal(1, x=2.0, y=1.0), 0.0, time.time_ns())
    robot = Robot(cfg, -0.5, 1.0)
    robot.step(nav, 0.0, {"b": (2.0, 1.0)})  # b stands on the goal
    assert nav.state == "waiting" and "blocked by the other robots" in nav.reason
    run(nav, robot, {"b": (2.0, 1.0)}, 30.0, t0=DT)
    assert nav.state == FAILED and "for 15 s" in nav.reason
    assert math.hypot(*(robot.pose[:2] - (-0.5, 1.0))) < 0.01  # it never moved


def test_potential_field_stuck_is_reported() -> None:
    cfg = config()
    nav = GoalFollower(cfg, "a")
    # Straight behind the circle: the repulsion cancels the attraction on the axis.
    nav.offer("a", goal(1, planner="potential"), 0.0, time.time_ns())
    Robot(cfg, -0.5, 0.0).step(nav, 0.0, {})
    assert nav.state == FAILED and "potential field: stuck" in nav.reason


def test_quintic_refuses_a_line_through_an_obstacle_and_drives_a_clear_one() -> None:
    cfg = config()
    nav = GoalFollower(cfg, "a")
    nav.offer("a", goal(1, planner="quintic"), 0.0, time.time_ns())
    Robot(cfg, -0.5, 0.0).step(nav, 0.0, {})
    assert nav.state == FAILED and "straight line passes" in nav.reason
    nav.offer("a", goal(2, x=2.0, y=1.0, planner="quintic"), 1.0, time.time_ns())
    robot = Robot(cfg, -0.5, 1.0)
    run(nav, robot, {}, 60.0, t0=1.0)
    assert nav.state == ARRIVED, nav.reason


def test_intake_counts_bad_input_and_cancels() -> None:
    cfg = config()
    nav = GoalFollower(cfg, "a")
    nav.offer("a", b"\x00junk", 0.0, time.time_ns())
    nav.offer("b", goal(1), 0.0, time.time_ns())  # a goal for a on b's key
    assert (nav.counters.rejected, nav.counters.spoofed, nav.state) == (1, 1, "idle")
    nav.offer("a", goal(5), 0.0, time.time_ns())
    nav.offer("a", goal(5), 0.1, time.time_ns())  # repeated: the same goal, nothing new
    nav.offer("a", goal(4), 0.2, time.time_ns())  # older: a replay
    assert nav.counters.stale == 1 and nav.goal is not None and nav.goal.seq == 5
    nav.offer("a", goal(6, cancel=True), 0.3, time.time_ns())
    # It stands on its slot: nothing to drive back, the formation takes over at once.
    assert nav.step(0.4, np.zeros(3), {}, FORMATION, np.zeros(2)) is None
    assert nav.state == CANCELLED
    assert nav.status_fields()["goal_seq"] == 6


def test_cancel_drives_back_to_the_slot_round_the_obstacle() -> None:
    cfg = config()
    nav = GoalFollower(cfg, "a")
    nav.offer("a", goal(1), 0.0, time.time_ns())
    robot = Robot(cfg, -0.5, 0.0)
    now = run(nav, robot, {}, 60.0)
    assert nav.state == ARRIVED
    nav.offer("a", goal(2, cancel=True), now, time.time_ns())
    robot.trail = []
    for _ in range(3000):
        robot.step(nav, now, {})
        now += DT
        if nav.state == CANCELLED:
            break
        assert nav.status_fields()["goal_state"] == "returning"
    assert nav.state == CANCELLED and "back on the formation slot" in nav.reason
    assert math.hypot(*(robot.pose[:2] - robot.slot)) <= 0.05
    trail = np.array(robot.trail)
    assert (np.hypot(trail[:, 0] - 1.0, trail[:, 1]) - 0.3).min() > cfg.limits.robot_radius_m


def test_a_new_formation_releases_the_goal() -> None:
    cfg = config()
    nav = GoalFollower(cfg, "a")
    nav.offer("a", goal(1), 0.0, time.time_ns())
    assert nav.step(0.0, np.array([-0.5, 0.0, 0.0]), {}, FORMATION, np.zeros(2)) is not None
    assert nav.step(0.02, np.array([-0.5, 0.0, 0.0]), {}, (1, 2), np.zeros(2)) is None
    assert nav.state == RELEASED


def test_an_agent_without_a_goal_loads_no_planner() -> None:
    import subprocess
    import sys

    code = (
        "import sys, agent.runtime; "
        "print(sorted(m for m in sys.modules if m == 'nav' or m.startswith(('nav.', 'scipy'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
