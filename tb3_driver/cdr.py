"""The CDR bytes of the ROS 2 messages a TurtleBot3 needs: Twist, TwistStamped and Odometry.

Theory of operation
-------------------
ROS 2 puts every message on the wire as plain OMG CDR (XCDR version 1): a 4-byte
encapsulation header, then the fields in declaration order with no names and no lengths
except for strings and sequences. Each primitive is aligned to its own size (8 for a
float64) counted from the first byte after the header. Our messages always start with
``00 01 00 00`` (CDR, little-endian, no options); when reading we also accept big-endian
``00 00``, and reject every other representation (XCDR2, parameter lists) with `CdrError`.

Cyclone DDS, zenoh-bridge-ros2dds and rmw_zenoh carry these very bytes, so this module is
the one place that knows the layouts::

    Twist        = Vector3 linear, Vector3 angular           (Vector3 = 3 x float64)
    TwistStamped = Header header, Twist twist
    Header       = Time stamp (int32 sec, uint32 nanosec), string frame_id
    Odometry     = Header header, string child_frame_id,
                   PoseWithCovariance pose  (Point, Quaternion, float64[36]),
                   TwistWithCovariance twist (Twist, float64[36])

A Twist is 52 bytes: 4 of header and 48 of float64s. A CDR string is a uint32 length that
counts the terminating NUL, the UTF-8 bytes, then the NUL.

Written by hand on `struct`: cyclonedds-python can serialise these types too (the tests
check that both give the same bytes), but it ships a native DDS library, and the Zenoh
back end must run on a machine where no DDS is installed. Records are frozen dataclasses;
nothing here does I/O.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

ENCAPSULATION_LE = b"\x00\x01\x00\x00"
"""Plain CDR, little-endian, no options: what every ROS 2 middleware writes on x86 and ARM."""

_HEADER_SIZE = 4
_COVARIANCE_SIZE = 36
_MAX_STRING = 4096  # a frame id longer than this is a corrupt length field, not a name


class CdrError(ValueError):
    """Bytes that are not a well-formed CDR message of the expected type."""


@dataclass(frozen=True)
class Vector3:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


@dataclass(frozen=True)
class Quaternion:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    w: float = 1.0


@dataclass(frozen=True)
class Twist:
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)

    @classmethod
    def planar(cls, v: float, w: float) -> Twist:
        """A differential-drive command: forward speed v (m/s), yaw rate w (rad/s)."""
        return cls(Vector3(x=v), Vector3(z=w))


@dataclass(frozen=True)
class Time:
    """builtin_interfaces/Time: seconds and nanoseconds since the Unix epoch."""

    sec: int = 0
    nanosec: int = 0

    @classmethod
    def from_ns(cls, ns: int) -> Time:
        sec, nanosec = divmod(ns, 1_000_000_000)
        return cls(sec, nanosec)

    def to_ns(self) -> int:
        return self.sec * 1_000_000_000 + self.nanosec


@dataclass(frozen=True)
class Header:
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass(frozen=True)
class TwistStamped:
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass(frozen=True)
class Odometry:
    """nav_msgs/Odometry without its covariances, which no back end uses."""

    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    position: Vector3 = field(default_factory=Vector3)
    orientation: Quaternion = field(default_factory=Quaternion)
    twist: Twist = field(default_factory=Twist)


# --- writing -------------------------------------------------------------------------


class _Writer:
    """Appends aligned little-endian primitives after the encapsulation header."""

    def __init__(self) -> None:
        self._buf = bytearray(ENCAPSULATION_LE)

    def _align(self, size: int) -> None:
        body = len(self._buf) - _HEADER_SIZE
        self._buf.extend(b"\x00" * (-body % size))

    def f64(self, *values: float) -> None:
        self._align(8)
        self._buf.extend(struct.pack(f"<{len(values)}d", *values))

    def i32(self, value: int) -> None:
        self._align(4)
        self._buf.extend(struct.pack("<i", value))

    def u32(self, value: int) -> None:
        self._align(4)
        self._buf.extend(struct.pack("<I", value))

    def string(self, text: str) -> None:
        raw = text.encode("utf-8")
        if b"\x00" in raw:
            raise CdrError("a CDR string cannot contain NUL")
        self.u32(len(raw) + 1)
        self._buf.extend(raw + b"\x00")

    def bytes(self) -> bytes:
        return bytes(self._buf)


def _put_header(out: _Writer, header: Header) -> None:
    if not (-(2**31) <= header.stamp.sec < 2**31 and 0 <= header.stamp.nanosec < 10**9):
        raise CdrError(f"stamp out of range: {header.stamp}")
    out.i32(header.stamp.sec)
    out.u32(header.stamp.nanosec)
    out.string(header.frame_id)


def _put_twist(out: _Writer, twist: Twist) -> None:
    lin, ang = twist.linear, twist.angular
    values = (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z)
    if not all(math.isfinite(v) for v in values):
        raise CdrError(f"non-finite velocity {values}: a robot must never be sent NaN")
    out.f64(*values)


def encode_twist(twist: Twist) -> bytes:
    """geometry_msgs/Twist: always 52 bytes."""
    out = _Writer()
    _put_twist(out, twist)
    return out.bytes()


def encode_twist_stamped(msg: TwistStamped) -> bytes:
    out = _Writer()
    _put_header(out, msg.header)
    _put_twist(out, msg.twist)
    return out.bytes()


def encode_odometry(msg: Odometry) -> bytes:
    """nav_msgs/Odometry with zero covariances (for tests and stand-in robots)."""
    out = _Writer()
    _put_header(out, msg.header)
    out.string(msg.child_frame_id)
    p, q = msg.position, msg.orientation
    out.f64(p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    out.f64(*([0.0] * _COVARIANCE_SIZE))
    _put_twist(out, msg.twist)
    out.f64(*([0.0] * _COVARIANCE_SIZE))
    return out.bytes()


# --- reading -------------------------------------------------------------------------


class _Reader:
    """Reads aligned primitives, checking every length against what is left."""

    def __init__(self, data: bytes) -> None:
        if len(data) < _HEADER_SIZE:
            raise CdrError(f"{len(data)} bytes: shorter than the 4-byte CDR header")
        if data[0] != 0x00 or data[1] not in (0x00, 0x01):
            raise CdrError(f"encapsulation {data[:2].hex()}: expected plain CDR (0000 or 0001)")
        self._order = "<" if data[1] == 0x01 else ">"
        self._data = data
        self._pos = _HEADER_SIZE

    def _take(self, size: int, align: int) -> int:
        self._pos += -(self._pos - _HEADER_SIZE) % align
        start = self._pos
        if start + size > len(self._data):
            raise CdrError(f"truncated: need {start + size} bytes, have {len(self._data)}")
        self._pos = start + size
        return start

    def f64(self, count: int, finite: bool = True) -> tuple[float, ...]:
        start = self._take(8 * count, 8)
        values: tuple[float, ...] = struct.unpack_from(f"{self._order}{count}d", self._data, start)
        if finite and not all(math.isfinite(v) for v in values):
            raise CdrError("non-finite float64 in a pose or velocity")
        return values

    def i32(self) -> int:
        value: int = struct.unpack_from(f"{self._order}i", self._data, self._take(4, 4))[0]
        return value

    def u32(self) -> int:
        value: int = struct.unpack_from(f"{self._order}I", self._data, self._take(4, 4))[0]
        return value

    def string(self) -> str:
        length = self.u32()
        if not 1 <= length <= _MAX_STRING:
            raise CdrError(f"string length {length} out of range 1..{_MAX_STRING}")
        start = self._take(length, 1)
        raw = self._data[start : start + length]
        if raw[-1] != 0:
            raise CdrError("string not NUL-terminated")
        try:
            return raw[:-1].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CdrError(f"string is not UTF-8: {exc}") from exc


def _get_header(inp: _Reader) -> Header:
    sec = inp.i32()
    nanosec = inp.u32()
    if nanosec >= 10**9:
        raise CdrError(f"nanosec {nanosec} out of range")
    return Header(Time(sec, nanosec), inp.string())


def _get_twist(inp: _Reader) -> Twist:
    lx, ly, lz, ax, ay, az = inp.f64(6)
    return Twist(Vector3(lx, ly, lz), Vector3(ax, ay, az))


def decode_twist(data: bytes) -> Twist:
    return _get_twist(_Reader(data))


def decode_twist_stamped(data: bytes) -> TwistStamped:
    inp = _Reader(data)
    header = _get_header(inp)
    return TwistStamped(header, _get_twist(inp))


def decode_odometry(data: bytes) -> Odometry:
    inp = _Reader(data)
    header = _get_header(inp)
    child = inp.string()
    px, py, pz, qx, qy, qz, qw = inp.f64(7)
    inp.f64(_COVARIANCE_SIZE, finite=False)  # some drivers mark unknown covariance with NaN
    twist = _get_twist(inp)
    inp.f64(_COVARIANCE_SIZE, finite=False)
    return Odometry(header, child, Vector3(px, py, pz), Quaternion(qx, qy, qz, qw), twist)
