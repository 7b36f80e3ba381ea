"""The `serial` back end against the pty OpenCR emulator: the real SDK on a real tty.

Every test waits on conditions with deadlines; the emulator runs in this process, so its
wheel state can be polled directly, while the driver runs here or in a subprocess.
"""

from __future__ import annotations

import asyncio
import itertools
import os
import signal
import struct
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Callable, Iterator
from contextlib import asynccontextmanager

import pytest

from tb3_driver import dxl
from tb3_driver.base import DriverError
from tb3_driver.emulator import Fault, OpenCREmulator, OpenCRModel
from tb3_driver.opencr import HEARTBEAT_TIMEOUT_S, MOTOR_CONTROL_PERIOD_S
from tb3_driver.serial import SerialDriver, SerialSettings

pytestmark = pytest.mark.integration

REF_COMMAND = bytes.fromhex(
    "FF FF FD 00 C8 1D 00 03 96 00 0A 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00"
    " 32 00 00 00 4D 37"
)
REF_HEARTBEAT_7 = bytes.fromhex("FF FF FD 00 C8 06 00 03 13 00 07 23 A7")
REF_READ_TELEMETRY = bytes.fromhex("FF FF FD 00 C8 07 00 02 0A 00 AC 00 B6 2F")


def wait_for(condition: Callable[[], bool], timeout: float, step: float = 0.002) -> float:
    """Poll until `condition` holds; returns when it did (time.monotonic()), or fails."""
    deadline = time.monotonic() + timeout
    while True:
        if condition():
            return time.monotonic()
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout} s")
        time.sleep(step)


async def await_for(condition: Callable[[], bool], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout} s")
        await asyncio.sleep(0.005)


@pytest.fixture
def emulator() -> Iterator[OpenCREmulator]:
    with OpenCREmulator() as emu:
        yield emu


@asynccontextmanager
async def running(emu: OpenCREmulator, **options: object) -> AsyncIterator[SerialDriver]:
    driver = SerialDriver("tb3", SerialSettings.from_options({"port": emu.path, **options}))
    await driver.start()
    try:
        yield driver
    finally:
        await driver.stop()


def moving(emu: OpenCREmulator) -> bool:
    return emu.state().v > 0.05


def stopped(emu: OpenCREmulator) -> bool:
    return emu.wheel_speeds() == (0.0, 0.0)


def writes(emu: OpenCREmulator) -> list[dxl.Packet]:
    out = []
    for raw in emu.frames():
        for event in dxl.Parser().feed(raw):
            if isinstance(event, dxl.Packet) and event.instruction == dxl.Instruction.WRITE:
                out.append(event)
    return out


def test_bytes_on_the_wire_equal_the_reference_packets(emulator: OpenCREmulator) -> None:
    async def main() -> None:
        async with running(emulator) as driver:
            for _ in range(200):
                driver.send(0.10, 0.50)
                await asyncio.sleep(0.01)
                if REF_HEARTBEAT_7 in emulator.frames() and moving(emulator):
                    break

    asyncio.run(main())
    frames = emulator.frames()
    assert REF_COMMAND in frames
    assert REF_HEARTBEAT_7 in frames
    assert REF_READ_TELEMETRY in frames
    # Only the heartbeat and the command are ever written (never debug mode at 14).
    assert {struct.unpack("<H", p.params[:2])[0] for p in writes(emulator)} == {19, 150}


def test_driver_waits_for_host_connected_before_commanding(emulator: OpenCREmulator) -> None:
    async def main() -> None:
        async with running(emulator) as driver:
            driver.send(0.10, 0.0)
            await await_for(lambda: moving(emulator), 2.0)

    asyncio.run(main())
    frames = emulator.frames()
    first_command = next(i for i, f in enumerate(frames) if f[7:10] == b"\x03\x96\x00")
    host_reads = [i for i, f in enumerate(frames) if f[7:12] == b"\x02\x0f\x00\x01\x00"]
    assert host_reads and host_reads[0] < first_command


