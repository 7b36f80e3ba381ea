"""`swarm record --out run.mcap`: every message of one swarm, into an MCAP file, as it comes.

An observer only: it subscribes to `swarm/<name>/**` and watches liveliness, declares nothing
and publishes nothing. It stops at the end of `--duration` or on SIGINT/SIGTERM, and closes the
file (summary and index written) either way.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from pathlib import Path

from observe.channels import Decoder
from observe.recording import McapRecording
from swarm.bus import Bus, BusProfile, open_bus
from swarm.config import SwarmConfig
from swarm.protocol import Keys


def start_recording(
    bus: Bus, cfg: SwarmConfig, out: Path, config_text: str | None
) -> McapRecording:
    """Open the file and subscribe it to the swarm's keys on an open bus."""
    keys = Keys(cfg.name)
    rec = McapRecording(
        out,
        Decoder(edges=cfg.edges_by_name()),
        config_text,
        metadata={"swarm": cfg.name, "robots": ",".join(cfg.robot_names)},
    )
    bus.subscribe(f"{keys.root}/**", rec.add_sample)
    bus.watch_liveliness(keys.alive("*"), rec.add_liveliness)
    return rec


async def record_mcap(
    cfg: SwarmConfig,
    profile: BusProfile,
    out: Path,
    stop: asyncio.Event,
    duration_s: float | None = None,
    config_text: str | None = None,
    on_ready: Callable[[], None] | None = None,
) -> dict[str, int]:
    """Record until stopped (or for `duration_s`); returns the message count per topic.

    `on_ready` is called once the subscriptions are declared (the sim waits for it).
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    bus = await open_bus(profile)
    rec = start_recording(bus, cfg, out, config_text)
    if on_ready is not None:
        on_ready()
    try:
        deadline = None if duration_s is None else time.monotonic() + duration_s
        while not stop.is_set():
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                break
            try:
                await asyncio.wait_for(stop.wait(), timeout=left)
            except TimeoutError:
                break
    finally:
        await bus.close()  # first, so no sample arrives after the index is written
        rec.close()
    return dict(rec.counts)
