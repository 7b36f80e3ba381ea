"""The leader process: publishes a `Plan`'s reference and template on the bus.

The trajectory clock starts when every robot of the swarm is alive (liveliness), so a
moving formation does not run away while agents are still booting, and, when the plan asks
for it, once they are in their slots (leader.gather); until then xi_d(0) is published,
which lets agents converge on the start of the trajectory. Once running, the trajectory
waits (leader.pace) while a robot has no fresh pose, and its scale is re-planned around
robots whose agent died in place (leader.avoid).
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

from leader.avoid import Avoider, AvoidRule, scaled
from leader.gather import GatherGate, assign_slots, slot_errors
from leader.pace import Pace, PaceRule, blind_robots
from leader.reference import Plan
from swarm.bus import Bus, Subscription, bus_counters
from swarm.config import LeaderSection, TimeoutsSection
from swarm.freshness import new_epoch
from swarm.geometry import wrap_angle
from swarm.protocol import (
    Formation,
    Keys,
    LeaderState,
    PoseFrame,
    ProtocolError,
    Status,
    decode,
    encode,
)
from swarm.ticker import Ticker, wall_clock_at, wall_time, wall_time_ns

FORMATION_PERIOD_S = 0.5
STATUS_PERIOD_S = 1.0
OBSTACLE_FORGET_S = 5.0  # a dead robot unseen this long was carried away


class LeaderRuntime:
    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        plan: Plan,
        robots: list[str],
        rate_hz: float = LeaderSection().rate_hz,
        wait_for_robots: bool = True,
        name: str = "leader",
        pace: PaceRule | None = None,
        avoid: AvoidRule | None = None,
        pose_fresh_s: float = TimeoutsSection().pose_s,
    ) -> None:
        self.bus = bus
        self.keys = keys
        self.plan = plan
        self.robots = robots
        self.name = name
        self.pose_fresh_s = pose_fresh_s  # an older pose does not show a robot in its slot
        self.ticker = Ticker(rate_hz)
        self.alive: set[str] = set()
        self.wait_for_robots = wait_for_robots
        self.t0: float | None = None
        self.seq = 0
        self.epoch = new_epoch(wall_time_ns())
        self._next_formation = 0.0
        self._next_status = 0.0
        self.gate = GatherGate(plan.gather) if plan.gather is not None else None
        self._xi0 = plan.reference.sample(0.0).xi  # where the robots gather
        self.offsets = dict(plan.offsets)
        self.assignment = "file order"
        # With slot assignment the template waits for every robot's pose (agents stay
        # stopped without one), at most the gathering timeout; then it goes in file order.
        self._formation: Formation | None = None
        self._assign_by: float | None = None
        if plan.gather is None or not plan.gather.assign:
            self._formation = self._template()
        self.positions: dict[str, tuple[float, float, float]] = {}  # x, y, receipt time
        # A static plan has nothing to pace; not reading 8 robots' poses at 120 Hz then
        # spares the router and the cores (an 8-robot crossing on 2 cores needs them).
        self.pace = Pace(pace) if pace is not None and plan.steady_after_s is not None else None
        self._poses: Subscription | None = None
        # Re-planning around dead robots reads the poses the pace reads: moving plans only.
        self.avoider = Avoider(avoid) if avoid is not None and self.pace is not None else None
        self.dead: set[str] = set()  # robots whose agent left after the start
        self.holding_for: list[str] = []
        self._last_tick: float | None = None
        self.started_stamp: float | None = None  # wall clock at the trajectory's start
        self._drain_inputs: Callable[[], None] = lambda: None  # until `run` subscribes

    def _on_frame(self, key: str, payload: bytes) -> None:
        try:
            m = decode(payload, PoseFrame)
        except ProtocolError:
            return
        if m.source != self.keys.last_chunk(key):
            return  # under another source's key: spoofed (docs/protocol.md)
        now = asyncio.get_running_loop().time()
        for robot, (x, y, _) in m.poses.items():
            if robot in self.robots:
                self.positions[robot] = (x, y, now)

    def _on_alive(self, key: str, alive: bool) -> None:
        who = self.keys.last_chunk(key)
        if alive:
            self.alive.add(who)
            self.dead.discard(who)
        else:
            self.alive.discard(who)
            if self.started and who in self.robots:
                self.dead.add(who)

    @property
    def started(self) -> bool:
        return self.t0 is not None

    def _ready(self, now: float) -> bool:
        if self.wait_for_robots and not set(self.robots) <= self.alive:
            return False
        if self.gate is None or self.plan.steady_after_s is None:
            return True  # a static formation has nothing to wait for: only the assignment
        fresh = self._fresh_positions(now)
        return self.gate.update(now, slot_errors(self._xi0, self.offsets, fresh))

    def _fresh_positions(self, now: float) -> dict[str, tuple[float, float]]:
        return {
            r: (p[0], p[1]) for r, p in self.positions.items() if now - p[2] <= self.pose_fresh_s
        }

    def _settle_template(self, now: float) -> None:
        assert self.plan.gather is not None
        if self._assign_by is None:
            self._assign_by = now + self.plan.gather.timeout_s
        fresh = self._fresh_positions(now)
        if set(self.robots) <= set(fresh):
            self.offsets = assign_slots(self._xi0, self.offsets, fresh)
            self.assignment = "nearest slots"
        elif now < self._assign_by:
            return
        self._formation = self._template()

    def _template(self) -> Formation:
        """The template as the agents get it: the slots, and the frame xi_d(0) they start in."""
        x, y, theta, scale = (float(v) for v in self._xi0)
        return Formation(
            formation=self.plan.name,
            version=1,
            epoch=self.epoch,
            offsets=self.offsets,
            start=(x, y, theta, scale),
        )

    def tick(self, now: float) -> None:
        self._drain_inputs()
        if self._formation is None:
            self._settle_template(now)
        if self.t0 is None and self._formation is not None and self._ready(now):
            self.t0 = now
            self.started_stamp = wall_clock_at(now)
            if self.pace is None and self._poses is not None:
                self._poses.close()  # gathered: the poses are not needed any more
                self._poses = None
        dt = 0.0 if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        t = self._trajectory_time(now, dt)
        sample = self.plan.reference.sample(t)
        rate, accel = sample.xi_rate, sample.xi_accel
        xi = sample.xi
        if self.t0 is None:
            rate = accel = (0.0, 0.0, 0.0, 0.0)
        elif self.pace is not None:
            rate, accel = self.pace.scale(rate, accel)
        if self.avoider is not None and self.t0 is not None:
            if self.avoider.due(now):
                self._replan(now, t)
            xi, rate, accel = scaled(xi, rate, accel, self.avoider.decision.ramp, now)
        self.seq += 1
        msg = LeaderState(
            seq=self.seq,
            epoch=self.epoch,
            stamp=wall_clock_at(now),
            formation=self.plan.name,
            xi=(xi[0], xi[1], wrap_angle(xi[2]), xi[3]),
            xi_rate=rate,
            xi_accel=accel,
        )
        self.bus.put(self.keys.leader_state, encode(msg))
        if self._formation is not None and now >= self._next_formation:
            self._next_formation = now + FORMATION_PERIOD_S
            self.bus.put(self.keys.leader_formation, encode(self._formation))
        if now >= self._next_status:
            self._next_status = now + STATUS_PERIOD_S
            fields: dict[str, float | int | bool | str] = {
                "formation": self.plan.name,
                "started": self.started,
                "trajectory_time_s": t,
                "robots_alive": len(self.alive),
                **self._start_fields(now),
                **self.ticker.stats.as_fields(),
                **bus_counters(self.bus),
            }
            status = Status(source=self.name, role="leader", stamp=wall_time(), fields=fields)
            self.bus.put(self.keys.status(self.name), encode(status))

    def _replan(self, now: float, tau: float) -> None:
        assert self.avoider is not None
        obstacles = {
            r: (p[0], p[1])
            for r, p in self.positions.items()
            if r in self.dead and now - p[2] <= OBSTACLE_FORGET_S
        }
        survivors = {r: o for r, o in self.offsets.items() if r not in self.dead}
        reference = self.plan.reference
        self.avoider.update(now, tau, lambda x: reference.sample(x).xi, survivors, obstacles)

    def _trajectory_time(self, now: float, dt: float) -> float:
        if self.t0 is None:
            return 0.0
        if self.pace is None:
            return now - self.t0
        # A dead robot's stopped body holds nobody: the others go on without it.
        ages = {r: now - p[2] for r, p in self.positions.items() if r not in self.dead}
        self.holding_for = blind_robots(ages, self.pace.rule)
        waiting = self.avoider is not None and self.avoider.decision.hold
        return self.pace.advance(dt, bool(self.holding_for) or waiting)

    def _start_fields(self, now: float) -> dict[str, float | int | bool | str]:
        fields: dict[str, float | int | bool | str] = {}
        if self.pace is not None:
            fields["pace"] = round(self.pace.pace, 3)
            fields["held_s"] = round(self.pace.held_s, 3)
            fields["holding_for"] = ",".join(self.holding_for)
        if self.avoider is not None:
            fields["dead"] = ",".join(sorted(self.dead))
            d = self.avoider.decision
            fields["scale_factor"] = round(d.ramp.factor(now), 3)
            fields["avoid_hold"] = d.hold
            fields["blocked_by"] = ",".join(d.blocked_by)
            if math.isfinite(d.clearance_m):
                fields["dead_clearance_m"] = round(d.clearance_m, 3)
        if self.started_stamp is not None:
            fields["started_stamp"] = self.started_stamp
        if self.gate is not None:
            fields["assignment"] = self.assignment if self._formation else "waiting for poses"
            fields["gathering"] = not self.gate.open
            fields["gather_waited_s"] = round(self.gate.waited_s(now), 3)
            fields["gather_timed_out"] = self.gate.timed_out
            if math.isfinite(self.gate.worst_m):
                fields["gather_worst_m"] = round(self.gate.worst_m, 4)
        return fields

    async def run(self, stop: asyncio.Event) -> None:
        # Its inputs are read once a tick, as the agents' are: the pose frames come at the
        # mocap rate (120 Hz), and handled on arrival each cost a decode of every robot's
        # pose (3.5 CPU s in 50 s with 16 robots, while a moving plan is paced).
        self._drain_inputs = self.bus.deliver_on_demand()
        token = self.bus.declare_token(self.keys.alive(self.name))
        watch = self.bus.watch_liveliness(self.keys.alive("*"), self._on_alive)
        if self.gate is not None or self.pace is not None:
            self._poses = self.bus.subscribe(self.keys.poses("*"), self._on_frame, latest=True)
        try:
            await self.ticker.run(self.tick, stop)
        finally:
            if self._poses is not None:
                self._poses.close()
            watch.close()
            token.close()
