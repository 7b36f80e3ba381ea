"""The `serial` back end: a TurtleBot3 driven straight through its OpenCR, no ROS anywhere.

Theory of operation
-------------------
The OpenCR speaks Dynamixel Protocol 2.0 on a USB serial port, through the `dynamixel-sdk`
package. The SDK is blocking and not thread-safe (a second caller gets COMM_PORT_BUSY), so
one worker thread owns the port and makes every SDK call; the asyncio side never touches
it. `send()` only puts the command on the worker's queue (the worker keeps the newest),
so it never blocks the event loop.

The worker, in order:
1. opens the port exclusively: an flock (which pyserial's `exclusive=True` honours too),
   and TIOCEXCL, which makes the kernel refuse further opens by anyone but root, such as
   a turtlebot3_node started by mistake;
2. reads the model number at address 0 (the connection test), the model information and
   the firmware version, and refuses what it does not know with a DriverError saying why;
3. changes the heartbeat (address 19) at `heartbeat_hz` (default 20 Hz, at least 10) and
   waits until the firmware reports "host connected" (address 15) before any command;
4. then, until stopped: writes each new command as 24 bytes at address 150 (int32[6] in
   0.01 units, exactly as the stock node, so the firmware applies v and w together),
   keeps the heartbeat going, re-sends the command once per heartbeat period if nothing
   newer came (the firmware zeroes it after a heartbeat gap and then waits for a new one),
   and reads the 172-byte telemetry block at `telemetry_hz` (default 20 Hz).

Every transaction whose reply is missing, short or corrupt is retried (`retries`, default
3). When a transaction still fails, the worker writes zero (best effort), stops changing
the heartbeat, so the firmware zeroes the wheels within about 0.52 s even if the zero was lost,
closes the port, and records a DriverError that `telemetry()` reports (connected False,
extra["error"]). `stop()` writes zero and releases the port; an exit hook does the same
if the process ends without `stop()`. A killed process cannot do anything: that case is
the firmware's heartbeat timeout, which is why the heartbeat is sent from the same thread
as the commands — if that thread stalls, the robot stops.

Options (the swarm file's `driver_options`, or `swarm drive`): port (default
/dev/ttyACM0), heartbeat_hz, telemetry_hz, retries, connect_timeout_s,
allow_any_firmware (skip the firmware-version check, at your own risk).
"""

from __future__ import annotations

import asyncio
import atexit
import contextlib
import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

from swarm.bus import Bus
from swarm.config import TimeoutsSection
from tb3_driver.base import CommandDeadline, DriverError, Telemetry, user_options, watchdog_s
from tb3_driver.opencr import (
    BAUDRATE,
    CMD_ADDR,
    DEFAULT_PORT,
    DEVICE_ID,
    FIELDS,
    MODEL_NUMBER,
    MODELS,
    SUPPORTED_FIRMWARE,
    SUPPORTED_MODELS,
    TELEMETRY_ADDR,
    TELEMETRY_LEN,
    OpenCRTelemetry,
    WheelOdometry,
    clamp_command,
    command_params,
    decode_telemetry,
    heartbeat_params,
)
from tb3_driver.serial_link import Link, LinkError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SerialSettings:
    port: str = DEFAULT_PORT
    heartbeat_hz: float = 20.0
    telemetry_hz: float = 20.0
    retries: int = 3
    connect_timeout_s: float = 3.0
    allow_any_firmware: bool = False
    # Zero once no command came for this long (the swarm file's timeouts.watchdog_s).
    watchdog_s: float = TimeoutsSection().watchdog_s

    @classmethod
    def from_options(cls, options: Mapping[str, Any]) -> SerialSettings:
        deadline_s = watchdog_s(options)
        options = user_options(options)
        known = {
            "port": str,
            "heartbeat_hz": float,
            "telemetry_hz": float,
            "retries": int,
            "connect_timeout_s": float,
            "allow_any_firmware": bool,
        }
        unknown = sorted(set(options) - set(known))
        if unknown:
            raise DriverError(
                f"serial driver: unknown option(s) {', '.join(unknown)}; "
                f"known: {', '.join(sorted(known))}"
            )
        values: dict[str, Any] = {}
        for key, kind in known.items():
            if key not in options:
                continue
            raw = options[key]
            ok = isinstance(raw, kind) or (kind is float and isinstance(raw, int))
            if not ok or (kind is not bool and isinstance(raw, bool)):
                raise DriverError(f"serial driver: option {key} must be {kind.__name__}")
            values[key] = kind(raw)
        settings = cls(**values, watchdog_s=deadline_s)
        if settings.heartbeat_hz < 10.0:
            raise DriverError(
                "serial driver: heartbeat_hz must be at least 10 (the firmware stops the "
                "robot after 500 ms without a heartbeat change)"
            )
        if not 0.5 <= settings.telemetry_hz <= 100.0:
            raise DriverError("serial driver: telemetry_hz must be within 0.5..100")
        if not 0 <= settings.retries <= 10:
            raise DriverError("serial driver: retries must be within 0..10")
        if not settings.port:
            raise DriverError("serial driver: port must not be empty")
        return settings


