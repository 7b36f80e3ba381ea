"""A blocked event loop must not keep a serial robot driving: the worker's own deadline."""

from __future__ import annotations

import asyncio
import re
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from simrun import ATTEMPTS, read_trace, run_sim
from test_serial_emulator import await_for, emulator, running, stopped

from swarm.config import TimeoutsSection
from tb3_driver.emulator import OpenCREmulator

pytestmark = pytest.mark.integration
__all__ = ["emulator"]  # the fixture, imported for pytest
FROZEN = "tb3_2"
FREEZE_S = 3.0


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


@pytest.mark.slow
@pytest.mark.timeout(ATTEMPTS * 240 + 60)
def test_a_frozen_agent_in_a_serial_emulated_sim_stops_its_robot_and_resumes(
    tmp_path: Path,
) -> None:
    # `swarm sim --freeze tb3_2@15:3` with every robot behind the serial driver, a pty and an
    # emulated OpenCR: the driver commands zero within its watchdog time of the block, the
    # wheel goal the OpenCR hands the world (the trace's tb3_2_v/_w) is zero while the loop
    # stays blocked, and the robot drives again once the loop is back.
    # The rotating circle keeps every robot moving, so a stop can only come from the freeze;
    # a run in which the robot was not moving when its agent froze (on a loaded machine the
    # loop ran late before the freeze, and the watchdog stopped the wheels then) cannot
    # test the freeze, and run_sim repeats it.
    m = run_sim(
        tmp_path,
        "--formation",
        "rotating-circle",
        "--duration",
        "30",
        "--driver",
        "serial-emulated",
        "--freeze",
        f"{FROZEN}@15:{FREEZE_S:g}",
        premise=_moving_when_frozen,
    )
    log, frozen_at = _freeze(m, tmp_path)
    t, col = read_trace(tmp_path / "trace.csv")
    v, w = col[f"{FROZEN}_v"], col[f"{FROZEN}_w"]
    # The agent's part: its driver's own thread commands zero once no command came for the
    # watchdog time, though the loop that sends them is blocked. Measured where it happens:
    # the trace only sees it after the pty, the emulated OpenCR, the bus and the world,
    # whose delays on a loaded machine say nothing about the agent.
    zeroed = [
        float(z) - m["started_at"] - frozen_at
        for z in re.findall(r"wheels commanded to zero at unix time ([0-9.]+)", log)
    ]
    zeroed_after = min((z for z in zeroed if z >= 0.0), default=None)
    assert zeroed_after is not None, log[-2000:]
    assert zeroed_after <= TimeoutsSection().watchdog_s + 0.1, f"zeroed {zeroed_after:.3f} s after"
    # And the wheels: zero before the freeze ends, and zero until it does.
    zero = np.flatnonzero((t >= frozen_at) & (v == 0.0) & (w == 0.0))
    assert zero.size, "the OpenCR never saw a zero wheel goal while the agent was frozen"
    stopped_after = float(t[zero[0]]) - frozen_at
    assert stopped_after < FREEZE_S - 1.0, f"zero wheel goal {stopped_after:.3f} s after the freeze"
    held = (t >= t[zero[0]]) & (t < frozen_at + FREEZE_S)
    assert np.abs(v[held]).max() == 0.0, "the robot moved again while its agent was frozen"
    after = (t > frozen_at + FREEZE_S) & (t < frozen_at + FREEZE_S + 3.0)
    assert np.abs(v[after]).max() > 0.02, "the robot did not drive again after the freeze"


def _freeze(m: dict[str, Any], out: Path) -> tuple[str, float]:
    """The frozen agent's log, and when (in the trace's seconds) its loop blocked."""
    log = (out / "logs" / f"{FROZEN}.log").read_text()
    found = re.search(r"event loop blocked for [0-9.]+ s from unix time ([0-9.]+)", log)
    assert found, log[-2000:]
    return log, float(found.group(1)) - m["started_at"]


def _moving_when_frozen(m: dict[str, Any], out: Path) -> str | None:
    _, frozen_at = _freeze(m, out)
    t, col = read_trace(out / "trace.csv")
    assert 2.0 < frozen_at < t[-1] - FREEZE_S - 3.0, f"froze at {frozen_at:.2f} s of the trace"
    before = (t > frozen_at - 1.0) & (t < frozen_at)
    slowest = float(np.abs(col[f"{FROZEN}_v"][before]).min())
    if slowest > 0.02:
        return None
    return f"{FROZEN} was not moving when its agent froze (|v| down to {slowest:.3f} m/s)"
