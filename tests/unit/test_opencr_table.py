"""The OpenCR control table, value encodings, int32 conversions, clamps and odometry."""

from __future__ import annotations

import itertools
import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tb3_driver import opencr
from tb3_driver.opencr import (
    CONTROL_TABLE,
    FIELDS,
    TELEMETRY_ADDR,
    TELEMETRY_LEN,
    WheelOdometry,
    clamp_command,
    command_params,
    decode_telemetry,
    encode_field,
    quantize,
    to_int32,
    to_uint32,
)


def test_fields_are_sorted_disjoint_and_sourced() -> None:
    for a, b in itertools.pairwise(CONTROL_TABLE):
        assert a.end <= b.addr, (a.name, b.name)
    assert all(f.source for f in CONTROL_TABLE)
    assert len(FIELDS) == len(CONTROL_TABLE)


def test_documented_addresses() -> None:
    expected = {
        "model_number": 0,
        "model_information": 2,
        "firmware_version": 6,
        "millis": 10,
        "debug_mode": 14,
        "host_connected": 15,
        "device_status": 18,
        "heartbeat": 19,
        "battery_voltage": 42,
        "battery_percentage": 46,
        "imu_recalibration": 59,
        "gyro_x": 60,
        "accel_x": 72,
        "orientation_w": 96,
        "present_velocity_left": 128,
        "present_velocity_right": 132,
        "present_position_left": 136,
        "present_position_right": 140,
        "motor_torque_enable": 149,
        "cmd_linear_x": 150,
        "cmd_angular_z": 170,
        "profile_acceleration_left": 174,
        "profile_acceleration_right": 178,
    }
    assert {name: FIELDS[name].addr for name in expected} == expected


def test_telemetry_block_and_command_span() -> None:
    assert (TELEMETRY_ADDR, TELEMETRY_LEN) == (10, 172)
    assert FIELDS["profile_acceleration_right"].end == TELEMETRY_ADDR + TELEMETRY_LEN
    assert (opencr.CMD_ADDR, opencr.CMD_LEN) == (150, 24)


@pytest.mark.parametrize(
    ("unsigned", "signed"),
    [
        (0, 0),
        (1, 1),
        (0x7FFF_FFFF, 2**31 - 1),
        (0x8000_0000, -(2**31)),
        (0xFFFF_FFFF, -1),
        (0xFFFF_FFF6, -10),
    ],
)
def test_int32_conversions(unsigned: int, signed: int) -> None:
    assert to_int32(unsigned) == signed
    assert to_uint32(signed) == unsigned


@given(st.integers(-(2**31), 2**31 - 1))
def test_int32_round_trip(value: int) -> None:
    assert to_int32(to_uint32(value)) == value
    assert to_uint32(value) == int.from_bytes(struct.pack("<i", value), "little")


@pytest.mark.parametrize("bad", [-1, 2**32])
def test_to_int32_rejects_out_of_range(bad: int) -> None:
    with pytest.raises(ValueError):
        to_int32(bad)


@pytest.mark.parametrize("bad", [2**31, -(2**31) - 1])
def test_to_uint32_rejects_out_of_range(bad: int) -> None:
    with pytest.raises(ValueError):
        to_uint32(bad)


def test_command_layout_and_signs() -> None:
    assert command_params(0.10, 0.50) == struct.pack("<6i", 10, 0, 0, 0, 0, 50)
    back = struct.unpack("<6i", command_params(-0.10, -0.50))
    assert back == (-10, 0, 0, 0, 0, -50)
    # What the SDK's read4ByteTxRx would return for the linear field, converted back.
    unsigned = int.from_bytes(command_params(-0.10, 0.0)[:4], "little")
    assert unsigned == 0xFFFF_FFF6 and to_int32(unsigned) == -10


def test_quantize_rounds_where_the_stock_node_truncates() -> None:
    assert int(0.29 * 100) == 28
    assert quantize(0.29) == 29
    assert quantize(-0.29) == -29


