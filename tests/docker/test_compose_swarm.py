"""The docker-compose swarm, run for real: built, started, recorded, one agent killed, torn down.

Everything deploy/compose.py does for `make compose-up` / `make compose-down`, under a
project name of its own, on the project's private bridge network (nothing published on the
host). The recorder is a container writing its run folder to a temporary host folder.

Without a Docker engine it skips, except on CI (CI=true), where it fails: CI installs the
engine itself (deploy/ci_docker_setup.sh), so a missing engine there is a broken set-up.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from integration.simrun import ATTEMPTS, timing, world_stall
from repo_scripts import load_script

# A swarm whose world stalled is brought up again, as simrun.run_sim repeats a sim run.
pytestmark = [pytest.mark.docker, pytest.mark.timeout(900)]

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
STEADY_RECORD_S = 40.0
KILL_RECORD_S = 35.0
INFORMED = "tb3_1"  # never killed: the ring loses a member, not its reference
# The circle is static: its robots settle and stand still, so a killed one would stop
# trivially. The kill is made on the same circle driven along +x (deploy/compose/
# circle-moving.toml), where every robot is moving; the killed one is the uninformed robot
# furthest back, so no survivor has to drive through its body.
MOVING = "/etc/swarm/sim/circle-moving.toml"
# Into the recording, when the circle is well on its way: the move is a quintic that starts
# once the robots hold their slots, so its first seconds are too slow (0.02 m/s at 8 s) for
# the "moving when killed" check to tell from standing; at 14 s the robots drive 0.08 m/s.
KILL_AFTER_S = 14.0
TRUTH_PERIOD_S = 0.01  # trace.csv's rows: a command is seen at most this late
STOP_WITHIN_S = 0.5
KEEP_FORMATION_AFTER_S = 5.0  # the survivors' errors are judged from 5 s after the kill on


def load_compose() -> ModuleType:
    return load_script(DEPLOY / "compose.py", "deploy_compose")


compose = load_compose()


@pytest.fixture(scope="module")
def engine(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    log = tmp_path_factory.mktemp("dockerd") / "dockerd.log"
    try:
        started = compose.start_engine(log)
    except compose.ComposeError as exc:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI must run the compose swarm, but: {exc}")
        pytest.skip(str(exc))
    try:
        yield
    finally:
        compose.stop_engine(started)


def read_trace(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    with path.open() as f:
        rows = list(csv.reader(f))
    data = np.array(rows[1:], dtype=float)
    return data[:, 0], {h: data[:, i] for i, h in enumerate(rows[0])}


def rearmost_uninformed(trace: Path, robots: list[str]) -> str:
    """The uninformed robot whose slot is furthest back along +x at the end of a trace.

    Slots follow from where the robots gathered (the leader assigns the nearest), so which
    robot stands where is read off the run, not assumed.
    """
    _, col = read_trace(trace)
    return min((r for r in robots if r != INFORMED), key=lambda r: (col[f"{r}_target_x"][-1], r))


def figures(name: str, values: dict[str, Any]) -> None:
    """The measured figures, for docs/deploy.md (pytest -s shows them; CI logs keep them)."""
    print(f"\ncompose swarm {name}: {json.dumps(values)}", flush=True)


def compose_tool_or_skip(tool: str) -> None:
    """Whether `tool` (v2's `docker compose`, or 1.29's `docker-compose`) is installed; on CI
    both must be (deploy/ci_docker_setup.sh installs them)."""
    argv = tool.split()
    present = shutil.which(argv[0]) is not None and (
        subprocess.run([*argv, "version"], capture_output=True, check=False).returncode == 0
    )
    if present:
        return
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI must run the compose swarm with `{tool}`, which is not installed")
    pytest.skip(f"`{tool}` is not installed")


@pytest.mark.parametrize("tool", ["docker compose", "docker-compose"], ids=["v2", "v1.29"])
def test_compose_swarm_holds_the_circle_stops_a_killed_robot_and_leaves_nothing(
    engine: None, tool: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    compose_tool_or_skip(tool)
    monkeypatch.setenv("SWARM_COMPOSE", tool)
    project = f"swarmci{os.getpid()}{tool.count(' ')}"
    image = f"swarm-formation:{project}"
    t_start = time.monotonic()
    build_s = compose.build_image(image)
    unusable: list[str] = []
    try:
        for attempt in range(1, ATTEMPTS + 1):
            why = bring_up_record_kill_and_take_down(
                compose.Swarm(project, variables={"SWARM_IMAGE": image, "FORMATION": "circle"}),
                tmp_path / f"attempt{attempt}",
                build_s,
                t_start,
            )
            if why is None:
                return
            figures("not judged", {"attempt": attempt, "why": why})
            unusable.append(why)
    finally:
        subprocess.run(["docker", "rmi", image], check=False, capture_output=True)
        compose.prune_build_stage()
    raise AssertionError(
        f"none of {ATTEMPTS} swarms could be measured ({'; '.join(unusable)}): "
        "the machine is too busy"
    )


def bring_up_record_kill_and_take_down(
    swarm: Any, out: Path, build_s: float, t_start: float
) -> str | None:
    """One swarm's whole life, its checks asserted; or why its runs could not be judged."""
    try:
        why = bring_up_record_and_kill(swarm, out, build_s)
    finally:
        # Only this project's volumes: another stack on the same daemon is not a leftover.
        mounted = swarm.mounted_volumes()
        t_down = time.monotonic()
        swarm.down()
        down_s = time.monotonic() - t_down
        left = swarm.leftovers()
        existing = set(compose.run(["docker", "volume", "ls", "-q"]).split())
        left["volumes"] = sorted(set(left["volumes"]) | (mounted & existing))
        figures(
            "down", {"down_s": round(down_s, 1), "test_s": round(time.monotonic() - t_start, 1)}
        )
    assert left == {"containers": [], "networks": [], "volumes": []}, left
    return why


