"""The in-process engine's pieces: the simulated clock, the CLI's coverage verdict and the
per-process usage reader. The whole engine runs in tests/integration/test_sim_inproc.py."""

from __future__ import annotations

import asyncio
import os
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from sim.cli import register
from sim.inproc import SIM_EPOCH_S, SimulatedClockLoop
from sim.processes import process_usage
from swarm.ticker import Ticker, wall_clock_at, wall_time, wall_time_ns


def test_the_simulated_clock_jumps_to_the_next_timer() -> None:
    loop = SimulatedClockLoop()
    seen: list[tuple[float, float]] = []

    async def main() -> None:
        await asyncio.sleep(3600.0)  # an hour, at once
        seen.append((loop.time(), wall_time()))
        await asyncio.sleep(0.5)
        seen.append((loop.time(), wall_clock_at(loop.time() - 0.5)))

    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
    assert seen[0] == (pytest.approx(3600.0), pytest.approx(SIM_EPOCH_S + 3600.0))
    assert seen[1] == (pytest.approx(3600.5), pytest.approx(SIM_EPOCH_S + 3600.0))


def test_a_ticker_on_the_simulated_clock_keeps_its_rate_exactly() -> None:
    loop = SimulatedClockLoop()
    ticks: list[float] = []
    ticker = Ticker(50.0)

    async def main() -> None:
        stop = asyncio.Event()

        def tick(now: float) -> None:
            ticks.append(now)
            if len(ticks) == 500:
                stop.set()

        await ticker.run(tick, stop)

    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
    assert ticks[-1] == pytest.approx(499 * 0.02)
    assert ticker.stats.deadline_misses == 0


def test_outside_a_simulated_loop_the_wall_clock_is_the_machines() -> None:
    import time

    before = time.time()
    assert before <= wall_time() <= time.time()
    assert abs(wall_time_ns() / 1e9 - time.time()) < 60.0

    async def main() -> float:
        return wall_time()

    assert asyncio.run(main()) >= before


def sim_app() -> typer.Typer:
    app = typer.Typer()
    register(app)
    return app


@pytest.mark.parametrize("engine", ["process", "inproc"])
def test_sim_exits_non_zero_when_the_trace_misses_the_run(
    engine: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Any
) -> None:
    metrics = {"trace_coverage": 0.4, "sim_time_s": 20.0, "summary": {"world_max_gap_s": 12.0}}

    async def run_sim(opts: Any, stop: Any) -> dict[str, Any]:
        assert opts.engine == engine
        return metrics

    def run_inproc(opts: Any) -> dict[str, Any]:
        assert opts.engine == engine
        return metrics

    monkeypatch.setattr("sim.orchestrator.run_sim", run_sim)
    monkeypatch.setattr("sim.inproc.run_inproc", run_inproc)
    res = CliRunner().invoke(
        sim_app(), ["sim", "--engine", engine, "--out", str(tmp_path), "--no-live"]
    )
    assert res.exit_code == 1, res.output
    assert "the trace covers 40.0% of the 20.0 s run" in res.output
    assert "rms error" not in res.output  # no figures for a run it did not see


def test_an_unknown_engine_is_refused(tmp_path: Any) -> None:
    res = CliRunner().invoke(sim_app(), ["sim", "--engine", "threads", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert "--engine must be process or inproc" in res.output


def test_process_usage_reads_cpu_and_peak_memory() -> None:
    sum(i * i for i in range(200_000))  # some CPU of our own
    found = process_usage(os.getpid())
    assert found is not None
    assert found["cpu_s"] > 0 and found["rss_mb"] > 10
    assert process_usage(2**22 + 12345) is None  # no such process
