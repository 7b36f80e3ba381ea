"""The sans-IO NatNet session: version from server info, drops, latency, decode errors."""

from __future__ import annotations

from mocap_bridge.natnet import (
    ConnectionInfo,
    ConnectMessage,
    FrameOfData,
    KeepAlive,
    ModelDefinitions,
    NatNetVersion,
    RigidBody,
    RigidBodyDescription,
    ServerInfo,
    decode_packet,
    encode_packet,
)
from mocap_bridge.session import (
    DecodeFailed,
    FrameDropped,
    FrameReceived,
    ModelDefinitionsReceived,
    NatNetSession,
    OtherMessage,
    ServerInfoReceived,
)
from mocap_bridge.stats import Order

V41 = NatNetVersion(4, 1)
INFO_41 = ServerInfo(
    "Motive", (3, 1, 0, 0), (4, 1, 0, 0), ConnectionInfo(1_000_000, 1511, True, "239.255.42.99")
)


def frame(n: int, mid: int = 1000, transmit: int = 3500) -> FrameOfData:
    return FrameOfData(
        n,
        rigid_bodies=(RigidBody(1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), 0.0, 1),),
        timestamp=1.0,
        stamp_camera_mid_exposure=mid,
        stamp_data_received=mid,
        stamp_transmit=transmit,
        params=0,
    )


def test_frames_wait_for_the_version_then_follow_the_server_info() -> None:
    s = NatNetSession()
    packet = encode_packet(frame(1), V41)
    assert s.receive(packet, 0.0) == FrameDropped(None, "version unknown")
    assert s.stats.awaiting_version == 1
    event = s.receive(encode_packet(INFO_41, V41), 0.0)
    assert isinstance(event, ServerInfoReceived) and event.version_changed
    assert s.version == V41 and s.clock_frequency == 1_000_000
    got = s.receive(packet, 5.0)
    assert isinstance(got, FrameReceived)
    assert got.frame == frame(1) and got.received_at == 5.0 and got.order is Order.FIRST
    assert got.server_latency_s is not None
    assert abs(got.server_latency_s - 0.0025) < 1e-12  # (3500 - 1000) ticks at 1 MHz
    assert s.stats.latency_s.percentile(50) == got.server_latency_s


def test_forced_version_wins_over_the_server() -> None:
    s = NatNetSession(NatNetVersion(3, 0))
    s.receive(encode_packet(INFO_41, V41), 0.0)
    assert s.version == NatNetVersion(3, 0)
    assert isinstance(s.receive(encode_packet(frame(7), NatNetVersion(3, 0)), 0.0), FrameReceived)


def test_duplicates_and_late_frames_are_dropped_gaps_counted() -> None:
    s = NatNetSession(V41, clock_frequency=1_000_000)
    for n in (1, 2, 5):
        assert isinstance(s.receive(encode_packet(frame(n), V41), 0.0), FrameReceived)
    assert s.receive(encode_packet(frame(5), V41), 0.0) == FrameDropped(5, "duplicate")
    assert s.receive(encode_packet(frame(4), V41), 0.0) == FrameDropped(4, "late")
    assert (s.stats.sequence.gaps, s.stats.sequence.lost) == (1, 2)
    assert s.stats.frames.count == 3


def test_garbage_is_counted_and_dropped() -> None:
    s = NatNetSession(V41)
    for junk in (b"", b"\x07", b"\x07\x00\x10\x00abc", b"\xff\xff\x00\x00"):
        assert isinstance(s.receive(junk, 0.0), DecodeFailed)
    assert s.stats.decode_errors == 4 and s.stats.datagrams == 4
    assert "unknown message id 65535" in s.stats.last_error


def test_insane_latency_is_ignored() -> None:
    s = NatNetSession(V41, clock_frequency=1_000_000)
    event = s.receive(encode_packet(frame(1, mid=10**12, transmit=5), V41), 0.0)
    assert isinstance(event, FrameReceived) and event.server_latency_s is None
    assert not s.stats.latency_s.samples


def test_model_definitions_and_other_messages() -> None:
    s = NatNetSession(V41)
    defs = ModelDefinitions((RigidBodyDescription("tb3_1", 1, -1, (0.0, 0.0, 0.0), None, ()),))
    event = s.receive(encode_packet(defs, V41), 0.0)
    assert isinstance(event, ModelDefinitionsReceived) and s.model_definitions == defs
    assert s.receive(encode_packet(KeepAlive(), V41), 0.0) == OtherMessage(KeepAlive())


def test_requests_the_session_sends() -> None:
    s = NatNetSession(NatNetVersion(4, 1))
    connect = decode_packet(s.connect_request(), V41)
    assert isinstance(connect, ConnectMessage)
    assert connect.app_name == "swarm-mocap" and connect.natnet_version == (4, 1, 0, 0)
    assert decode_packet(NatNetSession().connect_request(), V41) == ConnectMessage(
        "swarm-mocap", (0, 1, 0, 0), (0, 0, 0, 0)
    )
    assert s.keepalive() == b"\x0a\x00\x00\x00"
    assert s.model_definitions_request() == b"\x04\x00\x00\x00"


def test_a_server_info_on_the_data_port_does_not_change_the_rules() -> None:
    s = NatNetSession()
    stray = encode_packet(INFO_41, V41)
    assert isinstance(s.receive(stray, 0.0, control=False), OtherMessage)
    assert s.version is None and s.server_info is None
    odd = ServerInfo("x", (1, 0, 0, 0), (9, 1, 0, 0))
    assert isinstance(s.receive(encode_packet(odd, V41), 0.0), DecodeFailed)
    assert s.version is None and "NatNet 9.1: not supported" in s.stats.last_error
    assert isinstance(s.receive(stray, 0.0, control=True), ServerInfoReceived)
    assert s.version == V41
