"""The bridge's logic on a MemoryBus: id mapping, tracking-valid filter, stamps, status."""

from __future__ import annotations

import asyncio
import math
import random

import pytest

from mocap_bridge.axes import UpAxis, natnet_pose
from mocap_bridge.bridge import BridgeSettings, MocapBridge, bodies_from_config
from mocap_bridge.natnet import (
    ConnectionInfo,
    FrameOfData,
    NatNetVersion,
    RigidBody,
    ServerInfo,
    encode_packet,
)
from mocap_bridge.session import FrameReceived, NatNetSession
from mocap_bridge.stats import Order
from swarm.bus import MemoryBus
from swarm.config import default_config, parse_config
from swarm.protocol import Keys, Pose, PoseFrame, Status, decode

V3 = NatNetVersion(3, 0)
KEYS = Keys("default")


def body(rb_id: int, x: float, y: float, yaw: float, valid: bool = True) -> RigidBody:
    position, q = natnet_pose(x, y, yaw, 0.1, UpAxis.Y)
    return RigidBody(rb_id, position, q, 0.0001, 1 if valid else 0)


def collect(bus: MemoryBus) -> list[Pose]:
    got: list[Pose] = []
    bus.subscribe(KEYS.pose("*"), lambda key, payload: got.append(decode(payload, Pose)))
    return got


def event(
    frame: FrameOfData, received_at: float = 100.0, latency: float | None = None
) -> FrameReceived:
    return FrameReceived(frame, received_at, Order.NEXT, latency)


def test_bodies_from_the_swarm_file() -> None:
    cfg = parse_config(default_config(3))
    assert bodies_from_config(cfg) == {1: "tb3_1", 2: "tb3_2", 3: "tb3_3"}
    data = default_config(2)
    data["robots"][1]["rigid_body_id"] = 1
    with pytest.raises(ValueError, match="rigid_body_id 1 is given to both"):
        bodies_from_config(parse_config(data))


def test_maps_ids_filters_untracked_and_unknown_and_stamps_source_time() -> None:
    async def run() -> None:
        bus = MemoryBus()
        got = collect(bus)
        bridge = MocapBridge(bus, KEYS, {1: "tb3_1", 2: "tb3_2"}, clock=lambda: 100.0015)
        frame = FrameOfData(
            42,
            rigid_bodies=(
                body(1, 0.5, -1.25, 2.0),
                body(2, 1.0, 1.0, 0.0, valid=False),
                body(9, 0.0, 0.0, 0.0),
            ),
        )
        assert bridge.publish_frame(event(frame, 100.0, 0.004)) == 1
        await asyncio.sleep(0)
        (pose,) = got
        assert pose.robot == "tb3_1" and pose.frame == 42 and pose.valid
        assert (pose.x, pose.y, pose.yaw) == pytest.approx((0.5, -1.25, 2.0))
        assert pose.stamp == pytest.approx(99.996)  # arrival minus Motive's latency
        assert (bridge.published, bridge.untracked, bridge.unmapped) == (1, 1, 1)
        assert bridge.unmapped_ids == {9}
        fields = bridge.status(101.0, NatNetSession()).fields
        assert fields["processing_p50_ms"] == pytest.approx(1.5)  # arrival to last put
        assert fields["unmapped_ids"] == "9" and fields["natnet_version"] == "unknown"

    asyncio.run(run())


def test_the_whole_frame_goes_out_first_on_one_key() -> None:
    async def run() -> None:
        bus = MemoryBus()
        order: list[str] = []
        frames: list[PoseFrame] = []

        def on_frame(key: str, payload: bytes) -> None:
            order.append(key)
            frames.append(decode(payload, PoseFrame))

        bus.subscribe(KEYS.poses("*"), on_frame)
        bus.subscribe(KEYS.pose("*"), lambda key, payload: order.append(key))
        bridge = MocapBridge(bus, KEYS, {1: "tb3_1", 2: "tb3_2", 3: "tb3_3"})
        frame = FrameOfData(
            42,
            rigid_bodies=(
                body(1, 0.5, -1.25, 2.0),
                body(2, 1.0, 1.0, 0.0, valid=False),
                body(3, -0.5, 0.25, -1.0),
            ),
        )
        assert bridge.publish_frame(event(frame)) == 2
        await asyncio.sleep(0)
        assert order == [KEYS.poses("mocap"), KEYS.pose("tb3_1"), KEYS.pose("tb3_3")]
        (together,) = frames
        assert (together.source, together.frame) == ("mocap", 42)
        assert set(together.poses) == {"tb3_1", "tb3_3"}  # the untracked body is left out
        assert together.poses["tb3_3"] == pytest.approx((-0.5, 0.25, -1.0))
        # A frame with nothing to publish sends no empty frame either.
        assert bridge.publish_frame(event(FrameOfData(43, rigid_bodies=()))) == 0
        await asyncio.sleep(0)
        assert len(frames) == 1

    asyncio.run(run())


