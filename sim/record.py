"""`swarm record`: the run folder of a swarm that something else started (docker compose).

It joins the bus as an observer, waits until the world and every robot of the swarm file
are alive, records ground truth, the leader's reference and the commands for the duration,
then writes metrics.json, trace.csv and the figures exactly as `swarm sim` does.
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

from sim.errors import SimError
from sim.metrics import aggregate_loops, build_trace, summarize
from sim.recorder import Recorder
from sim.rundir import write_run_folder
from sim.waiting import wait_for
from swarm.bus import BusProfile, open_bus
from swarm.config import SwarmConfig
from swarm.protocol import Keys

STARTUP_TIMEOUT_S = 120.0


async def record(
    cfg: SwarmConfig,
    profile: BusProfile,
    duration_s: float,
    out: Path,
    stop: asyncio.Event,
    steady_after_s: float | None = None,
) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    robots = cfg.robot_names
    keys = Keys(cfg.name)
    rec = Recorder(keys, robots)
    bus = await open_bus(profile)
    try:
        rec.attach(bus)
        members = {"world", *robots}
        await wait_for(
            lambda: members <= rec.alive or stop.is_set(),
            STARTUP_TIMEOUT_S,
            f"all of {sorted(members)} to be alive",
        )
        rec.recording = True
        t0 = time.time()
        while time.time() < t0 + duration_s and not stop.is_set():
            await asyncio.sleep(0.1)
        rec.recording = False
        t_end = time.time()
    finally:
        await bus.close()
    if not rec.truth or not rec.offsets or not rec.leader:
        raise SimError("no ground truth, leader state or formation was recorded")
    trace = build_trace(robots, t0, rec.truth, rec.leader, rec.offsets, rec.commands)
    formation = rec.formation_name or "unknown"
    metrics = summarize(
        trace,
        formation=formation,
        duration_s=t_end - t0,
        control_rate_hz=cfg.control.rate_hz,
        steady_after_s=steady_after_s if steady_after_s is not None else duration_s / 2,
        loop=aggregate_loops({r: rec.status.get(r, {}) for r in robots}),
        arena=cfg.arena,
        robot_radius_m=cfg.limits.robot_radius_m,
        # started_at: the wall clock of trace.csv's t = 0, so events timed elsewhere (a
        # container killed from the host) can be placed on the trace.
        extra={"interrupted": stop.is_set(), "recorded_by": "swarm record", "started_at": t0},
    )
    write_run_folder(
        out,
        metrics,
        trace,
        formation,
        arena=cfg.arena,
        robot_radius_m=cfg.limits.robot_radius_m,
    )
    return metrics
