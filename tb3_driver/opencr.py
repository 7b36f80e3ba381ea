"""The OpenCR's control table (TurtleBot3 ROS 2 firmware) and pure encoding of its values.

Theory of operation
-------------------
The OpenCR is a Dynamixel Protocol 2.0 device (ID 200) whose control table holds the
robot's state and its velocity command. Everything this project knows about that table is
in `CONTROL_TABLE`, one row per field, each naming where the fact comes from:

- [fw]   ROBOTIS-GIT/OpenCR, libraries/turtlebot3_ros2/src/turtlebot3/turtlebot3.cpp
         (enum ControlTableItemAddr, the write callback, the heartbeat check), firmware
         0.2.1, which reports firmware version 5
- [node] ROBOTIS-GIT/turtlebot3, turtlebot3_node/include/turtlebot3_node/control_table.hpp

Older firmware kept `micros` at 14..17, where 0.2.1 has debug mode and host connected,
which is one reason the driver refuses firmware versions it does not know.

All values are little-endian. The host reads telemetry as one 172-byte block from address
10 (`TELEMETRY_ADDR`, `TELEMETRY_LEN`, as the stock node does) and decodes it with
`decode_telemetry`; it commands with one 24-byte write at address 150 (`command_params`):
int32[6] = {linear x, linear y, linear z, angular x, angular y, angular z} in 0.01 units,
of which the firmware uses the first and the last. The firmware applies a field only when
a single write covers all of it, so the command must never be split.

The SDK returns 4-byte values as unsigned integers; `to_int32` / `to_uint32` convert.
`WheelOdometry` integrates the wheel encoders (4096 ticks per revolution, int32 counters
that may wrap) into a planar pose, as the stock node's odometry does. Nothing here does I/O.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

from swarm.geometry import BURGER, DiffDriveLimits, saturate_wheels, unicycle_step

# Where the OpenCR enumerates over USB (CDC ACM) when nothing renames it (deploy/udev does).
DEFAULT_PORT = "/dev/ttyACM0"
DEVICE_ID = 200
BAUDRATE = 1_000_000
PROTOCOL_VERSION = 2.0
MODEL_NUMBER = 0x5000
MODELS: Mapping[int, str] = {1: "Burger", 2: "Waffle", 3: "Waffle with manipulator"}
SUPPORTED_MODELS = frozenset({1})  # limits and odometry here are the Burger's
SUPPORTED_FIRMWARE = frozenset({5})  # firmware 0.2.1, the table below [fw]
HEARTBEAT_TIMEOUT_S = 0.5  # [fw] HEARTBEAT_TIMEOUT_MS
MOTOR_CONTROL_PERIOD_S = 0.020  # [fw] INTERVAL_MS_TO_CONTROL_MOTOR

TICKS_PER_REV = 4096
RPM_PER_UNIT = 0.229  # Dynamixel X-series present velocity unit
# The firmware's own clamps of the command [fw]: 0.033 m * 2 pi * 61 rpm / 60, and that
# over the Burger's turning radius (0.080 m).
FIRMWARE_MAX_LINEAR = 0.033 * 2.0 * math.pi * 61.0 / 60.0
FIRMWARE_MAX_ANGULAR = FIRMWARE_MAX_LINEAR / 0.080

Kind = Literal["u8", "i8", "u16", "u32", "i32", "f32"]
_FORMAT: Mapping[Kind, str] = {
    "u8": "<B",
    "i8": "<b",
    "u16": "<H",
    "u32": "<I",
    "i32": "<i",
    "f32": "<f",
}


@dataclass(frozen=True)
class Field:
    """One control-table item."""

    name: str
    addr: int
    kind: Kind
    writable: bool
    meaning: str
    source: str

    @property
    def size(self) -> int:
        return struct.calcsize(_FORMAT[self.kind])

    @property
    def end(self) -> int:
        return self.addr + self.size


CONTROL_TABLE: tuple[Field, ...] = (
    Field("model_number", 0, "u16", False, "0x5000", "fw, node"),
    Field("model_information", 2, "u32", False, "1 Burger, 2 Waffle, 3 manipulator", "fw, node"),
    Field("firmware_version", 6, "u8", False, "5 for firmware 0.2.1", "fw, ref"),
    Field("id", 7, "u8", False, "200", "fw, node"),
    Field("baud_rate", 8, "u8", False, "3 = 1 Mbaud", "fw, node"),
    Field("millis", 10, "u32", False, "firmware uptime, ms", "fw, node"),
    Field("debug_mode", 14, "u8", True, "1 disables the heartbeat timeout: never write", "ref"),
    Field("host_connected", 15, "u8", False, "1 while the heartbeat is alive", "ref"),
    Field("device_status", 18, "i8", False, "0 running, -1 motors not connected", "fw, node"),
    Field("heartbeat", 19, "u8", True, "counter the host changes within 500 ms", "fw, node"),
    Field("user_led_1", 20, "u8", True, "", "fw, node"),
    Field("user_led_2", 21, "u8", True, "", "fw, node"),
    Field("user_led_3", 22, "u8", True, "", "fw, node"),
    Field("user_led_4", 23, "u8", True, "", "fw, node"),
    Field("button_1", 26, "u8", False, "", "fw, node"),
    Field("button_2", 27, "u8", False, "", "fw, node"),
    Field("bumper_1", 28, "u8", False, "", "fw, node"),
    Field("bumper_2", 29, "u8", False, "", "fw, node"),
    Field("illumination", 30, "u32", False, "", "fw, node"),
    Field("ir", 34, "u32", False, "", "fw, node"),
    Field("sonar", 38, "f32", False, "", "fw, node"),
    Field("battery_voltage", 42, "u32", False, "V x 100", "fw, node"),
    Field("battery_percentage", 46, "u32", False, "% x 100", "fw, node"),
    Field("sound", 50, "u8", True, "melody number", "fw, node"),
    Field("imu_recalibration", 59, "u8", True, "1 recalibrates; blocks up to 5 s", "fw, node"),
    Field("gyro_x", 60, "f32", False, "rad/s", "fw, node"),
    Field("gyro_y", 64, "f32", False, "rad/s", "fw, node"),
    Field("gyro_z", 68, "f32", False, "rad/s", "fw, node"),
    Field("accel_x", 72, "f32", False, "m/s^2", "fw, node"),
    Field("accel_y", 76, "f32", False, "m/s^2", "fw, node"),
    Field("accel_z", 80, "f32", False, "m/s^2", "fw, node"),
    Field("magnetic_x", 84, "f32", False, "", "fw, node"),
    Field("magnetic_y", 88, "f32", False, "", "fw, node"),
    Field("magnetic_z", 92, "f32", False, "", "fw, node"),
    Field("orientation_w", 96, "f32", False, "quaternion", "fw, node"),
    Field("orientation_x", 100, "f32", False, "quaternion", "fw, node"),
    Field("orientation_y", 104, "f32", False, "quaternion", "fw, node"),
    Field("orientation_z", 108, "f32", False, "quaternion", "fw, node"),
    Field("present_current_left", 120, "i32", False, "", "fw, node"),
    Field("present_current_right", 124, "i32", False, "", "fw, node"),
    Field("present_velocity_left", 128, "i32", False, "0.229 rpm per unit", "fw, node"),
    Field("present_velocity_right", 132, "i32", False, "0.229 rpm per unit", "fw, node"),
    Field("present_position_left", 136, "i32", False, "ticks, 4096 per rev", "fw, node"),
    Field("present_position_right", 140, "i32", False, "ticks, 4096 per rev", "fw, node"),
    Field("motor_torque_enable", 149, "u8", True, "", "fw, node"),
    Field("cmd_linear_x", 150, "i32", True, "0.01 m/s", "fw, node"),
    Field("cmd_linear_y", 154, "i32", True, "unused", "fw, node"),
    Field("cmd_linear_z", 158, "i32", True, "unused", "fw, node"),
    Field("cmd_angular_x", 162, "i32", True, "unused", "fw, node"),
    Field("cmd_angular_y", 166, "i32", True, "unused", "fw, node"),
    Field("cmd_angular_z", 170, "i32", True, "0.01 rad/s", "fw, node"),
    Field("profile_acceleration_left", 174, "u32", True, "motor units", "fw, node"),
    Field("profile_acceleration_right", 178, "u32", True, "motor units", "fw, node"),
)
FIELDS: Mapping[str, Field] = {f.name: f for f in CONTROL_TABLE}

TELEMETRY_ADDR = 10
TELEMETRY_LEN = 172  # addresses 10..181, everything from millis to the profile accelerations
CMD_ADDR = FIELDS["cmd_linear_x"].addr
CMD_LEN = FIELDS["cmd_angular_z"].end - CMD_ADDR  # 24


def to_int32(value: int) -> int:
    """An unsigned 32-bit value (as the SDK returns it) read as two's-complement int32."""
    if not 0 <= value <= 0xFFFF_FFFF:
        raise ValueError(f"{value} is not an unsigned 32-bit value")
    return value - (1 << 32) if value & 0x8000_0000 else value


