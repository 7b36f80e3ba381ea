"""Codec rules that the fixtures do not reach: 4.1 sizes, optional fields, errors."""

from __future__ import annotations

import struct

import pytest

from mocap_bridge.natnet import (
    MAX_PAYLOAD,
    ConnectMessage,
    EchoRequest,
    EchoResponse,
    FrameOfData,
    KeepAlive,
    MarkerSetDescription,
    Message,
    ModelDefinitions,
    NatNetDecodeError,
    NatNetEncodeError,
    NatNetVersion,
    Request,
    RequestModelDefinitions,
    Response,
    RigidBody,
    RigidBodyDescription,
    Rules,
    ServerInfo,
    UnknownDataset,
    UnrecognizedRequest,
    decode_packet,
    encode_packet,
)

V30, V41, V42 = NatNetVersion(3, 0), NatNetVersion(4, 1), NatNetVersion(4, 2)
RB = RigidBody(1, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), 0.5, 1)


def test_version_parsing_and_order() -> None:
    assert NatNetVersion.parse("2.11") == NatNetVersion(2, 11)
    assert NatNetVersion.parse(" 4.1.0.0 ") == NatNetVersion(4, 1)
    assert NatNetVersion(2, 9) < NatNetVersion(2, 11) < NatNetVersion(3, 0) < V41
    assert str(V41) == "4.1"
    for bad in ("4", "v3.0", "3.0.0.0.0", "", "300.1", "3,0"):
        with pytest.raises(ValueError):
            NatNetVersion.parse(bad)


def test_rules_by_version() -> None:
    r25, r26, r30, r41 = (Rules.of(NatNetVersion.parse(v)) for v in ("2.5", "2.6", "3.0", "4.1"))
    assert not r25.params and r26.params and r25.rigid_body_markers and not r30.rigid_body_markers
    assert r25.latency and not r30.latency and r30.hires_stamps
    assert not r30.section_sizes and r41.section_sizes and r41.assets
    with pytest.raises(NatNetDecodeError, match="not supported"):
        decode_packet(encode_packet(FrameOfData(1), V30), NatNetVersion(1, 5))


def test_header_must_match_the_datagram() -> None:
    good = encode_packet(KeepAlive(), V30)
    assert decode_packet(good, V30) == KeepAlive()
    with pytest.raises(NatNetDecodeError, match="4-byte header"):
        decode_packet(b"\x0a\x00", V30)
    with pytest.raises(NatNetDecodeError, match="header says 5"):
        decode_packet(b"\x0a\x00\x05\x00", V30)
    with pytest.raises(NatNetDecodeError, match="unknown message id 77"):
        decode_packet(b"\x4d\x00\x00\x00", V30)
    # OptiTrack's samples append a NUL to empty requests.
    assert decode_packet(b"\x0a\x00\x01\x00\x00", V30) == KeepAlive()
    with pytest.raises(NatNetDecodeError, match="unexpected bytes"):
        decode_packet(b"\x0a\x00\x02\x00\x00\x00", V30)


def test_frame_bytes_after_the_end_tag_are_an_error() -> None:
    packet = encode_packet(FrameOfData(5, rigid_bodies=(RB,)), V30)
    body = packet[4:] + b"\x00"
    with pytest.raises(NatNetDecodeError, match="unexpected bytes"):
        decode_packet(struct.pack("<HH", 7, len(body)) + body, V30)


def test_41_section_byte_counts_are_checked() -> None:
    packet = bytearray(encode_packet(FrameOfData(5, rigid_bodies=(RB,)), V41))
    # Layout: header, frame number, markersets (count, size), legacy (count, size), rigid
    # bodies (count, size = 38 per body).
    offset = 4 + 4 + 8 + 8
    assert struct.unpack_from("<ii", packet, offset) == (1, 38)
    decode_packet(bytes(packet), V41)
    struct.pack_into("<i", packet, offset + 4, 40)
    with pytest.raises(NatNetDecodeError, match="rigid bodies declares 40 bytes"):
        decode_packet(bytes(packet), V41)
    struct.pack_into("<i", packet, offset + 4, 10_000)
    with pytest.raises(NatNetDecodeError, match="byte count 10000"):
        decode_packet(bytes(packet), V41)


def test_41_precision_timestamp_is_optional_on_the_wire() -> None:
    with_it = FrameOfData(9, rigid_bodies=(RB,), precision_timestamp=(1_700_000_000, 2**31))
    without = FrameOfData(9, rigid_bodies=(RB,))
    a, b = encode_packet(with_it, V41), encode_packet(without, V41)
    assert len(a) == len(b) + 8
    assert decode_packet(a, V41).precision_timestamp == (1_700_000_000, 2**31)  # type: ignore[union-attr]
    assert decode_packet(b, V41).precision_timestamp is None  # type: ignore[union-attr]
    # Before 4.1 the field does not exist: it is left out.
    assert decode_packet(encode_packet(with_it, V30), V30).precision_timestamp is None  # type: ignore[union-attr]


