"""OptiTrack NatNet: every message Motive sends or accepts, as bytes <-> frozen records.

Theory of operation
-------------------
A NatNet datagram is a 4-byte header (uint16 message id, uint16 nDataBytes, little-endian;
nDataBytes excludes the header) and a payload. `decode_packet(data, version)` turns one
datagram into one record (`FrameOfData`, `ServerInfo`, `ModelDefinitions`, ...);
`encode_packet(record, version)` is its inverse. Nothing here touches a socket or a clock:
the client (`mocap_bridge.client`) feeds bytes in, the sim world's emitter takes bytes out.

A frame carries no version. Its layout depends on the bitstream version the server streams,
which the client learns from the server's `ServerInfo` (or is told with `--natnet-version`),
so the decoder for frames and model definitions takes that version and derives its layout
rules (`Rules`) from it:

==========  ==================================================================================
version     what changes
==========  ==================================================================================
2.0         rigid-body marker ids and sizes, rigid-body mean error, rigid-body names in models
2.1         skeletons
2.3         labeled markers
2.6         int16 params (rigid body: 0x01 tracking valid; labeled marker: 0x01 occluded,
            0x02 point-cloud solved, 0x04 model solved; frame: 0x01 recording, 0x02 models
            changed), float32 frame timestamp
2.7         the frame timestamp becomes float64
2.9         force plates
2.11        devices
3.0         rigid bodies lose their marker arrays; labeled markers gain a residual; the
            float32 software latency goes, three uint64 high-resolution tick stamps come
            (camera mid-exposure, data received, transmit); model definitions gain rigid-body
            marker offsets and active labels, force plates, devices and cameras
4.0         rigid-body marker names in model definitions
4.1         every frame section count is followed by an int32 byte count of the section; an
            asset section follows the skeletons; a precision timestamp (uint32 seconds,
            uint32 fraction) precedes the frame params; every model-definition dataset is
            followed by its int32 byte count; asset descriptions
4.2         a rotation offset (quaternion) in rigid-body model definitions
==========  ==================================================================================

Messages that do not depend on the bitstream (connect, server info, requests, echo, ...)
decode the same under every version. `ServerInfo` is recognised by its length: 264 bytes for
a 2.x server (sender block only), 279 or more for 3.0+ (sender block, tick-clock frequency,
data port, multicast flag and group). The 4.1 precision timestamp is optional on the wire
(OptiTrack's own sample treats it so): the decoder reads it when the bytes left before the
frame params say it is there, and `FrameOfData.precision_timestamp` is None otherwise.

Safety. Every read goes through `_Reader`, which checks the bytes left before each read and
raises `NatNetDecodeError` (a `ValueError`) for a truncated, oversized or inconsistent
packet: never IndexError or struct.error. Every count is checked against the bytes left
(count x the smallest item's size must fit) before anything is allocated, so a forged count
cannot make the decoder loop or allocate beyond the packet's own size; every item consumes
at least one byte, so every loop ends. A packet must be consumed exactly: a header length
that disagrees with the datagram, a 4.1 section whose byte count disagrees with its items,
or bytes left after the end-of-data tag all raise. That strictness is what turns "decoded
with the wrong version's rules" into an error instead of silently shifted counts.

Encoding writes exactly what the given version's bitstream carries: a field the version
lacks (rigid-body markers from 3.0 on, params before 2.6, assets before 4.1, ...) is left
out, and decodes as its empty default (None or ()). Round trip: for a record that holds only
what its version carries, `decode_packet(encode_packet(m, v), v) == m`.

Written by hand: no maintained Python library decodes NatNet 2.5 to 4.x without sockets;
layouts follow OptiTrack's PacketClient sample (SDK 2.5 to 4.3) and real Motive captures.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from functools import lru_cache
from typing import Any, ClassVar, TypeAlias

__all__ = [
    "MAX_PAYLOAD",
    "Asset",
    "AssetDescription",
    "AssetMarker",
    "AssetMarkerDescription",
    "AssetRigidBody",
    "CameraDescription",
    "ConnectMessage",
    "ConnectionInfo",
    "Dataset",
    "Device",
    "DeviceDescription",
    "DisconnectMessage",
    "DiscoveryMessage",
    "EchoRequest",
    "EchoResponse",
    "ForcePlate",
    "ForcePlateDescription",
    "FrameOfData",
    "KeepAlive",
    "LabeledMarker",
    "MarkerSet",
    "MarkerSetDescription",
    "Message",
    "MessageId",
    "MessageString",
    "ModelDefinitions",
    "NatNetDecodeError",
    "NatNetEncodeError",
    "NatNetVersion",
    "Request",
    "RequestFrameOfData",
    "RequestModelDefinitions",
    "Response",
    "RigidBody",
    "RigidBodyDescription",
    "RigidBodyMarker",
    "RigidBodyMarkerDescription",
    "Rules",
    "ServerInfo",
    "Skeleton",
    "SkeletonDescription",
    "UnknownDataset",
    "UnrecognizedRequest",
    "decode_packet",
    "encode_packet",
    "peek_message_id",
]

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


_VERSION_TEXT = re.compile(r"^\s*(\d{1,3})\.(\d{1,3})(?:\.(\d{1,3}))?(?:\.(\d{1,3}))?\s*$")


@dataclass(frozen=True, order=True, slots=True)
class NatNetVersion:
    """A NatNet bitstream version, ordered (2.5 < 2.11 < 3.0 < 4.1)."""

    major: int
    minor: int
    build: int = 0
    revision: int = 0

    def __post_init__(self) -> None:
        for part in (self.major, self.minor, self.build, self.revision):
            if not 0 <= part <= 255:
                raise ValueError(f"NatNet version parts are bytes (0..255), got {self}")

    @classmethod
    def parse(cls, text: str) -> NatNetVersion:
        """`"3.0"`, `"4.1"`, `"2.11"` or a four-part `"3.0.0.0"`."""
        m = _VERSION_TEXT.match(text)
        if m is None:
            raise ValueError(f"NatNet version {text!r}: expected MAJOR.MINOR, e.g. 3.0 or 4.1")
        parts = [int(p) for p in m.groups(default="0")]
        return cls(parts[0], parts[1], parts[2], parts[3])

    @classmethod
    def from_bytes4(cls, parts: Version4) -> NatNetVersion:
        return cls(*parts)

    def as_tuple(self) -> Version4:
        return (self.major, self.minor, self.build, self.revision)

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}"


def _at_least(v: NatNetVersion, major: int, minor: int) -> bool:
    return (v.major, v.minor) >= (major, minor)


@dataclass(frozen=True, slots=True)
class Rules:
    """What one bitstream version carries; see the table in the module docstring."""

    rigid_body_markers: bool
    params: bool
    skeletons: bool
    labeled_markers: bool
    labeled_residual: bool
    force_plates: bool
    devices: bool
    latency: bool
    timestamp_double: bool
    hires_stamps: bool
    section_sizes: bool
    assets: bool
    precision_timestamp: bool
    description_markers: bool
    description_marker_names: bool
    description_rotation: bool
    descriptions_3: bool
    dataset_sizes: bool

    @staticmethod
    @lru_cache(maxsize=64)
    def of(version: NatNetVersion) -> Rules:
        if version.major < 2:
            raise ValueError(f"NatNet {version}: versions before 2.0 are not supported")
        v3 = _at_least(version, 3, 0)
        v41 = _at_least(version, 4, 1)
        return Rules(
            rigid_body_markers=not v3,
            params=_at_least(version, 2, 6),
            skeletons=_at_least(version, 2, 1),
            labeled_markers=_at_least(version, 2, 3),
            labeled_residual=v3,
            force_plates=_at_least(version, 2, 9),
            devices=_at_least(version, 2, 11),
            latency=not v3,
            timestamp_double=_at_least(version, 2, 7),
            hires_stamps=v3,
            section_sizes=v41,
            assets=v41,
            precision_timestamp=v41,
            description_markers=v3,
            description_marker_names=_at_least(version, 4, 0),
            description_rotation=_at_least(version, 4, 2),
            descriptions_3=v3,
            dataset_sizes=v41,
        )


# ---------------------------------------------------------------------------------------------
# Records: the control channel


@dataclass(frozen=True, slots=True)
class ConnectMessage:
    """NAT_CONNECT from a client: its 264-byte sender block (name, app and NatNet versions).

    OptiTrack's Python sample sends "Ping" padded to 270 bytes with the requested NatNet
    version at bytes 265-268 instead; that form is read too (app_version is then zeros).
    """

    MESSAGE_ID: ClassVar[int] = MessageId.CONNECT
    app_name: str
    app_version: Version4 = (0, 0, 0, 0)
    natnet_version: Version4 = (0, 0, 0, 0)


@dataclass(frozen=True, slots=True)
class DiscoveryMessage:
    """NAT_DISCOVERY (broadcast server discovery, NatNet 4.x): the same sender block."""

    MESSAGE_ID: ClassVar[int] = MessageId.DISCOVERY
    app_name: str
    app_version: Version4 = (0, 0, 0, 0)
    natnet_version: Version4 = (0, 0, 0, 0)


@dataclass(frozen=True, slots=True)
class ConnectionInfo:
    """The 3.0+ tail of the server info: how to time and where to listen for frames."""

    clock_frequency: int  # ticks per second of the frame stamps
    data_port: int
    multicast: bool
    multicast_group: str  # dotted quad


@dataclass(frozen=True, slots=True)
class ServerInfo:
    """NAT_SERVERINFO, the reply to NAT_CONNECT: the server's name and versions."""

    MESSAGE_ID: ClassVar[int] = MessageId.SERVERINFO
    app_name: str
    app_version: Version4
    natnet_version: Version4
    connection: ConnectionInfo | None = None

    @property
    def version(self) -> NatNetVersion:
        """The bitstream version the server streams: the rules for its frames."""
        return NatNetVersion.from_bytes4(self.natnet_version)