def test_driver_moves_the_wheels_and_reports_telemetry(emulator: OpenCREmulator) -> None:
    async def main() -> None:
        async with running(emulator) as driver:
            start = emulator.state().pose
            for _ in range(100):  # 1 s at 100 Hz
                driver.send(0.10, 0.50)
                await asyncio.sleep(0.01)
            state = emulator.state()
            assert state.left_mps == pytest.approx(0.06, abs=2e-3)
            assert state.right_mps == pytest.approx(0.14, abs=2e-3)
            assert state.pose[2] - start[2] > 0.3
            await await_for(lambda: driver.telemetry().wheel_velocity_mps is not None, 1.0)
            t = driver.telemetry()
            assert t.connected and t.battery_v == pytest.approx(12.1)
            assert t.wheel_velocity_mps == pytest.approx((0.06, 0.14), abs=2e-3)
            assert t.odometry is not None and t.odometry[0] > 0.05 and t.odometry[2] > 0.3
            assert t.extra["host_connected"] and t.extra["firmware"] == 5
            assert t.extra["cmd_v"] == pytest.approx(0.10)
            driver.send(0.5, 5.0)  # beyond every limit: clamped per wheel
            await await_for(lambda: emulator.state().right_mps > 0.2, 1.0)
            assert emulator.state().right_mps <= 0.2105 and emulator.state().left_mps > -0.05
        # stop() commanded zero before releasing the port (applied at the next 20 ms step).
        await await_for(lambda: stopped(emulator), 0.1)

    asyncio.run(main())


def test_heartbeat_is_at_least_10_hz(emulator: OpenCREmulator) -> None:
    async def main() -> None:
        async with running(emulator):
            await asyncio.sleep(1.2)

    asyncio.run(main())
    changes: list[float] = []
    last = None
    for t, f in emulator.timed_frames():
        if f[7:10] == b"\x03\x13\x00" and f[10] != last:  # a retry re-sends the same value
            changes.append(t)
            last = f[10]
    gaps = [b - a for a, b in itertools.pairwise(changes)]
    rate = (len(changes) - 1) / (changes[-1] - changes[0])
    # 20 Hz nominal; a retried transaction may delay one beat, never near the 0.5 s timeout.
    assert rate >= 10.0 and max(gaps) < 0.25, gaps


@pytest.mark.parametrize(
    ("model", "words"),
    [
        (dict(firmware_version=4), "firmware version 4"),
        (dict(model_info=2), "Waffle"),
        (dict(model_number=0x0406), "model number 0x0406"),
        (dict(motors_connected=False), "motors not connected"),
    ],
)
def test_unsupported_devices_are_refused_clearly(model: dict[str, int], words: str) -> None:
    with OpenCREmulator(OpenCRModel(time.monotonic(), **model)) as emu:  # type: ignore[arg-type]

        async def main() -> None:
            async with running(emu):
                pass

        with pytest.raises(DriverError, match=words):
            asyncio.run(main())


def test_unknown_firmware_can_be_allowed_explicitly() -> None:
    with OpenCREmulator(OpenCRModel(time.monotonic(), firmware_version=6)) as emu:

        async def main() -> None:
            async with running(emu, allow_any_firmware=True) as driver:
                assert driver.telemetry().extra["firmware"] == 6

        asyncio.run(main())


def test_missing_port_and_silent_device() -> None:
    async def start(port: str) -> None:
        driver = SerialDriver("tb3", SerialSettings(port=port, retries=1))
        await driver.start()

    with pytest.raises(DriverError, match="does not exist"):
        asyncio.run(start("/dev/ttyNOPE0"))
    with OpenCREmulator() as emu:
        emu.inject(Fault.DEAF)
        with pytest.raises(DriverError, match="no answer from an OpenCR"):
            asyncio.run(start(emu.path))


def test_a_board_that_misses_replies_at_start_up_is_waited_for() -> None:
    # More unanswered reads than one read's retries: a booting or busy OpenCR. The driver
    # keeps asking until connect_timeout_s, the robot still, and then drives.
    with OpenCREmulator() as emu:
        emu.inject(Fault.SILENT, count=12)

        async def main() -> None:
            async with running(emu, retries=1) as driver:
                assert driver.telemetry().extra["host_connected"]

        asyncio.run(main())


def test_host_never_connected_is_an_error() -> None:
    class Unplugged(OpenCRModel):
        def tick(self, now: float) -> None:
            super().tick(now)
            self.connected = False
            self._set("host_connected", 0)

    with OpenCREmulator(Unplugged(time.monotonic())) as emu:

        async def main() -> None:
            async with running(emu, connect_timeout_s=0.4):
                pass

        with pytest.raises(DriverError, match="never reported the host connected"):
            asyncio.run(main())


def test_the_port_has_one_owner(emulator: OpenCREmulator) -> None:
    async def main() -> None:
        async with running(emulator) as first:
            second = SerialDriver("tb3", SerialSettings(port=emulator.path))
            with pytest.raises(DriverError, match="owned by another process"):
                await second.start()
            first.send(0.1, 0.0)
            await await_for(lambda: moving(emulator), 1.0)
            assert first.error is None

    asyncio.run(main())


