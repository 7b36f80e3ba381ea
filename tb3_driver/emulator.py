"""An OpenCR emulator: a pseudo-terminal that answers Dynamixel Protocol 2.0 as the TurtleBot3
ROS 2 firmware does, so the serial back end can be tested, and simulated, without a robot.

Theory of operation
-------------------
`OpenCRModel` is the firmware, pure: it is handed parsed packets (`tb3_driver.dxl`) and
the time, and returns status packets; `tick(now)` runs the firmware's main loop. It copies
the behaviours the driver depends on, from ROBOTIS' turtlebot3_ros2 firmware and its
Dynamixel slave library:

- ID 200; PING, READ and WRITE only. Other instructions, broadcasts and other IDs get no
  answer. Reads return the byte-wise control table; a write touching a read-only byte is
  refused with an access error and changes nothing.
- A write is stored byte by byte, but a field takes effect only when one write covers all
  of it: a partial write is ignored and still answered as a success.
- The command (addresses 150 and 170, int32 in 0.01 units) is clamped to 0.2108 m/s and
  2.635 rad/s; each wheel to the XL430's velocity limit (265 x 0.229 rpm, 0.21 m/s).
- Heartbeat: while address 19 has not changed for 500 ms the host is "disconnected", and
  every 20 ms motor-control step then zeroes the command; after reconnection the wheels
  stay still until a new command is written. Debug mode (address 14 = 1) disables this.
- The wheels follow their goal at once (no acceleration profile) and are integrated into
  present velocity, present position (int32 ticks, wrapping), the IMU yaw and a pose.

`OpenCREmulator` is the thin I/O shell: a raw pty (`os.openpty`), one thread that reads
the master side, feeds the parser, writes replies and ticks the model every 2 ms. It can
inject faults into its replies (none, too short, corrupt, or no reply) for tests. It
holds the slave side open only until the first packet, so that when the host process
closes the port, or dies, the pty sees it as the USB host going away.

`python -m tb3_driver.emulator --robot NAME [--bus local:PORT]` runs one as a process: it
prints the pty path as the first stdout line and, with a bus, publishes the wheels' body
velocity as `swarm.protocol.Command` on `keys.cmd(NAME)` at 50 Hz, so the simulated world
moves that robot as the OpenCR would.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import errno
import fcntl
import math
import os
import select
import signal
import struct
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass, field
from enum import Enum

from swarm.geometry import BURGER, unicycle_step, wrap_angle
from tb3_driver import dxl
from tb3_driver.opencr import (
    DEVICE_ID,
    FIELDS,
    FIRMWARE_MAX_ANGULAR,
    FIRMWARE_MAX_LINEAR,
    HEARTBEAT_TIMEOUT_S,
    MODEL_NUMBER,
    MOTOR_CONTROL_PERIOD_S,
    RPM_PER_UNIT,
    TICKS_PER_REV,
    Field,
    decode_field,
    encode_field,
)

TABLE_SIZE = 256  # covers every field the firmware defines (the last ends at 182)
# Goal velocity per m/s of rim speed: [fw] turtlebot3_motor_driver.cpp VELOCITY_CONSTANT_VALUE
_UNITS_PER_MPS = 1.0 / (RPM_PER_UNIT * 2.0 * math.pi / 60.0 * BURGER.wheel_radius_m)
WHEEL_LIMIT_UNITS = 265  # XL430-W250 velocity limit (e-Manual default), the Burger's motors
_WRITABLE = (
    "debug_mode",
    "heartbeat",
    "user_led_1",
    "user_led_2",
    "user_led_3",
    "user_led_4",
    "sound",
    "imu_recalibration",
)
_WRITABLE_RANGE = (FIELDS["motor_torque_enable"].addr, FIELDS["profile_acceleration_right"].end)


class Fault(Enum):
    """How the emulator spoils its replies, for tests of the host's retries."""

    NONE = "none"
    SILENT = "silent"  # executes the request, sends no reply
    DEAF = "deaf"  # ignores the request altogether, as if the cable were cut
    PARTIAL = "partial"  # sends only the first half of the reply
    CORRUPT = "corrupt"  # sends the reply with a wrong CRC