@dataclass(frozen=True, slots=True)
class Request:
    """NAT_REQUEST: a text command such as "Bitstream,3.1" or "TimelinePlay"."""

    MESSAGE_ID: ClassVar[int] = MessageId.REQUEST
    command: str


@dataclass(frozen=True, slots=True)
class Response:
    """NAT_RESPONSE: a 4-byte payload is an int32 code, anything else a text."""

    MESSAGE_ID: ClassVar[int] = MessageId.RESPONSE
    code: int | None = None
    text: str | None = None


@dataclass(frozen=True, slots=True)
class RequestModelDefinitions:
    MESSAGE_ID: ClassVar[int] = MessageId.REQUEST_MODELDEF


@dataclass(frozen=True, slots=True)
class RequestFrameOfData:
    MESSAGE_ID: ClassVar[int] = MessageId.REQUEST_FRAMEOFDATA


@dataclass(frozen=True, slots=True)
class MessageString:
    MESSAGE_ID: ClassVar[int] = MessageId.MESSAGESTRING
    text: str


@dataclass(frozen=True, slots=True)
class DisconnectMessage:
    MESSAGE_ID: ClassVar[int] = MessageId.DISCONNECT


@dataclass(frozen=True, slots=True)
class KeepAlive:
    """NAT_KEEPALIVE: what a unicast client sends so the server keeps streaming to it."""

    MESSAGE_ID: ClassVar[int] = MessageId.KEEPALIVE


@dataclass(frozen=True, slots=True)
class EchoRequest:
    MESSAGE_ID: ClassVar[int] = MessageId.ECHOREQUEST
    timestamp: int  # the client's clock, echoed back


@dataclass(frozen=True, slots=True)
class EchoResponse:
    MESSAGE_ID: ClassVar[int] = MessageId.ECHORESPONSE
    request_timestamp: int
    server_timestamp: int


@dataclass(frozen=True, slots=True)
class UnrecognizedRequest:
    MESSAGE_ID: ClassVar[int] = MessageId.UNRECOGNIZED_REQUEST


# ---------------------------------------------------------------------------------------------
# Records: model definitions


@dataclass(frozen=True, slots=True)
class MarkerSetDescription:
    DATASET_TYPE: ClassVar[int] = 0
    name: str
    marker_names: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class RigidBodyMarkerDescription:
    """A marker of a rigid body's model (3.0+): offset, active label, name (4.0+)."""

    offset: Vec3
    active_label: int = 0
    name: str | None = None


@dataclass(frozen=True, slots=True)
class RigidBodyDescription:
    DATASET_TYPE: ClassVar[int] = 1
    name: str
    id: int
    parent_id: int = -1
    offset: Vec3 = (0.0, 0.0, 0.0)
    rotation_offset: Quat | None = None  # 4.2+
    markers: tuple[RigidBodyMarkerDescription, ...] = ()  # 3.0+


@dataclass(frozen=True, slots=True)
class SkeletonDescription:
    DATASET_TYPE: ClassVar[int] = 2
    name: str
    id: int
    rigid_bodies: tuple[RigidBodyDescription, ...] = ()


@dataclass(frozen=True, slots=True)
class ForcePlateDescription:
    """A force plate (3.0+): geometry, 12x12 calibration matrix, 4 corners, channels."""

    DATASET_TYPE: ClassVar[int] = 3
    id: int
    serial: str
    width: float
    length: float
    origin: Vec3
    calibration: tuple[float, ...]  # 144 values, row-major
    corners: tuple[float, ...]  # 12 values: 4 corners x (x, y, z)
    plate_type: int
    channel_data_type: int
    channel_names: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class DeviceDescription:
    DATASET_TYPE: ClassVar[int] = 4
    id: int
    name: str
    serial: str
    device_type: int
    channel_data_type: int
    channel_names: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class CameraDescription:
    DATASET_TYPE: ClassVar[int] = 5
    name: str
    position: Vec3
    orientation: Quat


@dataclass(frozen=True, slots=True)
class AssetMarkerDescription:
    name: str
    id: int
    position: Vec3
    size: float
    params: int


@dataclass(frozen=True, slots=True)
class AssetDescription:
    DATASET_TYPE: ClassVar[int] = 6
    name: str
    asset_type: int
    id: int
    rigid_bodies: tuple[RigidBodyDescription, ...] = ()
    markers: tuple[AssetMarkerDescription, ...] = ()


