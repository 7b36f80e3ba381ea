"""The driver watchdog: a silent agent's robot is commanded zero after the timeout."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from tb3_driver.base import Driver, Telemetry, Watchdog

TIMEOUT_S = 0.05


class RecordingDriver:
    """A fake back end that records every command it is given."""

    def __init__(self) -> None:
        self.name = "tb3_1"
        self.sends: list[tuple[float, float]] = []
        self.started = False
        self.stopped = False

    async def start(self) -> None:
        self.started = True

    def send(self, v: float, w: float) -> None:
        self.sends.append((v, w))

    async def stop(self) -> None:
        self.stopped = True
        self.sends.append((0.0, 0.0))

    def telemetry(self) -> Telemetry:
        return Telemetry(battery_v=12.1)


async def wait_until(cond: Callable[[], bool], timeout: float = 3.0) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not cond():
        if loop.time() > deadline:
            raise AssertionError("condition not met before the deadline")
        await asyncio.sleep(0.005)


def test_watchdog_is_a_driver_and_passes_through() -> None:
    inner = RecordingDriver()
    dog = Watchdog(inner, timeout_s=TIMEOUT_S)
    assert isinstance(dog, Driver)
    assert dog.name == "tb3_1"
    assert dog.telemetry().battery_v == 12.1
    dog.send(0.1, 0.2)
    assert inner.sends == [(0.1, 0.2)]
    assert not dog.tripped and dog.trips == 0


def test_silence_trips_it_and_zero_is_commanded() -> None:
    async def main() -> None:
        inner = RecordingDriver()
        dog = Watchdog(inner, timeout_s=TIMEOUT_S)
        await dog.start()
        assert inner.started
        dog.send(0.15, 0.5)
        await wait_until(lambda: dog.tripped)
        assert dog.trips == 1
        assert inner.sends[0] == (0.15, 0.5)
        assert inner.sends[-1] == (0.0, 0.0)
        # It keeps asserting zero while tripped, but counts the trip once.
        count = len(inner.sends)
        await wait_until(lambda: len(inner.sends) >= count + 3)
        assert set(inner.sends[1:]) == {(0.0, 0.0)}
        assert dog.trips == 1
        await dog.stop()

    asyncio.run(main())


def test_a_new_command_rearms_it() -> None:
    async def main() -> None:
        inner = RecordingDriver()
        dog = Watchdog(inner, timeout_s=TIMEOUT_S)
        await dog.start()
        dog.send(0.1, 0.0)
        await wait_until(lambda: dog.tripped)
        dog.send(0.05, 0.1)
        assert not dog.tripped
        assert inner.sends[-1] == (0.05, 0.1)
        await wait_until(lambda: dog.trips == 2)
        assert inner.sends[-1] == (0.0, 0.0)
        await dog.stop()

    asyncio.run(main())


def test_it_trips_even_if_nothing_was_ever_sent() -> None:
    async def main() -> None:
        inner = RecordingDriver()
        dog = Watchdog(inner, timeout_s=TIMEOUT_S)
        await dog.start()
        await wait_until(lambda: dog.tripped)
        assert inner.sends and set(inner.sends) == {(0.0, 0.0)}
        await dog.stop()

    asyncio.run(main())


def test_steady_commands_never_trip_it() -> None:
    async def main() -> None:
        inner = RecordingDriver()
        dog = Watchdog(inner, timeout_s=1.0)  # far above the 20 ms command period
        await dog.start()
        for _ in range(20):
            dog.send(0.1, 0.0)
            await asyncio.sleep(0.02)
        assert dog.trips == 0
        assert set(inner.sends) == {(0.1, 0.0)}
        await dog.stop()

    asyncio.run(main())


def test_an_async_stall_of_the_control_loop_still_trips_it() -> None:
    async def main() -> None:
        inner = RecordingDriver()
        dog = Watchdog(inner, timeout_s=TIMEOUT_S)
        await dog.start()

        async def stalled_control_loop() -> None:
            dog.send(0.2, 0.0)
            await asyncio.Event().wait()  # waits forever, e.g. on a dead peer

        task = asyncio.create_task(stalled_control_loop())
        await wait_until(lambda: dog.tripped)
        assert inner.sends[-1] == (0.0, 0.0)
        task.cancel()
        await dog.stop()

    asyncio.run(main())


def test_stop_ends_the_watch_and_stops_the_inner_driver() -> None:
    async def main() -> None:
        inner = RecordingDriver()
        dog = Watchdog(inner, timeout_s=TIMEOUT_S)
        await dog.start()
        dog.send(0.1, 0.0)
        await dog.stop()
        assert inner.stopped and inner.sends[-1] == (0.0, 0.0)
        count = len(inner.sends)
        # Absence can only be checked over a while: several timeouts, and no more commands.
        await asyncio.sleep(5 * TIMEOUT_S)
        assert len(inner.sends) == count
        await dog.stop()  # a second stop is harmless
        assert not [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]

    asyncio.run(main())
