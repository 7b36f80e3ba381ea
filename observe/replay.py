"""`swarm replay`: a recording's raw channels put back on a bus at the recorded pace.

Each sample goes out on its own key with its own bytes, in the order it was recorded, at
its recorded time divided by the speed; liveliness changes become tokens declared and
withdrawn, so a live view or a leader sees robots come and go as they did. A replay goes
through the bus like any publisher: do not replay into a swarm that is running.
"""

from __future__ import annotations

import asyncio
import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

from observe.recording import iter_raw, time_range
from swarm.bus import Bus, BusProfile, Token, open_bus
from swarm.progress import Progress

# Samples due within this much of now go out without yielding: sleeping per message would
# cost more than the spacing of a 120 Hz pose burst.
SLACK_S = 0.002


@dataclass
class ReplayStats:
    samples: int = 0
    liveliness: int = 0
    per_key: dict[str, int] = field(default_factory=dict)
    span_s: float = 0.0


async def replay_into(
    bus: Bus,
    path: Path,
    stop: asyncio.Event,
    speed: float = 1.0,
    from_s: float | None = None,
    to_s: float | None = None,
    progress: Progress | None = None,
) -> ReplayStats:
    if speed <= 0:
        raise ValueError("--speed must be > 0")
    first_ns, last_ns = time_range(path)
    start_ns = first_ns + int((from_s or 0.0) * 1e9)
    end_ns = last_ns if to_s is None else first_ns + int(to_s * 1e9)
    stats = ReplayStats()
    tokens: dict[str, Token] = {}
    origin: int | None = None
    wall0 = time.monotonic()
    try:
        for event in iter_raw(path, start_ns, end_ns + 1):
            if stop.is_set():
                break
            if origin is None:
                origin = event.log_ns
                wall0 = time.monotonic()
            offset_s = (event.log_ns - origin) * 1e-9
            delay = wall0 + offset_s / speed - time.monotonic()
            if delay > SLACK_S:
                try:
                    await asyncio.wait_for(stop.wait(), timeout=delay)
                    break
                except TimeoutError:
                    pass
            if event.payload is not None:
                bus.put(event.key, event.payload)
                stats.samples += 1
                stats.per_key[event.key] = stats.per_key.get(event.key, 0) + 1
            elif event.alive:
                if event.key not in tokens:
                    tokens[event.key] = bus.declare_token(event.key)
                stats.liveliness += 1
            else:
                token = tokens.pop(event.key, None)
                if token is not None:
                    token.close()
                stats.liveliness += 1
            stats.span_s = offset_s
            if progress is not None:
                progress.update((event.log_ns - start_ns) * 1e-9)
    finally:
        for token in tokens.values():
            token.close()
        if progress is not None:
            progress.close()
    return stats


async def replay(
    path: Path,
    profile: BusProfile,
    stop: asyncio.Event,
    speed: float = 1.0,
    from_s: float | None = None,
    to_s: float | None = None,
    show_progress: bool = True,
) -> ReplayStats:
    first_ns, last_ns = time_range(path)
    span = (last_ns - first_ns) * 1e-9
    window = (span if to_s is None else min(to_s, span)) - (from_s or 0.0)
    progress = Progress(f"replay {path.name} x{speed:g}", window) if show_progress else None
    # A replay reproduces the recording, so it waits for room rather than drop a sample.
    bus = await open_bus(dataclasses.replace(profile, lossless=True))
    try:
        return await replay_into(bus, path, stop, speed, from_s, to_s, progress)
    finally:
        await bus.close()