@dataclass(frozen=True, slots=True)
class UnknownDataset:
    """A 4.1+ dataset of a type this decoder does not know, skipped by its byte count."""

    dataset_type: int
    payload: bytes


Dataset: TypeAlias = (
    MarkerSetDescription
    | RigidBodyDescription
    | SkeletonDescription
    | ForcePlateDescription
    | DeviceDescription
    | CameraDescription
    | AssetDescription
    | UnknownDataset
)


@dataclass(frozen=True, slots=True)
class ModelDefinitions:
    """NAT_MODELDEF, the reply to NAT_REQUEST_MODELDEF: what the frames will contain."""

    MESSAGE_ID: ClassVar[int] = MessageId.MODELDEF
    datasets: tuple[Dataset, ...] = ()

    def rigid_body_names(self) -> dict[int, str]:
        return {d.id: d.name for d in self.datasets if isinstance(d, RigidBodyDescription)}


# ---------------------------------------------------------------------------------------------
# Records: frames


@dataclass(frozen=True, slots=True)
class MarkerSet:
    name: str
    markers: tuple[Vec3, ...] = ()


@dataclass(frozen=True, slots=True)
class RigidBodyMarker:
    """A marker carried inside a rigid body before 3.0."""

    position: Vec3
    id: int = 0
    size: float = 0.0


@dataclass(frozen=True, slots=True)
class RigidBody:
    id: int
    position: Vec3
    orientation: Quat  # qx, qy, qz, qw
    mean_error: float = 0.0
    params: int | None = None  # 2.6+; bit 0x01: tracked in this frame
    markers: tuple[RigidBodyMarker, ...] = ()  # before 3.0 only

    @property
    def tracking_valid(self) -> bool:
        """Bit 0x01 of params; before 2.6 the stream has no such bit, so True."""
        return self.params is None or bool(self.params & 0x01)


@dataclass(frozen=True, slots=True)
class Skeleton:
    id: int
    rigid_bodies: tuple[RigidBody, ...] = ()


@dataclass(frozen=True, slots=True)
class AssetRigidBody:
    id: int
    position: Vec3
    orientation: Quat
    mean_error: float
    params: int


@dataclass(frozen=True, slots=True)
class AssetMarker:
    id: int
    position: Vec3
    size: float
    params: int
    residual: float


@dataclass(frozen=True, slots=True)
class Asset:
    id: int
    rigid_bodies: tuple[AssetRigidBody, ...] = ()
    markers: tuple[AssetMarker, ...] = ()


@dataclass(frozen=True, slots=True)
class LabeledMarker:
    id: int  # model id in the high 16 bits, marker id in the low 16 (passive markers)
    position: Vec3
    size: float
    params: int | None = None  # 2.6+
    residual: float | None = None  # 3.0+, metres

    @property
    def model_id(self) -> int:
        return (self.id >> 16) & 0xFFFF

    @property
    def marker_id(self) -> int:
        return self.id & 0xFFFF


@dataclass(frozen=True, slots=True)
class ForcePlate:
    id: int
    channels: tuple[tuple[float, ...], ...] = ()  # per channel, its sub-frame samples


@dataclass(frozen=True, slots=True)
class Device:
    id: int
    channels: tuple[tuple[float, ...], ...] = ()


@dataclass(frozen=True, slots=True)
class FrameOfData:
    """NAT_FRAMEOFDATA: one motion-capture frame."""

    MESSAGE_ID: ClassVar[int] = MessageId.FRAMEOFDATA
    frame_number: int
    marker_sets: tuple[MarkerSet, ...] = ()
    legacy_markers: tuple[Vec3, ...] = ()
    rigid_bodies: tuple[RigidBody, ...] = ()
    skeletons: tuple[Skeleton, ...] = ()
    assets: tuple[Asset, ...] = ()  # 4.1+
    labeled_markers: tuple[LabeledMarker, ...] = ()  # 2.3+
    force_plates: tuple[ForcePlate, ...] = ()  # 2.9+
    devices: tuple[Device, ...] = ()  # 2.11+
    latency: float | None = None  # software latency, before 3.0
    timecode: int = 0
    timecode_sub: int = 0
    timestamp: float | None = None  # seconds since Motive started; 2.6+
    stamp_camera_mid_exposure: int | None = None  # ticks, 3.0+
    stamp_data_received: int | None = None
    stamp_transmit: int | None = None
    precision_timestamp: tuple[int, int] | None = None  # (seconds, fraction), 4.1+, optional
    params: int | None = None  # 2.6+; 0x01 recording, 0x02 tracked models changed

    def server_latency_s(self, clock_frequency: int) -> float | None:
        """Motive's own latency, mid-exposure to transmit, from the 3.0+ tick stamps."""
        if (
            self.stamp_transmit is None
            or self.stamp_camera_mid_exposure is None
            or clock_frequency <= 0
        ):
            return None
        return (self.stamp_transmit - self.stamp_camera_mid_exposure) / clock_frequency


Message: TypeAlias = (
    ConnectMessage
    | DiscoveryMessage
    | ServerInfo
    | Request
    | Response
    | RequestModelDefinitions
    | ModelDefinitions
    | RequestFrameOfData
    | FrameOfData
    | MessageString
    | DisconnectMessage
    | KeepAlive
    | EchoRequest
    | EchoResponse
    | UnrecognizedRequest
)


# ---------------------------------------------------------------------------------------------
# Decoding

_HEADER = struct.Struct("<HH")
_I32 = struct.Struct("<i")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_F32 = struct.Struct("<f")
_F64 = struct.Struct("<d")
_U16 = struct.Struct("<H")
_VEC3 = struct.Struct("<3f")
_QUAT = struct.Struct("<4f")
_BYTES4 = struct.Struct("<4B")
_TIMECODE = struct.Struct("<II")
_STAMPS = struct.Struct("<QQQ")
_PRECISION = struct.Struct("<II")
_ID_POSE = struct.Struct("<i3f4f")  # id, position, orientation
_RB_3 = struct.Struct("<i3f4ffH")  # 3.0+: id, position, orientation, mean error, params
_RB_MARKER_2 = struct.Struct("<3f")
_LM_23 = struct.Struct("<i3ff")
_LM_26 = struct.Struct("<i3ffH")
_LM_30 = struct.Struct("<i3ffHf")
_ASSET_MARKER = struct.Struct("<i3ffHf")
_RB_DESC_HEAD = struct.Struct("<ii3f")
_CONNECTION = struct.Struct("<QHB4B")
_ASSET_MARKER_DESC = struct.Struct("<i3ffH")
_FP_DIMS = struct.Struct("<ff3f")
_CAMERA = struct.Struct("<3f4f")

_FLOATS_CACHE: dict[int, struct.Struct] = {}


def _floats(n: int) -> struct.Struct:
    st = _FLOATS_CACHE.get(n)
    if st is None:
        st = struct.Struct(f"<{n}f")
        if len(_FLOATS_CACHE) < 1024:
            _FLOATS_CACHE[n] = st
    return st