def to_uint32(value: int) -> int:
    """An int32 as the unsigned 32-bit value the SDK's write4Byte calls expect."""
    if not -(1 << 31) <= value < (1 << 31):
        raise ValueError(f"{value} does not fit in int32")
    return value & 0xFFFF_FFFF


def encode_field(field: Field, value: float) -> bytes:
    """The little-endian bytes of one field's value."""
    if field.kind == "f32":
        return struct.pack(_FORMAT[field.kind], float(value))
    return struct.pack(_FORMAT[field.kind], int(value))


def decode_field(field: Field, block: bytes | bytearray, block_addr: int = 0) -> int | float:
    """One field's value out of a block of bytes read from `block_addr`."""
    offset = field.addr - block_addr
    if offset < 0 or offset + field.size > len(block):
        raise ValueError(f"{field.name} ({field.addr}..{field.end}) is not in the block")
    value: int | float = struct.unpack_from(_FORMAT[field.kind], block, offset)[0]
    return value


def clamp_command(v: float, w: float, limits: DiffDriveLimits = BURGER) -> tuple[float, float]:
    """Within the Burger's real limits (0.21 m/s, 2.63 rad/s, 0.21 m/s per wheel).

    Non-finite input becomes zero: a NaN must never reach the motors.
    """
    if not (math.isfinite(v) and math.isfinite(w)):
        return 0.0, 0.0
    return saturate_wheels(v, w, limits)


