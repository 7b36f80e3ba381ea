"""Runs `swarm sim` as a user would, for the integration tests."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

# The simulated world is one process that must keep real time for a run to measure the
# controller: when it stalls longer than this (half the agents' 0.5 s pose timeout), the
# agents coast on stale poses or stop while the reference runs on, and the run's figures
# measure how busy the machine was. Such a run is repeated, up to ATTEMPTS in all, and if
# the world never kept time the test fails saying so, rather than on an accuracy figure.
# The same goes for a run `swarm sim` refused because its trace missed too much of it, and
# for a run in which the premise a test states (the robot was moving when its agent froze)
# did not hold. A repeat writes over the same run folder.
WORLD_STALL_LIMIT_S = 0.25
ATTEMPTS = 3

# Why a finished run cannot test what the caller wants (None: it can), from its metrics
# and its run folder.
Premise = Callable[[dict[str, Any], Path], str | None]


def run_sim(
    out: Path, *args: str, timeout: float = 240, premise: Premise | None = None
) -> dict[str, Any]:
    from sim.report import coverage_problem

    written = out / "metrics.json"
    unusable = []
    for _ in range(ATTEMPTS):
        written.unlink(missing_ok=True)
        res = subprocess.run(
            [sys.executable, "-m", "swarm", "sim", "--out", str(out), "--no-live", *args],
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
        metrics: dict[str, Any] = json.loads(written.read_text()) if written.exists() else {}
        if res.returncode != 0:
            problem = coverage_problem(metrics) if metrics else None
            assert problem is not None, res.stderr[-3000:]
            unusable.append(problem)
            continue
        why = world_stall(metrics) or (premise(metrics, out) if premise is not None else None)
        if why is None:
            return metrics
        unusable.append(why)
    raise AssertionError(
        f"none of {ATTEMPTS} runs could measure the controller ({'; '.join(unusable)}): "
        "the machine is too busy"
    )


def world_stall(metrics: dict[str, Any]) -> str | None:
    """How long the world of a run stalled, when that was too long to judge the controller."""
    gap = metrics["summary"]["world_max_gap_s"]
    if gap is not None and gap > WORLD_STALL_LIMIT_S:
        return f"the world waited {gap:.2f} s between ground-truth samples"
    return None


LATE_TICKS_LIMIT = 0.02


def kept_rate(metrics: dict[str, Any], out: Path) -> str | None:
    """A premise for an accuracy figure: the agents kept their control rate. Late ticks make
    the robots lag a moving reference; a quiet run of the rotating circle has none."""
    loop = metrics["loop"]
    if loop["deadline_misses"] > LATE_TICKS_LIMIT * loop["ticks"]:
        return f"{loop['deadline_misses']} of {loop['ticks']} agent ticks came late"
    return None


def read_trace(path: Path) -> tuple[Any, dict[str, Any]]:
    """trace.csv as its time column and every column by name (numpy arrays)."""
    import numpy as np

    with path.open() as f:
        rows = list(csv.reader(f))
    data = np.array(rows[1:], dtype=float)
    return data[:, 0], {h: data[:, i] for i, h in enumerate(rows[0])}


def timing(m: dict[str, Any]) -> str:
    """How well the run kept time, to put in an accuracy assert's message."""
    loop = m.get("loop", {})
    return (
        f"world_max_gap_s={m['summary'].get('world_max_gap_s')}, agent ticks "
        f"{loop.get('ticks')}, deadline misses {loop.get('deadline_misses')}, "
        f"period p99 {loop.get('period_p99_ms')} ms"
    )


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


def config_without_safety(tmp_path: Path, robots: int = 4) -> Path:
    """A default swarm file with the safety filter off, for tests that isolate another path."""
    import tomli_w

    from swarm.config import default_config

    cfg = default_config(robots)
    cfg["safety"] = {"enabled": False}
    path = tmp_path / "swarm.toml"
    path.write_text(tomli_w.dumps(cfg))
    return path