class _Reader:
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
        value: int = _I32.unpack_from(self.buf, self.take(4, what))[0]
        return value

    def uint16(self, what: str) -> int:
        value: int = _U16.unpack_from(self.buf, self.take(2, what))[0]
        return value

    def uint32(self, what: str) -> int:
        value: int = _U32.unpack_from(self.buf, self.take(4, what))[0]
        return value

    def uint64(self, what: str) -> int:
        value: int = _U64.unpack_from(self.buf, self.take(8, what))[0]
        return value

    def float32(self, what: str) -> float:
        value: float = _F32.unpack_from(self.buf, self.take(4, what))[0]
        return value

    def float64(self, what: str) -> float:
        value: float = _F64.unpack_from(self.buf, self.take(8, what))[0]
        return value

    def vec3(self, what: str) -> Vec3:
        x, y, z = _VEC3.unpack_from(self.buf, self.take(12, what))
        return (x, y, z)

    def quat(self, what: str) -> Quat:
        x, y, z, w = _QUAT.unpack_from(self.buf, self.take(16, what))
        return (x, y, z, w)

    def floats(self, n: int, what: str) -> tuple[float, ...]:
        if n == 0:
            return ()
        st = _floats(n)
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


def peek_message_id(data: bytes) -> int | None:
    """The message id of a datagram, or None if it is shorter than a header."""
    if len(data) < 2:
        return None
    value: int = _U16.unpack_from(data, 0)[0]
    return value


def decode_packet(data: bytes, version: NatNetVersion) -> Message:
    """Decode one datagram; frames and model definitions follow `version`'s rules.

    Raises NatNetDecodeError, and nothing else, for any datagram that is not valid NatNet.
    """
    if not isinstance(data, bytes):
        data = bytes(data)
    if len(data) < 4:
        raise NatNetDecodeError(f"a NatNet datagram has a 4-byte header; got {len(data)} bytes")
    message_id, size = _HEADER.unpack_from(data, 0)
    if size != len(data) - 4:
        raise NatNetDecodeError(
            f"header says {size} payload bytes, the datagram has {len(data) - 4}"
        )
    r = _Reader(data, 4, len(data))
    decoder = _DECODERS.get(message_id)
    if decoder is None:
        raise NatNetDecodeError(f"unknown message id {message_id}")
    message = decoder(r, version)
    if r.pos != r.end:
        raise NatNetDecodeError(
            f"message {message_id}: {r.end - r.pos} unexpected bytes after offset {r.pos}"
        )
    return message


def _rules(version: NatNetVersion) -> Rules:
    try:
        return Rules.of(version)
    except ValueError as exc:
        raise NatNetDecodeError(str(exc)) from None


def _sender(r: _Reader, what: str) -> tuple[str, Version4, Version4]:
    n = r.remaining()
    if n < SENDER_BLOCK:
        # A short form: just a name, as some clients send.
        if n == 0:
            return "", (0, 0, 0, 0), (0, 0, 0, 0)
        p = r.take(n, what)
        name = r.buf[p : p + n].split(b"\0", 1)[0].decode("utf-8", "replace")
        return name, (0, 0, 0, 0), (0, 0, 0, 0)
    name = r.fixed_name(f"{what} name")
    app = _v4(r.unpack(_BYTES4, f"{what} app version"))
    natnet = _v4(r.unpack(_BYTES4, f"{what} NatNet version"))
    return name, app, natnet


def _v4(t: tuple[Any, ...]) -> Version4:
    a, b, c, d = t
    return (int(a), int(b), int(c), int(d))


def _decode_connect(r: _Reader, version: NatNetVersion) -> Message:
    start = r.pos
    name, app, natnet = _sender(r, "connect")
    if natnet == (0, 0, 0, 0) and r.end - start >= 269:
        # The "Ping" form: requested version at bytes 265..268 of the payload.
        r.pos = start + 265
        natnet = _v4(r.unpack(_BYTES4, "connect requested version"))
    r.pos = r.end  # padding (Ping form) or options a newer client appends: not needed here
    return ConnectMessage(name, app, natnet)


def _decode_discovery(r: _Reader, version: NatNetVersion) -> Message:
    name, app, natnet = _sender(r, "discovery")
    r.pos = r.end
    return DiscoveryMessage(name, app, natnet)


def _decode_server_info(r: _Reader, version: NatNetVersion) -> Message:
    if r.remaining() < SENDER_BLOCK:
        raise NatNetDecodeError(f"server info of {r.remaining()} bytes, needs {SENDER_BLOCK}")
    name, app, natnet = _sender(r, "server info")
    left = r.remaining()
    if left == 0:
        return ServerInfo(name, app, natnet, None)
    if left < CONNECTION_INFO:
        raise NatNetDecodeError(
            f"server info: {left} bytes after the sender block, connection info needs "
            f"{CONNECTION_INFO}"
        )
    clock, port, multicast, a, b, c, d = r.unpack(_CONNECTION, "server info connection")
    r.pos = r.end  # later servers may append fields: they carry nothing this client needs
    return ServerInfo(
        name,
        app,
        natnet,
        ConnectionInfo(int(clock), int(port), bool(multicast), f"{a}.{b}.{c}.{d}"),
    )


def _text(r: _Reader) -> str:
    """A text payload: up to its first NUL, or all of it if the sender left the NUL out."""
    p = r.pos
    raw = r.buf[p : r.end]
    r.pos = r.end
    return raw.split(b"\0", 1)[0].decode("utf-8", "replace")


def _decode_request(r: _Reader, version: NatNetVersion) -> Message:
    return Request(_text(r))


def _decode_response(r: _Reader, version: NatNetVersion) -> Message:
    if r.remaining() == 4:
        return Response(code=r.int32("response code"))
    return Response(text=_text(r))


def _decode_message_string(r: _Reader, version: NatNetVersion) -> Message:
    return MessageString(_text(r))


_Decoder: TypeAlias = Callable[[_Reader, NatNetVersion], Message]


def _empty(make: Callable[[], Message]) -> _Decoder:
    def decode(r: _Reader, version: NatNetVersion) -> Message:
        # Tolerate a lone NUL: OptiTrack's samples append one to empty requests.
        if r.remaining() == 1 and r.buf[r.pos] == 0:
            r.pos = r.end
        return make()

    return decode


def _decode_echo_request(r: _Reader, version: NatNetVersion) -> Message:
    return EchoRequest(r.uint64("echo timestamp"))


def _decode_echo_response(r: _Reader, version: NatNetVersion) -> Message:
    return EchoResponse(r.uint64("echo request timestamp"), r.uint64("echo server timestamp"))


# --- model definitions


def _decode_model_defs(r: _Reader, version: NatNetVersion) -> Message:
    rules = _rules(version)
    n = r.count("datasets", 8 if rules.dataset_sizes else 5)
    datasets: list[Dataset] = []
    for _ in range(n):
        kind = r.int32("dataset type")
        if rules.dataset_sizes:
            size = r.int32("dataset byte count")
            if size < 0 or size > r.remaining():
                raise NatNetDecodeError(
                    f"dataset byte count {size} with {r.remaining()} bytes left"
                )
            outer_end = r.end
            start = r.pos
            r.end = start + size
            if kind in _DATASET_DECODERS:
                datasets.append(_DATASET_DECODERS[kind](r, rules))
                if r.pos != r.end:
                    raise NatNetDecodeError(
                        f"dataset type {kind} declares {size} bytes, its fields use {r.pos - start}"
                    )
            else:
                datasets.append(UnknownDataset(kind, r.buf[start : r.end]))
                r.pos = r.end
            r.end = outer_end
        else:
            decoder = _DATASET_DECODERS.get(kind)
            if decoder is None:
                raise NatNetDecodeError(f"unknown dataset type {kind} in NatNet {version}")
            datasets.append(decoder(r, rules))
    return ModelDefinitions(tuple(datasets))


