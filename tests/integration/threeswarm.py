"""A three-robot swarm (world, leader, agents) as separate processes, for the attack tests."""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import tomli_w

from swarm.protocol import AgentState

STARTS = {"tb3_1": [0.6, 0.3, 0.0], "tb3_2": [-0.6, 0.5, 1.0], "tb3_3": [0.0, -0.7, -2.0]}


@contextmanager
def three_robot_swarm(
    config: dict[str, Any], router_port: int, folder: Path
) -> Iterator[list[subprocess.Popen[bytes]]]:
    """The swarm of `config` on the circle, logging into `folder`; stopped on the way out."""
    cfg_path = folder / "swarm.toml"
    cfg_path.write_text(tomli_w.dumps(config))
    starts = folder / "starts.json"
    starts.write_text(json.dumps(STARTS))
    common = ["--config", str(cfg_path), "--bus", f"local:{router_port}"]
    argvs = [
        ["world", *common, "--starts", str(starts)],
        ["leader", *common, "--formation", "circle"],
    ]
    argvs += [["agent", *common, "--robot", f"tb3_{i}"] for i in (1, 2, 3)]
    logs = [(folder / f"{n}.log").open("w") for n in ("world", "leader", "a1", "a2", "a3")]
    procs = [
        subprocess.Popen([sys.executable, "-m", "swarm", *a], stdout=log, stderr=subprocess.STDOUT)
        for a, log in zip(argvs, logs, strict=True)
    ]
    try:
        yield procs
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        for log in logs:
            log.close()


async def wait_while_alive(
    procs: list[subprocess.Popen[bytes]], cond: Callable[[], bool], timeout: float, what: str
) -> None:
    """Wait for `cond`, failing at once if a process of the swarm died."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not cond():
        assert all(p.poll() is None for p in procs), "a process died"
        assert loop.time() < deadline, f"timed out waiting for {what}"
        await asyncio.sleep(0.05)


def tracking_error(state: AgentState) -> float:
    """What an agent reports: its distance from its target."""
    return math.hypot(state.target[0] - state.pose[0], state.target[1] - state.pose[1])
