"""The control channel: connect, server info, requests and responses, echo, keep-alive.

None of these depends on the bitstream version: they decode the same under every one.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, TypeAlias

from mocap_bridge.natnet._primitives import (
    BYTES4,
    CONNECTION_INFO,
    I32,
    NAME_FIELD,
    SENDER_BLOCK,
    U64,
    MessageId,
    NatNetDecodeError,
    NatNetEncodeError,
    Reader,
    Version4,
    put_cstr,
)
from mocap_bridge.natnet._versions import NatNetVersion, Rules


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
    """NAT_UNRECOGNIZED_REQUEST: the server's answer to a request it does not understand.

    Its payload has no published layout (a Motive 2.1 server sends 264 bytes), so it is
    carried as it came: an event to log, not a packet to reject.
    """

    MESSAGE_ID: ClassVar[int] = MessageId.UNRECOGNIZED_REQUEST
    payload: bytes = b""


ControlMessage: TypeAlias = (
    ConnectMessage
    | DiscoveryMessage
    | ServerInfo
    | Request
    | Response
    | RequestModelDefinitions
    | RequestFrameOfData
    | MessageString
    | DisconnectMessage
    | KeepAlive
    | EchoRequest
    | EchoResponse
    | UnrecognizedRequest
)

_CONNECTION = struct.Struct("<QHB4B")


# --- decoding


def _sender(r: Reader, what: str) -> tuple[str, Version4, Version4]:
    n = r.remaining()
    if n < SENDER_BLOCK:
        # A short form: just a name, as some clients send.
        if n == 0:
            return "", (0, 0, 0, 0), (0, 0, 0, 0)
        p = r.take(n, what)
        name = r.buf[p : p + n].split(b"\0", 1)[0].decode("utf-8", "replace")
        return name, (0, 0, 0, 0), (0, 0, 0, 0)
    name = r.fixed_name(f"{what} name")
    app = _v4(r.unpack(BYTES4, f"{what} app version"))
    natnet = _v4(r.unpack(BYTES4, f"{what} NatNet version"))
    return name, app, natnet


def _v4(t: tuple[Any, ...]) -> Version4:
    a, b, c, d = t
    return (int(a), int(b), int(c), int(d))


def _decode_connect(r: Reader, version: NatNetVersion) -> ControlMessage:
    start = r.pos
    name, app, natnet = _sender(r, "connect")
    if natnet == (0, 0, 0, 0) and r.end - start >= 269:
        # The "Ping" form: requested version at bytes 265..268 of the payload.
        r.pos = start + 265
        natnet = _v4(r.unpack(BYTES4, "connect requested version"))
    r.pos = r.end  # padding (Ping form) or options a newer client appends: not needed here
    return ConnectMessage(name, app, natnet)


def _decode_discovery(r: Reader, version: NatNetVersion) -> ControlMessage:
    name, app, natnet = _sender(r, "discovery")
    r.pos = r.end
    return DiscoveryMessage(name, app, natnet)


def _decode_server_info(r: Reader, version: NatNetVersion) -> ControlMessage:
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


def _text(r: Reader) -> str:
    """A text payload: up to its first NUL, or all of it if the sender left the NUL out."""
    p = r.pos
    raw = r.buf[p : r.end]
    r.pos = r.end
    return raw.split(b"\0", 1)[0].decode("utf-8", "replace")


def _decode_request(r: Reader, version: NatNetVersion) -> ControlMessage:
    return Request(_text(r))


def _decode_response(r: Reader, version: NatNetVersion) -> ControlMessage:
    if r.remaining() == 4:
        return Response(code=r.int32("response code"))
    return Response(text=_text(r))


def _decode_message_string(r: Reader, version: NatNetVersion) -> ControlMessage:
    return MessageString(_text(r))


_Decoder: TypeAlias = Callable[[Reader, NatNetVersion], ControlMessage]


def _empty(make: Callable[[], ControlMessage]) -> _Decoder:
    def decode(r: Reader, version: NatNetVersion) -> ControlMessage:
        # Tolerate a lone NUL: OptiTrack's samples append one to empty requests.
        if r.remaining() == 1 and r.buf[r.pos] == 0:
            r.pos = r.end
        return make()

    return decode


def _decode_unrecognized(r: Reader, version: NatNetVersion) -> ControlMessage:
    p = r.take(r.remaining(), "unrecognized request payload")
    return UnrecognizedRequest(r.buf[p : r.end])


def _decode_echo_request(r: Reader, version: NatNetVersion) -> ControlMessage:
    return EchoRequest(r.uint64("echo timestamp"))


def _decode_echo_response(r: Reader, version: NatNetVersion) -> ControlMessage:
    return EchoResponse(r.uint64("echo request timestamp"), r.uint64("echo server timestamp"))


DECODERS: dict[int, _Decoder] = {
    MessageId.CONNECT: _decode_connect,
    MessageId.SERVERINFO: _decode_server_info,
    MessageId.REQUEST: _decode_request,
    MessageId.RESPONSE: _decode_response,
    MessageId.REQUEST_MODELDEF: _empty(RequestModelDefinitions),
    MessageId.REQUEST_FRAMEOFDATA: _empty(RequestFrameOfData),
    MessageId.MESSAGESTRING: _decode_message_string,
    MessageId.DISCONNECT: _empty(DisconnectMessage),
    MessageId.KEEPALIVE: _empty(KeepAlive),
    MessageId.ECHOREQUEST: _decode_echo_request,
    MessageId.ECHORESPONSE: _decode_echo_response,
    MessageId.DISCOVERY: _decode_discovery,
    MessageId.UNRECOGNIZED_REQUEST: _decode_unrecognized,
}


# --- encoding


def _put_fixed_name(out: bytearray, text: str) -> None:
    raw = text.encode("utf-8")
    if b"\0" in raw or len(raw) >= NAME_FIELD:
        raise NatNetEncodeError(f"name {text!r} must be under {NAME_FIELD} bytes without NUL")
    out += raw.ljust(NAME_FIELD, b"\0")


def _put_sender(out: bytearray, name: str, app: Version4, natnet: Version4) -> None:
    _put_fixed_name(out, name)
    out += BYTES4.pack(*app)
    out += BYTES4.pack(*natnet)


def _enc_connect(out: bytearray, m: ControlMessage, rules: Rules) -> None:
    assert isinstance(m, ConnectMessage | DiscoveryMessage)
    _put_sender(out, m.app_name, m.app_version, m.natnet_version)


def _enc_server_info(out: bytearray, m: ControlMessage, rules: Rules) -> None:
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


def _enc_request(out: bytearray, m: ControlMessage, rules: Rules) -> None:
    assert isinstance(m, Request)
    put_cstr(out, m.command)


def _enc_response(out: bytearray, m: ControlMessage, rules: Rules) -> None:
    assert isinstance(m, Response)
    if (m.code is None) == (m.text is None):
        raise NatNetEncodeError("a Response carries exactly one of code and text")
    if m.code is not None:
        out += I32.pack(m.code)
        return
    assert m.text is not None
    start = len(out)
    put_cstr(out, m.text)
    if len(out) - start == 4:
        out.append(0)  # a 4-byte payload would read as an int32 code


def _enc_message_string(out: bytearray, m: ControlMessage, rules: Rules) -> None:
    assert isinstance(m, MessageString)
    put_cstr(out, m.text)


def _enc_nothing(out: bytearray, m: ControlMessage, rules: Rules) -> None:
    pass


def _enc_unrecognized(out: bytearray, m: ControlMessage, rules: Rules) -> None:
    assert isinstance(m, UnrecognizedRequest)
    out += m.payload


def _enc_echo_request(out: bytearray, m: ControlMessage, rules: Rules) -> None:
    assert isinstance(m, EchoRequest)
    out += U64.pack(m.timestamp)


def _enc_echo_response(out: bytearray, m: ControlMessage, rules: Rules) -> None:
    assert isinstance(m, EchoResponse)
    out += U64.pack(m.request_timestamp)
    out += U64.pack(m.server_timestamp)


ENCODERS: dict[type[Any], Callable[[bytearray, ControlMessage, Rules], None]] = {
    ConnectMessage: _enc_connect,
    DiscoveryMessage: _enc_connect,
    ServerInfo: _enc_server_info,
    Request: _enc_request,
    Response: _enc_response,
    RequestModelDefinitions: _enc_nothing,
    RequestFrameOfData: _enc_nothing,
    MessageString: _enc_message_string,
    DisconnectMessage: _enc_nothing,
    KeepAlive: _enc_nothing,
    EchoRequest: _enc_echo_request,
    EchoResponse: _enc_echo_response,
    UnrecognizedRequest: _enc_unrecognized,
}