def _decode_markerset_desc(r: _Reader, rules: Rules) -> Dataset:
    name = r.string("markerset name")
    n = r.count("markerset marker names", 1)
    return MarkerSetDescription(name, tuple(r.string("marker name") for _ in range(n)))


def _rb_desc_min(rules: Rules) -> int:
    return (
        1
        + _RB_DESC_HEAD.size
        + (16 if rules.description_rotation else 0)
        + (4 if rules.description_markers else 0)
    )


def _decode_rb_desc(r: _Reader, rules: Rules) -> RigidBodyDescription:
    name = r.string("rigid body name")
    rb_id, parent, ox, oy, oz = r.unpack(_RB_DESC_HEAD, "rigid body description")
    rotation = r.quat("rigid body rotation offset") if rules.description_rotation else None
    markers: tuple[RigidBodyMarkerDescription, ...] = ()
    if rules.description_markers:
        n = r.count("rigid body markers", 16 + (1 if rules.description_marker_names else 0))
        offsets = [r.vec3("marker offset") for _ in range(n)]
        labels = [r.int32("marker active label") for _ in range(n)]
        names: list[str | None] = (
            [r.string("marker name") for _ in range(n)]
            if rules.description_marker_names
            else [None] * n
        )
        markers = tuple(
            RigidBodyMarkerDescription(o, lab, nm)
            for o, lab, nm in zip(offsets, labels, names, strict=True)
        )
    return RigidBodyDescription(
        name,
        int(rb_id),
        int(parent),
        (ox, oy, oz),
        rotation,
        markers,
    )


def _decode_skeleton_desc(r: _Reader, rules: Rules) -> Dataset:
    name = r.string("skeleton name")
    sk_id = r.int32("skeleton id")
    n = r.count("skeleton bones", _rb_desc_min(rules))
    return SkeletonDescription(name, sk_id, tuple(_decode_rb_desc(r, rules) for _ in range(n)))


def _need_3(rules: Rules, what: str) -> None:
    if not rules.descriptions_3:
        raise NatNetDecodeError(f"{what} descriptions exist from NatNet 3.0 on")


def _decode_force_plate_desc(r: _Reader, rules: Rules) -> Dataset:
    _need_3(rules, "force plate")
    fp_id = r.int32("force plate id")
    serial = r.string("force plate serial")
    width, length, ox, oy, oz = r.unpack(_FP_DIMS, "force plate dimensions")
    calibration = r.floats(144, "force plate calibration matrix")
    corners = r.floats(12, "force plate corners")
    plate_type = r.int32("force plate type")
    channel_type = r.int32("force plate channel data type")
    n = r.count("force plate channel names", 1)
    names = tuple(r.string("channel name") for _ in range(n))
    return ForcePlateDescription(
        fp_id,
        serial,
        width,
        length,
        (ox, oy, oz),
        calibration,
        corners,
        plate_type,
        channel_type,
        names,
    )


def _decode_device_desc(r: _Reader, rules: Rules) -> Dataset:
    _need_3(rules, "device")
    dev_id = r.int32("device id")
    name = r.string("device name")
    serial = r.string("device serial")
    device_type = r.int32("device type")
    channel_type = r.int32("device channel data type")
    n = r.count("device channel names", 1)
    names = tuple(r.string("channel name") for _ in range(n))
    return DeviceDescription(dev_id, name, serial, device_type, channel_type, names)


def _decode_camera_desc(r: _Reader, rules: Rules) -> Dataset:
    _need_3(rules, "camera")
    name = r.string("camera name")
    px, py, pz, qx, qy, qz, qw = r.unpack(_CAMERA, "camera pose")
    return CameraDescription(name, (px, py, pz), (qx, qy, qz, qw))


def _decode_asset_desc(r: _Reader, rules: Rules) -> Dataset:
    if not rules.assets:
        raise NatNetDecodeError("asset descriptions exist from NatNet 4.1 on")
    name = r.string("asset name")
    asset_type = r.int32("asset type")
    asset_id = r.int32("asset id")
    n = r.count("asset rigid bodies", _rb_desc_min(rules))
    bodies = tuple(_decode_rb_desc(r, rules) for _ in range(n))
    m = r.count("asset markers", 1 + _ASSET_MARKER_DESC.size)
    markers = []
    for _ in range(m):
        marker_name = r.string("asset marker name")
        mid, x, y, z, size, params = r.unpack(_ASSET_MARKER_DESC, "asset marker")
        markers.append(AssetMarkerDescription(marker_name, mid, (x, y, z), size, params))
    return AssetDescription(name, asset_type, asset_id, bodies, tuple(markers))


_DATASET_DECODERS: dict[int, Callable[[_Reader, Rules], Dataset]] = {
    0: _decode_markerset_desc,
    1: _decode_rb_desc,
    2: _decode_skeleton_desc,
    3: _decode_force_plate_desc,
    4: _decode_device_desc,
    5: _decode_camera_desc,
    6: _decode_asset_desc,
}


# --- frames


class _Section:
    """A frame section's count, and under 4.1 rules its byte count, narrowing the reader."""

    __slots__ = ("outer_end", "r", "sized", "start", "what")

    def __init__(self, r: _Reader, rules: Rules, what: str) -> None:
        self.r = r
        self.what = what
        self.sized = rules.section_sizes
        self.outer_end = r.end
        self.start = r.pos

    def open(self, min_item_size: int) -> int:
        r = self.r
        n = r.int32(f"{self.what} count")
        if self.sized:
            size = r.int32(f"{self.what} byte count")
            if size < 0 or size > r.remaining():
                raise NatNetDecodeError(
                    f"{self.what} byte count {size} with {r.remaining()} bytes left"
                )
            self.start = r.pos
            r.end = r.pos + size
        if n < 0:
            raise NatNetDecodeError(f"negative {self.what} count {n}")
        if n * min_item_size > r.remaining():
            raise NatNetDecodeError(
                f"{self.what} count {n} needs at least {n * min_item_size} bytes, "
                f"{r.remaining()} left"
            )
        return n

    def close(self) -> None:
        r = self.r
        if self.sized:
            if r.pos != r.end:
                raise NatNetDecodeError(
                    f"{self.what} declares {r.end - self.start} bytes, its items use "
                    f"{r.pos - self.start}"
                )
            r.end = self.outer_end


def _rb_min(rules: Rules) -> int:
    if not rules.rigid_body_markers:
        return _RB_3.size
    return _ID_POSE.size + 4 + 4 + (2 if rules.params else 0)


