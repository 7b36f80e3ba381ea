"""What `swarm sim` and `swarm record` collect from the bus for the run folder.

`Recorder` holds liveliness, ground truth, the leader's reference, the template's offsets,
the commands and every process's latest status. Samples are kept only while `recording`
is set; malformed messages are counted in `rejected` and dropped.
"""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np

from sim.metrics import LeaderSample
from swarm.bus import Bus
from swarm.geometry import formation_points
from swarm.protocol import (
    Command,
    Formation,
    Keys,
    LeaderState,
    ProtocolError,
    Status,
    Truth,
    decode,
)


class Recorder:
    """Everything the run folder needs, collected from the bus by this process."""

    def __init__(self, keys: Keys, robots: list[str]) -> None:
        self.keys = keys
        self.robots = robots
        self.alive: set[str] = set()
        self.truth: list[
            tuple[float, dict[str, tuple[float, ...]], dict[str, tuple[float, ...]]]
        ] = []
        self.leader: list[LeaderSample] = []
        self.offsets: dict[str, tuple[float, float]] = {}
        self.commands: dict[str, list[tuple[float, float, float]]] = {r: [] for r in robots}
        self.status: dict[str, dict[str, Any]] = {}
        self.rejected = 0
        self.recording = False
        self.formation_name: str | None = None
        self.latest_truth: Truth | None = None

    def attach(self, bus: Bus) -> None:
        """Subscribe to everything the run folder needs."""
        keys = self.keys
        bus.watch_liveliness(keys.alive("*"), self.on_alive)
        bus.subscribe(keys.truth, self.on_truth)
        bus.subscribe(keys.leader_state, self.on_leader)
        bus.subscribe(keys.leader_formation, self.on_formation)
        bus.subscribe(keys.cmd("*"), self.on_cmd)
        bus.subscribe(keys.status("*"), self.on_status)

    def on_alive(self, key: str, alive: bool) -> None:
        who = self.keys.last_chunk(key)
        (self.alive.add if alive else self.alive.discard)(who)

    def on_truth(self, key: str, payload: bytes) -> None:
        try:
            m = decode(payload, Truth)
        except ProtocolError:
            self.rejected += 1
            return
        if self.recording:
            self.truth.append((m.stamp, dict(m.poses), dict(m.velocities)))
        self.latest_truth = m

    def on_leader(self, key: str, payload: bytes) -> None:
        try:
            m = decode(payload, LeaderState)
        except ProtocolError:
            self.rejected += 1
            return
        self.leader.append(LeaderSample(m.stamp, m.xi, m.xi_rate, m.xi_accel))

    def on_formation(self, key: str, payload: bytes) -> None:
        with contextlib.suppress(ProtocolError):
            formation = decode(payload, Formation)
            self.offsets = dict(formation.offsets)
            self.formation_name = formation.formation

    def on_cmd(self, key: str, payload: bytes) -> None:
        try:
            m = decode(payload, Command)
        except ProtocolError:
            self.rejected += 1
            return
        if m.robot in self.commands and self.recording:
            self.commands[m.robot].append((m.stamp, m.v, m.w))

    def on_status(self, key: str, payload: bytes) -> None:
        with contextlib.suppress(ProtocolError):
            m = decode(payload, Status)
            self.status[m.source] = dict(m.fields)

    def live_errors(self) -> dict[str, float]:
        """Each robot's distance to its target now, from the latest truth and leader state."""
        truth = self.latest_truth
        if truth is None or not self.leader or not self.offsets:
            return {}
        s = self.leader[-1]
        dt = truth.stamp - s.stamp
        xi = np.array(s.xi) + np.array(s.xi_rate) * dt
        off = np.array([self.offsets.get(r, (0.0, 0.0)) for r in self.robots])
        tg = formation_points(xi, off)
        return {
            r: float(np.hypot(*(tg[i] - np.array(truth.poses[r][:2]))))
            for i, r in enumerate(self.robots)
            if r in truth.poses
        }
