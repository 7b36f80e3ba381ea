"""`swarm sim` in process mode runs the world and what records it ahead of the agents."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sim.processes import CONTROL_NICE, WORLD_NICE

pytestmark = pytest.mark.integration
SUBCOMMANDS = ("router", "world", "leader", "record", "agent")


def _nice(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[16])


def _children_by_role(parent: int) -> dict[str, list[int]]:
    """The sim's `swarm <subcommand>` children, by subcommand."""
    out: dict[str, list[int]] = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            ppid = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
            words = (proc / "cmdline").read_bytes().decode(errors="replace").split("\0")
        except (OSError, ValueError, IndexError):
            continue
        if ppid != parent or "swarm" not in words:
            continue
        role = words[words.index("swarm") + 1]
        if role in SUBCOMMANDS:
            out.setdefault(role, []).append(int(proc.name))
    return out


def test_the_world_router_leader_and_recorders_run_ahead_of_the_agents(tmp_path: Path) -> None:
    argv = [sys.executable, "-m", "swarm", "sim", "--robots", "2", "--duration", "60"]
    argv += ["--no-live", "--out", str(tmp_path / "run")]
    ours = os.getpriority(os.PRIO_PROCESS, 0)
    log = (tmp_path / "sim.log").open("w")
    sim = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 90
        roles: dict[str, list[int]] = {}
        while len(roles.get("agent", [])) < 2 or not set(SUBCOMMANDS) <= roles.keys():
            assert sim.poll() is None, (tmp_path / "sim.log").read_text()
            assert time.monotonic() < deadline, f"the sim's processes did not all start: {roles}"
            time.sleep(0.2)
            roles = _children_by_role(sim.pid)
        nice = {role: {_nice(p) for p in pids} for role, pids in roles.items()}
        sim_nice = _nice(sim.pid)
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(60)
        except subprocess.TimeoutExpired:
            sim.kill()
            sim.wait(10)
        log.close()
    if os.geteuid() == 0:
        ahead, agents = max(ours + WORLD_NICE, -20), max(ours + CONTROL_NICE, -20)
    else:  # only root may raise priority: everything runs on as it started
        ahead = agents = ours
    assert nice.pop("agent") == {agents}
    assert nice == {role: {ahead} for role in SUBCOMMANDS if role != "agent"}
    assert sim_nice == ahead  # it records the ground truth
