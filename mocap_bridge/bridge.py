"""The mocap bridge: NatNet frames in, `Pose` messages on the swarm's bus out.

`MocapBridge` is the logic, driven by the session's events and free of sockets (its unit
tests run it on a `MemoryBus`): it maps rigid-body ids to robot names from the swarm file,
skips bodies whose tracking-valid bit is off, bodies it does not know, and bodies whose pose
is not finite or whose quaternion is far from unit length (counting each), turns the rest
into floor poses with the configured up axis, and publishes them: the whole frame on
`keys.poses(source)` first, then each robot on `keys.pose(robot)`.

A pose's `stamp` is the source time: the frame's arrival (wall clock) minus Motive's own
latency from the 3.0+ tick stamps (camera mid-exposure to transmit), i.e. an estimate of when
the cameras saw it; the network's sub-millisecond share is not removed. Before 3.0 the stream
has no such stamps and the arrival time is used.

`run_bridge` is the thin shell: bus, NatNet client, liveliness token, periodic status.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from mocap_bridge.axes import UpAxis, floor_pose, quaternion_norm
from mocap_bridge.client import ClientSettings, NatNetClient
from mocap_bridge.session import Event, FrameReceived, NatNetSession
from mocap_bridge.stats import Window
from swarm.bus import Bus, BusProfile, open_bus
from swarm.config import SwarmConfig
from swarm.protocol import Keys, Status, encode, pose_frame_messages

log = logging.getLogger(__name__)


class BridgeError(RuntimeError):
    """The bridge cannot start: the message says what to check."""


@dataclass(frozen=True)
class BridgeSettings:
    source: str = "mocap"  # the status and liveliness name, and the frame key poses/<source>
    up_axis: UpAxis = UpAxis.Y
    status_period_s: float = 1.0
    quaternion_tolerance: float = 0.1  # accept 1 - tol <= |q| <= 1 + tol


def bodies_from_config(cfg: SwarmConfig) -> dict[int, str]:
    """rigid_body_id -> robot name, for the robots that have an id."""
    bodies: dict[int, str] = {}
    for robot in cfg.robots:
        if robot.rigid_body_id is None:
            continue
        other = bodies.get(robot.rigid_body_id)
        if other is not None:
            raise ValueError(
                f"rigid_body_id {robot.rigid_body_id} is given to both {other!r} and "
                f"{robot.name!r}: each robot needs its own Motive rigid body"
            )
        bodies[robot.rigid_body_id] = robot.name
    return bodies


class MocapBridge:
    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        bodies: Mapping[int, str],
        settings: BridgeSettings | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.bus = bus
        self.clock = clock
        self.keys = keys
        self.bodies = dict(bodies)
        self.settings = settings or BridgeSettings()
        self.published = 0
        self.untracked = 0
        self.unmapped = 0
        self.invalid = 0
        self.unmapped_ids: set[int] = set()
        self.processing_s = Window()  # datagram arrival to the frame's last put

    @classmethod
    def from_config(
        cls, bus: Bus, cfg: SwarmConfig, settings: BridgeSettings | None = None
    ) -> MocapBridge:
        return cls(bus, Keys(cfg.name), bodies_from_config(cfg), settings)

    def handle(self, event: Event) -> None:
        if isinstance(event, FrameReceived):
            self.publish_frame(event)

    def publish_frame(self, event: FrameReceived) -> int:
        """Publish the poses of one frame's known, tracked bodies; return how many."""
        frame = event.frame
        if frame.frame_number < 0:
            self.invalid += len(frame.rigid_bodies)
            return 0
        stamp = event.received_at - (event.server_latency_s or 0.0)
        tol = self.settings.quaternion_tolerance
        up = self.settings.up_axis
        poses: dict[str, tuple[float, float, float]] = {}
        for rb in frame.rigid_bodies:
            name = self.bodies.get(rb.id)
            if name is None:
                self.unmapped += 1
                if len(self.unmapped_ids) < 64:
                    self.unmapped_ids.add(rb.id)
                continue
            if not rb.tracking_valid:
                self.untracked += 1
                continue
            norm = quaternion_norm(rb.orientation)
            if not (all(math.isfinite(c) for c in rb.position) and abs(norm - 1.0) <= tol):
                self.invalid += 1
                continue
            p = floor_pose(rb.position, rb.orientation, up)
            poses[name] = (p.x, p.y, p.yaw)
        sent = len(poses)
        source = self.settings.source
        for key, payload in pose_frame_messages(
            self.keys, source, frame.frame_number, stamp, poses
        ):
            self.bus.put(key, payload)
        self.published += sent
        if sent:
            self.processing_s.add(self.clock() - event.received_at)
        return sent

    def status(
        self,
        now: float,
        session: NatNetSession,
        foreign: dict[str, int] | None = None,
        foreign_total: int = 0,
    ) -> Status:
        """The bridge's health; `foreign`: datagrams ignored because not from the server."""
        fields: dict[str, float | int | str | bool] = dict(session.stats.fields(now))
        if foreign is not None:
            fields["foreign_datagrams"] = foreign_total
            if foreign:
                fields["foreign_senders"] = ",".join(
                    f"{who}={n}" for who, n in sorted(foreign.items())
                )[:200]
        version = session.version
        fields.update(
            natnet_version=str(version) if version is not None else "unknown",
            server=session.server_info.app_name[:64] if session.server_info else "",
            published=self.published,
            untracked=self.untracked,
            unmapped=self.unmapped,
            invalid=self.invalid,
            up_axis=self.settings.up_axis.value,
        )
        p50, p99 = self.processing_s.percentile(50), self.processing_s.percentile(99)
        if p50 is not None and p99 is not None:
            fields["processing_p50_ms"] = round(p50 * 1000.0, 3)
            fields["processing_p99_ms"] = round(p99 * 1000.0, 3)
        if self.unmapped_ids:
            fields["unmapped_ids"] = ",".join(str(i) for i in sorted(self.unmapped_ids))[:200]
        return Status(source=self.settings.source, role="mocap", stamp=now, fields=fields)


async def run_bridge(
    cfg: SwarmConfig,
    profile: BusProfile,
    client_settings: ClientSettings,
    settings: BridgeSettings | None = None,
    stop: asyncio.Event | None = None,
) -> None:
    """Run the bridge until `stop` is set (or forever)."""
    settings = settings or BridgeSettings()
    stop = stop or asyncio.Event()
    keys = Keys(cfg.name)
    try:
        # One put per robot per frame: unbatched (express) puts cost a write each.
        bus = await open_bus(dataclasses.replace(profile, express=False))
    except Exception as exc:  # zenoh raises its own error types, which only swarm.bus knows
        raise BridgeError(f"cannot join the bus: {exc}") from None
    try:
        bridge = MocapBridge.from_config(bus, cfg, settings)
        if not bridge.bodies:
            log.warning("no robot in %s has a rigid_body_id: nothing will be published", cfg.name)
        client = NatNetClient(client_settings, bridge.handle)
        await client.start()
        token = bus.declare_token(keys.alive(settings.source))
        try:
            while not stop.is_set():
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), settings.status_period_s)
                status = bridge.status(
                    time.time(), client.session, client.foreign, client.foreign_total
                )
                bus.put(keys.status(settings.source), encode(status))
        finally:
            token.close()
            await client.close()
    finally:
        await bus.close()
