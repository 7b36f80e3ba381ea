"""The agent process: wires the pure estimator, targets and tracker to the bus and a driver.

Every input is decoded and checked when it arrives (on the loop, handed over by the bus;
the handlers are `agent.inputs`), stored with its local receive time, and only read at the
next tick: the tick never waits for I/O. Rejected payloads and stale or replayed messages
are counted in status. Ages are measured on this machine's monotonic clock from receipt,
plus the time the message spent on its way there, read from its wall-clock stamp and bounded
by `estimator.max_latency_s` (as the pose's latency is): the consensus extrapolates every
state over its age, and on a loaded machine the transit is a good part of it
(docs/scaling.md). A clock that is off costs at most that bound of extrapolation.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

import numpy as np

from agent.consensus import Neighbour, consensus_step, propagate
from agent.deadlock import DeadlockState, steer
from agent.envelope import Envelope, Refusals, finite_command
from agent.estimator import FilterConfig, PoseFilter
from agent.formation import frame_for, target
from agent.inputs import AgentInputs, Counters, Received, Sighting
from agent.navigate import GoalFollower
from agent.safety import MotionTracker, Other, SafetyParams, check_params, safe_command
from agent.tracking import MoveToPoseGains, TrackerState, TrackGains, limit, move_to_pose, track
from swarm.bus import Bus, bus_counters
from swarm.config import SwarmConfig
from swarm.freshness import Freshness, FreshnessRules, new_epoch
from swarm.geometry import saturate_wheels
from swarm.protocol import (
    AgentState,
    Keys,
    LeaderState,
    Status,
    encode,
)
from swarm.ticker import Ticker, bounded_transit, wall_clock_at, wall_time, wall_time_ns
from tb3_driver.base import Driver

STATUS_PERIOD_S = 0.5
LEADER_STOP_S = 2.0  # a silent leader's reference slows to rest over this long
SAME_COMMAND = 1e-12  # m/s and rad/s: two commands this close are one (round-off)
ESCAPE_HOLD_S = 0.5  # how long a safety-filter escape turn, once begun, is kept


class AgentRuntime(AgentInputs):
    def __init__(self, bus: Bus, config: SwarmConfig, robot: str, driver: Driver) -> None:
        self.bus = bus
        self.cfg = config
        self.robot = robot
        self.driver = driver
        self.keys = Keys(config.name)
        self.informed = config.is_informed(robot)
        self.departed: set[str] = set()
        self.seen: set[str] = {robot}
        self._started_at: float | None = None
        self.neighbours = config.neighbours_of(robot)
        self.ticker = Ticker(config.control.rate_hz)
        self.dt = 1.0 / config.control.rate_hz
        self.limits = config.limits.diff_drive()
        self.track_gains = TrackGains.from_config(config)
        self.mtp_gains = MoveToPoseGains.from_config(config)
        self.pose_filter = PoseFilter(FilterConfig.from_config(config))
        sf = config.safety
        self.safety = SafetyParams.from_config(config)
        problems = check_params(self.safety) if sf.enabled else []
        if problems:
            raise ValueError(f"agent {robot}: " + "; ".join(problems))
        self.others: dict[str, Sighting] = {}
        self._drain_inputs: Callable[[], None] = lambda: None  # until `run` subscribes
        self.motion = MotionTracker(sf.look_ahead_m, sf.velocity_window_s)
        self.min_distance = -1.0
        self.deadlock = DeadlockState()
        self._constrained = False
        self._escape_held_until = -math.inf
        self.stop_reason = ""

        self.envelope = Envelope.from_config(
            config.envelope, config.limits, config.arena, config.control.kappa
        )
        self.refusals = Refusals(config.envelope.implausible_stop_s)
        self._resets_seen = 0
        self._last_pose: np.ndarray | None = None
        self._pose_hold_until = -math.inf

        self.pose: Received | None = None
        # (key, robot) -> (frame, receive time) of the last pose taken from that key
        self._frames_seen: dict[tuple[str, str], tuple[int, float]] = {}
        self._frame_at: float | None = None  # receive time of the last pose frame
        self.leader: Received | None = None
        self.states: dict[str, Received] = {}
        self.alive: set[str] = set()
        self.offset: np.ndarray | None = None
        self.start_frame: tuple[float, float, float, float] | None = None
        self.formation_version = -1

        self.xi: np.ndarray | None = None
        self.xi_rate = np.zeros(4)
        self._xi_at = 0.0  # loop time the estimate refers to
        self.xi_accel = np.zeros(4)
        self.tracker_state = TrackerState()
        self.command = (0.0, 0.0)
        self.mode = "starting"
        self.target = np.zeros(2)
        self.seq = 0
        self.epoch = new_epoch(wall_time_ns())
        env = config.envelope
        self.freshness = Freshness(
            FreshnessRules(
                stale_s=max(config.timeouts.neighbour_s, config.timeouts.leader_extrapolate_s),
                clock_skew_s=env.clock_skew_s,
                max_rate_hz=env.max_message_rate_hz,
            )
        )
        self.formation_epoch = -1
        self.goal = GoalFollower(config, robot)  # `swarm goto`: plans only once a goal comes
        self.counters = Counters()
        self._next_status = 0.0
        self._loop: asyncio.AbstractEventLoop | None = None

    # ---- the control tick ----

    def _age(self, received_at: float, now: float, stamp: float) -> float:
        """A message's age: the time since its receipt plus its bounded transit (module
        docstring)."""
        bound = self.cfg.estimator.max_latency_s
        return now - received_at + bounded_transit(stamp, wall_clock_at(received_at), bound)

    def _neighbour_inputs(self, now: float) -> list[Neighbour]:
        out = []
        for who in self.neighbours:
            rec = self.states.get(who)
            if rec is None or who not in self.alive:
                continue
            age = now - rec.at
            if age > self.cfg.timeouts.neighbour_s:
                continue
            m = rec.message
            assert isinstance(m, AgentState)
            out.append(Neighbour(m.xi, m.xi_rate, self._age(rec.at, now, m.stamp), m.xi_accel))
        return out

    def _leader_input(self, now: float) -> Neighbour | None:
        if not self.informed or self.leader is None:
            return None
        m = self.leader.message
        assert isinstance(m, LeaderState)
        age = self._age(self.leader.at, now, m.stamp)
        horizon = self.cfg.timeouts.leader_extrapolate_s
        weight = self.cfg.control.leader_weight
        if age <= horizon:
            return Neighbour(m.xi, m.xi_rate, age, m.xi_accel, weight)
        # Silent leader: past the horizon its rate ramps down to zero over LEADER_STOP_S, so a
        # moving formation comes to rest smoothly and holds its shape where it stopped.
        rate = np.array(m.xi_rate)
        late = min(age - horizon, LEADER_STOP_S)
        travelled = horizon + late - late**2 / (2 * LEADER_STOP_S)
        fade = 1.0 - late / LEADER_STOP_S
        decel = -rate / LEADER_STOP_S if fade > 0 else np.zeros(4)
        return Neighbour(np.array(m.xi) + rate * travelled, rate * fade, 0.0, decel, weight)

    def _stop(self, mode: str, now: float, reason: str = "") -> None:
        self.mode = mode
        self.stop_reason = reason
        self.command = (0.0, 0.0)
        self.driver.send(0.0, 0.0)
        self.pose_filter.command(0.0, 0.0, now)

    def _others(self, now: float, x: float, y: float) -> list[Other]:
        reach2 = self.cfg.safety.sensing_range_m**2
        out = []
        for who, m in list(self.others.items()):
            age = now - m.at
            if age > self.cfg.safety.obstacle_memory_s:
                del self.others[who]
                self.motion.forget(who)
                continue
            # A live agent with a fresh pose avoids us too: it takes half of each barrier.
            cooperative = who in self.alive and age <= self.cfg.timeouts.pose_s
            # Only a barrier in range reads it; the frame cut keeps others half a metre beyond.
            near = (m.x - x) ** 2 + (m.y - y) ** 2 <= reach2
            velocity = self.motion.velocity(who, now) if near else None
            out.append(Other(who, m.x, m.y, m.yaw, velocity, cooperative))
        return out

    def _update_estimate(self, now: float) -> str:
        """One consensus step (eqs. 3.35/3.36) to `now`; whom it heard: the mode to report."""
        assert self.xi is not None
        elapsed = now - self._xi_at
        own_now = propagate(self.xi, self.xi_rate, elapsed, self.xi_accel)
        own_rate = self.xi_rate + self.xi_accel * elapsed
        leader = self._leader_input(now)
        heard = self._neighbour_inputs(now)
        # Bounded influence: a neighbour far from our own estimate pulls no harder than one
        # at the bound, and weighs less the further it is off compared with the sources
        # that agree best, so one faulty neighbour cannot drag the formation away.
        neighbours, clipped = self.envelope.bound_sources(heard, leader, own_now, own_rate)
        self.counters.neighbour_clipped += clipped
        self._xi_at = now
        result = consensus_step(
            self.xi,
            self.xi_rate,
            elapsed,
            neighbours,
            leader,
            self.cfg.control.kappa,
            self.xi_accel,
            self.cfg.control.self_weight,
        )
        self.xi, self.xi_rate = result.xi, result.xi_rate
        self.xi_accel = result.xi_accel if leader is not None or neighbours else np.zeros(4)
        return "informed" if leader is not None else ("consensus" if neighbours else "alone")

    def tick(self, now: float) -> None:
        self._drain_inputs()
        try:
            self._tick(now)
        except (ArithmeticError, ValueError) as exc:
            # Inputs are bounded by the envelope, so this is a bug or an input it missed:
            # either way the robot stops, and the estimate restarts from its own pose.
            self.xi = None
            self.xi_rate = np.zeros(4)
            self.xi_accel = np.zeros(4)
            self._stop("fault", now, f"control arithmetic failed: {exc.__class__.__name__}")
            self._publish(now)

    def _tick(self, now: float) -> None:
        estimate = self.pose_filter.estimate(now)
        self.estimate = estimate
        if self.xi is None and estimate.usable and self.offset is not None:
            theta, scale = self.start_frame[2:] if self.start_frame is not None else (0.0, 1.0)
            self.xi = frame_for(estimate.pose(), self.offset, theta, scale)
            self._xi_at = now
        heard = "alone"
        if self.xi is not None:
            # The formation state does not depend on the robot's own pose: a blind robot keeps
            # estimating and relaying it, so it never cuts its neighbours' path to the leader,
            # and it resumes from a current estimate. Frozen instead, it would resume by
            # carrying a stale rate and accel over the whole gap (after a 1 s blackout in f4,
            # the decelerating reference's accel put every estimate 3 cm behind).
            heard = self._update_estimate(now)
        if not estimate.usable:
            why = (
                "no pose yet"
                if self.pose is None
                else f"no accepted pose for {estimate.age_s:.2f} s"
            )
            self._stop("no-pose", now, why)
            self._publish(now)
            return
        pose = estimate.pose()
        resets = self.pose_filter.stats.resets
        previous, self._last_pose = self._last_pose, pose
        if resets != self._resets_seen:
            self._resets_seen = resets
            # The filter re-locked onto poses it had refused. A few centimetres are a robot
            # pushed or held (a contact, a stuck wheel): drive on. A leap no robot could make
            # is a made-up position: stand still until it has held for a while.
            leap = math.inf if previous is None else float(np.hypot(*(pose[:2] - previous[:2])))
            if leap > self.cfg.envelope.pose_reset_hold_m:
                self._pose_hold_until = now + self.cfg.envelope.pose_reset_hold_s
        if now < self._pose_hold_until:
            self._stop("pose-hold", now, "own pose jumped: waiting for it to hold still")
            self._publish(now)
            return
        implausible = self.refusals.implausible(now)
        if implausible is not None:
            self._stop("implausible", now, implausible)
            self._publish(now)
            return
        if self.offset is None or self.xi is None:
            self._stop("no-formation", now, "no formation template from the leader yet")
            self._publish(now)
            return
        tgt = target(self.xi, self.xi_rate, self.xi_accel, self.offset)
        around = {w: (m.x, m.y) for w, m in self.others.items()}
        formation = (self.formation_epoch, self.formation_version)
        tgt = self.goal.step(now, pose, around, formation, tgt.position) or tgt  # or the slot
        self.target = tgt.position
        if not self.envelope.target_inside(float(tgt.position[0]), float(tgt.position[1])):
            self.counters.geofence_stops += 1
            self._stop("geofence", now, "target outside the arena")
            self._publish(now)
            return
        frame_age = math.inf if self._frame_at is None else now - self._frame_at
        if self.cfg.safety.enabled and frame_age > self.cfg.timeouts.pose_s:
            # Our own pose can arrive without the frames (a source that publishes only
            # pose/<robot>, a frame key the access control denies): then the safety filter
            # would see no other robot, and the robot must not move.
            self._stop("no-frames", now, "no pose frame: the other robots cannot be seen")
            self._publish(now)
            return

        detour, self.deadlock = steer(
            now,
            pose,
            tgt.position,
            self.cfg.safety.enabled and self._constrained,
            self.deadlock,
            others=around.values(),
        )
        if detour is not None:
            # Boxed in by the safety filter: head for a point to the right (or the left, if
            # a robot stands on the right one), then resume.
            zero = np.zeros(2)
            v, w, self.tracker_state = track(
                pose, detour, zero, zero, self.track_gains, self.tracker_state
            )
        elif self.goal.turning is not None:
            v, w = 0.0, self.goal.turning  # turning in place to a goal's heading
        elif self.cfg.control.tracker == "move_to_pose":
            v, w = move_to_pose(pose, tgt.position, float(self.xi[2]), self.mtp_gains)
        else:
            v, w, self.tracker_state = track(
                pose,
                tgt.position,
                tgt.velocity,
                tgt.acceleration,
                self.track_gains,
                self.tracker_state,
            )
        lim = self.cfg.limits

        def accel_limited(v: float, w: float) -> tuple[float, float]:
            return limit(
                v,
                w,
                self.command,
                self.dt,
                self.limits,
                lim.max_linear_accel_mps2,
                lim.max_angular_accel_radps2,
            )

        if self.cfg.safety.enabled:
            # The safety filter sees what the tracker wants (wheel-saturated), not what the
            # acceleration limit allows this tick: judged against the last safe command, a
            # blocked robot's nominal would shrink to nothing and the filter's deadlock
            # escape (which needs a real nominal) could never act. The limited result is
            # filtered once more, so the limiter can never undo a barrier.
            others = self._others(now, float(pose[0]), float(pose[1]))
            holding = now < self._escape_held_until
            first = safe_command(
                pose, saturate_wheels(v, w, self.limits), others, self.safety, holding
            )
            if first.escaping and not holding:
                # An escape turn is kept for a while once begun: decided afresh every tick,
                # a blocked robot flipped between turning one way to escape and the other
                # way to track, and the acceleration limit let it turn neither (seen as a
                # robot stuck 0.29 m from its slot beside a settled neighbour, 16-robot ring).
                self._escape_held_until = now + ESCAPE_HOLD_S
            limited = accel_limited(first.v, first.w)
            if (
                abs(limited[0] - first.v) < SAME_COMMAND
                and abs(limited[1] - first.w) < SAME_COMMAND
                and not first.relaxed
            ):
                # The filter's own command, within round-off, is admissible as it is:
                # filtering it again would give it back unchanged.
                safe = first
            else:
                safe = safe_command(pose, limited, others, self.safety)
            v, w = safe.v, safe.w
            self._constrained = bool(first.active or safe.active)
            self.min_distance = safe.min_distance_m if math.isfinite(safe.min_distance_m) else -1
            self.counters.safety_modified += first.modified or safe.modified
            self.counters.safety_escapes += first.escaping
            self.counters.safety_relaxed += first.relaxed or safe.relaxed
        else:
            v, w = accel_limited(v, w)
        fenced = self.envelope.fence(float(pose[0]), float(pose[1]), float(pose[2]), v)
        if fenced != v:
            self.counters.geofence_stops += 1
            v = fenced
        if not finite_command(v, w):
            self._stop("fault", now, "non-finite command")
            self._publish(now)
            return
        self.command = (v, w)
        self.mode = heard
        self.stop_reason = ""
        self.driver.send(v, w)
        self.pose_filter.command(v, w, now)
        self._publish(now)

    # ---- outputs ----

    def _publish(self, now: float) -> None:
        self.seq += 1
        pose = (0.0, 0.0, 0.0)
        est = getattr(self, "estimate", None)
        if est is not None and math.isfinite(est.x):
            pose = (est.x, est.y, est.theta)
        if self.xi is not None:
            state = AgentState(
                robot=self.robot,
                seq=self.seq,
                epoch=self.epoch,
                stamp=wall_clock_at(now),
                xi=tuple(float(x) for x in self.xi),  # type: ignore[arg-type]
                xi_rate=tuple(float(x) for x in self.xi_rate),  # type: ignore[arg-type]
                xi_accel=tuple(float(x) for x in self.xi_accel),  # type: ignore[arg-type]
                pose=pose,
                target=(float(self.target[0]), float(self.target[1])),
                mode=self.mode,
                informed=self.informed,
            )
            self.bus.put(self.keys.state(self.robot), encode(state))
        if now >= self._next_status:
            self._next_status = now + STATUS_PERIOD_S
            self._update_informed()  # also catches robots that never showed up
            self.publish_status(now)

    def status_fields(self, now: float) -> dict[str, float | int | bool | str]:
        pose_age = -1.0 if self.pose is None else (now - self.pose.at) * 1e3
        est = self.pose_filter.estimate(now)
        stats = self.pose_filter.stats
        fields: dict[str, float | int | bool | str] = {
            "mode": self.mode,
            "informed": self.informed,
            "rate_hz": self.cfg.control.rate_hz,
            "neighbours_fresh": len(self._neighbour_inputs(now)),
            "neighbours_alive": len(set(self.neighbours) & self.alive),
            "pose_age_ms": pose_age,
            "rejected": self.counters.rejected,
            "stale": self.counters.stale,
            "spoofed": self.counters.spoofed,
            "failovers": self.counters.failovers,
            **{f"envelope_{r}": n for r, n in self.refusals.counts.items()},
            "envelope_neighbour_clipped": self.counters.neighbour_clipped,
            "geofence_stops": self.counters.geofence_stops,
            "stop_reason": self.stop_reason,
            "pose_status": est.status,
            "pose_std_mm": est.std_xy * 1e3 if math.isfinite(est.std_xy) else -1.0,
            "pose_noise_scale": est.noise_scale,
            "pose_rejected_jump": stats.rejected_jump,
            "pose_rejected_gate": stats.rejected_gate,
            "pose_resets": stats.resets,
            "pose_reinits": stats.reinits,
            "safety_min_distance_m": self.min_distance,
            "safety_modified": self.counters.safety_modified,
            "safety_escapes": self.counters.safety_escapes,
            "safety_relaxed": self.counters.safety_relaxed,
            "deadlock_escapes": self.deadlock.escapes,
            "v": self.command[0],
            "w": self.command[1],
            **self.ticker.stats.as_fields(),
            **self.goal.status_fields(),
        }
        trips = getattr(self.driver, "trips", None)
        if isinstance(trips, int):
            fields["watchdog_trips"] = trips
        fields.update(bus_counters(self.bus))
        return fields

    def publish_status(self, now: float) -> None:
        status = Status(
            source=self.robot, role="agent", stamp=wall_time(), fields=self.status_fields(now)
        )
        self.bus.put(self.keys.status(self.robot), encode(status))

    async def run(self, stop: asyncio.Event) -> None:
        self._loop = asyncio.get_running_loop()
        self._started_at = self._now()
        # Inputs are read once a tick, not as each sample arrives: the tick is what uses them,
        # and a wake-up per sample cost more than the reading. Asked before subscribing, so
        # that on Zenoh the subscriptions are polled, with no thread hand-off per sample.
        self._drain_inputs = self.bus.deliver_on_demand()
        k = self.keys
        subs = [
            # Every robot's pose, frame by frame: ours for control, the others' for collision
            # avoidance. Ours also on its own key where the source puts it there (the mocap
            # bridge; the world when frames are thinned): whichever arrives first is used.
            # Only the newest counts: a loop that fell behind skips the stale ones.
            self.bus.subscribe(k.pose(self.robot), self.on_pose, latest=True),
            self.bus.subscribe(k.poses("*"), self.on_frame, latest=True),
            self.bus.subscribe(k.leader_formation, self.on_formation),
            self.bus.watch_liveliness(k.alive("*"), self.on_alive),
        ]
        subs += [
            self.bus.subscribe(k.state(n), self.on_state, latest=True) for n in self.neighbours
        ]
        # Every agent listens to the leader: failover may make any of them informed.
        subs.append(self.bus.subscribe(k.leader_state, self.on_leader, latest=True))
        subs.append(
            self.bus.subscribe(
                k.goal(self.robot),
                lambda key, p: self.goal.offer(k.last_chunk(key), p, self._now(), wall_time_ns()),
            )
        )
        await self.driver.start()
        token = self.bus.declare_token(k.alive(self.robot))
        try:
            await self.ticker.run(self.tick, stop)
        finally:
            # Stop the robot first: nothing below may run before the wheels are told zero.
            await self.driver.stop()
            self.mode = "stopped"
            self.publish_status(self._now())
            token.close()
            for s in subs:
                s.close()
