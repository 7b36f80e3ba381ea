"""The agent's inputs: each incoming message decoded, checked and stored as it arrives.

A message is refused when it does not decode, is not from the key's owner (spoofed), is
older than one already taken (stale or replayed, by `swarm.freshness` and pose frame
numbers) or is implausible (by the safety envelope, `agent.envelope`); refusals are
counted in `Counters` and the envelope's `Refusals`. What is taken is stored with its loop
time of receipt for the control tick (`agent.runtime`) to read; nothing here commands the
robot. `AgentInputs` is a mixin of `AgentRuntime`, which owns and initialises the state
declared below.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from agent.envelope import Envelope, Refusals
from agent.estimator import PoseFilter
from agent.membership import informed_set
from agent.navigate import FOLLOWING, GoalFollower
from agent.safety import MotionTracker
from swarm.config import SwarmConfig
from swarm.freshness import Freshness
from swarm.protocol import (
    AgentState,
    Formation,
    Keys,
    LeaderState,
    Message,
    Pose,
    PoseFrame,
    ProtocolError,
    decode,
)
from swarm.ticker import bounded_transit, wall_time, wall_time_ns

FRAMES_SEEN_MAX = 256
# Past the safety filter's sensing range, how much further others are still taken from a
# frame: two robots closing at full speed (0.44 m/s) need more than a second to cross it,
# so one that enters the range has been tracked for that long (its velocity known).
FRAME_CUT_MARGIN_M = 0.5
# A configured robot never seen alive this long after start counts as gone (for failover).
MEMBERSHIP_GRACE_S = 5.0
M = TypeVar("M", bound=Message)


@dataclass
class Received:
    message: Message
    at: float  # loop time of receipt


@dataclass(slots=True)
class Sighting:
    """Another robot's pose from a frame, with its loop time of receipt."""

    x: float
    y: float
    yaw: float
    frame: int
    at: float


@dataclass
class Counters:
    rejected: int = 0
    stale: int = 0
    spoofed: int = 0
    failovers: int = 0
    safety_modified: int = 0
    safety_escapes: int = 0
    safety_relaxed: int = 0
    neighbour_clipped: int = 0
    geofence_stops: int = 0


