"""The world process: integrates every robot, publishes noisy poses and the ground truth.

With an `[arena]` in the swarm file, its walls and obstacles are solid (sim/obstacles.py):
a robot that touches one stops there, and the world counts the contacts in its status.

Like the OpenCR firmware, the world applies a command only while it is fresh
(`world.command_timeout_s`): a robot whose agent died coasts to a stop by itself.

Injected motion-capture faults run on a fault clock that starts, like the leader's
trajectory clock, once every robot is alive; its wall-clock origin is in the world's status
(`fault_clock_epoch`), so the run's metrics can place the blackouts on their own time axis.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Mapping
from typing import Protocol

import numpy as np

from sim.faults import PoseFaults, PoseFaultSpec
from sim.obstacles import Bumpers
from sim.plant import Plants
from swarm.bus import Bus
from swarm.config import SwarmConfig
from swarm.protocol import (
    Command,
    Keys,
    ProtocolError,
    Status,
    Truth,
    decode,
    encode,
    pose_frame_messages,
)
from swarm.ticker import Ticker, wall_clock_at

TRUTH_RATE_HZ = 100.0
STATUS_PERIOD_S = 1.0


class PoseOutput(Protocol):
    """Where measured poses go: the bus directly, or a motion-capture emulator."""

    def publish(
        self, frame: int, stamp: float, poses: Mapping[str, tuple[float, float, float]]
    ) -> None: ...

    def close(self) -> None: ...


class DirectPoses:
    """Each frame on `poses/world`, and on every `pose/<robot>` too if `per_robot`."""

    def __init__(self, bus: Bus, keys: Keys, per_robot: bool = False) -> None:
        self.bus = bus
        self.keys = keys
        self.per_robot = per_robot

    def publish(
        self, frame: int, stamp: float, poses: Mapping[str, tuple[float, float, float]]
    ) -> None:
        for key, payload in pose_frame_messages(
            self.keys, "world", frame, stamp, poses, self.per_robot
        ):
            self.bus.put(key, payload)

    def close(self) -> None:
        return None


class World:
    def __init__(
        self,
        bus: Bus,
        config: SwarmConfig,
        starts: Mapping[str, tuple[float, float, float]],
        seed: int = 0,
        output_factory: Callable[[Bus, Keys], PoseOutput] | None = None,
        faults: PoseFaultSpec | None = None,
    ) -> None:
        self.bus = bus
        self.cfg = config
        self.keys = Keys(config.name)
        self.plants = Plants(config.robot_names, starts, config.limits.diff_drive())
        self.rng = np.random.default_rng(seed)
        self.ticker = Ticker(config.world.rate_hz)
        # Without a motion-capture emulator the poses go on the bus directly.
        self.output = (
            output_factory(bus, self.keys)
            if output_factory is not None
            else DirectPoses(bus, self.keys, config.world_puts_per_robot_poses)
        )
        self.frame = 0
        self.faults = PoseFaults(faults, seed) if faults is not None and faults.active else None
        self.bumpers = (
            Bumpers(config.arena, config.limits.robot_radius_m)
            if config.arena is not None
            else None
        )
        self.alive: set[str] = set()
        self.fault_clock_start: float | None = None
        self.fault_clock_epoch: float | None = None
        self.command_at: dict[str, float] = {}
        self.rejected = 0
        self.timeouts = 0
        self._last: float | None = None
        self._next_pose = 0.0
        self._next_truth = 0.0
        self._next_status = 0.0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._drain_inputs: Callable[[], None] = lambda: None

    def on_command(self, key: str, payload: bytes) -> None:
        try:
            msg = decode(payload, Command)
        except ProtocolError:
            self.rejected += 1
            return
        name = self.keys.last_chunk(key)
        if msg.robot != name or name not in self.plants.index:
            self.rejected += 1
            return
        self.plants.command(name, msg.v, msg.w)
        assert self._loop is not None
        self.command_at[name] = self._loop.time()

    def _on_alive(self, key: str, alive: bool) -> None:
        (self.alive.add if alive else self.alive.discard)(self.keys.last_chunk(key))

    def measured(self) -> dict[str, tuple[float, float, float]]:
        w = self.cfg.world
        out = {}
        for i, name in enumerate(self.plants.names):
            x, y, yaw = self.plants.poses[i]
            nx, ny = self.rng.normal(0.0, w.pose_noise_m, 2)
            nyaw = self.rng.normal(0.0, w.pose_noise_rad)
            out[name] = (float(x + nx), float(y + ny), float(np.angle(np.exp(1j * (yaw + nyaw)))))
        return out

    def tick(self, now: float) -> None:
        self._drain_inputs()
        dt = 0.0 if self._last is None else now - self._last
        self._last = now
        for name in self.plants.names:
            at = self.command_at.get(name)
            if at is not None and now - at > self.cfg.world.command_timeout_s:
                self.plants.command(name, 0.0, 0.0)
                del self.command_at[name]
                self.timeouts += 1
        if dt > 0:
            before = self.plants.poses.copy()
            self.plants.step(dt)
            if self.bumpers is not None:
                self.plants.poses[:] = self.bumpers.guard(before, self.plants.poses)
        stamp = wall_clock_at(now)
        if now >= self._next_pose:
            self._next_pose += 1.0 / self.cfg.world.pose_rate_hz
            if self._next_pose < now:
                self._next_pose = now + 1.0 / self.cfg.world.pose_rate_hz
            self.frame += 1
            if self.faults is None:
                self.output.publish(self.frame, stamp, self.measured())
            else:
                if self.fault_clock_start is None and set(self.plants.names) <= self.alive:
                    self.fault_clock_start, self.fault_clock_epoch = now, stamp
                t = -1.0 if self.fault_clock_start is None else now - self.fault_clock_start
                released = self.faults.apply(t, self.frame, stamp, self.measured())
                for frame, at, measured in released:
                    self.output.publish(frame, at, measured)
        if now >= self._next_truth:
            self._next_truth = now + 1.0 / TRUTH_RATE_HZ
            names = self.plants.names
            poses, applied = self.plants.poses, self.plants.applied
            truth = Truth(
                stamp=stamp,
                poses={
                    n: (float(poses[i, 0]), float(poses[i, 1]), float(poses[i, 2]))
                    for i, n in enumerate(names)
                },
                velocities={
                    n: (float(applied[i, 0]), float(applied[i, 1])) for i, n in enumerate(names)
                },
            )
            self.bus.put(self.keys.truth, encode(truth))
        if now >= self._next_status:
            self._next_status = now + STATUS_PERIOD_S
            fields: dict[str, float | int | bool | str] = {
                "frame": self.frame,
                "rejected": self.rejected,
                "command_timeouts": self.timeouts,
                "frames_dropped": 0 if self.faults is None else self.faults.dropped,
                "obstacle_contacts": 0 if self.bumpers is None else self.bumpers.contacts,
                "fault_clock_epoch": self.fault_clock_epoch or 0.0,
                **self.ticker.stats.as_fields(),
            }
            status = Status(source="world", role="world", stamp=stamp, fields=fields)
            self.bus.put(self.keys.status("world"), encode(status))

    async def run(self, stop: asyncio.Event) -> None:
        self._loop = asyncio.get_running_loop()
        # Commands are read once a step, as the plants use them: on a bus that delivers on
        # demand, 16 robots' 800 commands a second then cost no thread hand-off each
        # (swarm.bus). One subscription a robot: a polled one keeps the newest of each of
        # its keys only while its ring has room, and a flood on other keys cannot take that.
        self._drain_inputs = self.bus.deliver_on_demand()
        subs = [
            self.bus.subscribe(self.keys.cmd(name), self.on_command, latest=True)
            for name in self.plants.names
        ]
        watch = self.bus.watch_liveliness(self.keys.alive("*"), self._on_alive)
        token = self.bus.declare_token(self.keys.alive("world"))
        try:
            await self.ticker.run(self.tick, stop)
        finally:
            token.close()
            watch.close()
            for sub in subs:
                sub.close()
            self.output.close()