@pytest.mark.parametrize("fault", [Fault.SILENT, Fault.DEAF, Fault.PARTIAL, Fault.CORRUPT])
def test_a_few_bad_replies_are_retried(emulator: OpenCREmulator, fault: Fault) -> None:
    async def main() -> None:
        async with running(emulator) as driver:
            driver.send(0.10, 0.0)
            await await_for(lambda: moving(emulator), 1.0)
            emulator.inject(fault, count=2)
            for _ in range(50):
                driver.send(0.10, 0.0)
                await asyncio.sleep(0.01)
            assert driver.error is None
            await await_for(lambda: driver.telemetry().extra.get("retries", 0) >= 2, 1.0)
            assert moving(emulator) and driver.telemetry().connected

    asyncio.run(main())


@pytest.mark.parametrize("fault", [Fault.SILENT, Fault.DEAF, Fault.PARTIAL, Fault.CORRUPT])
def test_persistent_bad_replies_are_reported_with_the_robot_stopped(
    emulator: OpenCREmulator, fault: Fault
) -> None:
    async def main() -> None:
        async with running(emulator) as driver:
            driver.send(0.15, 0.3)
            await await_for(lambda: moving(emulator), 1.0)
            emulator.inject(fault)
            while driver.error is None:  # bounded below
                driver.send(0.15, 0.3)
                await asyncio.sleep(0.01)
                assert time.monotonic() - began < 2.0, "no error reported"
            t = driver.telemetry()
            assert not t.connected and "failed" in t.extra["error"]
            assert "times" in str(driver.error) and "stopped the heartbeat" in str(driver.error)
            if fault is Fault.DEAF:
                # Nothing reaches the OpenCR: the firmware's heartbeat timeout stops it.
                await await_for(lambda: stopped(emulator), HEARTBEAT_TIMEOUT_S + 0.2)
            else:
                # The zero write was executed (only its reply was spoiled) before the report.
                assert stopped(emulator)
            driver.send(0.2, 0.0)  # a dead link ignores commands, it does not raise
            await asyncio.sleep(0.1)
            assert stopped(emulator)

    began = time.monotonic()
    asyncio.run(main())


def test_killing_the_driver_process_stops_the_wheels(emulator: OpenCREmulator) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarm",
            "drive",
            "--driver",
            "serial",
            "--port",
            emulator.path,
            "--v",
            "0.15",
            "--duration",
            "60",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        wait_for(lambda: moving(emulator), 20.0)
        time.sleep(0.2)  # steady driving; no condition to wait for
        killed = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        stop = wait_for(lambda: stopped(emulator), 2.0, step=0.001)
    finally:
        proc.kill()
        proc.wait()
    beats = [t for t, f in emulator.timed_frames() if f[7:10] == b"\x03\x13\x00"]
    last_beat = max(t for t in beats if t <= killed)
    # The stock firmware stops the wheels 500 ms after the heartbeat last changed, at its
    # next 20 ms motor-control step; the driver beats at 20 Hz, so that is at most 0.52 s
    # after the kill (+ the emulator's 2 ms tick and this poll).
    assert stop - last_beat >= HEARTBEAT_TIMEOUT_S - 0.005
    assert stop - killed <= HEARTBEAT_TIMEOUT_S + MOTOR_CONTROL_PERIOD_S + 0.01


def test_swarm_drive_end_to_end(emulator: OpenCREmulator) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm",
            "drive",
            "--driver",
            "serial",
            "--port",
            emulator.path,
            "--v",
            "0.1",
            "--w",
            "0.5",
            "--duration",
            "1.0",
            "--rate",
            "25",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == f"drive: serial back end up (port={emulator.path}, model=Burger, firmware=5)"
    assert any("connected=yes" in line and "wheels=(+0.059,+0.139)" in line for line in lines)
    assert "wheels=(+0.000,+0.000)" in lines[-1]
    x, _y, yaw = emulator.state().pose
    assert x > 0.05 and 0.35 < yaw < 0.7
    assert stopped(emulator)


def test_swarm_drive_reports_a_start_failure() -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm",
            "drive",
            "--driver",
            "serial",
            "--port",
            "/dev/ttyNOPE0",
            "--v",
            "0.1",
            "--duration",
            "0.5",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "does not exist" in proc.stderr


def test_swarm_drive_reports_a_lost_link_and_leaves_the_robot_stopped(
    emulator: OpenCREmulator,
) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarm",
            "drive",
            "--driver",
            "serial",
            "--port",
            emulator.path,
            "--v",
            "0.15",
            "--duration",
            "30",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for(lambda: moving(emulator), 20.0)
        emulator.inject(Fault.DEAF)  # the cable is pulled
        out, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 1
    assert "drive: failed:" in err and "failed 4 times" in err
    assert "error=" in out.splitlines()[-1]
    wait_for(lambda: stopped(emulator), HEARTBEAT_TIMEOUT_S + 0.2)
