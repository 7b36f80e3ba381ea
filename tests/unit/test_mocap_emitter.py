"""The sim's NatNet emitter and the bridge's default mapping invert each other (no sockets)."""

from __future__ import annotations

import asyncio
import math

import pytest

from mocap_bridge.bridge import MocapBridge
from mocap_bridge.natnet import (
    ConnectMessage,
    ModelDefinitions,
    NatNetVersion,
    RequestModelDefinitions,
    ServerInfo,
    decode_packet,
    encode_packet,
)
from mocap_bridge.session import NatNetSession
from sim.natnet_mocap import NatNetEmitter, NatNetPoseOutput
from swarm.bus import MemoryBus
from swarm.config import default_config, parse_config
from swarm.protocol import Keys, Pose, decode

VERSIONS = ["2.5", "2.6", "2.7", "2.9", "2.11", "3.0", "3.1", "4.0", "4.1", "4.2"]
WORLD = {"tb3_1": (1.25, -0.5, 3.0), "tb3_2": (-2.0, 0.75, -math.pi / 2), "tb3_3": (0.0, 0.0, 0.0)}


@pytest.mark.parametrize("version", VERSIONS)
def test_world_poses_come_back_out_of_the_bridge(version: str) -> None:
    async def run() -> list[Pose]:
        cfg = parse_config(default_config(3))
        stamp = 1_700_000_000.5
        now = [stamp - 10.0]  # the emitter's clock: started 10 s before the poses
        emitter = NatNetEmitter(version, clock=lambda: now[0])
        v = emitter.version
        bus = MemoryBus()
        got: list[Pose] = []
        bus.subscribe(Keys().pose("*"), lambda k, p: got.append(decode(p, Pose)))
        session = NatNetSession()
        bridge = MocapBridge.from_config(bus, cfg)
        # The bridge learns the version the way it does from Motive: from the server info.
        reply = emitter.answer(session.connect_request())
        assert reply is not None
        bridge.handle(session.receive(reply, 0.0))
        assert session.version == v
        ids = {r.name: r.rigid_body_id for r in cfg.robots}
        now[0] = stamp + 0.002  # sent 2 ms after the exposure
        packet = encode_packet(emitter.frame(17, stamp, {ids[n]: p for n, p in WORLD.items()}), v)
        bridge.handle(session.receive(packet, stamp + 0.0023))  # 0.3 ms on the wire
        await asyncio.sleep(0)
        return got

    got = asyncio.run(run())
    assert {p.robot for p in got} == set(WORLD)
    for p in got:
        x, y, yaw = WORLD[p.robot]
        assert (p.x, p.y) == pytest.approx((x, y), abs=1e-6)
        assert math.remainder(p.yaw - yaw, 2 * math.pi) == pytest.approx(0, abs=1e-6)
        assert p.frame == 17
        if NatNetVersion.parse(version) >= NatNetVersion(3, 0):
            # Motive's share (exposure to transmit) is taken out, the wire's is not.
            assert p.stamp == pytest.approx(1_700_000_000.5003, abs=1e-6)
        else:
            assert p.stamp == pytest.approx(1_700_000_000.5023, abs=1e-6)


def test_emitter_answers_like_motive() -> None:
    emitter = NatNetEmitter("4.2", ("127.0.0.1", 4000), bodies={3: "tb3_3", 1: "tb3_1"})
    v = NatNetVersion(4, 2)
    info = decode_packet(emitter.answer(encode_packet(ConnectMessage("x"), v)) or b"", v)
    assert isinstance(info, ServerInfo) and info.version == v
    assert info.connection is not None and info.connection.data_port == 4000
    assert info.connection.clock_frequency == emitter.clock_frequency
    defs = decode_packet(emitter.answer(encode_packet(RequestModelDefinitions(), v)) or b"", v)
    assert isinstance(defs, ModelDefinitions)
    assert defs.rigid_body_names() == {1: "tb3_1", 3: "tb3_3"}
    old = NatNetEmitter("2.9")
    info = decode_packet(old.answer(encode_packet(ConnectMessage("x"), v)) or b"", v)
    assert isinstance(info, ServerInfo) and info.connection is None  # as a 2.x Motive sends


def test_untracked_bodies_have_the_valid_bit_off() -> None:
    frame = NatNetEmitter("3.0").frame(1, 10.0, {1: (0, 0, 0), 2: (1, 1, 1)}, untracked={2})
    assert [rb.tracking_valid for rb in frame.rigid_bodies] == [True, False]


def test_pose_output_needs_a_rigid_body_per_robot() -> None:
    data = default_config(2)
    data["robots"][1]["rigid_body_id"] = None
    with pytest.raises(ValueError, match="tb3_2"):
        NatNetPoseOutput(parse_config(data), NatNetEmitter("3.0"))
    out = NatNetPoseOutput(parse_config(default_config(2)), NatNetEmitter("3.0"))
    assert out.ids == {"tb3_1": 1, "tb3_2": 2}
    assert out.emitter.bodies == {1: "tb3_1", 2: "tb3_2"}
