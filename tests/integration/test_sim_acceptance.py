"""`swarm sim` end to end: the run-folder contract and the foundation's accuracy figures."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def run_sim(out: Path, *args: str, timeout: float = 240) -> dict[str, Any]:
    res = subprocess.run(
        [sys.executable, "-m", "swarm", "sim", "--out", str(out), "--no-live", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    metrics: dict[str, Any] = json.loads((out / "metrics.json").read_text())
    return metrics


def assert_contract(m: dict[str, Any], out: Path, robots: int) -> None:
    assert m["schema"] == 1 and m["robots"] == robots
    for key in ("formation", "duration_s", "control_rate_hz", "per_robot", "summary", "loop"):
        assert key in m
    for p in m["per_robot"].values():
        assert set(p) >= {
            "rms_error_m",
            "max_error_m",
            "final_error_m",
            "settle_time_s",
            "steady_max_error_m",
        }
    assert set(m["summary"]) >= {
        "rms_error_m",
        "steady_max_error_m",
        "settle_time_s",
        "min_separation_m",
        "collisions",
    }
    assert set(m["loop"]) >= {
        "ticks",
        "period_p50_ms",
        "period_p99_ms",
        "tick_compute_p99_ms",
        "deadline_misses",
    }
    with (out / "trace.csv").open() as f:
        header = next(csv.reader(f))
    assert header[0] == "t" and "tb3_1_error" in header and "tb3_1_target_x" in header
    assert (out / "paths.png").stat().st_size > 10_000
    assert (out / "errors.png").stat().st_size > 10_000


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