def quantize(value: float) -> int:
    """A velocity in the command's 0.01 units.

    The stock node truncates (`static_cast<int32_t>(x * 100)`), which turns 0.29 into 28
    because 0.29 * 100 is 28.999...; rounding keeps the value the caller asked for.
    """
    return round(value * 100.0)


def command_params(v: float, w: float) -> bytes:
    """The 24 bytes written at address 150: int32[6] {v x 100, 0, 0, 0, 0, w x 100}."""
    return struct.pack("<6i", quantize(v), 0, 0, 0, 0, quantize(w))


def heartbeat_params(counter: int) -> bytes:
    return bytes([counter & 0xFF])


@dataclass(frozen=True)
class OpenCRTelemetry:
    """The 172-byte telemetry block, decoded."""

    millis: int
    debug_mode: bool
    host_connected: bool
    device_status: int
    heartbeat: int
    battery_v: float
    battery_percent: float
    gyro: tuple[float, float, float]
    accel: tuple[float, float, float]
    orientation_wxyz: tuple[float, float, float, float]
    present_velocity: tuple[int, int]  # left, right in 0.229 rpm units
    present_position: tuple[int, int]  # left, right in ticks
    torque_enabled: bool
    cmd_linear: int  # as last written, 0.01 m/s
    cmd_angular: int  # as last written, 0.01 rad/s

    @property
    def wheel_speeds_mps(self) -> tuple[float, float]:
        left, right = self.present_velocity
        return wheel_speed_mps(left), wheel_speed_mps(right)

    @property
    def wheel_angles_rad(self) -> tuple[float, float]:
        left, right = self.present_position
        return ticks_to_rad(left), ticks_to_rad(right)


