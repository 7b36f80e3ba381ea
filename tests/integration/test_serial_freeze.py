"""A blocked event loop must not keep a serial robot driving: the worker's own deadline."""

from __future__ import annotations

import asyncio
import threading
import time

import pytest
from test_serial_emulator import await_for, emulator, running, stopped

from tb3_driver.emulator import OpenCREmulator

pytestmark = pytest.mark.integration
__all__ = ["emulator"]  # the fixture, imported for pytest


def test_a_frozen_loop_stops_the_wheels_within_half_a_second_and_resumes(
    emulator: OpenCREmulator,
) -> None:
    async def main() -> None:
        async with running(emulator, _watchdog_s=0.3) as driver:
            for _ in range(50):
                driver.send(0.15, 0.0)
                await asyncio.sleep(0.01)
            await await_for(lambda: emulator.state().left_mps > 0.1, 1.0)
            zero_at: list[float] = []

            def watch() -> None:
                # The emulator runs in its own thread: poll it while the loop is blocked.
                end = time.monotonic() + 2.5
                while time.monotonic() < end and not zero_at:
                    if stopped(emulator):
                        zero_at.append(time.monotonic())
                    time.sleep(0.002)

            watcher = threading.Thread(target=watch)
            watcher.start()
            frozen_at = time.monotonic()
            time.sleep(2.0)  # the loop itself blocks: nothing on it runs, not even a watchdog
            await asyncio.to_thread(watcher.join)
            assert zero_at, "the wheels kept turning while the loop was frozen"
            assert zero_at[0] - frozen_at <= 0.5
            assert driver.deadline.trips == 1
            # The loop is back: fresh commands drive again.
            for _ in range(50):
                driver.send(0.15, 0.0)
                await asyncio.sleep(0.01)
            await await_for(lambda: emulator.state().left_mps > 0.1, 1.0)

    asyncio.run(main())
