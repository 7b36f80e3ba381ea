"""What the dynamixel-sdk puts on the wire for the driver's transactions, captured in memory.

A PortHandler subclass stands in for the serial port: it records every byte the SDK writes
and answers from an emulated OpenCR model, so the SDK's own framing and parsing run as they
do on a real port, without one.
"""

from __future__ import annotations

import struct

from dynamixel_sdk import COMM_SUCCESS, PacketHandler, PortHandler

from tb3_driver import dxl
from tb3_driver.emulator import OpenCRModel
from tb3_driver.opencr import (
    CMD_ADDR,
    TELEMETRY_ADDR,
    TELEMETRY_LEN,
    command_params,
    decode_telemetry,
    heartbeat_params,
    to_int32,
)

REF_COMMAND = bytes.fromhex(
    "FF FF FD 00 C8 1D 00 03 96 00 0A 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00"
    " 32 00 00 00 4D 37"
)
REF_HEARTBEAT_7 = bytes.fromhex("FF FF FD 00 C8 06 00 03 13 00 07 23 A7")
REF_READ_TELEMETRY = bytes.fromhex("FF FF FD 00 C8 07 00 02 0A 00 AC 00 B6 2F")


class MemoryPort(PortHandler):  # type: ignore[misc]
    def __init__(self, model: OpenCRModel) -> None:
        super().__init__("memory")
        self.model = model
        self.written: list[bytes] = []
        self._rx = bytearray()
        self._parser = dxl.Parser()
        self.is_open = True
        self.tx_time_per_byte = 0.01

    def clearPort(self) -> None:
        self._rx.clear()

    def writePort(self, packet: list[int]) -> int:
        data = bytes(packet)
        self.written.append(data)
        for event in self._parser.feed(data):
            if isinstance(event, dxl.Packet):
                reply = self.model.handle(event, 0.0)
                if reply is not None:
                    self._rx += reply
        return len(data)

    def readPort(self, length: int) -> bytes:
        out = bytes(self._rx[:length])
        del self._rx[:length]
        return out

    def getBytesAvailable(self) -> int:
        return len(self._rx)


def test_sdk_command_write_is_the_reference_packet() -> None:
    port = MemoryPort(OpenCRModel(0.0))
    result, error = PacketHandler(2.0).writeTxRx(
        port, 200, CMD_ADDR, 24, list(command_params(0.10, 0.50))
    )
    assert (result, error) == (COMM_SUCCESS, 0)
    assert port.written == [REF_COMMAND]


def test_sdk_heartbeat_write_is_the_reference_packet() -> None:
    port = MemoryPort(OpenCRModel(0.0))
    result, error = PacketHandler(2.0).writeTxRx(port, 200, 19, 1, list(heartbeat_params(7)))
    assert (result, error) == (COMM_SUCCESS, 0)
    assert port.written == [REF_HEARTBEAT_7]


def test_sdk_telemetry_read_is_the_reference_packet_and_unstuffs_the_reply() -> None:
    # Positions -1 and -3 make the status hold FF FF FF FF FD FF FF FF: the reply is stuffed.
    model = OpenCRModel(0.0, initial_ticks=(-1, -3))
    port = MemoryPort(model)
    data, result, error = PacketHandler(2.0).readTxRx(port, 200, TELEMETRY_ADDR, TELEMETRY_LEN)
    assert (result, error) == (COMM_SUCCESS, 0)
    assert port.written == [REF_READ_TELEMETRY]
    assert decode_telemetry(bytes(data)).present_position == (-1, -3)


def test_sdk_returns_int32_unsigned() -> None:
    model = OpenCRModel(0.0)
    port = MemoryPort(model)
    handler = PacketHandler(2.0)
    handler.writeTxRx(port, 200, CMD_ADDR, 24, list(command_params(-0.15, -1.2)))
    raw, result, _ = handler.read4ByteTxRx(port, 200, CMD_ADDR)
    assert result == COMM_SUCCESS and raw == struct.unpack("<I", struct.pack("<i", -15))[0]
    assert to_int32(raw) == -15
    raw, _, _ = handler.read4ByteTxRx(port, 200, CMD_ADDR + 20)
    assert to_int32(raw) == -120
