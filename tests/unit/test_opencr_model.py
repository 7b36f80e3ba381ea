"""The emulated OpenCR firmware (tb3_driver.emulator.OpenCRModel), driven with a fake clock."""

from __future__ import annotations

import struct

import pytest

from tb3_driver import dxl
from tb3_driver.emulator import WHEEL_LIMIT_UNITS, Fault, OpenCRModel, spoil
from tb3_driver.opencr import (
    FIELDS,
    TELEMETRY_ADDR,
    TELEMETRY_LEN,
    WheelOdometry,
    command_params,
    decode_telemetry,
)

ID = 200


def packet(instruction: int, params: bytes = b"", packet_id: int = ID) -> dxl.Packet:
    raw = dxl.encode(packet_id, instruction, params)
    return dxl.Packet(packet_id, instruction, params, raw)


def status(reply: bytes | None) -> tuple[int, bytes]:
    assert reply is not None
    (event,) = dxl.Parser().feed(reply)
    assert isinstance(event, dxl.Packet) and event.instruction == dxl.Instruction.STATUS
    return event.params[0], event.params[1:]


def read(model: OpenCRModel, addr: int, length: int, now: float = 0.0) -> bytes:
    error, data = status(model.handle(packet(2, struct.pack("<HH", addr, length)), now))
    assert error == 0
    return data


def write(model: OpenCRModel, addr: int, data: bytes, now: float = 0.0) -> int:
    error, _ = status(model.handle(packet(3, struct.pack("<H", addr) + data), now))
    return error


class Clock:
    def __init__(self, model: OpenCRModel) -> None:
        self.model = model
        self.now = 0.0
        self.beat = 0
        self.last_beat_at = 0.0

    def run(
        self, seconds: float, heartbeat_every: float | None = None, step: float = 0.002
    ) -> None:
        end = self.now + seconds
        next_beat = self.now
        while self.now < end - 1e-12:
            if heartbeat_every is not None and self.now >= next_beat:
                self.beat = (self.beat + 1) & 0xFF
                assert write(self.model, 19, bytes([self.beat]), self.now) == 0
                self.last_beat_at = self.now
                next_beat += heartbeat_every
            self.model.tick(self.now)
            self.now += step


def moving_model() -> tuple[OpenCRModel, Clock]:
    model = OpenCRModel(0.0)
    clock = Clock(model)
    clock.run(0.1, heartbeat_every=0.05)
    assert write(model, 150, command_params(0.10, 0.50), clock.now) == 0
    clock.run(0.1, heartbeat_every=0.05)
    return model, clock


def test_ping_and_identity() -> None:
    model = OpenCRModel(0.0, firmware_version=5)
    error, params = status(model.handle(packet(dxl.Instruction.PING), 0.0))
    assert error == 0 and params == b"\x00\x50\x05"
    assert read(model, 0, 2) == b"\x00\x50"
    assert read(model, 2, 5) == b"\x01\x00\x00\x00\x05"


def test_silent_for_other_ids_broadcast_and_unsupported_instructions() -> None:
    model = OpenCRModel(0.0)
    assert model.handle(packet(dxl.Instruction.PING, packet_id=1), 0.0) is None
    assert model.handle(packet(dxl.Instruction.PING, packet_id=dxl.BROADCAST_ID), 0.0) is None
    assert model.handle(packet(dxl.Instruction.SYNC_READ, b"\x00\x00\x02\x00\xc8"), 0.0) is None
    assert model.handle(packet(dxl.Instruction.BULK_READ, b"\xc8\x00\x00\x02\x00"), 0.0) is None
    assert model.handle(packet(dxl.Instruction.READ, b"\x00\x00"), 0.0) is None
    assert model.counters.ignored == 5


def test_read_out_of_range_and_read_only_writes_are_refused() -> None:
    model = OpenCRModel(0.0)
    error, _ = status(model.handle(packet(2, struct.pack("<HH", 250, 10)), 0.0))
    assert error == dxl.StatusError.DATA_RANGE
    assert write(model, 0, b"\x00\x00") == dxl.StatusError.ACCESS
    assert write(model, 15, b"\x01") == dxl.StatusError.ACCESS  # host connected is the firmware's
    assert read(model, 0, 2) == b"\x00\x50"
    assert model.counters.refused_writes == 2


def test_commands_wait_for_a_heartbeat() -> None:
    model = OpenCRModel(0.0)
    clock = Clock(model)
    assert write(model, 150, command_params(0.10, 0.0)) == 0
    clock.run(0.3)
    assert model.wheel_speeds == (0.0, 0.0) and not model.connected
    clock.run(0.1, heartbeat_every=0.05)
    assert model.connected and read(model, 15, 1) == b"\x01"
    # The command written before the connection was zeroed by the disconnected firmware.
    assert model.wheel_speeds == (0.0, 0.0)
    assert write(model, 150, command_params(0.10, 0.0), clock.now) == 0
    clock.run(0.05, heartbeat_every=0.05)
    left, right = model.wheel_speeds
    assert left == right == pytest.approx(0.10, abs=1e-3)


