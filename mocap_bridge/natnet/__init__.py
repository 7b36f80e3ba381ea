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

Safety. Every read goes through `Reader`, which checks the bytes left before each read and
raises `NatNetDecodeError` (a `ValueError`) for a truncated, oversized or inconsistent
packet: never IndexError or struct.error. Every count is checked against the bytes left
(count x the smallest item's size must fit) before anything is allocated, so a forged count
cannot make the decoder loop or allocate beyond the packet's own size; every item consumes
at least one byte, so every loop ends. A packet must be consumed exactly: a header length
that disagrees with the datagram, a 4.1 section whose byte count disagrees with its items,
or bytes left after the end-of-data tag all raise. That strictness is what turns "decoded
with the wrong version's rules" into an error instead of silently shifted counts. It holds
wherever the layout is known; NAT_UNRECOGNIZED_REQUEST has none published (Motive 2.1
sends a 264-byte payload with it), so its payload is kept as opaque bytes.

Encoding writes exactly what the given version's bitstream carries: a field the version
lacks (rigid-body markers from 3.0 on, params before 2.6, assets before 4.1, ...) is left
out, and decodes as its empty default (None or ()). Round trip: for a record that holds only
what its version carries, `decode_packet(encode_packet(m, v), v) == m`.

Layout. The package is this docstring and its public names; the work is done in private
modules, each of one part of the protocol: `_primitives` (header, message ids, error types,
the bounds-checked reader), `_versions` (`NatNetVersion`, `Rules`), `_messages` (the control
channel), `_models` (model definitions), `_frames` (frames) and `_packets` (`decode_packet`,
`encode_packet`: a payload to its message's decoder or encoder). Import from
`mocap_bridge.natnet` only.

Written by hand: no maintained Python library decodes NatNet 2.5 to 4.x without sockets;
layouts follow OptiTrack's PacketClient sample (SDK 2.5 to 4.3) and real Motive captures.
"""

from __future__ import annotations

from mocap_bridge.natnet._frames import (
    Asset,
    AssetMarker,
    AssetRigidBody,
    Device,
    ForcePlate,
    FrameOfData,
    LabeledMarker,
    MarkerSet,
    RigidBody,
    RigidBodyMarker,
    Skeleton,
)
from mocap_bridge.natnet._messages import (
    ConnectionInfo,
    ConnectMessage,
    DisconnectMessage,
    DiscoveryMessage,
    EchoRequest,
    EchoResponse,
    KeepAlive,
    MessageString,
    Request,
    RequestFrameOfData,
    RequestModelDefinitions,
    Response,
    ServerInfo,
    UnrecognizedRequest,
)
from mocap_bridge.natnet._models import (
    AssetDescription,
    AssetMarkerDescription,
    CameraDescription,
    Dataset,
    DeviceDescription,
    ForcePlateDescription,
    MarkerSetDescription,
    ModelDefinitions,
    RigidBodyDescription,
    RigidBodyMarkerDescription,
    SkeletonDescription,
    UnknownDataset,
)
from mocap_bridge.natnet._packets import (
    Message,
    decode_packet,
    encode_packet,
    peek_message_id,
)
from mocap_bridge.natnet._primitives import (
    MAX_PAYLOAD,
    MessageId,
    NatNetDecodeError,
    NatNetEncodeError,
)
from mocap_bridge.natnet._versions import (
    NatNetVersion,
    Rules,
)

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
