"""`swarm goto` against a running `swarm sim`: one robot sent across a formation, round a post.

Three robots hold a circle at the origin; the arena has a round post on the far side. The
robot furthest from the post is sent past the other two and round the post to a point
behind it. It must arrive within 2 cm, touch no obstacle and no robot, and `swarm goto`
must exit 0.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import tomli_w

from swarm.bus import BusProfile, open_bus
from swarm.config import default_config
from swarm.protocol import AgentState, Keys, ProtocolError, decode

pytestmark = pytest.mark.integration

GOAL = (2.7, 0.0)
POST = {"center": [1.7, 0.0], "radius_m": 0.25}


def _sim(tmp_path: Path) -> tuple[subprocess.Popen[str], Path, Path]:
    data = default_config(3)
    data["arena"] = {"x_min": -2.0, "x_max": 3.3, "y_min": -2.0, "y_max": 2.0, "circles": [POST]}
    cfg = tmp_path / "swarm.toml"
    cfg.write_text(tomli_w.dumps(data))
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "swarm", "sim", "--config", str(cfg), "--out", str(out)]
    argv += ["--formation", "circle", "--duration", "120", "--no-live", "--seed", "2"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return proc, cfg, out


def _bus_of(proc: subprocess.Popen[str]) -> str:
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith("sim: bus "):
            return line.split()[-1]
    raise AssertionError(f"swarm sim exited ({proc.wait()}) without naming its bus")


async def _settled_formation(bus_spec: str, timeout: float) -> dict[str, tuple[float, float]]:
    """Each robot's position once all three hold their slots within 3 cm."""
    keys = Keys()
    bus = await open_bus(BusProfile.local(int(bus_spec.split(":")[1])))
    states: dict[str, AgentState] = {}

    def on_state(key: str, payload: bytes) -> None:
        with contextlib.suppress(ProtocolError):
            states[keys.last_chunk(key)] = decode(payload, AgentState)

    def settled() -> bool:
        return len(states) == 3 and all(
            math.hypot(s.target[0] - s.pose[0], s.target[1] - s.pose[1]) < 0.03
            for s in states.values()
        )

    sub = bus.subscribe(keys.state("*"), on_state)
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    try:
        while not settled():
            assert loop.time() < deadline, f"the formation did not settle: {states}"
            await asyncio.sleep(0.1)
        return {r: (s.pose[0], s.pose[1]) for r, s in states.items()}
    finally:
        sub.close()
        await bus.close()


def test_goto_crosses_the_formation_and_rounds_the_post(tmp_path: Path) -> None:
    proc, cfg, out = _sim(tmp_path)
    try:
        bus = _bus_of(proc)
        where = asyncio.run(_settled_formation(bus, 60))
        robot = min(where, key=lambda r: where[r][0])  # the far side from the post
        argv = [sys.executable, "-m", "swarm", "goto", "--config", str(cfg), "--bus", bus]
        argv += ["--robot", robot, "--to", str(GOAL[0]), str(GOAL[1]), "--timeout", "90"]
        goto = subprocess.run(
            argv,
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert goto.returncode == 0, goto.stdout + goto.stderr
        assert "arrived" in goto.stdout + goto.stderr
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGINT)  # ends the run early; it still writes metrics
        assert proc.stdout is not None
        tail = proc.stdout.read()
        proc.wait(timeout=60)
    metrics = json.loads((out / "metrics.json").read_text())
    summary = metrics["summary"]
    assert summary["obstacle_collisions"] == 0, summary
    assert summary["collisions"] == 0, summary
    # Robot discs (0.105 m radius) never touched.
    assert summary["min_separation_m"] > 0.21, summary
    with (out / "trace.csv").open() as f:
        last = list(csv.DictReader(f))[-1]
    x, y = float(last[f"{robot}_x"]), float(last[f"{robot}_y"])
    assert math.hypot(x - GOAL[0], y - GOAL[1]) <= 0.02, (x, y, tail[-2000:])
