"""Datagrams: the header, and the dispatch of a payload to its message's decoder or encoder."""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any, TypeAlias

from mocap_bridge.natnet import _messages
from mocap_bridge.natnet._frames import FrameOfData, decode_frame, encode_frame
from mocap_bridge.natnet._messages import ControlMessage
from mocap_bridge.natnet._models import (
    ModelDefinitions,
    decode_model_definitions,
    encode_model_definitions,
)
from mocap_bridge.natnet._primitives import (
    HEADER,
    MAX_PAYLOAD,
    U16,
    MessageId,
    NatNetDecodeError,
    NatNetEncodeError,
    Reader,
)
from mocap_bridge.natnet._versions import NatNetVersion, Rules

Message: TypeAlias = ControlMessage | ModelDefinitions | FrameOfData


_DECODERS: dict[int, Callable[[Reader, NatNetVersion], Message]] = {
    **_messages.DECODERS,
    MessageId.MODELDEF: decode_model_definitions,
    MessageId.FRAMEOFDATA: decode_frame,
}
_ENCODERS: dict[type[Any], Callable[[bytearray, Any, Rules], None]] = {
    **_messages.ENCODERS,
    ModelDefinitions: encode_model_definitions,
    FrameOfData: encode_frame,
}


def peek_message_id(data: bytes) -> int | None:
    """The message id of a datagram, or None if it is shorter than a header."""
    if len(data) < 2:
        return None
    value: int = U16.unpack_from(data, 0)[0]
    return value


def decode_packet(data: bytes, version: NatNetVersion) -> Message:
    """Decode one datagram; frames and model definitions follow `version`'s rules.

    Raises NatNetDecodeError, and nothing else, for any datagram that is not valid NatNet.
    """
    if not isinstance(data, bytes):
        data = bytes(data)
    if len(data) < 4:
        raise NatNetDecodeError(f"a NatNet datagram has a 4-byte header; got {len(data)} bytes")
    message_id, size = HEADER.unpack_from(data, 0)
    if size != len(data) - 4:
        raise NatNetDecodeError(
            f"header says {size} payload bytes, the datagram has {len(data) - 4}"
        )
    r = Reader(data, 4, len(data))
    decoder = _DECODERS.get(message_id)
    if decoder is None:
        raise NatNetDecodeError(f"unknown message id {message_id}")
    message = decoder(r, version)
    if r.pos != r.end:
        raise NatNetDecodeError(
            f"message {message_id}: {r.end - r.pos} unexpected bytes after offset {r.pos}"
        )
    return message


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
    HEADER.pack_into(out, 0, message.MESSAGE_ID, size)
    return bytes(out)