RECONNECT_PERIOD_S = 1.0


@dataclass(frozen=True)
class DeviceInfo:
    model: str
    firmware_version: int


_STOP = object()


class SerialDriver:
    """The OpenCR back end. `send` is non-blocking; all port I/O is in one worker thread."""

    name = "serial"

    def __init__(self, robot: str, settings: SerialSettings) -> None:
        self.robot = robot
        self.settings = settings
        self._queue: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._error: DriverError | None = None
        self._info: DeviceInfo | None = None
        self._telemetry = Telemetry(connected=False, extra={"port": settings.port})
        self._odometry = WheelOdometry()
        self._command = (0.0, 0.0)
        self.clamped = 0
        self.deadline = CommandDeadline(settings.watchdog_s)

    # --- the Driver interface ---------------------------------------------------------------
    async def start(self) -> None:
        if self._thread is not None:
            raise DriverError("serial driver: start() called twice")
        loop = asyncio.get_running_loop()
        ready: asyncio.Future[None] = loop.create_future()

        def settle(exc: DriverError | None) -> None:
            if ready.done():
                return
            if exc is None:
                ready.set_result(None)
            else:
                ready.set_exception(exc)

        def report(exc: DriverError | None) -> None:
            with contextlib.suppress(RuntimeError):  # the loop may already be closed
                loop.call_soon_threadsafe(settle, exc)

        self._thread = threading.Thread(
            target=self._work, args=(report,), name=f"opencr-{self.robot}", daemon=True
        )
        atexit.register(self._at_exit)
        self._thread.start()
        try:
            await ready
        except BaseException:
            await self._join()
            raise

    def send(self, v: float, w: float) -> None:
        if self._error is not None or self._stopping.is_set():
            return
        cv, cw = clamp_command(v, w)
        if (cv, cw) != (v, w):
            self.clamped += 1
        self.deadline.noted()
        self._queue.put((cv, cw))

    async def stop(self) -> None:
        await self._join()

    def telemetry(self) -> Telemetry:
        return self._telemetry

    @property
    def error(self) -> DriverError | None:
        """Why the link was given up, once it has been."""
        return self._error

    async def _join(self) -> None:
        thread = self._thread
        if thread is None:
            return
        self._stopping.set()
        self._queue.put(_STOP)
        await asyncio.to_thread(thread.join, 5.0)
        atexit.unregister(self._at_exit)

    def _at_exit(self) -> None:
        self._stopping.set()
        self._queue.put(_STOP)
        if self._thread is not None:
            self._thread.join(2.0)

    # --- the worker thread: the only code that touches the port -------------------------------
    def _work(self, report: Callable[[DriverError | None], None]) -> None:
        link = Link(self.settings.port, self.settings.retries)
        ready = False
        try:
            heartbeat = self._connect(link)
            self._sample(link)
            ready = True
            report(None)
            while True:
                try:
                    self._serve(link, heartbeat)
                    self._write_zero(link)
                    return
                except LinkError as exc:
                    # The robot is stopped (zero written, or the heartbeat stops and the
                    # firmware zeroes it); a USB glitch must not end the run, so reconnect.
                    self._give_up(link, exc, None)
                    reconnected = self._reconnect(link)
                    if reconnected is None:
                        return
                    heartbeat = reconnected
        except (DriverError, LinkError) as exc:
            self._give_up(link, exc, report if not ready else None)
        except Exception as exc:  # a bug here must still leave the robot stopped
            log.exception("serial driver worker crashed")
            self._give_up(link, exc, report if not ready else None)
        finally:
            link.close()
            self._telemetry = replace(self._telemetry, connected=False, stamp=time.time())

    def _connect(self, link: Link) -> int:
        """Identify the OpenCR and wait for "host connected"; returns the last heartbeat.

        A read that goes unanswered is retried until `connect_timeout_s` has passed: an
        OpenCR that is still booting, or a busy one (an emulated board on a loaded machine
        misses a status packet now and then), answers a moment later, and the robot is
        still while nothing has been commanded. A board that answers wrongly (another
        model, firmware, debug mode) fails at once.
        """
        link.open()
        deadline = time.monotonic() + self.settings.connect_timeout_s
        while True:
            try:
                self._info = self._identify(link)
                return self._await_host(link, deadline)
            except LinkError as exc:
                if time.monotonic() > deadline:
                    raise _no_answer(self.settings.port, exc) from None
                if self._stopping.wait(0.1):
                    raise DriverError("serial driver stopped while connecting") from None

    def _reconnect(self, link: Link) -> int | None:
        """Retry the connection every second, robot stopped, until it answers or we stop."""
        while not self._stopping.wait(RECONNECT_PERIOD_S):
            try:
                if not link.is_open:
                    link.open()
                self._identify(link)
                heartbeat = self._await_host(
                    link, time.monotonic() + self.settings.connect_timeout_s
                )
            except (DriverError, LinkError) as exc:
                log.warning("%s: reconnecting to %s: %s", self.robot, self.settings.port, exc)
                link.close()
                continue
            # After a reconnection the firmware keeps the wheels still until a new command.
            self._command = (0.0, 0.0)
            self._error = None
            extra = {k: v for k, v in self._telemetry.extra.items() if k != "error"}
            extra["reconnects"] = int(extra.get("reconnects", 0)) + 1
            self._telemetry = replace(self._telemetry, connected=True, extra=extra)
            log.warning("%s: OpenCR on %s is back", self.robot, self.settings.port)
            return heartbeat
        return None

    def _give_up(
        self,
        link: Link,
        exc: BaseException,
        report: Callable[[DriverError | None], None] | None,
    ) -> None:
        self._write_zero(link)
        if isinstance(exc, DriverError):
            error = exc
        else:
            error = DriverError(
                f"OpenCR on {self.settings.port}: {exc}; commanded zero and stopped the "
                "heartbeat (the firmware stops the wheels within about 0.5 s); reconnecting"
            )
        self._error = error
        extra = dict(self._telemetry.extra)
        extra["error"] = str(error)
        self._telemetry = replace(self._telemetry, connected=False, extra=extra)
        log.error("%s: %s", self.robot, error)
        if report is not None:
            report(error)

    def _write_zero(self, link: Link) -> None:
        if not link.is_open:
            return
        try:
            link.write(CMD_ADDR, command_params(0.0, 0.0), "zero command")
        except LinkError as exc:
            log.error(
                "%s: zero not confirmed (%s); the heartbeat timeout stops it", self.robot, exc
            )

    def _identify(self, link: Link) -> DeviceInfo:
        port = self.settings.port
        raw = link.read(FIELDS["model_number"].addr, 2, "model number")
        number = int.from_bytes(raw, "little")
        if number != MODEL_NUMBER:
            raise DriverError(
                f"the device on {port} reports model number {number:#06x}, not an OpenCR with "
                f"the TurtleBot3 firmware ({MODEL_NUMBER:#06x})"
            )
        info = link.read(FIELDS["model_information"].addr, 5, "model information")
        model_info = int.from_bytes(info[:4], "little")
        firmware = info[4]
        model = MODELS.get(model_info, f"unknown model {model_info}")
        if model_info not in SUPPORTED_MODELS:
            raise DriverError(
                f"the OpenCR on {port} is configured as {model}; this driver supports the "
                "Burger only (its limits and odometry); flash the Burger firmware"
            )
        if firmware not in SUPPORTED_FIRMWARE and not self.settings.allow_any_firmware:
            known = ", ".join(str(v) for v in sorted(SUPPORTED_FIRMWARE))
            raise DriverError(
                f"the OpenCR on {port} runs firmware version {firmware}; this driver knows "
                f"the control table of version {known} (ROS 2 firmware 0.2.1). Update the "
                "OpenCR firmware (docs/robots.md), or set allow_any_firmware = true at your "
                "own risk"
            )
        return DeviceInfo(model=model, firmware_version=firmware)

    def _await_host(self, link: Link, deadline: float) -> int:
        """Beat until the firmware reports the host connected (by `deadline`, monotonic);
        returns the last heartbeat."""
        status = link.read(FIELDS["debug_mode"].addr, 6, "status bytes")  # addresses 14..19
        debug_mode, device_status, heartbeat = status[0], status[4], status[5]
        if debug_mode == 1:
            raise DriverError(
                "the OpenCR is in debug mode (address 14 = 1): its heartbeat timeout is off, "
                "so the robot would not stop if this driver died. Power-cycle the OpenCR"
            )
        if device_status == 0xFF:
            raise DriverError(
                "the OpenCR reports its wheel motors not connected (device status -1): check "
                "the Dynamixel cables and the power switch, then power-cycle the OpenCR"
            )
        period = 1.0 / self.settings.heartbeat_hz
        while True:
            heartbeat = (heartbeat + 1) & 0xFF
            link.write(FIELDS["heartbeat"].addr, heartbeat_params(heartbeat), "heartbeat")
            connected = link.read(FIELDS["host_connected"].addr, 1, "host connected")[0]
            if connected:
                return heartbeat
            if time.monotonic() > deadline:
                raise DriverError(
                    f"the OpenCR on {self.settings.port} never reported the host connected "
                    f"within {self.settings.connect_timeout_s:.1f} s although the heartbeat "
                    "changed; power-cycle it and check the firmware (docs/robots.md)"
                )
            if self._stopping.wait(period):
                raise DriverError("serial driver stopped while connecting")

    def _serve(self, link: Link, heartbeat: int) -> None:
        beat = 1.0 / self.settings.heartbeat_hz
        sample = 1.0 / self.settings.telemetry_hz
        now = time.monotonic()
        next_beat = now + beat
        next_sample = now + sample
        last_command_write = 0.0
        while True:
            wait = max(0.0, min(next_beat, next_sample) - time.monotonic())
            if self._command != (0.0, 0.0):
                wait = min(wait, self.deadline.remaining_s())
            items: list[object] = []
            with contextlib.suppress(queue.Empty):
                items.append(self._queue.get(timeout=wait))
            while True:  # coalesce: only the newest command matters
                try:
                    items.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            if any(item is _STOP for item in items):
                return
            commands = [item for item in items if isinstance(item, tuple)]
            if commands:
                self._command = commands[-1]
                self._write_command(link)
                last_command_write = time.monotonic()
            now = time.monotonic()
            if self.deadline.expired() and self._command != (0.0, 0.0):
                # No fresh command (the agent's loop may be blocked): stop here, in the
                # thread that also keeps the heartbeat alive.
                self._command = (0.0, 0.0)
                self._write_command(link)
                last_command_write = time.monotonic()
                log.warning(
                    "no command for %g s: wheels commanded to zero at unix time %.6f",
                    self.deadline.timeout_s,
                    time.time(),
                )
            if now >= next_beat:
                heartbeat = (heartbeat + 1) & 0xFF
                link.write(FIELDS["heartbeat"].addr, heartbeat_params(heartbeat), "heartbeat")
                next_beat = max(next_beat + beat, now)
                if now - last_command_write >= beat:
                    self._write_command(link)
                    last_command_write = time.monotonic()
            if now >= next_sample:
                self._sample(link)
                next_sample = max(next_sample + sample, now)

    def _sample(self, link: Link) -> None:
        block = link.read(TELEMETRY_ADDR, TELEMETRY_LEN, "telemetry")
        self._update_telemetry(decode_telemetry(block), link)

    def _write_command(self, link: Link) -> None:
        v, w = self._command
        link.write(CMD_ADDR, command_params(v, w), "velocity command")

    def _update_telemetry(self, raw: OpenCRTelemetry, link: Link) -> None:
        self._odometry.update(*raw.present_position)
        qw, qx, qy, qz = raw.orientation_wxyz
        imu_yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        info = self._info
        extra: dict[str, Any] = {
            "port": self.settings.port,
            "model": info.model if info else "",
            "firmware": info.firmware_version if info else -1,
            "host_connected": raw.host_connected,
            "device_status": raw.device_status,
            "millis": raw.millis,
            "battery_percent": raw.battery_percent,
            "gyro_z": raw.gyro[2],
            "imu_yaw": imu_yaw,
            "torque": raw.torque_enabled,
            "cmd_v": raw.cmd_linear / 100.0,
            "cmd_w": raw.cmd_angular / 100.0,
            "transactions": link.transactions,
            "retries": link.retried,
            "last_failure": link.last_failure,
            "clamped": self.clamped,
        }
        self._telemetry = Telemetry(
            connected=raw.host_connected,
            battery_v=raw.battery_v,
            wheel_velocity_mps=raw.wheel_speeds_mps,
            wheel_position_rad=raw.wheel_angles_rad,
            odometry=self._odometry.pose,
            extra=extra,
        )


def create(robot: str, options: Mapping[str, Any], bus: Bus | None) -> SerialDriver:
    """Factory for the `swarm.drivers` entry point `serial`; the bus is not needed."""
    del bus
    return SerialDriver(robot, SerialSettings.from_options(options))


def probe(options: Mapping[str, Any]) -> DeviceInfo:
    """Read the model and firmware version without driving (for `swarm doctor`).

    Raises DriverError, whose message says what is wrong (missing port, permission, no
    answer, unsupported model or firmware). Never writes to the control table.
    """
    settings = SerialSettings.from_options(options)
    link = Link(settings.port, settings.retries)
    try:
        link.open()
        driver = SerialDriver("probe", settings)
        return driver._identify(link)
    except LinkError as exc:
        raise _no_answer(settings.port, exc) from None
    finally:
        link.close()


def _no_answer(port: str, exc: LinkError) -> DriverError:
    return DriverError(
        f"no answer from an OpenCR on {port} (ID {DEVICE_ID}, {BAUDRATE} baud): {exc}. "
        "Check the USB cable and power, that the OpenCR runs the TurtleBot3 ROS 2 "
        "firmware, and that no other program uses the port"
    )
