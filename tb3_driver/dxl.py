"""Dynamixel Protocol 2.0 framing, pure: CRC, byte stuffing, packet encoding and a stream parser.

Theory of operation
-------------------
A Protocol 2.0 packet is ``FF FF FD 00 | ID | LEN_L LEN_H | INST | params | CRC_L CRC_H``.
LEN counts the bytes after itself (instruction, parameters and CRC) *after* stuffing;
stuffing inserts an extra ``FD`` after every ``FF FF FD`` found between the instruction
and the CRC, so the header pattern never appears inside a packet. The CRC is CRC-16 with
polynomial 0x8005, initial value 0, no reflection (CRC-16/BUYPASS: "123456789" -> 0xFEE8),
computed over every byte before the CRC, header included, as sent (stuffed).

The host side of this project talks through the ``dynamixel-sdk`` package; this module is
the device side, which the SDK does not provide (it only builds instruction packets and
parses status packets, inside blocking port I/O). It is written by hand for the OpenCR
emulator and for tests, and it does no I/O: `Parser` is fed bytes as they arrive and
returns events, in the manner of h11. Bad input is never an exception: a frame with a bad
CRC or an impossible length becomes a `Rejected` event and the parser resynchronises on
the next header, one byte further on, so a corrupted length cannot swallow good frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_LENGTH = 1024  # the SDK's RXPACKET_MAX_LEN; longer LEN fields are treated as noise
_PREFIX = 7  # header (4) + id (1) + length (2)


class Instruction(IntEnum):
    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    CLEAR = 0x10
    STATUS = 0x55
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    BULK_READ = 0x92
    BULK_WRITE = 0x93


class StatusError(IntEnum):
    """The error byte of a status packet (bit 7, the alert bit, is separate)."""

    NONE = 0
    RESULT_FAIL = 1
    INSTRUCTION = 2
    CRC = 3
    DATA_RANGE = 4
    DATA_LENGTH = 5
    DATA_LIMIT = 6
    ACCESS = 7


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC-16 (poly 0x8005, init 0, MSB first) as Protocol 2.0 defines it."""
    for byte in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert FD after every FF FF FD of the original bytes (instruction through params)."""
    out = bytearray()
    for i, byte in enumerate(body):
        out.append(byte)
        if byte == 0xFD and i >= 2 and body[i - 1] == 0xFF and body[i - 2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Undo `stuff`: every FF FF FD FD becomes FF FF FD."""
    out = bytearray()
    i = 0
    while i < len(body):
        if body[i : i + 4] == b"\xff\xff\xfd\xfd":
            out += b"\xff\xff\xfd"
            i += 4
        else:
            out.append(body[i])
            i += 1
    return bytes(out)


def encode(packet_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A complete packet, stuffed, with its CRC."""
    if not 0 <= packet_id <= 0xFE:
        raise ValueError(f"packet id {packet_id} is outside 0..254")
    body = stuff(bytes([instruction]) + params)
    length = len(body) + 2
    if length > MAX_LENGTH:
        raise ValueError(f"packet of {length} bytes exceeds {MAX_LENGTH}")
    head = HEADER + bytes([packet_id, length & 0xFF, length >> 8]) + body
    crc = crc16(head)
    return head + bytes([crc & 0xFF, crc >> 8])


def encode_status(packet_id: int, error: int, params: bytes = b"") -> bytes:
    """A status packet: instruction 0x55, the error byte, then the parameters."""
    return encode(packet_id, Instruction.STATUS, bytes([error & 0xFF]) + params)


@dataclass(frozen=True)
class Packet:
    """A well-formed packet: parameters already unstuffed; `raw` is the frame as received."""

    id: int
    instruction: int
    params: bytes
    raw: bytes


@dataclass(frozen=True)
class Rejected:
    """Bytes the parser dropped, and why (noise before a header, bad CRC, bad length)."""

    reason: str
    raw: bytes


Event = Packet | Rejected


class Parser:
    """Turns a byte stream into `Packet` and `Rejected` events; keeps partial frames."""

    def __init__(self) -> None:
        self._buf = bytearray()

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def reset(self) -> Rejected | None:
        """Drop a partial frame (the sender went quiet mid-packet)."""
        if not self._buf:
            return None
        dropped = Rejected("incomplete frame", bytes(self._buf))
        self._buf.clear()
        return dropped

    def feed(self, data: bytes) -> list[Event]:
        self._buf += data
        events: list[Event] = []
        while True:
            start = self._buf.find(HEADER)
            if start < 0:
                # Keep a tail that may be the start of a header split across reads.
                keep = 0
                for n in (3, 2, 1):
                    if self._buf.endswith(HEADER[:n]):
                        keep = n
                        break
                if len(self._buf) > keep:
                    events.append(Rejected("noise", bytes(self._buf[: len(self._buf) - keep])))
                    del self._buf[: len(self._buf) - keep]
                return events
            if start > 0:
                events.append(Rejected("noise", bytes(self._buf[:start])))
                del self._buf[:start]
            if len(self._buf) < _PREFIX:
                return events
            length = self._buf[5] | (self._buf[6] << 8)
            if length < 3 or length > MAX_LENGTH:
                events.append(Rejected(f"bad length {length}", bytes(self._buf[:_PREFIX])))
                del self._buf[:1]
                continue
            total = _PREFIX + length
            if len(self._buf) < total:
                return events
            frame = bytes(self._buf[:total])
            crc = frame[-2] | (frame[-1] << 8)
            if crc16(frame[:-2]) != crc:
                events.append(Rejected("bad crc", frame))
                del self._buf[:1]
                continue
            del self._buf[:total]
            body = unstuff(frame[_PREFIX:-2])
            events.append(Packet(id=frame[4], instruction=body[0], params=body[1:], raw=frame))