def _decode_rigid_bodies(r: _Reader, rules: Rules, n: int) -> tuple[RigidBody, ...]:
    if not rules.rigid_body_markers:
        # 3.0+ fast path: fixed-size items, the count already checked against the bytes left.
        buf = r.buf
        p = r.take(n * _RB_3.size, "rigid bodies")
        out = []
        for rb_id, x, y, z, qx, qy, qz, qw, err, params in _RB_3.iter_unpack(
            buf[p : p + n * _RB_3.size]
        ):
            out.append(RigidBody(rb_id, (x, y, z), (qx, qy, qz, qw), err, params))
        return tuple(out)
    bodies = []
    for _ in range(n):
        rb_id, x, y, z, qx, qy, qz, qw = r.unpack(_ID_POSE, "rigid body")
        m = r.count("rigid body markers", 20)
        positions = [r.vec3("rigid body marker") for _ in range(m)]
        ids = [r.int32("rigid body marker id") for _ in range(m)]
        sizes = [r.float32("rigid body marker size") for _ in range(m)]
        err = r.float32("rigid body mean error")
        params = r.uint16("rigid body params") if rules.params else None
        bodies.append(
            RigidBody(
                rb_id,
                (x, y, z),
                (qx, qy, qz, qw),
                err,
                params,
                tuple(
                    RigidBodyMarker(pos, i, s)
                    for pos, i, s in zip(positions, ids, sizes, strict=True)
                ),
            )
        )
    return tuple(bodies)


def _decode_frame(r: _Reader, version: NatNetVersion) -> Message:
    rules = _rules(version)
    frame_number = r.int32("frame number")

    sec = _Section(r, rules, "marker sets")
    n = sec.open(5)
    marker_sets = []
    for _ in range(n):
        name = r.string("markerset name")
        m = r.count("markerset markers", 12)
        p = r.take(12 * m, "markerset markers")
        marker_sets.append(MarkerSet(name, tuple(_VEC3.iter_unpack(r.buf[p : p + 12 * m]))))
    sec.close()

    sec = _Section(r, rules, "legacy markers")
    n = sec.open(12)
    p = r.take(12 * n, "legacy markers")
    legacy: tuple[Vec3, ...] = tuple(_VEC3.iter_unpack(r.buf[p : p + 12 * n]))
    sec.close()

    sec = _Section(r, rules, "rigid bodies")
    n = sec.open(_rb_min(rules))
    rigid_bodies = _decode_rigid_bodies(r, rules, n)
    sec.close()

    skeletons: tuple[Skeleton, ...] = ()
    if rules.skeletons:
        sec = _Section(r, rules, "skeletons")
        n = sec.open(8)
        sk = []
        for _ in range(n):
            sk_id = r.int32("skeleton id")
            m = r.count("skeleton bones", _rb_min(rules))
            sk.append(Skeleton(sk_id, _decode_rigid_bodies(r, rules, m)))
        skeletons = tuple(sk)
        sec.close()

    assets: tuple[Asset, ...] = ()
    if rules.assets:
        sec = _Section(r, rules, "assets")
        n = sec.open(12)
        out = []
        for _ in range(n):
            asset_id = r.int32("asset id")
            m = r.count("asset rigid bodies", _RB_3.size)
            bodies = tuple(
                AssetRigidBody(rb.id, rb.position, rb.orientation, rb.mean_error, rb.params or 0)
                for rb in _decode_rigid_bodies(r, rules, m)
            )
            k = r.count("asset markers", _ASSET_MARKER.size)
            p = r.take(k * _ASSET_MARKER.size, "asset markers")
            markers = tuple(
                AssetMarker(mid, (x, y, z), size, params, residual)
                for mid, x, y, z, size, params, residual in _ASSET_MARKER.iter_unpack(
                    r.buf[p : p + k * _ASSET_MARKER.size]
                )
            )
            out.append(Asset(asset_id, bodies, markers))
        assets = tuple(out)
        sec.close()

    labeled: tuple[LabeledMarker, ...] = ()
    if rules.labeled_markers:
        st = _LM_30 if rules.labeled_residual else _LM_26 if rules.params else _LM_23
        sec = _Section(r, rules, "labeled markers")
        n = sec.open(st.size)
        p = r.take(n * st.size, "labeled markers")
        chunk = r.buf[p : p + n * st.size]
        if st is _LM_30:
            labeled = tuple(
                LabeledMarker(i, (x, y, z), s, prm, res)
                for i, x, y, z, s, prm, res in _LM_30.iter_unpack(chunk)
            )
        elif st is _LM_26:
            labeled = tuple(
                LabeledMarker(i, (x, y, z), s, prm)
                for i, x, y, z, s, prm in _LM_26.iter_unpack(chunk)
            )
        else:
            labeled = tuple(
                LabeledMarker(i, (x, y, z), s) for i, x, y, z, s in _LM_23.iter_unpack(chunk)
            )
        sec.close()

    force_plates: tuple[ForcePlate, ...] = ()
    if rules.force_plates:
        force_plates = tuple(
            ForcePlate(i, ch) for i, ch in _decode_analog(r, rules, "force plates")
        )
    devices: tuple[Device, ...] = ()
    if rules.devices:
        devices = tuple(Device(i, ch) for i, ch in _decode_analog(r, rules, "devices"))

    latency = r.float32("latency") if rules.latency else None
    timecode, timecode_sub = r.unpack(_TIMECODE, "timecode")
    timestamp: float | None = None
    if rules.timestamp_double:
        timestamp = r.float64("timestamp")
    elif rules.params:
        timestamp = r.float32("timestamp")
    mid = received = transmit = None
    if rules.hires_stamps:
        mid, received, transmit = r.unpack(_STAMPS, "high-resolution stamps")
    precision: tuple[int, int] | None = None
    tail = (2 if rules.params else 0) + 4
    if rules.precision_timestamp and r.remaining() == tail + _PRECISION.size:
        secs, frac = r.unpack(_PRECISION, "precision timestamp")
        precision = (secs, frac)
    params = r.uint16("frame params") if rules.params else None
    r.int32("end-of-data tag")
    return FrameOfData(
        frame_number=frame_number,
        marker_sets=tuple(marker_sets),
        legacy_markers=legacy,
        rigid_bodies=rigid_bodies,
        skeletons=skeletons,
        assets=assets,
        labeled_markers=labeled,
        force_plates=force_plates,
        devices=devices,
        latency=latency,
        timecode=timecode,
        timecode_sub=timecode_sub,
        timestamp=timestamp,
        stamp_camera_mid_exposure=mid,
        stamp_data_received=received,
        stamp_transmit=transmit,
        precision_timestamp=precision,
        params=params,
    )


def _decode_analog(
    r: _Reader, rules: Rules, what: str
) -> list[tuple[int, tuple[tuple[float, ...], ...]]]:
    sec = _Section(r, rules, what)
    n = sec.open(8)
    out = []
    for _ in range(n):
        item_id = r.int32(f"{what} id")
        c = r.count(f"{what} channels", 4)
        channels = []
        for _ in range(c):
            frames = r.count(f"{what} channel frames", 4)
            channels.append(r.floats(frames, f"{what} channel samples"))
        out.append((item_id, tuple(channels)))
    sec.close()
    return out


