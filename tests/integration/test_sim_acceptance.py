"""`swarm sim` end to end: the run-folder contract and the foundation's accuracy figures."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from simrun import (
    ATTEMPTS,
    assert_contract,
    config_without_safety,
    kept_rate,
    run_sim,
    timing,
)

# run_sim repeats a run whose world lost real time (up to ATTEMPTS x its 240 s limit).
pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(ATTEMPTS * 240 + 60)]


@pytest.fixture(scope="module")
def direct_circle(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("direct")
    return out, run_sim(out, "--robots", "4", "--formation", "circle", "--duration", "40")


def test_static_circle_settles(direct_circle: tuple[Path, dict[str, Any]]) -> None:
    out, m = direct_circle
    assert_contract(m, out, 4)
    assert all(p["settle_time_s"] is not None for p in m["per_robot"].values())
    assert m["summary"]["steady_max_error_m"] <= 0.02, timing(m)
    # The loop is reported; how well it keeps 50 Hz is a figure of the machine's load (the
    # sim's summary and the benches show it), not a verdict.
    assert m["loop"]["ticks"] > 0
    assert 0 <= m["loop"]["deadline_misses"] <= m["loop"]["ticks"]


def test_natnet_poses_reach_the_accuracy_of_direct_poses(
    direct_circle: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    # Same starts and noise seed; the poses go world -> NatNet 3.0 over UDP -> swarm mocap
    # -> Zenoh. "Within 10 %", plus the scatter of one run's figure: a static formation's
    # steady max is where the robots' holds stopped under 2 mm pose noise, and two runs of
    # the same path and seed differ by up to about 1.5 mm, so 2 mm is allowed on top. The
    # 10 % claim itself is made on the mean over seeds by bench/bench_natnet_accuracy.py.
    _, direct = direct_circle
    m = run_sim(
        tmp_path, "--robots", "4", "--formation", "circle", "--duration", "40", "--mocap", "natnet"
    )
    assert m["mocap"] == "natnet"
    assert all(p["settle_time_s"] is not None for p in m["per_robot"].values())
    ours, ref = m["summary"]["steady_max_error_m"], direct["summary"]["steady_max_error_m"]
    assert ours <= 1.1 * ref + 0.002, f"{timing(m)}; direct run: {timing(direct)}"


def test_serial_emulated_opencrs_meet_the_foundation_accuracy(tmp_path: Path) -> None:
    # agent -> serial driver (dynamixel-sdk) -> pty -> emulated OpenCR firmware -> world.
    # The safety filter is off: this measures the driver path against the foundation's
    # figures; with it on, a gathering knot from random starts (open in the formations and
    # faults issues) can strand robots, worse here as the OpenCR rounds commands to 0.01.
    config = config_without_safety(tmp_path)
    out = tmp_path / "run"
    m = run_sim(
        out,
        "--config",
        str(config),
        "--formation",
        "circle",
        "--duration",
        "40",
        "--driver",
        "serial-emulated",
    )
    assert m["driver"] == "serial-emulated"
    assert all(p["settle_time_s"] is not None for p in m["per_robot"].values())
    assert m["summary"]["steady_max_error_m"] <= 0.02, timing(m)


def test_rotating_circle_tracks_within_3cm(tmp_path: Path) -> None:
    m = run_sim(tmp_path, "--formation", "rotating-circle", "--duration", "60", premise=kept_rate)
    assert m["summary"]["steady_max_error_m"] <= 0.03, timing(m)


def test_ctrl_c_stops_everything_and_leaves_no_process(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarm",
            "sim",
            "--out",
            str(tmp_path),
            "--duration",
            "120",
            "--robots",
            "3",
            "--no-live",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 90
    while _members_alive(tmp_path) < 5:  # world, leader and 3 agents name the run folder
        assert time.monotonic() < deadline, "children never all started"
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    deadline = time.monotonic() + 10
    while _members_alive(tmp_path) > 0:
        assert time.monotonic() < deadline, "orphan processes left behind"
        time.sleep(0.1)


def _members_alive(out: Path) -> int:
    """Processes of `swarm sim`'s children (world, leader, agents) that name this run folder."""
    count = 0
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if str(out) in cmdline and "-m swarm " in cmdline and " sim " not in cmdline:
            count += 1
    return count
