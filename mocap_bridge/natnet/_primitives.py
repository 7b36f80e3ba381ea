"""The wire's building blocks: header, message ids, error types, fixed formats and the
bounds-checked `Reader` that every decoder reads through."""

from __future__ import annotations

import struct
from enum import IntEnum
from typing import Any, TypeAlias

MAX_PAYLOAD = 0xFFFF  # nDataBytes is a uint16
NAME_FIELD = 256  # the fixed-size, NUL-padded name of the sender block
SENDER_BLOCK = NAME_FIELD + 8
CONNECTION_INFO = 15  # uint64 clock, uint16 data port, uint8 multicast, 4-byte group

Vec3: TypeAlias = tuple[float, float, float]
Quat: TypeAlias = tuple[float, float, float, float]  # qx, qy, qz, qw
Version4: TypeAlias = tuple[int, int, int, int]


class NatNetDecodeError(ValueError):
    """A datagram that is not a valid NatNet message under the given version's rules."""


class NatNetEncodeError(ValueError):
    """A record that cannot be written as NatNet (too large, a name with NUL, ...)."""


class MessageId(IntEnum):
    CONNECT = 0
    SERVERINFO = 1
    REQUEST = 2
    RESPONSE = 3
    REQUEST_MODELDEF = 4
    MODELDEF = 5
    REQUEST_FRAMEOFDATA = 6
    FRAMEOFDATA = 7
    MESSAGESTRING = 8
    DISCONNECT = 9
    KEEPALIVE = 10
    ECHOREQUEST = 12
    ECHORESPONSE = 13
    DISCOVERY = 14
    UNRECOGNIZED_REQUEST = 100


HEADER = struct.Struct("<HH")  # message id, payload bytes
I32 = struct.Struct("<i")
U32 = struct.Struct("<I")
U64 = struct.Struct("<Q")
F32 = struct.Struct("<f")
F64 = struct.Struct("<d")
U16 = struct.Struct("<H")
VEC3 = struct.Struct("<3f")
QUAT = struct.Struct("<4f")
BYTES4 = struct.Struct("<4B")
_FLOATS_CACHE: dict[int, struct.Struct] = {}


def float_array(n: int) -> struct.Struct:
    """The format of n float32; the common sizes are kept, a forged size is not."""
    st = _FLOATS_CACHE.get(n)
    if st is None:
        st = struct.Struct(f"<{n}f")
        if len(_FLOATS_CACHE) < 1024:
            _FLOATS_CACHE[n] = st
    return st


class Reader:
    """A cursor over one payload that checks the bytes left before every read.

    `end` can be narrowed to a 4.1 section's declared byte count, so a section's items can
    never read into the next section.
    """

    __slots__ = ("buf", "end", "pos")

    def __init__(self, buf: bytes, pos: int, end: int) -> None:
        self.buf = buf
        self.pos = pos
        self.end = end

    def remaining(self) -> int:
        return self.end - self.pos

    def take(self, n: int, what: str) -> int:
        """Reserve n bytes and return where they start."""
        p = self.pos
        if p + n > self.end:
            raise NatNetDecodeError(
                f"truncated: {what} needs {n} bytes at offset {p}, {self.end - p} left"
            )
        self.pos = p + n
        return p

    def unpack(self, st: struct.Struct, what: str) -> tuple[Any, ...]:
        return st.unpack_from(self.buf, self.take(st.size, what))

    def int32(self, what: str) -> int:
        value: int = I32.unpack_from(self.buf, self.take(4, what))[0]
        return value

    def uint16(self, what: str) -> int:
        value: int = U16.unpack_from(self.buf, self.take(2, what))[0]
        return value

    def uint32(self, what: str) -> int:
        value: int = U32.unpack_from(self.buf, self.take(4, what))[0]
        return value

    def uint64(self, what: str) -> int:
        value: int = U64.unpack_from(self.buf, self.take(8, what))[0]
        return value

    def float32(self, what: str) -> float:
        value: float = F32.unpack_from(self.buf, self.take(4, what))[0]
        return value

    def float64(self, what: str) -> float:
        value: float = F64.unpack_from(self.buf, self.take(8, what))[0]
        return value

    def vec3(self, what: str) -> Vec3:
        x, y, z = VEC3.unpack_from(self.buf, self.take(12, what))
        return (x, y, z)

    def quat(self, what: str) -> Quat:
        x, y, z, w = QUAT.unpack_from(self.buf, self.take(16, what))
        return (x, y, z, w)

    def floats(self, n: int, what: str) -> tuple[float, ...]:
        if n == 0:
            return ()
        st = float_array(n)
        values: tuple[float, ...] = st.unpack_from(self.buf, self.take(st.size, what))
        return values

    def count(self, what: str, min_item_size: int) -> int:
        """An int32 item count that the bytes left can hold at min_item_size per item."""
        n = self.int32(f"{what} count")
        if n < 0:
            raise NatNetDecodeError(f"negative {what} count {n} at offset {self.pos - 4}")
        if n * min_item_size > self.end - self.pos:
            raise NatNetDecodeError(
                f"{what} count {n} needs at least {n * min_item_size} bytes, "
                f"{self.end - self.pos} left at offset {self.pos}"
            )
        return n

    def string(self, what: str) -> str:
        """A NUL-terminated string (UTF-8; undecodable bytes become U+FFFD)."""
        p = self.pos
        nul = self.buf.find(b"\0", p, self.end)
        if nul < 0:
            raise NatNetDecodeError(f"unterminated {what} string at offset {p}")
        self.pos = nul + 1
        return self.buf[p:nul].decode("utf-8", "replace")

    def fixed_name(self, what: str) -> str:
        """The 256-byte NUL-padded name field (bytes after the first NUL are junk)."""
        p = self.take(NAME_FIELD, what)
        raw = self.buf[p : p + NAME_FIELD]
        return raw.split(b"\0", 1)[0].decode("utf-8", "replace")


def put_cstr(out: bytearray, text: str) -> None:
    """A NUL-terminated UTF-8 string, NatNet's variable-length text."""
    raw = text.encode("utf-8")
    if b"\0" in raw:
        raise NatNetEncodeError(f"string {text!r} contains a NUL")
    out += raw
    out.append(0)