def test_z_up_setting() -> None:
    async def run() -> None:
        bus = MemoryBus()
        got = collect(bus)
        bridge = MocapBridge(bus, KEYS, {1: "tb3_1"}, BridgeSettings(up_axis=UpAxis.Z))
        position, q = natnet_pose(0.3, 0.7, -1.0, 0.1, UpAxis.Z)
        bridge.publish_frame(event(FrameOfData(1, rigid_bodies=(RigidBody(1, position, q),))))
        await asyncio.sleep(0)
        assert (got[0].x, got[0].y, got[0].yaw) == pytest.approx((0.3, 0.7, -1.0))
        assert got[0].stamp == 100.0  # no latency known: the arrival time

    asyncio.run(run())


def test_non_finite_or_non_unit_poses_are_refused() -> None:
    async def run() -> None:
        bus = MemoryBus()
        got = collect(bus)
        bridge = MocapBridge(bus, KEYS, {1: "tb3_1"})
        bad = (
            RigidBody(1, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
            RigidBody(1, (0.0, math.inf, 0.0), (0.0, 0.0, 0.0, 1.0)),
            RigidBody(1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)),
            RigidBody(1, (0.0, 0.0, 0.0), (0.0, 3.0, 0.0, 1.0)),
            RigidBody(1, (0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0)),
        )
        assert bridge.publish_frame(event(FrameOfData(3, rigid_bodies=bad))) == 0
        assert bridge.publish_frame(event(FrameOfData(-5, rigid_bodies=bad[:1]))) == 0
        await asyncio.sleep(0)
        assert got == [] and bridge.invalid == 6

    asyncio.run(run())


def test_garbage_interleaved_with_good_frames_only_good_poses_come_out() -> None:
    async def run() -> None:
        bus = MemoryBus()
        got = collect(bus)
        cfg = parse_config(default_config(2))
        bridge = MocapBridge.from_config(bus, cfg)
        session = NatNetSession()
        info = ServerInfo(
            "Motive", (2, 1, 0, 0), (3, 0, 0, 0), ConnectionInfo(1000, 1511, False, "239.255.42.99")
        )
        bridge.handle(session.receive(encode_packet(info, V3), 0.0))
        rng = random.Random(4)
        good = 0
        for n in range(1, 301):
            frame = FrameOfData(
                n,
                rigid_bodies=(body(1, 0.01 * n, 0.0, 0.1), body(2, 0.0, 0.02 * n, -0.1)),
                timestamp=n / 120,
                stamp_camera_mid_exposure=n * 10,
                stamp_data_received=n * 10,
                stamp_transmit=n * 10 + 2,
                params=0,
            )
            packet = encode_packet(frame, V3)
            bridge.handle(session.receive(packet, float(n)))
            good += 1
            for _ in range(3):  # garbage: random bytes, truncations, a corrupted copy
                junk = rng.choice(
                    [
                        rng.randbytes(rng.randint(0, 80)),
                        packet[: rng.randrange(len(packet))],
                        packet[:40] + rng.randbytes(len(packet) - 40),
                    ]
                )
                bridge.handle(session.receive(junk, float(n)))
        await asyncio.sleep(0)
        frames = sorted({p.frame for p in got if p.robot == "tb3_1"})
        assert frames == list(range(1, good + 1))
        assert all(
            p.x == pytest.approx(0.01 * p.frame, abs=1e-6) for p in got if p.robot == "tb3_1"
        )
        assert session.stats.decode_errors > 0
        status = bridge.status(500.0, session)
        assert isinstance(status, Status) and status.role == "mocap"
        f = status.fields
        assert f["natnet_version"] == "3.0" and f["published"] == 2 * good
        assert f["decode_errors"] == session.stats.decode_errors
        assert f["latency_p50_ms"] == pytest.approx(2.0)  # 2 ticks at 1 kHz
        assert f["gaps"] == 0 and f["frames"] == good

    asyncio.run(run())
