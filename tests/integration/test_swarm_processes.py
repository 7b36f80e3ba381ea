"""A real 3-robot swarm (router, world, leader, agents as processes) over Zenoh on loopback."""

from __future__ import annotations

import asyncio
import json
import math
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import tomli_w

from swarm.bus import BusProfile, open_bus
from swarm.config import default_config
from swarm.protocol import AgentState, Keys, Status, decode

pytestmark = pytest.mark.integration
ROBOTS = ["tb3_1", "tb3_2", "tb3_3"]


def _spawn(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "swarm", *args], stdout=log.open("w"), stderr=subprocess.STDOUT
    )


def test_three_robots_converge_and_survive_losing_one(router_port: int, tmp_path: Path) -> None:
    cfg = tmp_path / "swarm.toml"
    cfg.write_text(tomli_w.dumps(default_config(3)))
    starts = tmp_path / "starts.json"
    starts.write_text(
        json.dumps(
            {"tb3_1": [1.0, 1.0, 0.0], "tb3_2": [-1.0, 0.8, 1.0], "tb3_3": [0.2, -1.0, -2.0]}
        )
    )
    common = ["--config", str(cfg), "--bus", f"local:{router_port}"]
    procs = {
        "world": _spawn(["world", *common, "--starts", str(starts)], tmp_path / "world.log"),
        "leader": _spawn(["leader", *common, "--formation", "circle"], tmp_path / "leader.log"),
    }
    for r in ROBOTS:
        procs[r] = _spawn(["agent", *common, "--robot", r], tmp_path / f"{r}.log")

    async def main() -> None:
        keys = Keys()
        bus = await open_bus(BusProfile.local(router_port))
        states: dict[str, AgentState] = {}
        status: dict[str, dict[str, object]] = {}
        bus.subscribe(
            keys.state("*"),
            lambda k, p: states.__setitem__(keys.last_chunk(k), decode(p, AgentState)),
        )
        bus.subscribe(
            keys.status("*"),
            lambda k, p: status.__setitem__(keys.last_chunk(k), dict(decode(p, Status).fields)),
        )
        loop = asyncio.get_running_loop()

        async def wait(cond, timeout: float, what: str) -> None:  # type: ignore[no-untyped-def]
            deadline = loop.time() + timeout
            while not cond():
                for name, p in procs.items():
                    assert p.poll() is None or (name == "tb3_2" and killed), f"{name} died"
                assert loop.time() < deadline, f"timed out waiting for {what}"
                await asyncio.sleep(0.05)

        def error(r: str) -> float:
            s = states[r]
            return math.hypot(s.target[0] - s.pose[0], s.target[1] - s.pose[1])

        def on_circle(r: str) -> bool:
            s = states[r]
            return abs(math.hypot(*s.target) - 0.5) < 0.02 and error(r) < 0.03

        killed = False
        await wait(lambda: all(r in states and on_circle(r) for r in ROBOTS), 90, "convergence")
        assert {status[r]["neighbours_alive"] for r in ROBOTS} == {2}

        procs["tb3_2"].send_signal(signal.SIGKILL)
        killed = True
        await wait(
            lambda: all(status.get(r, {}).get("neighbours_alive") == 1 for r in ("tb3_1", "tb3_3")),
            10,
            "the others to drop tb3_2",
        )
        seq_before = {r: states[r].seq for r in ("tb3_1", "tb3_3")}
        await wait(
            lambda: all(states[r].seq > seq_before[r] + 50 for r in seq_before),
            10,
            "the survivors to keep ticking",
        )
        assert all(on_circle(r) for r in ("tb3_1", "tb3_3"))
        await bus.close()

    try:
        asyncio.run(main())
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.terminate()
        for p in procs.values():
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
