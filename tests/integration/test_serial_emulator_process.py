"""`python -m tb3_driver.emulator` as a process: its pty, and its commands to the sim world.

The chain under test is the one `swarm sim --driver serial-emulated` uses: serial driver ->
pty -> emulator process -> `swarm.protocol.Command` on the bus (a Zenoh router on
127.0.0.1, scouting off).
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from swarm.bus import BusProfile, open_bus, run_router
from swarm.protocol import Command, Keys, ProtocolError, decode
from tb3_driver.serial import SerialDriver, SerialSettings

pytestmark = pytest.mark.integration


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.fixture
def router() -> Iterator[int]:
    port = free_port()
    stop = threading.Event()
    profile = BusProfile.router((f"tcp/127.0.0.1:{port}",))
    thread = threading.Thread(target=run_router, args=(profile, stop), daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    yield port
    stop.set()
    thread.join(timeout=10)


def emulator_process(*args: str) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "tb3_driver.emulator", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    path = proc.stdout.readline().strip()
    assert path.startswith("/dev/"), proc.stderr.read() if proc.stderr else ""
    return proc, path


async def until(condition: Callable[[], bool], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout} s")
        await asyncio.sleep(0.01)


def test_emulator_process_prints_its_pty_and_serves_the_driver() -> None:
    proc, path = emulator_process("--robot", "tb3_1")
    try:

        async def main() -> None:
            driver = SerialDriver("tb3_1", SerialSettings(port=path))
            await driver.start()
            try:
                driver.send(0.1, 0.0)
                await until(lambda: (driver.telemetry().wheel_velocity_mps or (0, 0))[0] > 0.09, 3)
            finally:
                await driver.stop()

        asyncio.run(main())
    finally:
        proc.terminate()
        assert proc.wait(timeout=10) == 0


def test_emulator_process_publishes_the_wheels_velocity(router: int) -> None:
    proc, path = emulator_process("--robot", "tb3_2", "--bus", f"local:{router}", "--swarm", "t")
    try:

        async def main() -> None:
            received: list[tuple[float, Command]] = []

            def on_cmd(key: str, payload: bytes) -> None:
                with contextlib.suppress(ProtocolError):
                    received.append((time.monotonic(), decode(payload, Command)))

            bus = await open_bus(BusProfile.local(router))
            bus.subscribe(Keys("t").cmd("tb3_2"), on_cmd)
            await until(lambda: len(received) > 5, 10)
            assert all(c.v == 0.0 and c.w == 0.0 and c.robot == "tb3_2" for _, c in received)
            driver = SerialDriver("tb3_2", SerialSettings(port=path))
            await driver.start()
            try:
                for _ in range(60):
                    driver.send(0.10, 0.50)
                    await asyncio.sleep(0.01)
                _, last = received[-1]
                assert last.v == pytest.approx(0.10, abs=2e-3)
                assert last.w == pytest.approx(0.50, abs=2e-2)
            finally:
                await driver.stop()
            await until(lambda: received[-1][1].v == 0.0, 1.0)
            seqs = [c.seq for _, c in received]
            assert seqs == sorted(seqs)
            window = [t for t, _ in received if t > received[-1][0] - 1.0]
            assert len(window) >= 25  # 50 Hz nominal
            await bus.close()

        asyncio.run(main())
    finally:
        proc.terminate()
        assert proc.wait(timeout=10) == 0