def spoil(reply: bytes, fault: Fault) -> bytes | None:
    """The reply as the host will receive it under `fault` (None: nothing at all)."""
    if fault in (Fault.SILENT, Fault.DEAF):
        return None
    if fault is Fault.PARTIAL:
        return reply[: len(reply) // 2]
    if fault is Fault.CORRUPT:
        return reply[:-1] + bytes([reply[-1] ^ 0x5A])
    return reply


@dataclass(frozen=True)
class WheelState:
    """What the emulated robot is doing."""

    left_mps: float
    right_mps: float
    v: float
    w: float
    pose: tuple[float, float, float]
    host_connected: bool


@dataclass
class ModelCounters:
    requests: int = 0
    ignored: int = 0  # other IDs, broadcasts, unsupported instructions
    refused_writes: int = 0
    partial_writes: int = 0
    heartbeat_timeouts: int = 0
    commands: int = 0


class OpenCRModel:
    """The firmware's behaviour on its control table, driven by packets and the clock."""

    def __init__(
        self,
        now: float,
        *,
        model_info: int = 1,
        firmware_version: int = 5,
        model_number: int = MODEL_NUMBER,
        motors_connected: bool = True,
        battery_v: float = 12.1,
        initial_ticks: tuple[int, int] = (0, 0),
    ) -> None:
        self.table = bytearray(TABLE_SIZE)
        self._writable = bytearray(TABLE_SIZE)
        for name in _WRITABLE:
            f = FIELDS[name]
            self._writable[f.addr : f.end] = b"\x01" * f.size
        lo, hi = _WRITABLE_RANGE
        self._writable[lo:hi] = b"\x01" * (hi - lo)
        self.counters = ModelCounters()
        self._boot = now
        self._set("model_number", model_number)
        self._set("model_information", model_info)
        self._set("firmware_version", firmware_version)
        self._set("id", DEVICE_ID)
        self._set("baud_rate", 3)
        self._set("device_status", 0 if motors_connected else -1)
        self._set("battery_voltage", round(battery_v * 100))
        self._set("motor_torque_enable", 1 if motors_connected else 0)
        self._set("accel_z", 9.81)
        self._set("orientation_w", 1.0)
        self.motors_connected = motors_connected
        self.torque = motors_connected
        self.connected = False
        self._seen_heartbeat = 0
        self._heartbeat_at = now
        self._goal = (0.0, 0.0)
        self._units = (0, 0)
        self._ticks = [float(initial_ticks[0]), float(initial_ticks[1])]
        self._next_control = now
        self._last_tick = now
        self.pose = (0.0, 0.0, 0.0)
        self._publish(now)

    # --- the control table -------------------------------------------------------------
    def _set(self, name: str, value: float) -> None:
        f = FIELDS[name]
        self.table[f.addr : f.end] = encode_field(f, value)

    def _get(self, f: Field) -> int | float:
        return decode_field(f, self.table)

    # --- packets ----------------------------------------------------------------------
    def handle(self, packet: dxl.Packet, now: float) -> bytes | None:
        """The status packet the firmware sends back, or None when it stays silent."""
        if packet.id != DEVICE_ID or packet.instruction == dxl.Instruction.STATUS:
            self.counters.ignored += 1
            return None
        self.counters.requests += 1
        if packet.instruction == dxl.Instruction.PING:
            f = FIELDS["firmware_version"]
            params = struct.pack("<H", MODEL_NUMBER) + bytes([self.table[f.addr]])
            return dxl.encode_status(DEVICE_ID, 0, params)
        if packet.instruction == dxl.Instruction.READ:
            return self._read(packet.params)
        if packet.instruction == dxl.Instruction.WRITE:
            return self._write(packet.params, now)
        self.counters.ignored += 1
        return None

    def _read(self, params: bytes) -> bytes | None:
        if len(params) != 4:
            self.counters.ignored += 1  # the slave library drops a malformed READ unanswered
            return None
        addr, length = struct.unpack("<HH", params)
        if length == 0 or addr + length > TABLE_SIZE:
            return dxl.encode_status(DEVICE_ID, dxl.StatusError.DATA_RANGE)
        return dxl.encode_status(DEVICE_ID, 0, bytes(self.table[addr : addr + length]))

    def _write(self, params: bytes, now: float) -> bytes:
        if len(params) <= 2:
            return dxl.encode_status(DEVICE_ID, dxl.StatusError.DATA_LENGTH)
        addr = params[0] | (params[1] << 8)
        data = params[2:]
        end = addr + len(data)
        if end > TABLE_SIZE:
            return dxl.encode_status(DEVICE_ID, dxl.StatusError.DATA_RANGE)
        if not all(self._writable[addr:end]):
            self.counters.refused_writes += 1
            return dxl.encode_status(DEVICE_ID, dxl.StatusError.ACCESS)
        self.table[addr:end] = data
        self._on_write(addr, end)
        return dxl.encode_status(DEVICE_ID, 0)

    def _on_write(self, start: int, end: int) -> None:
        def covered(name: str) -> bool:
            f = FIELDS[name]
            inside = start <= f.addr and f.end <= end
            if not inside and start < f.end and f.addr < end:
                self.counters.partial_writes += 1
            return inside

        v, w = self._goal
        touched = False
        if covered("cmd_linear_x"):
            raw = self._get(FIELDS["cmd_linear_x"])
            v = min(max(raw * 0.01, -FIRMWARE_MAX_LINEAR), FIRMWARE_MAX_LINEAR)
            touched = True
        if covered("cmd_angular_z"):
            raw = self._get(FIELDS["cmd_angular_z"])
            w = min(max(raw * 0.01, -FIRMWARE_MAX_ANGULAR), FIRMWARE_MAX_ANGULAR)
            touched = True
        if touched:
            self._goal = (v, w)
            self.counters.commands += 1
        if covered("motor_torque_enable") and self.motors_connected:
            self.torque = bool(self._get(FIELDS["motor_torque_enable"]))
        if covered("imu_recalibration"):
            self._set("imu_recalibration", 0)

    # --- the main loop ----------------------------------------------------------------
    def tick(self, now: float) -> None:
        """One pass of the firmware's loop: heartbeat check, motor control, table update."""
        heartbeat = self.table[FIELDS["heartbeat"].addr]
        debug = self.table[FIELDS["debug_mode"].addr] == 1
        if heartbeat != self._seen_heartbeat:
            self._seen_heartbeat = heartbeat
            self._heartbeat_at = now
            self.connected = True
        elif self.connected and not debug and now - self._heartbeat_at >= HEARTBEAT_TIMEOUT_S:
            self.connected = False
            self.counters.heartbeat_timeouts += 1
        self._integrate(now)
        if now >= self._next_control:
            self._next_control = max(self._next_control + MOTOR_CONTROL_PERIOD_S, now)
            if not self.connected:
                self._goal = (0.0, 0.0)
            self._control()
        self._publish(now)

    def _control(self) -> None:
        v, w = self._goal
        if not (self.motors_connected and self.torque):
            self._units = (0, 0)
            return
        left, right = BURGER.wheel_speeds(v, w)

        def units(speed: float) -> int:
            raw = int(speed * _UNITS_PER_MPS)  # the firmware's (int32_t) cast truncates
            return max(-WHEEL_LIMIT_UNITS, min(WHEEL_LIMIT_UNITS, raw))

        self._units = (units(left), units(right))

    def _integrate(self, now: float) -> None:
        dt = now - self._last_tick
        self._last_tick = now
        if dt <= 0.0:
            return
        for i in (0, 1):
            self._ticks[i] += self._units[i] * RPM_PER_UNIT / 60.0 * TICKS_PER_REV * dt
        v, w = self.body_velocity
        self.pose = unicycle_step(*self.pose, v, w, dt)

    def _publish(self, now: float) -> None:
        self._set("millis", int((now - self._boot) * 1000.0) & 0xFFFF_FFFF)
        self._set("host_connected", 1 if self.connected else 0)
        self._set("present_velocity_left", self._units[0])
        self._set("present_velocity_right", self._units[1])
        for name, ticks in zip(
            ("present_position_left", "present_position_right"), self._ticks, strict=True
        ):
            wrapped = math.floor(ticks) & 0xFFFF_FFFF
            self._set(name, wrapped - (1 << 32) if wrapped & 0x8000_0000 else wrapped)
        self._set("motor_torque_enable", 1 if self.torque else 0)
        _, w = self.body_velocity
        yaw = self.pose[2]
        self._set("gyro_z", w)
        self._set("orientation_w", math.cos(yaw / 2.0))
        self._set("orientation_z", math.sin(yaw / 2.0))
        volts = self._get(FIELDS["battery_voltage"]) / 100.0
        self._set("battery_percentage", round(max(0.0, (volts - 10.5) / 1.8 * 100.0) * 100))

    # --- what the robot does ------------------------------------------------------------
    @property
    def wheel_speeds(self) -> tuple[float, float]:
        return self._units[0] / _UNITS_PER_MPS, self._units[1] / _UNITS_PER_MPS

    @property
    def body_velocity(self) -> tuple[float, float]:
        return BURGER.body_velocity(*self.wheel_speeds)

    def state(self) -> WheelState:
        left, right = self.wheel_speeds
        v, w = self.body_velocity
        x, y, yaw = self.pose
        return WheelState(left, right, v, w, (x, y, wrap_angle(yaw)), self.connected)


@dataclass
class LinkCounters:
    packets: int = 0
    rejected: int = 0
    faults_applied: int = 0
    host_closed: int = 0
    dropped_replies: int = 0
    reasons: dict[str, int] = field(default_factory=dict)


class OpenCREmulator:
    """An emulated OpenCR on a pty; one thread serves it. Use as a context manager."""

    def __init__(
        self, model: OpenCRModel | None = None, *, tick_s: float = 0.002, capture: int = 4096
    ) -> None:
        self.model = model if model is not None else OpenCRModel(time.monotonic())
        self.tick_s = tick_s
        self.counters = LinkCounters()
        self._frames: deque[tuple[float, bytes]] = deque(maxlen=capture)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._fault = Fault.NONE
        self._fault_left: int | None = None
        self._master, slave = os.openpty()
        tty.setraw(slave)
        self._slave: int | None = slave
        self.path = os.ttyname(slave)
        flags = fcntl.fcntl(self._master, fcntl.F_GETFL)
        fcntl.fcntl(self._master, fcntl.F_SETFL, flags | os.O_NONBLOCK)
        self._thread = threading.Thread(target=self._serve, name="opencr-emulator", daemon=True)

    def __enter__(self) -> OpenCREmulator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if self._slave is not None:
            os.close(self._slave)
            self._slave = None
        with contextlib.suppress(OSError):
            os.close(self._master)

    # --- for tests and the sim -------------------------------------------------------------
    def state(self) -> WheelState:
        with self._lock:
            return self.model.state()

    def wheel_speeds(self) -> tuple[float, float]:
        return self.state().left_mps, self.state().right_mps

    def body_velocity(self) -> tuple[float, float]:
        s = self.state()
        return s.v, s.w

    def frames(self) -> list[bytes]:
        """Every instruction frame received, as raw bytes (the last `capture` of them)."""
        return [raw for _, raw in self.timed_frames()]

    def timed_frames(self) -> list[tuple[float, bytes]]:
        """The frames with their arrival time (time.monotonic())."""
        with self._lock:
            return list(self._frames)

    def inject(self, fault: Fault, count: int | None = None) -> None:
        """Spoil the next `count` replies (None: until told otherwise)."""
        with self._lock:
            self._fault = fault
            self._fault_left = count

    def table_value(self, name: str) -> int | float:
        with self._lock:
            return self.model._get(FIELDS[name])

    # --- the I/O thread -------------------------------------------------------------------
    def _serve(self) -> None:
        parser = dxl.Parser()
        last_rx = time.monotonic()
        host_present = False
        while not self._stop.is_set():
            readable, _, _ = select.select([self._master], [], [], self.tick_s)
            now = time.monotonic()
            data = b""
            if readable:
                try:
                    data = os.read(self._master, 4096)
                except BlockingIOError:
                    pass
                except OSError as exc:
                    if exc.errno != errno.EIO:
                        raise
                    # No process has the port open: wait for the next host.
                    if host_present:
                        self.counters.host_closed += 1
                        host_present = False
                    self._stop.wait(self.tick_s)
                    now = time.monotonic()
            if data:
                host_present = True
                last_rx = now
                for event in parser.feed(data):
                    self._on_event(event, now)
            elif parser.pending and now - last_rx > 0.05:
                dropped = parser.reset()
                if dropped is not None:
                    self._count_rejected(dropped)
            with self._lock:
                self.model.tick(now)

    def _on_event(self, event: dxl.Event, now: float) -> None:
        if isinstance(event, dxl.Rejected):
            self._count_rejected(event)
            return
        self.counters.packets += 1
        if self._slave is not None:
            # The host has the port open now; from here its close is the pty's last close.
            os.close(self._slave)
            self._slave = None
        with self._lock:
            self._frames.append((now, event.raw))
            fault = self._fault
            if fault is not Fault.NONE and self._fault_left is not None:
                self._fault_left -= 1
                if self._fault_left <= 0:
                    self._fault, self._fault_left = Fault.NONE, None
            reply = None if fault is Fault.DEAF else self.model.handle(event, now)
        if fault is not Fault.NONE:
            self.counters.faults_applied += 1
        if reply is None:
            return
        out = spoil(reply, fault)
        if out:
            try:
                os.write(self._master, out)
            except OSError:
                self.counters.dropped_replies += 1

    def _count_rejected(self, event: dxl.Rejected) -> None:
        self.counters.rejected += 1
        self.counters.reasons[event.reason] = self.counters.reasons.get(event.reason, 0) + 1


# --- as a process ---------------------------------------------------------------------------
async def _publish_commands(
    emulator: OpenCREmulator, robot: str, bus_spec: str, swarm: str, stop: asyncio.Event
) -> None:
    from swarm.bus import BusProfile, open_bus
    from swarm.protocol import Command, Keys, encode

    bus = await open_bus(BusProfile.parse(bus_spec))
    key = Keys(swarm).cmd(robot)
    seq = 0
    try:
        while not stop.is_set():
            v, w = emulator.body_velocity()
            bus.put(key, encode(Command(robot=robot, seq=seq, stamp=time.time(), v=v, w=w)))
            seq += 1
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), timeout=0.02)
    finally:
        await bus.close()


async def _run(args: argparse.Namespace) -> None:
    model = OpenCRModel(
        time.monotonic(), model_info=args.model_info, firmware_version=args.firmware
    )
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    with OpenCREmulator(model) as emulator:
        print(emulator.path, flush=True)
        if args.bus:
            await _publish_commands(emulator, args.robot, args.bus, args.swarm, stop)
        else:
            await stop.wait()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m tb3_driver.emulator",
        description="An emulated TurtleBot3 OpenCR on a pseudo-terminal.",
    )
    parser.add_argument("--robot", required=True, help="robot name (for the bus key)")
    parser.add_argument("--bus", help="publish the wheels' (v, w) here: local:PORT, ...")
    parser.add_argument("--swarm", default="default", help="swarm name for the key")
    parser.add_argument("--model-info", type=int, default=1, help="1 Burger, 2 Waffle")
    parser.add_argument("--firmware", type=int, default=5, help="firmware version byte")
    args = parser.parse_args(argv)
    asyncio.run(_run(args))


if __name__ == "__main__":
    main()
