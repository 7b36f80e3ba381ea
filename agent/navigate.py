"""Goal following (`swarm goto`): one robot driven to a pose around the obstacles and the robots.

Theory of operation. An operator's `Goal` (swarm/protocol.py) replaces the robot's formation
slot as the target its tracker follows; the tracker, the limiter and the safety filter apply
unchanged. The planner runs here, in the agent, where the robot's information is: the map of
the `[arena]` plus every other robot the pose frames show (all of them, not only the graph
neighbours), each as a circle. A* (or the potential field, or a straight quintic) gives a
path, `nav.quintic.retime` times it within the wheel limits, and the target walks along that
trajectory. Its clock runs slower as the robot falls behind it and stops while the robot is
`lag_stop_m` away (the safety filter may have held the robot back), so the reference never
runs off without the robot.

The remaining path is checked every tick against the robots: one that has moved since the
plan (or was not seen then) and now stands within the clearance of the path makes the agent
re-plan from where it is. A plan that fails only because of robots (one stands on the goal,
or the robots close the way) is retried every `retry_s` and given up after `give_up_s`; one
that fails on the static map alone (the goal is inside an obstacle, or walled off), or a
potential field stuck in a local minimum, fails at once with the planner's reason. At the
end of the trajectory the target is the goal itself (the tracker's hold band brings the robot
within a few millimetres), then the robot turns in place to the goal heading if one was
given; within `arrive_m` (and the heading tolerance) the goal is `arrived`, and the robot
holds it until the operator cancels it or the leader sends a new formation template, which
both return it to its formation slot. A failed goal holds the robot where it failed, for the
same reason: driving straight back to its slot could cut through an obstacle.

`nav` (and numpy-heavy planning) is imported only when the first plan is made, so an agent
that never receives a goal loads none of it. No I/O: the runtime hands in payloads, clocks,
poses and the other robots.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from agent.formation import Target
from swarm.config import SwarmConfig
from swarm.freshness import Freshness, FreshnessRules
from swarm.geometry import FloatArray, wrap_angle
from swarm.protocol import Goal, ProtocolError, decode

if TYPE_CHECKING:
    from nav.map import ObstacleMap
    from nav.quintic import Trajectory

# Goal states, as reported in the agent's status (`goal_state`).
IDLE = "idle"
PLANNING = "planning"
WAITING = "waiting"
DRIVING = "driving"
ALIGNING = "aligning"
ARRIVED = "arrived"
FAILED = "failed"
CANCELLED = "cancelled"
RELEASED = "released"  # a new formation template took the robot back
ACTIVE = (PLANNING, WAITING, DRIVING, ALIGNING)
# States in which the goal, not the formation slot, gives the target.
FOLLOWING = (*ACTIVE, ARRIVED, FAILED)


@dataclass(frozen=True)
class NavParams:
    margin_m: float = 0.05  # clearance kept beyond the robot's radius (walls, obstacles)
    robot_margin_m: float = 0.02  # another robot is a circle of its radius plus this
    resolution_m: float = 0.05
    arrive_m: float = 0.02
    heading_tolerance_rad: float = 0.05
    turn_gain: float = 2.0  # 1/s, in-place turn to the goal heading
    lag_slow_m: float = 0.05  # the trajectory clock slows from here...
    lag_stop_m: float = 0.15  # ...and stops here
    blocked_tolerance_m: float = 0.03  # a robot this far inside the clearance blocks the path
    moved_m: float = 0.05  # a robot further than this from where it stood at planning time
    replan_interval_s: float = 0.5
    retry_s: float = 1.0
    give_up_s: float = 15.0
    stuck_s: float = 20.0  # no 5 cm of progress towards the goal for this long: failed
    progress_m: float = 0.05
    back_m: float = 0.05  # this close to its slot after a cancel, the formation takes over
    slot_moved_m: float = 0.2  # the slot moved this far from the way back's end: re-plan


@dataclass
class _Plan:
    trajectory: Trajectory
    planner_reason: str
    # where each robot stood at planning time, and the centre distance the plan keeps from it
    robots: dict[str, tuple[float, float]] = field(default_factory=dict)
    clock: float = 0.0  # trajectory time reached


@dataclass
class GoalCounters:
    rejected: int = 0
    stale: int = 0
    spoofed: int = 0
    replans: int = 0


class GoalFollower:
    """One robot's goal: intake of `Goal` messages, planning, and the target each tick."""

    def __init__(self, config: SwarmConfig, robot: str, params: NavParams = NavParams()) -> None:
        self.cfg = config
        self.robot = robot
        self.params = params
        self.radius = config.limits.robot_radius_m
        self.inflation = self.radius + params.margin_m
        env = config.envelope
        self.freshness = Freshness(
            FreshnessRules(
                stale_s=config.timeouts.neighbour_s,
                clock_skew_s=env.clock_skew_s,
                max_rate_hz=env.max_message_rate_hz,
            )
        )
        self.counters = GoalCounters()
        self.goal: Goal | None = None
        self.state = IDLE
        self.reason = ""
        self.turning: float | None = None  # in-place turn rate (rad/s) to command, if any
        self._static: ObstacleMap | None = None
        self._plan: _Plan | None = None
        self._formation: tuple[int, int] | None = None
        self._returning = False  # planning the way back to the slot after a cancel
        self._return_set = False
        self._hold = np.zeros(2)
        self._last_tick: float | None = None
        self._next_try = -math.inf
        self._waiting_since = 0.0
        self._last_plan_at = -math.inf
        self._best = math.inf
        self._best_at = 0.0
        self.plan_ms = -1.0
        self.remaining_m = -1.0

    # ---- intake (on the loop, one message at a time) ----

    def offer(self, key_robot: str, payload: bytes, now: float, wall_ns: int) -> None:
        """A payload from `goal/<key_robot>`: taken, or counted and dropped."""
        try:
            msg = decode(payload, Goal)
        except ProtocolError:
            self.counters.rejected += 1
            return
        if msg.robot != key_robot or msg.robot != self.robot:
            self.counters.spoofed += 1
            return
        if self.goal is not None and (msg.epoch, msg.seq) == (self.goal.epoch, self.goal.seq):
            return  # the sender repeating the goal we hold until it sees our acknowledgement
        if self.freshness.check("operator", msg.epoch, msg.seq, now, wall_ns):
            self.counters.stale += 1
            return
        following = self.state in FOLLOWING
        self.goal = msg
        self._plan = None
        self.turning = None
        self._formation = None
        self._returning = False
        if msg.cancel and not following:
            self._set(CANCELLED, "cancelled by the operator (there was no goal)")
            return
        # A cancelled goal drives back to the slot by a plan too: straight, it could cut
        # through an obstacle. The slot is only known at the next tick.
        self._returning = msg.cancel
        self._return_set = False
        self._set(PLANNING, "")
        self._next_try = -math.inf
        self._waiting_since = now
        self._best, self._best_at = math.inf, now
        self._last_tick = None

    # ---- the tick ----

    def step(
        self,
        now: float,
        pose: FloatArray,
        others: dict[str, tuple[float, float]],
        formation: tuple[int, int],
        slot: FloatArray,
    ) -> Target | None:
        """The target to track instead of the formation slot, or None to follow the slot."""
        self.turning = None
        if self.state not in FOLLOWING:
            return None
        if self._returning:
            self._follow_slot(now, slot)
        if self._formation is None:
            self._formation = formation
        elif formation != self._formation:
            self._plan = None
            self._set(RELEASED, "a new formation template: back to the formation slot")
            return None
        assert self.goal is not None
        goal = np.array([self.goal.x, self.goal.y])
        position = np.asarray(pose[:2], dtype=np.float64)
        to_go = float(np.hypot(*(goal - position)))
        self.remaining_m = to_go
        dt = 0.0 if self._last_tick is None else max(now - self._last_tick, 0.0)
        self._last_tick = now
        if self.state == PLANNING and not self._returning and to_go <= self.params.arrive_m:
            self._hold = goal.copy()
            self._set(ALIGNING, "already at the goal")
        if self._returning and self.state in (PLANNING, DRIVING) and to_go <= self.params.back_m:
            self._set(CANCELLED, "cancelled by the operator: back on the formation slot")
            self._returning = False
            return None
        if self.state in ACTIVE:
            if to_go < self._best - self.params.progress_m:
                self._best, self._best_at = to_go, now
            elif now - self._best_at > self.params.stuck_s and self.state != ALIGNING:
                self._fail(
                    position,
                    f"no progress towards the goal for {self.params.stuck_s:.0f} s, "
                    f"{to_go:.2f} m short",
                )
        if self.state == FAILED and self._returning:
            self._returning = False
            self._set(CANCELLED, f"could not plan the way back ({self.reason}): to the slot direct")
            return None
        if self.state == FAILED or (self.state == WAITING and now < self._next_try):
            return _static(self._hold)
        if self.state == DRIVING and self._plan is not None:
            blocker = self._blocked(others)
            if blocker is not None and now - self._last_plan_at >= self.params.replan_interval_s:
                self.counters.replans += 1
                self._set(PLANNING, f"re-planning: {blocker} stepped into the path")
        if self.state in (PLANNING, WAITING) and not self._try_plan(
            now, position, float(pose[2]), others
        ):
            return _static(self._hold)
        if self.state == DRIVING:
            return self._drive(dt, position, float(pose[2]), goal, to_go)
        if self.state == ALIGNING or self.state == ARRIVED:
            return self._align(float(pose[2]), goal, to_go)
        return _static(self._hold)

    def _follow_slot(self, now: float, slot: FloatArray) -> None:
        """After a cancel, the goal is the slot; re-planned when the slot has moved."""
        assert self.goal is not None
        x, y = float(slot[0]), float(slot[1])
        moved = math.hypot(x - self.goal.x, y - self.goal.y) > self.params.slot_moved_m
        if not self._return_set or (
            moved
            and self.state == DRIVING
            and now - self._last_plan_at >= self.params.replan_interval_s
        ):
            self.goal = self.goal.model_copy(
                update={"x": x, "y": y, "theta": None, "planner": "astar"}
            )
            self._return_set = True
            if self.state == DRIVING:
                self._set(PLANNING, "re-planning: the slot moved")

    def _drive(
        self, dt: float, position: FloatArray, heading: float, goal: FloatArray, to_go: float
    ) -> Target:
        assert self._plan is not None
        plan = self._plan
        traj = plan.trajectory
        ref = _sample(traj, plan.clock)
        lag = float(np.hypot(*(ref.position - position)))
        p = self.params
        rate = min(max((p.lag_stop_m - lag) / (p.lag_stop_m - p.lag_slow_m), 0.0), 1.0)
        plan.clock = min(plan.clock + rate * dt, traj.duration_s)
        if plan.clock >= traj.duration_s:
            self._hold = goal.copy()
            if to_go <= p.arrive_m:
                self._set(ALIGNING, "")
                return self._align(heading, goal, to_go)
            return _static(goal)
        ref = _sample(traj, plan.clock)
        return Target(ref.position, rate * ref.velocity, rate * rate * ref.acceleration)

    def _align(self, heading: float, goal: FloatArray, to_go: float) -> Target:
        assert self.goal is not None
        p = self.params
        theta = self.goal.theta
        error = 0.0 if theta is None else wrap_angle(theta - heading)
        if abs(error) > p.heading_tolerance_rad:
            cap = self.cfg.limits.max_angular_radps
            self.turning = max(-cap, min(cap, p.turn_gain * error))
            if self.state == ARRIVED:
                self._set(ALIGNING, "")
        elif self.state == ALIGNING and to_go <= p.arrive_m:
            self._set(ARRIVED, f"within {to_go * 100:.1f} cm of the goal")
        return _static(goal)

    # ---- planning ----

    def _try_plan(
        self,
        now: float,
        position: FloatArray,
        heading: float,
        others: dict[str, tuple[float, float]],
    ) -> bool:
        """Plan from here; True when driving. Sets WAITING or FAILED with the reason otherwise."""
        assert self.goal is not None
        self._last_plan_at = now
        started = time.perf_counter()
        robots = self._robots_for_plan(position, others)
        trajectory, why, static_failure = self._plan_path(position, robots)
        self.plan_ms = (time.perf_counter() - started) * 1e3
        if trajectory is not None:
            self._plan = _Plan(trajectory, why, dict(others))
            cause = self.reason if self.reason.startswith("re-planning") else ""
            self._set(DRIVING, f"{cause}; {why}" if cause else why)
            return True
        self._plan = None
        if static_failure:
            self._fail(position, why)
            return False
        if self.state != WAITING:
            self._waiting_since = now
            self._hold = position.copy()
        if now - self._waiting_since > self.params.give_up_s:
            self._fail(position, f"{why} (for {self.params.give_up_s:.0f} s)")
            return False
        self._set(WAITING, why)
        self._next_try = now + self.params.retry_s
        return False

    def _robots_for_plan(
        self, position: FloatArray, others: dict[str, tuple[float, float]]
    ) -> list[tuple[float, float, float]]:
        """Each other robot as (x, y, radius), shrunk where it stands next to us.

        A neighbour closer than the full clearance would make the start itself blocked; its
        circle shrinks so the start is just clear (the safety filter keeps the two apart).
        """
        full = self.radius + self.params.robot_margin_m
        out = []
        for x, y in others.values():
            gap = float(np.hypot(x - position[0], y - position[1])) - self.inflation - 1e-3
            r = min(full, gap)
            if r > 0.01:
                out.append((x, y, r))
        return out

    def _static_map(self, position: FloatArray) -> ObstacleMap:
        from nav.map import ObstacleMap

        if self._static is None and self.cfg.arena is not None:
            self._static = ObstacleMap.from_arena(self.cfg.arena)
        if self._static is not None:
            return self._static
        # No arena: open floor around the robot and the goal (no walls to keep clear of).
        assert self.goal is not None
        xs = (float(position[0]), self.goal.x)
        ys = (float(position[1]), self.goal.y)
        pad = 3.0
        return ObstacleMap(min(xs) - pad, max(xs) + pad, min(ys) - pad, max(ys) + pad)

    def _plan_path(
        self, position: FloatArray, robots: list[tuple[float, float, float]]
    ) -> tuple[Trajectory | None, str, bool]:
        """(trajectory, reason, failed on the static map alone)."""
        from nav import astar, potential
        from nav.paths import smooth

        assert self.goal is not None
        static = self._static_map(position)
        full = static
        for x, y, r in robots:
            full = full.with_circles([(x, y)], r)
        start = (float(position[0]), float(position[1]))
        goal = (self.goal.x, self.goal.y)
        goal_clear = float(static.clearance(np.array([goal]))[0])
        if goal_clear < self.inflation:
            where = "inside an obstacle or outside the arena" if goal_clear < 0 else "too close"
            return (
                None,
                f"the goal ({goal[0]:.2f}, {goal[1]:.2f}) is {where}: {goal_clear:.3f} m from "
                f"the nearest obstacle or wall, the robot needs {self.inflation:.3f} m",
                True,
            )
        planner = self.goal.planner
        if planner == "astar":
            result = astar.plan(full, start, goal, self.inflation, self.params.resolution_m)
            if result.ok and result.path is not None:
                return self._retime(result.path), f"A*: {result.reason}", False
            alone = astar.plan(static, start, goal, self.inflation, self.params.resolution_m)
            if not alone.ok:
                return None, f"A*: {alone.reason}", True
            return None, f"A*, blocked by the other robots: {result.reason}", False
        if planner == "potential":
            field_result = potential.plan(full, start, goal, self.inflation)
            if not field_result.arrived:
                return None, f"potential field: {field_result.reason}", True
            # The field's fixed steps, thinned to corners a fillet can round.
            points = field_result.path[:: max(1, round(0.1 / 0.02))]
            points = np.vstack([points, np.array([goal])])
            return self._retime(smooth(points, None, 0.0)), "potential field", False
        line = np.array([start, goal])
        clear = full.polyline_clearance(line)
        if clear < self.inflation:
            return (
                None,
                f"quintic: the straight line passes {clear:.3f} m from an obstacle or robot "
                f"(needs {self.inflation:.3f} m); plan around it with --planner astar",
                static.polyline_clearance(line) < self.inflation,
            )
        return self._retime(smooth(line, None, 0.0)), "quintic: straight line", False

    def _retime(self, path: object) -> Trajectory:
        from nav.paths import PathSamples
        from nav.quintic import MotionLimits, retime

        assert isinstance(path, PathSamples)
        lim = self.cfg.limits
        limits = MotionLimits(
            wheels=lim.diff_drive(),
            max_linear_accel_mps2=lim.max_linear_accel_mps2,
            max_angular_accel_radps2=lim.max_angular_accel_radps2,
        )
        return retime(path, limits, dt=1.0 / self.cfg.control.rate_hz)

    def _blocked(self, others: dict[str, tuple[float, float]]) -> str | None:
        """A robot that moved (or came) since the plan and now stands on the remaining path."""
        assert self._plan is not None
        traj = self._plan.trajectory
        ahead = traj.t >= self._plan.clock
        if not ahead.any():
            return None
        xs, ys = traj.x[ahead], traj.y[ahead]
        need = self.radius + self.params.robot_margin_m + self.inflation
        for who, (x, y) in others.items():
            then = self._plan.robots.get(who)
            if then is not None and math.hypot(x - then[0], y - then[1]) <= self.params.moved_m:
                continue
            if float(np.min(np.hypot(xs - x, ys - y))) < need - self.params.blocked_tolerance_m:
                return who
        return None

    # ---- state ----

    def _set(self, state: str, reason: str) -> None:
        self.state = state
        self.reason = reason

    def _fail(self, position: FloatArray, reason: str) -> None:
        self._hold = np.asarray(position, dtype=np.float64).copy()
        self._plan = None
        self._set(FAILED, reason)

    def status_fields(self) -> dict[str, float | int | bool | str]:
        g = self.goal
        returning = self._returning and self.state in ACTIVE
        return {
            "goal_state": "returning" if returning else self.state,
            "goal_reason": self.reason[:256],
            "goal_seq": g.seq if g is not None else -1,
            "goal_epoch": g.epoch if g is not None else -1,
            "goal_planner": g.planner if g is not None else "",
            "goal_remaining_m": self.remaining_m,
            "goal_plan_ms": self.plan_ms,
            "goal_replans": self.counters.replans,
            "goal_rejected": self.counters.rejected,
            "goal_stale": self.counters.stale,
            "goal_spoofed": self.counters.spoofed,
        }


@dataclass(frozen=True)
class _Sample:
    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray


_ACCEL_STEP_S = 0.02


def _sample(traj: Trajectory, t: float) -> _Sample:
    """Position, velocity and (finite-difference) acceleration of the trajectory at t."""

    def velocity(at: float) -> tuple[FloatArray, FloatArray]:
        x, y, heading, v, _ = traj.at(at)
        return np.array([x, y]), v * np.array([math.cos(heading), math.sin(heading)])

    position, vel = velocity(t)
    lo, hi = max(t - _ACCEL_STEP_S, 0.0), min(t + _ACCEL_STEP_S, traj.duration_s)
    accel = np.zeros(2)
    if hi > lo:
        accel = (velocity(hi)[1] - velocity(lo)[1]) / (hi - lo)
    return _Sample(position, vel, accel)


def _static(point: FloatArray) -> Target:
    zero = np.zeros(2)
    return Target(np.asarray(point, dtype=np.float64).copy(), zero, zero.copy())
