"""The fixed-rate loop: deadline misses, no catch-up bursts, stopping, timing histograms."""

from __future__ import annotations

import asyncio
import time

import pytest

from swarm.ticker import Histogram, LoopStats, Ticker, wall_clock_at

RATE_HZ = 20.0  # a long period keeps ordinary scheduling jitter far from a deadline miss
PERIOD = 1.0 / RATE_HZ


def test_rate_must_be_positive() -> None:
    for bad in (0.0, -5.0):
        with pytest.raises(ValueError, match="positive"):
            Ticker(bad)
    assert Ticker(50.0).period_s == pytest.approx(0.02)


def test_a_blocking_tick_is_one_deadline_miss_and_no_burst_follows() -> None:
    blocked_at = 3
    starts: list[float] = []
    block_end: list[float] = []

    async def main() -> Ticker:
        loop = asyncio.get_running_loop()
        ticker = Ticker(RATE_HZ)
        stop = asyncio.Event()

        def tick(now: float) -> None:
            starts.append(now)
            if len(starts) == blocked_at:
                time.sleep(3 * PERIOD)  # the tick itself overruns: three periods lost
                block_end.append(loop.time())
            if len(starts) == blocked_at + 8:
                stop.set()

        await asyncio.wait_for(ticker.run(tick, stop), timeout=10.0)
        return ticker

    ticker = asyncio.run(main())
    assert ticker.stats.deadline_misses == 1
    assert ticker.stats.ticks == blocked_at + 8
    # Right after the overrun exactly one (late) tick runs, then the schedule resumes at its
    # own pace: catching up on the lost slots would run three ticks back to back.
    soon_after = [t for t in starts if block_end[0] <= t < block_end[0] + PERIOD / 4]
    assert len(soon_after) == 1
    assert ticker.stats.period.max_ms >= 3 * PERIOD * 1e3


def test_an_async_tick_is_awaited() -> None:
    done: list[int] = []

    async def main() -> Ticker:
        ticker = Ticker(200.0)
        stop = asyncio.Event()

        async def tick(now: float) -> None:
            await asyncio.sleep(0)
            done.append(1)
            if len(done) == 5:
                stop.set()

        await asyncio.wait_for(ticker.run(tick, stop), timeout=10.0)
        return ticker

    ticker = asyncio.run(main())
    assert len(done) == 5 and ticker.stats.ticks == 5
    assert ticker.stats.compute.n == 5
    assert ticker.stats.period.n == 4


def test_stop_set_while_waiting_ends_the_loop() -> None:
    async def main() -> int:
        ticker = Ticker(10.0)
        stop = asyncio.Event()
        ticks: list[float] = []
        task = asyncio.create_task(ticker.run(ticks.append, stop))
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 5.0
        while len(ticks) < 2:
            assert loop.time() < deadline, "the ticker never ticked"
            await asyncio.sleep(0.005)
        stop.set()
        await asyncio.wait_for(task, timeout=2.0)
        return ticker.stats.ticks

    assert asyncio.run(main()) >= 2


def test_a_stop_set_before_running_means_no_tick() -> None:
    async def main() -> int:
        ticker = Ticker(50.0)
        stop = asyncio.Event()
        stop.set()
        ticks: list[float] = []
        await asyncio.wait_for(ticker.run(ticks.append, stop), timeout=2.0)
        return len(ticks)

    assert asyncio.run(main()) == 0


def test_tick_times_are_monotonic_loop_times() -> None:
    async def main() -> tuple[list[float], float, float]:
        loop = asyncio.get_running_loop()
        ticker = Ticker(100.0)
        stop = asyncio.Event()
        ticks: list[float] = []

        def tick(now: float) -> None:
            ticks.append(now)
            if len(ticks) == 10:
                stop.set()

        before = loop.time()
        await asyncio.wait_for(ticker.run(tick, stop), timeout=10.0)
        return ticks, before, loop.time()

    ticks, before, after = asyncio.run(main())
    assert ticks == sorted(ticks)
    assert before <= ticks[0] and ticks[-1] <= after
    # Ten ticks at 100 Hz span at least nine periods: the ticker never runs early.
    assert ticks[-1] - ticks[0] >= 9 * 0.01 - 1e-3


def test_histogram_percentiles() -> None:
    h = Histogram()
    assert h.percentile(50) == 0.0
    for ms in [1.0] * 98 + [10.0, 3000.0]:
        h.add(ms)
    assert h.n == 100
    assert h.percentile(50) == pytest.approx(1.0, abs=0.05)
    assert h.percentile(99) == pytest.approx(10.0, abs=0.05)
    assert h.percentile(100) == pytest.approx(2000.0, abs=0.05)  # past 2 s: the last bin
    assert h.max_ms == 3000.0
    h.add(-1.0)  # a clock oddity lands in the first bin, it does not crash
    assert h.counts[0] == 1


def test_loop_stats_fields() -> None:
    stats = LoopStats()
    stats.ticks, stats.deadline_misses = 10, 1
    stats.period.add(20.0)
    stats.compute.add(0.5)
    fields = stats.as_fields()
    assert set(fields) == {
        "ticks",
        "deadline_misses",
        "period_p50_ms",
        "period_p99_ms",
        "period_max_ms",
        "tick_compute_p50_ms",
        "tick_compute_p99_ms",
    }
    assert fields["ticks"] == 10 and fields["deadline_misses"] == 1
    assert fields["period_p50_ms"] == pytest.approx(20.0, abs=0.05)
    assert fields["tick_compute_p99_ms"] == pytest.approx(0.5, abs=0.05)


def test_a_stamp_is_the_wall_clock_time_of_the_tick_not_of_the_read() -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        wall_before, loop_before = time.time(), loop.time()
        stamp = wall_clock_at(loop_before - 0.5)  # a tick whose stamp is read 0.5 s late
        wall_after, loop_after = time.time(), loop.time()
        # Exact bounds from the clock reads around the call, whatever the scheduling.
        assert wall_before - 0.5 - (loop_after - loop_before) <= stamp <= wall_after - 0.5

    asyncio.run(main())
