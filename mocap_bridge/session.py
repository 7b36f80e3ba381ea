"""The NatNet client's protocol state, without I/O: datagrams in, events and requests out.

Theory of operation
-------------------
`NatNetSession` is what `mocap_bridge.client` wraps around its sockets, in the style of h11:
the client hands every datagram it receives to `receive(data, received_at)` and gets back one
event (`FrameReceived`, `ServerInfoReceived`, ...); it asks the session for the bytes of the
requests it sends (`connect_request()`, `keepalive()`, ...). The session owns:

* the bitstream version: the one given by the operator (`--natnet-version`), else the one the
  server reports in its `ServerInfo`. Only a server info that arrives on the command channel
  (`control=True`: the reply to our NAT_CONNECT) and names a supported version (2.x to 4.x)
  is taken, so a stray datagram on the data port cannot change the rules. Until a version
  is known, frames and model definitions (whose layout depends on it) are counted in
  `stats.awaiting_version` and dropped; version-independent messages still decode;
* the tick-clock frequency from the 3.0+ server info, which turns a frame's high-resolution
  stamps into Motive's own latency (camera mid-exposure to transmit);
* frame-number gap detection: duplicates and late (reordered) frames are dropped, gaps and
  resets counted;
* `stats`: counters and windows for the status message. A datagram that does not decode is
  counted in `stats.decode_errors`, its reason kept in `stats.last_error`, and dropped.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeAlias

from mocap_bridge.natnet import (
    ConnectMessage,
    FrameOfData,
    KeepAlive,
    Message,
    MessageId,
    ModelDefinitions,
    NatNetDecodeError,
    NatNetVersion,
    Request,
    RequestModelDefinitions,
    ServerInfo,
    decode_packet,
    encode_packet,
    peek_message_id,
)
from mocap_bridge.stats import Order, StreamStats

# Version-independent messages decode the same under any rules; this picks one.
_ANY_VERSION = NatNetVersion(3, 0)
_VERSIONED = (MessageId.FRAMEOFDATA, MessageId.MODELDEF)
CLIENT_NAME = "swarm-mocap"
CLIENT_VERSION = (0, 1, 0, 0)
SUPPORTED = (NatNetVersion(2, 0), NatNetVersion(5, 0))  # [from, to)
MAX_SANE_LATENCY_S = 1.0  # larger stamps differences are clock garbage, not latency


@dataclass(frozen=True, slots=True)
class FrameReceived:
    frame: FrameOfData
    received_at: float
    order: Order
    server_latency_s: float | None  # Motive's mid-exposure to transmit, when known


@dataclass(frozen=True, slots=True)
class FrameDropped:
    frame_number: int | None
    reason: str  # "duplicate", "late" or "version unknown"


@dataclass(frozen=True, slots=True)
class ServerInfoReceived:
    info: ServerInfo
    version_changed: bool


@dataclass(frozen=True, slots=True)
class ModelDefinitionsReceived:
    definitions: ModelDefinitions


@dataclass(frozen=True, slots=True)
class OtherMessage:
    message: Message


@dataclass(frozen=True, slots=True)
class DecodeFailed:
    reason: str


Event: TypeAlias = (
    FrameReceived
    | FrameDropped
    | ServerInfoReceived
    | ModelDefinitionsReceived
    | OtherMessage
    | DecodeFailed
)


class NatNetSession:
    def __init__(
        self,
        version: NatNetVersion | None = None,
        clock_frequency: int | None = None,
        client_name: str = CLIENT_NAME,
    ) -> None:
        self.forced_version = version
        self.server_info: ServerInfo | None = None
        self.model_definitions: ModelDefinitions | None = None
        self.clock_frequency = clock_frequency
        self.client_name = client_name
        self.stats = StreamStats()

    @property
    def version(self) -> NatNetVersion | None:
        if self.forced_version is not None:
            return self.forced_version
        if self.server_info is not None:
            return self.server_info.version
        return None

    # --- what the client sends

    def connect_request(self) -> bytes:
        # The NatNet field carries the operator's version as the requested bitstream, or
        # zeros ("no preference") so that the server keeps streaming what it streams.
        wanted = self.forced_version.as_tuple() if self.forced_version else (0, 0, 0, 0)
        msg = ConnectMessage(self.client_name, CLIENT_VERSION, wanted)
        return encode_packet(msg, _ANY_VERSION)

    def keepalive(self) -> bytes:
        return encode_packet(KeepAlive(), _ANY_VERSION)

    def model_definitions_request(self) -> bytes:
        return encode_packet(RequestModelDefinitions(), _ANY_VERSION)

    def command(self, text: str) -> bytes:
        return encode_packet(Request(text), _ANY_VERSION)

    # --- what the client receives

    def receive(self, data: bytes, received_at: float, control: bool = True) -> Event:
        """One datagram; `control` says it came on the command channel (from the server)."""
        stats = self.stats
        stats.datagrams += 1
        message_id = peek_message_id(data)
        version = self.version
        if message_id in _VERSIONED and version is None:
            stats.awaiting_version += 1
            return FrameDropped(None, "version unknown")
        try:
            message = decode_packet(data, version or _ANY_VERSION)
        except NatNetDecodeError as exc:
            stats.decode_errors += 1
            stats.last_error = str(exc)
            return DecodeFailed(str(exc))
        if isinstance(message, FrameOfData):
            return self._frame(message, received_at)
        if isinstance(message, ServerInfo):
            if not control:
                return OtherMessage(message)
            if not SUPPORTED[0] <= message.version < SUPPORTED[1]:
                stats.decode_errors += 1
                stats.last_error = f"server info names NatNet {message.version}: not supported"
                return DecodeFailed(stats.last_error)
            before = self.version
            self.server_info = message
            if message.connection is not None and message.connection.clock_frequency > 0:
                self.clock_frequency = message.connection.clock_frequency
            return ServerInfoReceived(message, self.version != before)
        if isinstance(message, ModelDefinitions):
            self.model_definitions = message
            return ModelDefinitionsReceived(message)
        return OtherMessage(message)

    def _frame(self, frame: FrameOfData, received_at: float) -> Event:
        stats = self.stats
        order = stats.sequence.observe(frame.frame_number)
        if not order.accepted:
            return FrameDropped(frame.frame_number, order.value)
        stats.frames.tick()
        latency = frame.server_latency_s(self.clock_frequency) if self.clock_frequency else None
        if latency is not None and not 0.0 <= latency < MAX_SANE_LATENCY_S:
            latency = None
        if latency is not None:
            stats.latency_s.add(latency)
        return FrameReceived(frame, received_at, order, latency)
