"""What the live view shows, kept from the bus: one robot's badge and the swarm's geometry.

`SwarmModel` takes raw samples and liveliness changes and gives a JSON-ready snapshot for
the page: the arena, the graph, the formation frame, and per robot its pose (and the pose's
age), target, error, mode, stop reason, battery and whether it is alive. Errors are the
report's J_i against the leader's xi_d and the template where both are known (as the sim's
metrics compute them), else against the agent's own target. Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from observe.channels import KINDS, unpack_map
from swarm.config import SwarmConfig
from swarm.geometry import formation_points
from swarm.protocol import (
    AgentState,
    Formation,
    LeaderState,
    Message,
    Pose,
    PoseFrame,
    ProtocolError,
    Status,
    decode,
)

BATTERY_FIELDS = ("battery_v", "battery_voltage", "voltage", "battery_percent")


@dataclass
class RobotView:
    name: str
    x: float | None = None
    y: float | None = None
    yaw: float | None = None
    pose_stamp: float | None = None
    pose_received: float | None = None
    target: tuple[float, float] | None = None
    mode: str = ""
    informed: bool = False
    alive: bool = False
    stop_reason: str = ""
    battery: dict[str, float] = field(default_factory=dict)


@dataclass
class SwarmModel:
    swarm: str = "default"
    config: SwarmConfig | None = None
    robots: dict[str, RobotView] = field(default_factory=dict)
    alive_others: set[str] = field(default_factory=set)
    leader_xi: tuple[float, float, float, float] | None = None
    leader_rate: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    leader_stamp: float | None = None
    formation_name: str = ""
    offsets: dict[str, tuple[float, float]] = field(default_factory=dict)
    last_sample: float | None = None
    rejected: int = 0

    def __post_init__(self) -> None:
        if self.config is not None:
            self.swarm = self.config.name
            for name in self.config.robot_names:
                self.robots[name] = RobotView(name)

    def robot(self, name: str) -> RobotView:
        view = self.robots.get(name)
        if view is None:
            view = self.robots[name] = RobotView(name)
        return view

    def on_sample(self, key: str, payload: bytes, now: float) -> None:
        self.last_sample = now
        body = unpack_map(payload)
        kind = None if body is None else body.get("type")
        if not isinstance(kind, str) or kind not in KINDS or kind == "truth":
            return
        try:
            message = decode(payload, KINDS[kind])
        except ProtocolError:
            self.rejected += 1
            return
        self._apply(message, now)

    def _apply(self, m: Message, now: float) -> None:
        if isinstance(m, PoseFrame):
            for name, (x, y, yaw) in m.poses.items():
                self._pose(name, x, y, yaw, m.stamp, now)
        elif isinstance(m, Pose):
            if m.valid:
                self._pose(m.robot, m.x, m.y, m.yaw, m.stamp, now)
        elif isinstance(m, AgentState):
            r = self.robot(m.robot)
            r.target = m.target
            r.mode = m.mode
            r.informed = m.informed
        elif isinstance(m, LeaderState):
            self.leader_xi = m.xi
            self.leader_rate = m.xi_rate
            self.leader_stamp = m.stamp
        elif isinstance(m, Formation):
            self.offsets = dict(m.offsets)
            self.formation_name = m.formation
        elif isinstance(m, Status) and m.role in ("agent", "driver"):
            r = self.robot(m.source)
            mode = m.fields.get("mode")
            if isinstance(mode, str) and m.role == "agent":
                r.mode = mode
            reason = m.fields.get("stop_reason")
            if isinstance(reason, str):
                r.stop_reason = reason
            for name in BATTERY_FIELDS:
                value = m.fields.get(name)
                if isinstance(value, int | float) and not isinstance(value, bool):
                    r.battery[name] = float(value)

    def _pose(self, name: str, x: float, y: float, yaw: float, stamp: float, now: float) -> None:
        r = self.robot(name)
        if r.pose_stamp is not None and stamp < r.pose_stamp:
            return  # an older frame arriving late: keep the newest
        r.x, r.y, r.yaw, r.pose_stamp, r.pose_received = x, y, yaw, stamp, now

    def on_alive(self, key: str, alive: bool) -> None:
        name = key.rsplit("/", 1)[-1]
        if name in self.robots:
            self.robots[name].alive = alive
        elif alive:
            self.alive_others.add(name)
        else:
            self.alive_others.discard(name)

    def true_targets(self, now: float) -> dict[str, tuple[float, float]]:
        """Targets from the leader's xi_d carried forward to `now`, and the template."""
        if self.leader_xi is None or self.leader_stamp is None or not self.offsets:
            return {}
        dt = min(max(now - self.leader_stamp, 0.0), 1.0)
        xi = np.array(self.leader_xi) + np.array(self.leader_rate) * dt
        names = [n for n in self.robots if n in self.offsets]
        if not names:
            return {}
        points = formation_points(xi, np.array([self.offsets[n] for n in names]))
        return {n: (float(points[i][0]), float(points[i][1])) for i, n in enumerate(names)}

    def snapshot(self, now: float) -> dict[str, Any]:
        targets = self.true_targets(now)
        robots = []
        for name, r in self.robots.items():
            target = targets.get(name, r.target)
            error = None
            if target is not None and r.x is not None and r.y is not None:
                error = math.hypot(target[0] - r.x, target[1] - r.y)
            robots.append(
                {
                    "name": name,
                    "x": r.x,
                    "y": r.y,
                    "yaw": r.yaw,
                    "pose_stamp": r.pose_stamp,
                    "pose_age_ms": None
                    if r.pose_received is None
                    else round((now - r.pose_received) * 1e3, 1),
                    "target": None if target is None else list(target),
                    "error": error,
                    "mode": r.mode,
                    "informed": r.informed,
                    "alive": r.alive,
                    "stop_reason": r.stop_reason,
                    "battery": r.battery,
                }
            )
        frame = None
        if self.leader_xi is not None:
            x, y, theta, scale = self.leader_xi
            frame = {"x": x, "y": y, "theta": theta, "scale": scale}
        return {
            "t": now,
            "swarm": self.swarm,
            "robots": robots,
            "edges": self.config.edges_by_name() if self.config is not None else [],
            "formation": frame,
            "formation_name": self.formation_name,
            "leader_alive": "leader" in self.alive_others,
            "bus_age_s": None if self.last_sample is None else round(now - self.last_sample, 3),
        }

    def arena(self) -> dict[str, Any] | None:
        if self.config is None or self.config.arena is None:
            return None
        a = self.config.arena
        return {
            "x_min": a.x_min,
            "x_max": a.x_max,
            "y_min": a.y_min,
            "y_max": a.y_max,
            "circles": [{"center": list(c.center), "radius": c.radius_m} for c in a.circles],
            "polygons": [[list(p) for p in poly.points] for poly in a.polygons],
        }