def decode_telemetry(block: bytes) -> OpenCRTelemetry:
    """Decode the block read from `TELEMETRY_ADDR`; raises ValueError if it is short."""
    if len(block) != TELEMETRY_LEN:
        raise ValueError(f"telemetry block of {len(block)} bytes, expected {TELEMETRY_LEN}")

    def get(name: str) -> int | float:
        return decode_field(FIELDS[name], block, TELEMETRY_ADDR)

    def floats(*names: str) -> tuple[float, ...]:
        return tuple(float(get(n)) for n in names)

    gx, gy, gz = floats("gyro_x", "gyro_y", "gyro_z")
    ax, ay, az = floats("accel_x", "accel_y", "accel_z")
    qw, qx, qy, qz = floats("orientation_w", "orientation_x", "orientation_y", "orientation_z")
    return OpenCRTelemetry(
        millis=int(get("millis")),
        debug_mode=bool(get("debug_mode")),
        host_connected=bool(get("host_connected")),
        device_status=int(get("device_status")),
        heartbeat=int(get("heartbeat")),
        battery_v=float(get("battery_voltage")) / 100.0,
        battery_percent=float(get("battery_percentage")) / 100.0,
        gyro=(gx, gy, gz),
        accel=(ax, ay, az),
        orientation_wxyz=(qw, qx, qy, qz),
        present_velocity=(int(get("present_velocity_left")), int(get("present_velocity_right"))),
        present_position=(int(get("present_position_left")), int(get("present_position_right"))),
        torque_enabled=bool(get("motor_torque_enable")),
        cmd_linear=int(get("cmd_linear_x")),
        cmd_angular=int(get("cmd_angular_z")),
    )


def wheel_speed_mps(units: int, wheel_radius_m: float = BURGER.wheel_radius_m) -> float:
    """Rim speed of a wheel from its present velocity (0.229 rpm units)."""
    return units * RPM_PER_UNIT * 2.0 * math.pi / 60.0 * wheel_radius_m


def ticks_to_rad(ticks: int) -> float:
    return ticks * 2.0 * math.pi / TICKS_PER_REV


class WheelOdometry:
    """Dead reckoning from the wheel encoders; the first reading sets the origin."""

    def __init__(self, limits: DiffDriveLimits = BURGER) -> None:
        self.limits = limits
        self.pose = (0.0, 0.0, 0.0)
        self._last: tuple[int, int] | None = None

    def update(self, left_ticks: int, right_ticks: int) -> tuple[float, float, float]:
        if self._last is None:
            self._last = (left_ticks, right_ticks)
            return self.pose
        # The counters are int32 and wrap: the difference is taken modulo 2^32.
        d_left = to_int32((left_ticks - self._last[0]) & 0xFFFF_FFFF)
        d_right = to_int32((right_ticks - self._last[1]) & 0xFFFF_FFFF)
        self._last = (left_ticks, right_ticks)
        r = self.limits.wheel_radius_m
        s_left, s_right = ticks_to_rad(d_left) * r, ticks_to_rad(d_right) * r
        ds, dth = self.limits.body_velocity(s_left, s_right)
        self.pose = unicycle_step(*self.pose, ds, dth, 1.0)
        return self.pose
