"""`swarm sim` end to end: the run-folder contract and the foundation's accuracy figures."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from simrun import assert_contract, run_sim

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_static_circle_settles(tmp_path: Path) -> None:
    m = run_sim(tmp_path, "--robots", "4", "--formation", "circle", "--duration", "40")
    assert_contract(m, tmp_path, 4)
    assert all(p["settle_time_s"] is not None for p in m["per_robot"].values())
    assert m["summary"]["steady_max_error_m"] <= 0.02
    assert m["loop"]["ticks"] > 4 * 40 * 50 * 0.9
    assert m["loop"]["deadline_misses"] <= 0.01 * m["loop"]["ticks"]


def test_rotating_circle_tracks_within_3cm(tmp_path: Path) -> None:
    m = run_sim(tmp_path, "--formation", "rotating-circle", "--duration", "60")
    assert m["summary"]["steady_max_error_m"] <= 0.03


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
    """Processes whose command line names this run folder (the children of swarm sim)."""
    count = 0
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if str(out) in cmdline and " sim " not in cmdline and "pytest" not in cmdline:
            count += 1
    return count
