"""ROS 2 names on Zenoh: key expressions for zenoh-bridge-ros2dds and rmw_zenoh, and the
attachment rmw_zenoh requires on every sample.

Theory of operation
-------------------
A ROS 2 topic has a fully qualified name such as ``/tb3_1/cmd_vel`` (namespace, then the
topic). Three middlewares turn it into a wire name:

- plain DDS (rmw_cyclonedds): topic ``rt/tb3_1/cmd_vel`` (`dds_topic`);
- zenoh-bridge-ros2dds on the robot: key ``tb3_1/cmd_vel`` (`bridge_key`), payload the CDR
  bytes, no attachment;
- rmw_zenoh (Jazzy and later): key ``<domain>/tb3_1/cmd_vel/<DDS type name>/<type hash>``
  (`rmw_key`), for example
  ``30/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45...``. The subscriber listens on
  that exact key, so a wrong type name or hash drops every sample without a word.

rmw_zenoh (0.2.4 and later) drops a sample that has no attachment. The attachment is three
values in zenoh-ext's serialisation (the layout of `AttachmentData::serialize_to_zbytes`
in rmw_zenoh_cpp's attachment_helpers.cpp)::

    int64  sequence_number      8 bytes, little-endian; 1 for the first sample
    int64  source_timestamp     8 bytes, little-endian; ns since the Unix epoch
    uint8[16] source_gid        sequence length as LEB128 (0x10), then the 16 bytes

33 bytes in all. Written by hand on `struct` because only `swarm.bus` may import zenoh,
whose `zenoh.ext` holds the same serialiser.

rmw_zenoh's graph (``ros2 topic list``) learns of endpoints from liveliness tokens
``@ros2_lv/<domain>/<zid>/<nid>/<id>/<kind>/<enclave>/<namespace>/<node>/<topic>/...`` in
which names have their slashes replaced by ``%``; `subscriber_tokens` gives the expression
that matches every subscription of one topic, so a driver can tell that the robot listens.

The type hashes are RIHS01 (ROS Interface Hashing Standard, version 1) digests of the type
descriptions; they change only when a message definition changes, and each back end lets
a setting override them.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass

TWIST = "geometry_msgs::msg::dds_::Twist_"
TWIST_STAMPED = "geometry_msgs::msg::dds_::TwistStamped_"
ODOMETRY = "nav_msgs::msg::dds_::Odometry_"

TYPE_HASHES: dict[str, str] = {
    TWIST: "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    TWIST_STAMPED: "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
}
"""RIHS01 hashes as `ros2 topic info -v` prints them (Jazzy, Kilted, Rolling)."""

GID_SIZE = 16
"""RMW_GID_STORAGE_SIZE since Jazzy."""

ATTACHMENT_SIZE = 8 + 8 + 1 + GID_SIZE

_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_HASH = re.compile(r"RIHS01_[0-9a-f]{64}")
_INT64 = (-(2**63), 2**63)
MAX_DOMAIN_ID = 232  # the RTPS port formula leaves no room above it; ROS 2 uses the same limit


class RosNameError(ValueError):
    """A namespace, topic or type hash that ROS 2 would not accept."""


class AttachmentError(ValueError):
    """Bytes that are not an rmw_zenoh attachment."""


# --- names ---------------------------------------------------------------------------


def _tokens(name: str, what: str) -> list[str]:
    stripped = name.strip("/")
    if not stripped:
        return []
    tokens = stripped.split("/")
    for token in tokens:
        if not _TOKEN.fullmatch(token):
            raise RosNameError(
                f"{what} {name!r}: each part must be letters, digits and '_', "
                "not starting with a digit"
            )
    return tokens


def ros_name(namespace: str, topic: str) -> str:
    """The fully qualified topic without its leading slash: ``tb3_1/cmd_vel`` or ``cmd_vel``."""
    topic_tokens = _tokens(topic, "topic")
    if not topic_tokens:
        raise RosNameError("topic must not be empty")
    return "/".join(_tokens(namespace, "namespace") + topic_tokens)


def dds_topic(namespace: str, topic: str) -> str:
    """The DDS topic rmw_cyclonedds uses for a ROS 2 topic: ``rt/`` then the name."""
    return "rt/" + ros_name(namespace, topic)


def bridge_key(namespace: str, topic: str) -> str:
    """The Zenoh key zenoh-bridge-ros2dds routes a ROS 2 topic to (bridge namespace unset)."""
    return ros_name(namespace, topic)


def check_domain(domain: int) -> int:
    if not 0 <= domain <= MAX_DOMAIN_ID:
        raise RosNameError(f"domain id {domain} out of range 0..{MAX_DOMAIN_ID}")
    return domain


def check_type_hash(type_hash: str) -> str:
    if not _HASH.fullmatch(type_hash):
        raise RosNameError(f"type hash {type_hash!r}: expected RIHS01_ and 64 lowercase hex digits")
    return type_hash


def rmw_key(domain: int, namespace: str, topic: str, type_name: str, type_hash: str) -> str:
    """The key rmw_zenoh publishes and subscribes a topic on."""
    check_domain(domain)
    check_type_hash(type_hash)
    return f"{domain}/{ros_name(namespace, topic)}/{type_name}/{type_hash}"


def rmw_key_any_hash(domain: int, namespace: str, topic: str, type_name: str) -> str:
    """A key expression for a topic whatever its type hash (to listen to the robot)."""
    check_domain(domain)
    return f"{domain}/{ros_name(namespace, topic)}/{type_name}/*"


def mangle(name: str) -> str:
    """A ROS name as one key chunk of a liveliness token: slashes become ``%``."""
    return name.replace("/", "%")


def subscriber_tokens(domain: int, namespace: str, topic: str, type_name: str) -> str:
    """The liveliness key expression of every rmw_zenoh subscription to one topic."""
    check_domain(domain)
    topic_chunk = mangle("/" + ros_name(namespace, topic))
    return f"@ros2_lv/{domain}/*/*/*/MS/*/*/*/{topic_chunk}/{type_name}/**"


# --- attachment ----------------------------------------------------------------------


def _leb128(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


@dataclass(frozen=True)
class Attachment:
    """What rmw_zenoh carries beside each sample: who sent it, when, and its number."""

    sequence_number: int
    source_timestamp_ns: int
    source_gid: bytes

    def __post_init__(self) -> None:
        for label, value in (
            ("sequence_number", self.sequence_number),
            ("source_timestamp_ns", self.source_timestamp_ns),
        ):
            if not _INT64[0] <= value < _INT64[1]:
                raise AttachmentError(f"{label} {value} does not fit an int64")
        if len(self.source_gid) != GID_SIZE:
            raise AttachmentError(
                f"source_gid has {len(self.source_gid)} bytes, rmw_zenoh needs {GID_SIZE}"
            )

    def encode(self) -> bytes:
        return (
            struct.pack("<qq", self.sequence_number, self.source_timestamp_ns)
            + _leb128(GID_SIZE)
            + bytes(self.source_gid)
        )

    @classmethod
    def decode(cls, data: bytes) -> Attachment:
        if len(data) < 17:
            raise AttachmentError(f"{len(data)} bytes: too short for an rmw_zenoh attachment")
        sequence_number, timestamp = struct.unpack_from("<qq", data, 0)
        length, pos, shift = 0, 16, 0
        while True:
            if pos >= len(data) or shift > 63:
                raise AttachmentError("gid length is not a valid LEB128 number")
            byte = data[pos]
            pos += 1
            length |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80:
                break
        if length != GID_SIZE:
            raise AttachmentError(f"gid length {length}, expected {GID_SIZE}")
        if len(data) != pos + GID_SIZE:
            raise AttachmentError(
                f"{len(data)} bytes: expected {pos + GID_SIZE} for a {GID_SIZE}-byte gid"
            )
        return cls(sequence_number, timestamp, bytes(data[pos:]))