class AgentInputs:
    """The message handlers (run on the loop, one message at a time)."""

    cfg: SwarmConfig
    robot: str
    keys: Keys
    neighbours: list[str]
    informed: bool
    departed: set[str]
    seen: set[str]
    alive: set[str]
    _started_at: float | None
    _loop: asyncio.AbstractEventLoop | None
    counters: Counters
    envelope: Envelope
    refusals: Refusals
    freshness: Freshness
    pose_filter: PoseFilter
    motion: MotionTracker
    pose: Received | None
    others: dict[str, Sighting]
    _frames_seen: dict[tuple[str, str], tuple[int, float]]
    _frame_at: float | None
    leader: Received | None
    states: dict[str, Received]
    offset: np.ndarray | None
    start_frame: tuple[float, float, float, float] | None
    formation_version: int
    formation_epoch: int
    goal: GoalFollower
    _robot_set: frozenset[str] | None = None
    _robot_names: tuple[str, ...] | None = None
    _informed_for: frozenset[str] | None = None  # the robots gone when `informed` was decided

    @property
    def _frame_cut_m(self) -> float:
        """How far from us another robot's pose is still taken from a frame."""
        return self.cfg.safety.sensing_range_m + FRAME_CUT_MARGIN_M

    def _now(self) -> float:
        assert self._loop is not None
        return self._loop.time()

    def _decode(self, key: str, payload: bytes, kind: type[M]) -> M | None:
        try:
            return decode(payload, kind)
        except ProtocolError:
            self.counters.rejected += 1
            return None

    def on_pose(self, key: str, payload: bytes) -> None:
        """Our own pose, on its per-robot key: it feeds the filter."""
        msg = self._decode(key, payload, Pose)
        if msg is None:
            return
        if msg.robot != self.keys.last_chunk(key) or msg.robot != self.robot:
            self.counters.spoofed += 1
            return
        if msg.valid:
            self._take_pose(key, msg)

    def on_frame(self, key: str, payload: bytes) -> None:
        """A whole frame: every other robot for the safety filter, and our own pose too."""
        msg = self._decode(key, payload, PoseFrame)
        if msg is None:
            return
        if msg.source != self.keys.last_chunk(key):
            self.counters.spoofed += 1
            return
        self._frame_at = self._now()
        if self._robot_set is None:
            self._robot_set = frozenset(self.cfg.robot_names)
        names = self._robot_set
        # Only the robots the safety filter could soon see matter (while no goal is being
        # followed, whose planner goes round every robot): the rest cost each agent a
        # Python step per robot per frame, O(swarm) for each, O(swarm^2) for a swarm.
        mine = msg.poses.get(self.robot)
        cut = None if mine is None or self.goal.state in FOLLOWING else self._frame_cut_m
        now = self._frame_at
        # When the frame was taken, for the others' velocities: receipt times bunch up when
        # frames arrive in bursts, and a difference over them would read a robot as faster.
        captured_at = now - bounded_transit(
            msg.stamp, wall_time(), self.cfg.estimator.max_latency_s
        )
        # Runs for every robot of every frame: what the loop reads is looked up once.
        me, frame, others = self.robot, msg.frame, self.others
        mx, my = (0.0, 0.0) if mine is None else (mine[0], mine[1])
        cut2 = math.inf if cut is None else cut * cut
        for who, (x, y, yaw) in msg.poses.items():
            if who not in names:
                self.counters.spoofed += 1
                continue
            if who == me:
                if frame == 0:
                    continue  # unnumbered: not told apart from the per-robot copy, taken instead
                # The frame was validated as a whole: its entries need no second validation.
                pose = Pose.model_construct(
                    robot=who, x=x, y=y, yaw=yaw, stamp=msg.stamp, frame=frame, valid=True
                )
                self._take_pose(key, pose)
                continue
            # Products, not powers: a float power overflows with an exception (|x| > 1e154
            # is a finite float the wire lets through), a product to inf, which is cut.
            dx, dy = x - mx, y - my
            if dx * dx + dy * dy > cut2:
                if others.pop(who, None) is not None:
                    self.motion.forget(who)  # no ghost of it where it left the cut
                continue
            self._take_other(key, who, x, y, yaw, frame, now, captured_at)

    def _replayed(self, key: str, who: str, frame: int, now: float) -> bool:
        """Not newer than the last frame taken from this key, which is still fresh.

        A source that restarted its numbering is followed once that is stale.
        """
        fresh_s = self.cfg.timeouts.pose_s
        seen = self._frames_seen.get((key, who))
        if seen is not None and frame <= seen[0] and now - seen[1] < fresh_s:
            self.counters.stale += 1
            return True
        if len(self._frames_seen) > FRAMES_SEEN_MAX:  # spoofed source names: stay bounded
            self._frames_seen = {k: v for k, v in self._frames_seen.items() if now - v[1] < fresh_s}
        self._frames_seen[(key, who)] = (frame, now)
        return False

    def _take_other(
        self,
        key: str,
        who: str,
        x: float,
        y: float,
        yaw: float,
        frame: int,
        now: float,
        captured_at: float,
    ) -> None:
        """Another robot, for the safety filter: kept cheap, the swarm's every frame comes here."""
        absurd = self.envelope.check_pose(x, y)
        if absurd is not None:
            self.refusals.count(absurd)
            return
        if frame > 0 and self._replayed(key, who, frame, now):
            return
        old = self.others.get(who)
        if old is not None and 0 < frame <= old.frame and now - old.at < self.cfg.timeouts.pose_s:
            return  # this frame came first by another source's key: nothing new
        self.others[who] = Sighting(x, y, yaw, frame, now)
        self.motion.observe(who, x, y, yaw, captured_at)

    def _take_pose(self, key: str, msg: Pose) -> None:
        """Our own pose, from its key or a frame: it feeds the filter."""
        now = self._now()
        absurd = self.envelope.check_pose(msg.x, msg.y)
        if absurd is not None:
            self.refusals.refuse("pose", absurd, now)
            return
        if msg.frame > 0 and self._replayed(key, msg.robot, msg.frame, now):
            return
        old = self.pose
        if (
            old is not None
            and isinstance(old.message, Pose)
            and 0 < msg.frame <= old.message.frame
            and now - old.at < self.cfg.timeouts.pose_s
        ):
            return  # this frame came first by the other key: nothing new
        self.pose = Received(msg, now)
        self.refusals.accept("pose")
        # The pose was taken `latency` ago (source stamp, bounded: clocks may differ).
        latency = bounded_transit(msg.stamp, wall_time(), self.cfg.estimator.max_latency_s)
        self.pose_filter.update(msg.x, msg.y, msg.yaw, now - latency)

    def on_state(self, key: str, payload: bytes) -> None:
        msg = self._decode(key, payload, AgentState)
        if msg is None:
            return
        who = self.keys.last_chunk(key)
        if msg.robot != who or who not in self.neighbours:
            self.counters.spoofed += 1
            return
        if self.freshness.check(who, msg.epoch, msg.seq, self._now(), wall_time_ns()):
            self.counters.stale += 1
            return
        absurd = self.envelope.check_state(msg.xi, msg.xi_rate, msg.xi_accel, neighbour=True)
        if absurd is not None:
            # Counted, never a reason to stop: the other neighbours and the leader carry on.
            self.refusals.count(absurd)
            return
        self.states[who] = Received(msg, self._now())

    def on_leader(self, key: str, payload: bytes) -> None:
        msg = self._decode(key, payload, LeaderState)
        if msg is None:
            return
        if self.freshness.check("leader", msg.epoch, msg.seq, self._now(), wall_time_ns()):
            self.counters.stale += 1
            return
        absurd = self.envelope.check_state(msg.xi, msg.xi_rate, msg.xi_accel)
        if absurd is not None:
            self.refusals.refuse("leader", absurd, self._now())
            return
        self.refusals.accept("leader")
        self.leader = Received(msg, self._now())

    def on_formation(self, key: str, payload: bytes) -> None:
        msg = self._decode(key, payload, Formation)
        if msg is None:
            return
        if (msg.epoch, msg.version) == (self.formation_epoch, self.formation_version):
            return  # the periodic republication of the template we hold
        # A template never goes back: an older version, or one of an older leader session.
        if self.freshness.check(
            "leader formation", msg.epoch, msg.version, self._now(), wall_time_ns()
        ):
            self.counters.stale += 1
            return
        offset = msg.offsets.get(self.robot)
        if offset is None:
            return
        absurd = self.envelope.check_offset(offset)
        if absurd is not None:
            self.refusals.refuse("formation", absurd, self._now())
            return
        self.refusals.accept("formation")
        self.offset = np.array(offset, dtype=np.float64)
        self.start_frame = msg.start
        self.formation_version = msg.version
        self.formation_epoch = msg.epoch

    def on_alive(self, key: str, alive: bool) -> None:
        who = self.keys.last_chunk(key)
        if alive:
            self.alive.add(who)
            self.seen.add(who)
            self.departed.discard(who)
        else:
            self.alive.discard(who)
            self.departed.add(who)
            self.states.pop(who, None)
        self._update_informed()

    def _update_informed(self) -> None:
        if self._robot_names is None:  # the config's property builds a new list every call
            self._robot_names = tuple(self.cfg.robot_names)
        names = self._robot_names
        gone = set(self.departed)
        assert self._started_at is not None
        if self._now() - self._started_at > MEMBERSHIP_GRACE_S:
            gone |= set(names) - self.seen
        gone.discard(self.robot)
        key = frozenset(gone)
        if key == self._informed_for:
            return  # who is gone decides it alone: every liveliness change and status
            # period of a 100-robot swarm recomputing it was O(swarm^2) each, for nothing
        self._informed_for = key
        alive = [n for n in names if n not in gone]
        now_informed = self.robot in informed_set(
            names, self.cfg.adjacency, self.cfg.graph.informed, alive
        )
        if now_informed != self.informed:
            self.informed = now_informed
            self.counters.failovers += 1