def bring_up_record_and_kill(swarm: Any, out: Path, build_s: float) -> str | None:
    """Up, 40 s on the circle, a kill on the moving circle; None when every check held, or why
    the recordings could not judge it. `swarm` is a deploy/compose.py Swarm (loaded by path)."""
    robots = compose.robot_names()
    t_up = time.monotonic()
    swarm.up()
    swarm.wait_healthy(["router", "world", "leader", *robots])
    up_s = time.monotonic() - t_up

    steady = out / "steady"
    swarm.record(STEADY_RECORD_S, steady)
    m = json.loads((steady / "metrics.json").read_text())
    health = swarm.health()
    figures(
        "steady",
        {
            "compose": " ".join(swarm.command),
            "build_s": round(build_s, 1),
            "up_s": round(up_s, 1),
            "steady_max_error_m": m["summary"]["steady_max_error_m"],
            "timing": timing(m),
            "health": health,
        },
    )
    assert m["robots"] == len(robots) and m["formation"] == "circle"
    assert all(health[s] == "healthy" for s in ["router", "world", "leader", *robots]), health
    if stalled := world_stall(m):
        return f"steady: {stalled}"
    assert m["summary"]["steady_max_error_m"] <= 0.02, (m["summary"], timing(m))
    assert m["summary"]["collisions"] == 0

    killed_robot = rearmost_uninformed(steady / "trace.csv", robots)
    swarm.set_formation(MOVING)
    killed = out / "kill"
    swarm.record(KILL_RECORD_S, killed, detach=True)
    recorder = swarm.containers()["recorder"]["Id"]
    # The recorder records from the moment its Zenoh link is up and it has heard every
    # member alive; the trace's own clock says afterwards where the kill fell.
    deadline = time.monotonic() + 60
    probe = ["docker", "exec", recorder, "python", compose.HEALTHCHECK, "connected", "7447"]
    while subprocess.run(probe, capture_output=True, check=False).returncode != 0:
        assert time.monotonic() < deadline, "the recorder never reached the router"
        time.sleep(0.5)
    time.sleep(KILL_AFTER_S)  # a margin only: where the kill fell is checked on the trace
    agent = swarm.containers()[killed_robot]["Id"]
    t_kill = time.time()
    subprocess.run(["docker", "kill", agent], check=True, capture_output=True)
    t_killed = time.time()
    subprocess.run(
        ["docker", "wait", recorder],
        check=True,
        capture_output=True,
        timeout=KILL_RECORD_S + 60,
    )
    compose.give_back(killed)
    after_kill = swarm.health()
    assert after_kill[killed_robot] == "exited", after_kill  # and not restarted
    assert all(after_kill[r] == "healthy" for r in robots if r != killed_robot), after_kill

    km = json.loads((killed / "metrics.json").read_text())
    if stalled := world_stall(km):
        return f"kill: {stalled}"
    t, col = read_trace(killed / "trace.csv")
    at = t_kill - km["started_at"]
    assert 2.0 <= at <= t[-1] - KEEP_FORMATION_AFTER_S - 2.0, f"kill at {at:.1f} s"
    v, w = col[f"{killed_robot}_applied_v"], col[f"{killed_robot}_applied_w"]
    before = (t > at - 1.0) & (t < at)
    assert np.abs(v[before]).min() > 0.02, "the robot was not moving when it was killed"
    moving = np.flatnonzero((np.abs(v) > 0) | (np.abs(w) > 0))
    assert moving[-1] + 1 < len(t), "the killed robot never stopped"
    stopped_at = t[moving[-1] + 1]
    # The agent's last command: where the commanded (v, w) last changed. The agent was
    # alive when it sent it, so the world's zero is at most this long after the death:
    # a bound that the time the `docker kill` call takes on a busy machine cannot move.
    cv, cw = col[f"{killed_robot}_v"], col[f"{killed_robot}_w"]
    changed = np.flatnonzero((np.diff(cv) != 0) | (np.diff(cw) != 0))
    last_command = t[changed[-1] + 1] - TRUTH_PERIOD_S
    assert last_command <= t_killed - km["started_at"], "it commanded after the kill"
    stop_bound = stopped_at - last_command
    rest = t >= stopped_at
    x, y = col[f"{killed_robot}_x"][rest], col[f"{killed_robot}_y"][rest]
    survivors = [r for r in robots if r != killed_robot]
    judged = t >= at + KEEP_FORMATION_AFTER_S
    survivors_max = max(float(col[f"{r}_error"][judged].max()) for r in survivors)
    figures(
        "kill",
        {
            "stop_after_last_command_s": round(stop_bound, 3),
            "stop_after_kill_call_s": round(stopped_at - at, 3),
            "docker_kill_call_s": round(t_killed - t_kill, 3),
            "survivors_max_error_m": round(survivors_max, 4),
            "kill_at_s": round(at, 2),
            "killed": killed_robot,
            "timing": timing(km),
        },
    )
    assert stop_bound <= STOP_WITHIN_S
    assert np.hypot(x - x[0], y - y[0]).max() < 1e-6  # at rest, not creeping
    # Each survivor's worst error and when, for the post-mortem of a failure.
    worst = {
        r: (
            round(float(col[f"{r}_error"][judged].max()), 3),
            round(float(t[judged][np.argmax(col[f"{r}_error"][judged])]), 2),
        )
        for r in survivors
    }
    assert survivors_max <= 0.05, (
        f"kill at {at:.2f} s; worst (m, s): {worst}; {timing(km)}; {killed}"
    )
    assert km["summary"]["collisions"] == 0
    return None
