"""A fixed-rate asyncio loop on the monotonic clock, with its own timing statistics.

Tick k is due at start + k * period, so lateness never accumulates into drift. A tick that
starts more than one period late is a deadline miss: it is counted, and the schedule skips
the slots it lost instead of bursting to catch up (a burst of stale control ticks helps no
robot). Periods and compute times go into fixed-bin histograms, so memory stays constant
however long a robot runs.
"""

from __future__ import annotations

import asyncio
import inspect
import math
import time
from collections.abc import Awaitable, Callable

import numpy as np

_BIN_MS = 0.05
_BINS = 40_000  # 0 to 2 s


class Histogram:
    """Millisecond histogram with 0.05 ms bins; values past 2 s land in the last bin."""

    def __init__(self) -> None:
        self.counts = np.zeros(_BINS, dtype=np.int64)
        self.n = 0
        self.max_ms = 0.0

    def add(self, ms: float) -> None:
        self.counts[min(_BINS - 1, max(0, int(ms / _BIN_MS)))] += 1
        self.n += 1
        self.max_ms = max(self.max_ms, ms)

    def percentile(self, q: float) -> float:
        if self.n == 0:
            return 0.0
        rank = max(1, math.ceil(q / 100.0 * self.n))
        index = int(np.searchsorted(np.cumsum(self.counts), rank))
        return (index + 0.5) * _BIN_MS


class LoopStats:
    def __init__(self) -> None:
        self.ticks = 0
        self.deadline_misses = 0
        self.period = Histogram()
        self.compute = Histogram()

    def as_fields(self) -> dict[str, float | int]:
        return {
            "ticks": self.ticks,
            "deadline_misses": self.deadline_misses,
            "period_p50_ms": self.period.percentile(50),
            "period_p99_ms": self.period.percentile(99),
            "period_max_ms": self.period.max_ms,
            "tick_compute_p50_ms": self.compute.percentile(50),
            "tick_compute_p99_ms": self.compute.percentile(99),
        }


def wall_time() -> float:
    """The wall-clock time now, as time.time(), or the simulated one of a loop that keeps it.

    A loop with a `wall_time()` method (the in-process engine's simulated clock,
    `sim.inproc`) is the clock of everything it runs: stamps, ages and epochs then follow
    simulated time, and a run is the same whatever the machine's speed.
    """
    try:
        loop = asyncio.get_running_loop()
    except RuntimeError:
        return time.time()
    clock = getattr(loop, "wall_time", None)
    return float(clock()) if clock is not None else time.time()


def wall_time_ns() -> int:
    """`wall_time()` in integer nanoseconds, as time.time_ns()."""
    try:
        loop = asyncio.get_running_loop()
    except RuntimeError:
        return time.time_ns()
    clock = getattr(loop, "wall_time", None)
    return int(clock() * 1e9) if clock is not None else time.time_ns()


def bounded_transit(stamp: float, received_wall: float, bound: float) -> float:
    """How long a message stamped `stamp` (its sender's wall clock) took to arrive at
    `received_wall` (this machine's), kept within [0, bound]: a clock that is off then costs
    at most `bound`."""
    return min(max(received_wall - stamp, 0.0), bound)


def wall_clock_at(loop_time: float) -> float:
    """The wall-clock time (as `wall_time()`) of an instant on the running loop's clock.

    A tick computes its state for its `now`; a stamp read from time.time() later in the tick
    would carry any stall in between (a GC pause, a slow step) into the published time, and a
    reader would place that state too late by as much (4 mm in a recorded trace for a 40 ms
    pause at 0.1 m/s).
    """
    return wall_time() - (asyncio.get_running_loop().time() - loop_time)


TickFn = Callable[[float], Awaitable[None] | None]


class Ticker:
    def __init__(self, rate_hz: float) -> None:
        if not rate_hz > 0:
            raise ValueError("rate_hz must be positive")
        self.rate_hz = rate_hz
        self.period_s = 1.0 / rate_hz
        self.stats = LoopStats()

    async def run(self, tick: TickFn, stop: asyncio.Event) -> None:
        """Call `tick(now)` at the fixed rate until `stop` is set."""
        loop = asyncio.get_running_loop()
        start = loop.time()
        k = 0
        last_start: float | None = None
        is_async = inspect.iscoroutinefunction(tick)
        while not stop.is_set():
            due = start + k * self.period_s
            now = loop.time()
            if now < due:
                # A plain sleep: stopping waits at most one period, and no task is created.
                await asyncio.sleep(due - now)
                if stop.is_set():
                    break
                now = loop.time()
            if now - due > self.period_s:
                self.stats.deadline_misses += 1
                k = math.floor((now - start) / self.period_s)
                # Late: let every other ready task run first (the watchdog, the bus inbox),
                # so a sustained overrun slows the control loop instead of starving them.
                await asyncio.sleep(0)
                if stop.is_set():
                    break
                now = loop.time()
            if last_start is not None:
                self.stats.period.add((now - last_start) * 1e3)
            last_start = now
            result = tick(now)
            if is_async and result is not None:
                await result
            self.stats.compute.add((loop.time() - now) * 1e3)
            self.stats.ticks += 1
            k += 1
