"""Dynamixel Protocol 2.0 framing (tb3_driver.dxl) against the reference packets and the SDK."""

from __future__ import annotations

from dynamixel_sdk import PacketHandler
from hypothesis import given
from hypothesis import strategies as st

from tb3_driver import dxl
from tb3_driver.opencr import command_params, heartbeat_params

# Packets as the Dynamixel SDK frames them: a 0.10 m/s, 0.50 rad/s command, a heartbeat of 7,
# a read of the 172-byte telemetry block from address 10.
REF_COMMAND = bytes.fromhex(
    "FF FF FD 00 C8 1D 00 03 96 00 0A 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00"
    " 32 00 00 00 4D 37"
)
REF_HEARTBEAT_7 = bytes.fromhex("FF FF FD 00 C8 06 00 03 13 00 07 23 A7")
REF_READ_TELEMETRY = bytes.fromhex("FF FF FD 00 C8 07 00 02 0A 00 AC 00 B6 2F")


def test_crc_check_value() -> None:
    assert dxl.crc16(b"123456789") == 0xFEE8


@given(st.binary(max_size=300))
def test_crc_agrees_with_the_sdk(data: bytes) -> None:
    assert dxl.crc16(data) == PacketHandler(2.0).updateCRC(0, list(data), len(data))


def test_encode_reproduces_the_reference_packets() -> None:
    assert dxl.encode(200, dxl.Instruction.WRITE, b"\x96\x00" + command_params(0.10, 0.50)) == (
        REF_COMMAND
    )
    assert dxl.encode(200, dxl.Instruction.WRITE, b"\x13\x00" + heartbeat_params(7)) == (
        REF_HEARTBEAT_7
    )
    assert dxl.encode(200, dxl.Instruction.READ, b"\x0a\x00\xac\x00") == REF_READ_TELEMETRY


@given(st.binary(max_size=200))
def test_stuffing_round_trips(body: bytes) -> None:
    assert dxl.unstuff(dxl.stuff(body)) == body


@given(st.binary(max_size=200))
def test_stuffed_bytes_never_hold_a_header(body: bytes) -> None:
    stuffed = dxl.stuff(body)
    for i in range(len(stuffed) - 2):
        if stuffed[i : i + 3] == b"\xff\xff\xfd":
            assert stuffed[i + 3 : i + 4] == b"\xfd"


def test_stuffing_example() -> None:
    assert dxl.stuff(b"\x55\x00\xff\xff\xfd\x01") == b"\x55\x00\xff\xff\xfd\xfd\x01"


@given(
    st.integers(0, 253),
    st.sampled_from(list(dxl.Instruction)),
    st.binary(max_size=300),
    st.integers(1, 17),
)
def test_parser_recovers_packets_fed_in_pieces(
    packet_id: int, instruction: int, params: bytes, chunk: int
) -> None:
    frame = dxl.encode(packet_id, instruction, params)
    parser = dxl.Parser()
    events: list[dxl.Event] = []
    for i in range(0, len(frame), chunk):
        events += parser.feed(frame[i : i + chunk])
    assert events == [dxl.Packet(packet_id, instruction, params, frame)]
    assert parser.pending == 0


def test_parser_drops_noise_and_bad_crc_then_resynchronises() -> None:
    good = dxl.encode(200, dxl.Instruction.PING)
    bad = bytearray(dxl.encode(200, dxl.Instruction.READ, b"\x00\x00\x02\x00"))
    bad[-1] ^= 0xFF
    events = dxl.Parser().feed(b"\x01\x02" + bytes(bad) + good)
    packets = [e for e in events if isinstance(e, dxl.Packet)]
    reasons = [e.reason for e in events if isinstance(e, dxl.Rejected)]
    assert packets == [dxl.Packet(200, dxl.Instruction.PING, b"", good)]
    assert "noise" in reasons and "bad crc" in reasons


def test_parser_rejects_impossible_lengths() -> None:
    junk = dxl.HEADER + bytes([200, 0xFF, 0xFF])
    good = dxl.encode(200, dxl.Instruction.PING)
    events = dxl.Parser().feed(junk + good)
    assert any(isinstance(e, dxl.Rejected) and e.reason.startswith("bad length") for e in events)
    assert next(e for e in events if isinstance(e, dxl.Packet)).raw == good


def test_parser_reset_drops_a_partial_frame() -> None:
    parser = dxl.Parser()
    frame = dxl.encode(200, dxl.Instruction.PING)
    assert parser.feed(frame[:5]) == []
    dropped = parser.reset()
    assert dropped is not None and dropped.raw == frame[:5]
    assert parser.feed(frame) == [dxl.Packet(200, dxl.Instruction.PING, b"", frame)]


def test_status_packet_layout() -> None:
    frame = dxl.encode_status(200, 0, b"\x00\x50\x05")
    assert frame[:8] == bytes.fromhex("FF FF FD 00 C8 07 00 55")
    assert frame[8] == 0 and frame[9:12] == b"\x00\x50\x05"