_DECODERS: dict[int, _Decoder] = {
    MessageId.CONNECT: _decode_connect,
    MessageId.SERVERINFO: _decode_server_info,
    MessageId.REQUEST: _decode_request,
    MessageId.RESPONSE: _decode_response,
    MessageId.REQUEST_MODELDEF: _empty(RequestModelDefinitions),
    MessageId.MODELDEF: _decode_model_defs,
    MessageId.REQUEST_FRAMEOFDATA: _empty(RequestFrameOfData),
    MessageId.FRAMEOFDATA: _decode_frame,
    MessageId.MESSAGESTRING: _decode_message_string,
    MessageId.DISCONNECT: _empty(DisconnectMessage),
    MessageId.KEEPALIVE: _empty(KeepAlive),
    MessageId.ECHOREQUEST: _decode_echo_request,
    MessageId.ECHORESPONSE: _decode_echo_response,
    MessageId.DISCOVERY: _decode_discovery,
    MessageId.UNRECOGNIZED_REQUEST: _empty(UnrecognizedRequest),
}


# ---------------------------------------------------------------------------------------------
# Encoding


def encode_packet(message: Message, version: NatNetVersion) -> bytes:
    """One datagram for `message`; frames and model definitions follow `version`'s rules.

    Raises NatNetEncodeError for a record that NatNet cannot carry (payload over 65535
    bytes, a name with a NUL or over 255 bytes in a fixed field, a number out of range).
    """
    try:
        rules = Rules.of(version)
    except ValueError as exc:
        raise NatNetEncodeError(str(exc)) from None
    out = bytearray(4)
    try:
        _ENCODERS[type(message)](out, message, rules)
    except KeyError:
        raise NatNetEncodeError(f"not a NatNet message record: {type(message).__name__}") from None
    except struct.error as exc:
        raise NatNetEncodeError(f"{type(message).__name__}: value out of range ({exc})") from None
    size = len(out) - 4
    if size > MAX_PAYLOAD:
        raise NatNetEncodeError(f"payload of {size} bytes exceeds NatNet's {MAX_PAYLOAD}")
    _HEADER.pack_into(out, 0, message.MESSAGE_ID, size)
    return bytes(out)


def _cstr(out: bytearray, text: str) -> None:
    raw = text.encode("utf-8")
    if b"\0" in raw:
        raise NatNetEncodeError(f"string {text!r} contains a NUL")
    out += raw
    out.append(0)


def _put_fixed_name(out: bytearray, text: str) -> None:
    raw = text.encode("utf-8")
    if b"\0" in raw or len(raw) >= NAME_FIELD:
        raise NatNetEncodeError(f"name {text!r} must be under {NAME_FIELD} bytes without NUL")
    out += raw.ljust(NAME_FIELD, b"\0")


def _put_sender(out: bytearray, name: str, app: Version4, natnet: Version4) -> None:
    _put_fixed_name(out, name)
    out += _BYTES4.pack(*app)
    out += _BYTES4.pack(*natnet)


def _enc_connect(out: bytearray, m: Message, rules: Rules) -> None:
    assert isinstance(m, ConnectMessage | DiscoveryMessage)
    _put_sender(out, m.app_name, m.app_version, m.natnet_version)


def _enc_server_info(out: bytearray, m: Message, rules: Rules) -> None:
    assert isinstance(m, ServerInfo)
    _put_sender(out, m.app_name, m.app_version, m.natnet_version)
    c = m.connection
    if c is not None:
        try:
            group = [int(part) for part in c.multicast_group.split(".")]
        except ValueError:
            group = []
        if len(group) != 4:
            raise NatNetEncodeError(f"multicast group {c.multicast_group!r} is not a dotted quad")
        out += _CONNECTION.pack(c.clock_frequency, c.data_port, int(c.multicast), *group)


def _enc_request(out: bytearray, m: Message, rules: Rules) -> None:
    assert isinstance(m, Request)
    _cstr(out, m.command)


def _enc_response(out: bytearray, m: Message, rules: Rules) -> None:
    assert isinstance(m, Response)
    if (m.code is None) == (m.text is None):
        raise NatNetEncodeError("a Response carries exactly one of code and text")
    if m.code is not None:
        out += _I32.pack(m.code)
        return
    assert m.text is not None
    start = len(out)
    _cstr(out, m.text)
    if len(out) - start == 4:
        out.append(0)  # a 4-byte payload would read as an int32 code


def _enc_message_string(out: bytearray, m: Message, rules: Rules) -> None:
    assert isinstance(m, MessageString)
    _cstr(out, m.text)


def _enc_nothing(out: bytearray, m: Message, rules: Rules) -> None:
    pass


def _enc_echo_request(out: bytearray, m: Message, rules: Rules) -> None:
    assert isinstance(m, EchoRequest)
    out += _U64.pack(m.timestamp)


def _enc_echo_response(out: bytearray, m: Message, rules: Rules) -> None:
    assert isinstance(m, EchoResponse)
    out += _U64.pack(m.request_timestamp)
    out += _U64.pack(m.server_timestamp)


# --- model definitions


def _enc_model_defs(out: bytearray, m: Message, rules: Rules) -> None:
    assert isinstance(m, ModelDefinitions)
    carried = [d for d in m.datasets if _dataset_carried(d, rules)]
    out += _I32.pack(len(carried))
    for d in carried:
        body = bytearray()
        if isinstance(d, UnknownDataset):
            out += _I32.pack(d.dataset_type)
            body += d.payload
        else:
            out += _I32.pack(d.DATASET_TYPE)
            _DATASET_ENCODERS[type(d)](body, d, rules)
        if rules.dataset_sizes:
            out += _I32.pack(len(body))
        out += body


def _dataset_carried(d: Dataset, rules: Rules) -> bool:
    if isinstance(d, UnknownDataset):
        return rules.dataset_sizes
    if isinstance(d, AssetDescription):
        return rules.assets
    if isinstance(d, ForcePlateDescription | DeviceDescription | CameraDescription):
        return rules.descriptions_3
    return True


def _enc_markerset_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, MarkerSetDescription)
    _cstr(out, d.name)
    out += _I32.pack(len(d.marker_names))
    for name in d.marker_names:
        _cstr(out, name)


def _enc_rb_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, RigidBodyDescription)
    _cstr(out, d.name)
    out += _RB_DESC_HEAD.pack(d.id, d.parent_id, *d.offset)
    if rules.description_rotation:
        out += _QUAT.pack(*(d.rotation_offset or (0.0, 0.0, 0.0, 1.0)))
    if rules.description_markers:
        out += _I32.pack(len(d.markers))
        for mk in d.markers:
            out += _VEC3.pack(*mk.offset)
        for mk in d.markers:
            out += _I32.pack(mk.active_label)
        if rules.description_marker_names:
            for mk in d.markers:
                _cstr(out, mk.name or "")


def _enc_skeleton_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, SkeletonDescription)
    _cstr(out, d.name)
    out += _I32.pack(d.id)
    out += _I32.pack(len(d.rigid_bodies))
    for rb in d.rigid_bodies:
        _enc_rb_desc(out, rb, rules)