def test_clamp_examples() -> None:
    assert clamp_command(0.30, 0.0) == pytest.approx((0.21, 0.0))
    assert clamp_command(0.0, 3.0) == pytest.approx((0.0, 2.625))  # wheel limit first
    assert clamp_command(0.20, 1.0) == pytest.approx((0.15, 0.75))  # curvature kept
    assert clamp_command(0.1, 0.5) == (0.1, 0.5)
    assert clamp_command(math.nan, 0.5) == (0.0, 0.0)
    assert clamp_command(0.1, math.inf) == (0.0, 0.0)


@given(st.floats(-5, 5), st.floats(-20, 20))
def test_clamped_commands_are_within_limits_and_never_need_stuffing(v: float, w: float) -> None:
    cv, cw = clamp_command(v, w)
    assert abs(cv) <= 0.21 + 1e-12 and abs(cw) <= 2.63 + 1e-12
    assert abs(cv) + abs(cw) * 0.080 <= 0.21 + 1e-9
    # The SDK's transmit stuffing has a bug (it drops the grown packet); the command bytes
    # must therefore never contain FF FF FD, which holds for every clamped command.
    body = b"\x03\x96\x00" + command_params(cv, cw)
    assert b"\xff\xff\xfd" not in body


def _block(values: dict[str, float]) -> bytes:
    block = bytearray(TELEMETRY_LEN)
    for name, value in values.items():
        f = FIELDS[name]
        block[f.addr - TELEMETRY_ADDR : f.end - TELEMETRY_ADDR] = encode_field(f, value)
    return bytes(block)


def test_decode_telemetry() -> None:
    t = decode_telemetry(
        _block(
            {
                "millis": 123456,
                "host_connected": 1,
                "device_status": -1,
                "heartbeat": 42,
                "battery_voltage": 1187,
                "battery_percentage": 8050,
                "gyro_z": 0.5,
                "accel_z": 9.81,
                "orientation_w": 1.0,
                "present_velocity_left": -100,
                "present_velocity_right": 100,
                "present_position_left": -(2**31),
                "present_position_right": 2**31 - 1,
                "motor_torque_enable": 1,
                "cmd_linear_x": -21,
                "cmd_angular_z": 263,
            }
        )
    )
    assert t.millis == 123456 and t.host_connected and t.heartbeat == 42
    assert t.device_status == -1
    assert t.battery_v == pytest.approx(11.87) and t.battery_percent == pytest.approx(80.5)
    assert t.gyro[2] == pytest.approx(0.5) and t.accel[2] == pytest.approx(9.81, rel=1e-6)
    assert t.present_velocity == (-100, 100)
    assert t.present_position == (-(2**31), 2**31 - 1)
    assert (t.cmd_linear, t.cmd_angular) == (-21, 263)
    left, right = t.wheel_speeds_mps
    assert right == pytest.approx(100 * 0.229 * 2 * math.pi / 60 * 0.033) and left == -right


def test_decode_telemetry_rejects_a_short_block() -> None:
    with pytest.raises(ValueError):
        decode_telemetry(bytes(TELEMETRY_LEN - 1))


def test_odometry_straight_and_turn() -> None:
    odo = WheelOdometry()
    odo.update(0, 0)
    x, y, yaw = odo.update(4096, 4096)
    assert x == pytest.approx(2 * math.pi * 0.033) and y == pytest.approx(0.0) and yaw == 0.0
    odo = WheelOdometry()
    odo.update(0, 0)
    quarter = round(4096 * (math.pi / 2 * 0.080) / (2 * math.pi * 0.033))
    _, _, yaw = odo.update(-quarter, quarter)
    assert yaw == pytest.approx(math.pi / 2, abs=2e-3)


def test_odometry_across_int32_wrap() -> None:
    odo = WheelOdometry()
    odo.update(2**31 - 10, 2**31 - 10)
    x, _, _ = odo.update(-(2**31) + 10, -(2**31) + 10)  # +20 ticks each, through the wrap
    assert x == pytest.approx(20 * 2 * math.pi / 4096 * 0.033)