def test_wheels_follow_the_command() -> None:
    model, _ = moving_model()
    left, right = model.wheel_speeds
    assert left == pytest.approx(0.06, abs=1e-3) and right == pytest.approx(0.14, abs=1e-3)
    v, w = model.body_velocity
    assert v == pytest.approx(0.10, abs=1e-3) and w == pytest.approx(0.50, abs=1e-2)


def test_heartbeat_timeout_zeroes_the_wheels_and_reconnection_keeps_them_still() -> None:
    model, clock = moving_model()
    clock.run(0.48 - (clock.now - clock.last_beat_at))  # no heartbeat change from here
    assert model.wheel_speeds != (0.0, 0.0) and model.connected
    clock.run(0.045)  # 500 ms timeout plus at most one 20 ms motor-control step
    assert model.wheel_speeds == (0.0, 0.0) and not model.connected
    assert model.counters.heartbeat_timeouts == 1
    clock.run(0.2, heartbeat_every=0.05)
    assert model.connected and model.wheel_speeds == (0.0, 0.0)


def test_debug_mode_disables_the_heartbeat_timeout() -> None:
    model, clock = moving_model()
    assert write(model, 14, b"\x01", clock.now) == 0
    clock.run(1.0)
    assert model.connected and model.wheel_speeds != (0.0, 0.0)


def test_partial_write_is_answered_but_ignored() -> None:
    model, clock = moving_model()
    before = model.wheel_speeds
    assert write(model, 150, struct.pack("<h", 0), clock.now) == 0  # 2 of the 4 bytes
    assert write(model, 168, struct.pack("<i", 0), clock.now) == 0  # straddles 170
    clock.run(0.1, heartbeat_every=0.05)
    assert model.wheel_speeds == before
    assert model.counters.partial_writes >= 2


def test_firmware_clamps_the_command_and_the_wheels() -> None:
    model, clock = moving_model()
    assert write(model, 150, struct.pack("<6i", 50, 0, 0, 0, 0, 0), clock.now) == 0
    clock.run(0.05, heartbeat_every=0.05)
    left, right = model.wheel_speeds
    assert left == right == pytest.approx(WHEEL_LIMIT_UNITS * 0.229 * 2 * 3.14159265 / 60 * 0.033)
    assert write(model, 150, struct.pack("<6i", 0, 0, 0, 0, 0, -1000), clock.now) == 0
    clock.run(0.05, heartbeat_every=0.05)
    left, right = model.wheel_speeds
    assert left == -right and right < 0 and abs(right) <= 0.2108


def test_torque_off_stops_the_wheels() -> None:
    model, clock = moving_model()
    assert write(model, 149, b"\x00", clock.now) == 0
    clock.run(0.05, heartbeat_every=0.05)
    assert model.wheel_speeds == (0.0, 0.0)


def test_telemetry_block_moves_and_wraps() -> None:
    model = OpenCRModel(0.0, initial_ticks=(2**31 - 50, 2**31 - 50))
    clock = Clock(model)
    clock.run(0.1, heartbeat_every=0.05)
    assert write(model, 150, command_params(0.20, 0.0), clock.now) == 0
    odo = WheelOdometry()
    first = decode_telemetry(read(model, TELEMETRY_ADDR, TELEMETRY_LEN))
    odo.update(*first.present_position)
    for _ in range(20):
        clock.run(0.05, heartbeat_every=0.05)
        t = decode_telemetry(read(model, TELEMETRY_ADDR, TELEMETRY_LEN))
        odo.update(*t.present_position)
    assert t.present_position[0] < 0  # the int32 counter wrapped
    assert t.present_velocity[0] == t.present_velocity[1] > 0
    assert t.host_connected and t.millis == pytest.approx(clock.now * 1000, abs=5)
    assert odo.pose[0] == pytest.approx(model.pose[0], abs=2e-3)
    assert 0.15 < odo.pose[0] < 0.25


def test_motors_not_connected_reports_device_status() -> None:
    model = OpenCRModel(0.0, motors_connected=False)
    assert struct.unpack("<b", read(model, FIELDS["device_status"].addr, 1))[0] == -1


def test_spoil() -> None:
    reply = dxl.encode_status(ID, 0, b"\x00\x50")
    assert spoil(reply, Fault.NONE) == reply
    assert spoil(reply, Fault.SILENT) is None and spoil(reply, Fault.DEAF) is None
    partial = spoil(reply, Fault.PARTIAL)
    assert partial is not None and 0 < len(partial) < len(reply)
    corrupt = spoil(reply, Fault.CORRUPT)
    assert corrupt is not None
    events = dxl.Parser().feed(corrupt)
    assert not any(isinstance(e, dxl.Packet) for e in events)
    assert isinstance(events[0], dxl.Rejected) and events[0].reason == "bad crc"