def _enc_force_plate_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, ForcePlateDescription)
    if len(d.calibration) != 144 or len(d.corners) != 12:
        raise NatNetEncodeError("a force plate has 144 calibration values and 12 corner values")
    out += _I32.pack(d.id)
    _cstr(out, d.serial)
    out += _FP_DIMS.pack(d.width, d.length, *d.origin)
    out += _floats(144).pack(*d.calibration)
    out += _floats(12).pack(*d.corners)
    out += _I32.pack(d.plate_type)
    out += _I32.pack(d.channel_data_type)
    out += _I32.pack(len(d.channel_names))
    for name in d.channel_names:
        _cstr(out, name)


def _enc_device_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, DeviceDescription)
    out += _I32.pack(d.id)
    _cstr(out, d.name)
    _cstr(out, d.serial)
    out += _I32.pack(d.device_type)
    out += _I32.pack(d.channel_data_type)
    out += _I32.pack(len(d.channel_names))
    for name in d.channel_names:
        _cstr(out, name)


def _enc_camera_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, CameraDescription)
    _cstr(out, d.name)
    out += _CAMERA.pack(*d.position, *d.orientation)


def _enc_asset_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, AssetDescription)
    _cstr(out, d.name)
    out += _I32.pack(d.asset_type)
    out += _I32.pack(d.id)
    out += _I32.pack(len(d.rigid_bodies))
    for rb in d.rigid_bodies:
        _enc_rb_desc(out, rb, rules)
    out += _I32.pack(len(d.markers))
    for mk in d.markers:
        _cstr(out, mk.name)
        out += _ASSET_MARKER_DESC.pack(mk.id, *mk.position, mk.size, mk.params)


_DATASET_ENCODERS: dict[type, Callable[[bytearray, Dataset, Rules], None]] = {
    MarkerSetDescription: _enc_markerset_desc,
    RigidBodyDescription: _enc_rb_desc,
    SkeletonDescription: _enc_skeleton_desc,
    ForcePlateDescription: _enc_force_plate_desc,
    DeviceDescription: _enc_device_desc,
    CameraDescription: _enc_camera_desc,
    AssetDescription: _enc_asset_desc,
}


# --- frames


def _put_section(out: bytearray, rules: Rules, n: int, body: bytes | bytearray) -> None:
    out += _I32.pack(n)
    if rules.section_sizes:
        out += _I32.pack(len(body))
    out += body


def _enc_rigid_bodies(out: bytearray, bodies: tuple[RigidBody, ...], rules: Rules) -> None:
    for rb in bodies:
        # No params in the record means "no tracking information": write it as tracked.
        params = 1 if rb.params is None else rb.params
        if not rules.rigid_body_markers:
            out += _RB_3.pack(rb.id, *rb.position, *rb.orientation, rb.mean_error, params)
            continue
        out += _ID_POSE.pack(rb.id, *rb.position, *rb.orientation)
        out += _I32.pack(len(rb.markers))
        for mk in rb.markers:
            out += _VEC3.pack(*mk.position)
        for mk in rb.markers:
            out += _I32.pack(mk.id)
        for mk in rb.markers:
            out += _F32.pack(mk.size)
        out += _F32.pack(rb.mean_error)
        if rules.params:
            out += _U16.pack(params)


def _enc_analog(
    out: bytearray, rules: Rules, items: tuple[ForcePlate, ...] | tuple[Device, ...]
) -> None:
    body = bytearray()
    for item in items:
        body += _I32.pack(item.id)
        body += _I32.pack(len(item.channels))
        for samples in item.channels:
            body += _I32.pack(len(samples))
            body += _floats(len(samples)).pack(*samples)
    _put_section(out, rules, len(items), body)


def _enc_frame(out: bytearray, m: Message, rules: Rules) -> None:
    assert isinstance(m, FrameOfData)
    out += _I32.pack(m.frame_number)

    body = bytearray()
    for ms in m.marker_sets:
        _cstr(body, ms.name)
        body += _I32.pack(len(ms.markers))
        for pos in ms.markers:
            body += _VEC3.pack(*pos)
    _put_section(out, rules, len(m.marker_sets), body)

    body = bytearray()
    for pos in m.legacy_markers:
        body += _VEC3.pack(*pos)
    _put_section(out, rules, len(m.legacy_markers), body)

    body = bytearray()
    _enc_rigid_bodies(body, m.rigid_bodies, rules)
    _put_section(out, rules, len(m.rigid_bodies), body)

    if rules.skeletons:
        body = bytearray()
        for sk in m.skeletons:
            body += _I32.pack(sk.id)
            body += _I32.pack(len(sk.rigid_bodies))
            _enc_rigid_bodies(body, sk.rigid_bodies, rules)
        _put_section(out, rules, len(m.skeletons), body)

    if rules.assets:
        body = bytearray()
        for asset in m.assets:
            body += _I32.pack(asset.id)
            body += _I32.pack(len(asset.rigid_bodies))
            for arb in asset.rigid_bodies:
                body += _RB_3.pack(
                    arb.id, *arb.position, *arb.orientation, arb.mean_error, arb.params
                )
            body += _I32.pack(len(asset.markers))
            for am in asset.markers:
                body += _ASSET_MARKER.pack(am.id, *am.position, am.size, am.params, am.residual)
        _put_section(out, rules, len(m.assets), body)

    if rules.labeled_markers:
        body = bytearray()
        for lm in m.labeled_markers:
            body += _LM_23.pack(lm.id, *lm.position, lm.size)
            if rules.params:
                body += _U16.pack(lm.params or 0)
            if rules.labeled_residual:
                body += _F32.pack(lm.residual or 0.0)
        _put_section(out, rules, len(m.labeled_markers), body)

    if rules.force_plates:
        _enc_analog(out, rules, m.force_plates)
    if rules.devices:
        _enc_analog(out, rules, m.devices)

    if rules.latency:
        out += _F32.pack(m.latency or 0.0)
    out += _TIMECODE.pack(m.timecode, m.timecode_sub)
    if rules.timestamp_double:
        out += _F64.pack(m.timestamp or 0.0)
    elif rules.params:
        out += _F32.pack(m.timestamp or 0.0)
    if rules.hires_stamps:
        out += _STAMPS.pack(
            m.stamp_camera_mid_exposure or 0, m.stamp_data_received or 0, m.stamp_transmit or 0
        )
    if rules.precision_timestamp and m.precision_timestamp is not None:
        out += _PRECISION.pack(*m.precision_timestamp)
    if rules.params:
        out += _U16.pack(m.params or 0)
    out += _I32.pack(0)  # end-of-data tag


_ENCODERS: dict[type, Callable[[bytearray, Message, Rules], None]] = {
    ConnectMessage: _enc_connect,
    DiscoveryMessage: _enc_connect,
    ServerInfo: _enc_server_info,
    Request: _enc_request,
    Response: _enc_response,
    RequestModelDefinitions: _enc_nothing,
    ModelDefinitions: _enc_model_defs,
    RequestFrameOfData: _enc_nothing,
    FrameOfData: _enc_frame,
    MessageString: _enc_message_string,
    DisconnectMessage: _enc_nothing,
    KeepAlive: _enc_nothing,
    EchoRequest: _enc_echo_request,
    EchoResponse: _enc_echo_response,
    UnrecognizedRequest: _enc_nothing,
}