def test_42_rotation_offset_in_model_definitions() -> None:
    rb = RigidBodyDescription("tb3_1", 1, -1, (0.0, 0.5, 0.0), (0.0, 0.5, 0.0, 0.75), ())
    assert decode_packet(encode_packet(ModelDefinitions((rb,)), V42), V42) == ModelDefinitions(
        (rb,)
    )
    got = decode_packet(encode_packet(ModelDefinitions((rb,)), V41), V41)
    assert isinstance(got, ModelDefinitions)
    assert got.datasets[0] == RigidBodyDescription("tb3_1", 1, -1, (0.0, 0.5, 0.0), None, ())
    with_42 = encode_packet(ModelDefinitions((rb,)), V42)
    with pytest.raises(NatNetDecodeError):
        decode_packet(with_42, V41)  # the 16 extra bytes break the 4.1 dataset byte count


def test_unknown_datasets_are_skipped_by_size_from_41_only() -> None:
    defs = ModelDefinitions(
        (UnknownDataset(42, b"\x01\x02\x03"), MarkerSetDescription("m", ("a",)))
    )
    assert decode_packet(encode_packet(defs, V41), V41) == defs
    body = struct.pack("<ii", 1, 42) + b"\x00" * 8
    with pytest.raises(NatNetDecodeError, match="unknown dataset type 42"):
        decode_packet(struct.pack("<HH", 5, len(body)) + body, V30)


def test_server_info_lengths() -> None:
    base = ServerInfo("Motive", (2, 2, 0, 0), (3, 1, 0, 0))
    packet = encode_packet(base, V30)
    assert len(packet) == 4 + 264 and decode_packet(packet, V30) == base
    body = packet[4:] + b"\x00" * 7  # neither 264 nor 279+
    with pytest.raises(NatNetDecodeError, match="connection info needs 15"):
        decode_packet(struct.pack("<HH", 1, len(body)) + body, V30)
    with pytest.raises(NatNetDecodeError, match="server info of 10 bytes"):
        decode_packet(struct.pack("<HH", 1, 10) + b"\x00" * 10, V30)


def test_ping_form_connect_carries_the_requested_version() -> None:
    body = bytearray(270)
    body[0:4] = b"Ping"
    body[265:269] = bytes([4, 2, 0, 0])
    body += b"\x00"
    msg = decode_packet(struct.pack("<HH", 0, len(body)) + bytes(body), V30)
    assert msg == ConnectMessage("Ping", (0, 0, 0, 0), (4, 2, 0, 0))


def test_response_code_or_text() -> None:
    assert decode_packet(encode_packet(Response(code=-1), V30), V30) == Response(code=-1)
    three = encode_packet(Response(text="abc"), V30)  # would be 4 bytes: padded to 5
    assert len(three) == 9 and decode_packet(three, V30) == Response(text="abc")
    with pytest.raises(NatNetEncodeError, match="exactly one"):
        encode_packet(Response(), V30)


def test_encode_errors() -> None:
    with pytest.raises(NatNetEncodeError, match="NUL"):
        encode_packet(Request("a\0b"), V30)
    with pytest.raises(NatNetEncodeError, match="under 256 bytes"):
        encode_packet(ConnectMessage("x" * 256), V30)
    with pytest.raises(NatNetEncodeError, match="out of range"):
        encode_packet(FrameOfData(2**40), V30)
    huge = FrameOfData(1, legacy_markers=((0.0, 0.0, 0.0),) * (MAX_PAYLOAD // 12 + 1))
    with pytest.raises(NatNetEncodeError, match="exceeds"):
        encode_packet(huge, V30)
    with pytest.raises(NatNetEncodeError, match="not a NatNet message"):
        encode_packet("hello", V30)  # type: ignore[arg-type]


def test_server_latency_needs_stamps_and_a_clock() -> None:
    f = FrameOfData(1, stamp_camera_mid_exposure=100, stamp_transmit=350)
    assert f.server_latency_s(1000) == 0.25
    assert f.server_latency_s(0) is None
    assert FrameOfData(1).server_latency_s(1000) is None


def test_an_unrecognized_request_carries_its_payload_as_opaque_bytes() -> None:
    # Motive 2.1 answers with 264 payload bytes of no published layout.
    payload = bytes(range(256)) + b"\x02\x01\x00\x00\x03\x00\x00\x00"
    packet = struct.pack("<HH", 100, len(payload)) + payload
    message = decode_packet(packet, V30)
    assert message == UnrecognizedRequest(payload)
    assert encode_packet(message, V30) == packet
    assert decode_packet(b"\x64\x00\x00\x00", V30) == UnrecognizedRequest(b"")


@pytest.mark.parametrize(
    "message",
    [
        KeepAlive(),
        RequestModelDefinitions(),
        EchoRequest(278554190),
        EchoResponse(278554190, 1416498545924),
    ],
    ids=lambda m: type(m).__name__,
)
def test_known_layouts_still_reject_bytes_after_their_fields(message: Message) -> None:
    packet = encode_packet(message, V30)
    for extra in (b"\x01\x02", bytes(264)):
        body = packet[4:] + extra
        with pytest.raises(NatNetDecodeError, match="unexpected bytes"):
            decode_packet(struct.pack("<HH", message.MESSAGE_ID, len(body)) + body, V30)
