"""Fault injection through `swarm sim`: lost agents and leaders, hostile payloads."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from simrun import ATTEMPTS, read_trace, run_sim

# run_sim repeats a run whose world lost real time (up to ATTEMPTS x its 240 s limit).
pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(ATTEMPTS * 240 + 60)]


def test_killing_the_informed_agent_fails_over_and_the_ring_goes_round_its_body(
    tmp_path: Path,
) -> None:
    # tb3_1 is f4's only informed robot; its neighbours take over. Its body stays on the
    # turning circle: the leader widens the ring round it (leader/avoid.py) and the safety
    # filter is on, so the survivors neither queue behind it nor touch it.
    out = tmp_path / "run"
    m = run_sim(out, "--formation", "f4", "--duration", "50", "--kill", "tb3_1@28", "--seed", "5")
    assert m["gather"]["started_at_s"] < 20.0  # turning well before the kill
    faults = m["faults"]
    assert faults["events"][0]["target"] == "tb3_1"
    assert faults["survivors"] == ["tb3_2", "tb3_3", "tb3_4"]
    assert faults["survivors_max_error_5s_after_m"] <= 0.05
    assert faults["recovery_time_s"] is not None and faults["recovery_time_s"] <= 5.0
    assert m["summary"]["collisions"] == 0
    t, col = read_trace(out / "trace.csv")
    after = t > faults["events"][0]["t"] + 1.0
    body = np.array([col["tb3_1_x"][after][-1], col["tb3_1_y"][after][-1]])
    centre = np.array([0.0, -0.5])  # f4 turns about (0, -0.5)
    body_angle = math.atan2(body[1] - centre[1], body[0] - centre[0])
    passed = []
    for r in ("tb3_2", "tb3_3", "tb3_4"):
        x, y = col[f"{r}_x"][after], col[f"{r}_y"][after]
        gap = np.hypot(x - body[0], y - body[1])
        assert gap.min() >= 0.22, f"{r} came within {gap.min():.3f} m of the dead robot"
        off = np.angle(np.exp(1j * (np.arctan2(y - centre[1], x - centre[0]) - body_angle)))
        passed.append(float(np.abs(off).min()))
    assert min(passed) < 0.1, "no survivor went past the body: the test did not test it"


def test_killing_the_leader_holds_the_shape_and_stops_smoothly(tmp_path: Path) -> None:
    m = run_sim(
        tmp_path, "--formation", "rotating-circle", "--duration", "25", "--kill", "leader@12"
    )
    t_kill = m["faults"]["events"][0]["t"]
    t, c = read_trace(tmp_path / "trace.csv")
    robots = [f"tb3_{i}" for i in range(1, 5)]
    speeds = np.abs(np.stack([c[f"{r}_applied_v"] for r in robots], axis=1)).max(axis=1)
    # Moving before the kill; at rest within extrapolation (0.5 s) + slow-down (2 s) + 1 s.
    assert speeds[(t > t_kill - 2) & (t < t_kill)].min() > 0.05
    assert speeds[t > t_kill + 3.5].max() < 1e-3
    # No jerk: the commanded speed never drops faster than the agents' accel limit allows.
    # (Over 0.1 s windows: the trace samples the 50 Hz commands at 100 Hz.)
    grid = np.arange(t_kill, t[-1], 0.1)
    v = np.stack([np.interp(grid, t, c[f"{r}_v"]) for r in robots], axis=1)
    assert np.abs(np.diff(v, axis=0)).max() <= 1.0 * 0.1 + 0.02
    final = np.array([[c[f"{r}_x"][-1], c[f"{r}_y"][-1]] for r in robots])
    side, diagonal = 0.5 * math.sqrt(2), 1.0
    for i, j in itertools.combinations(range(4), 2):
        expected = diagonal if abs(i - j) == 2 else side
        assert np.linalg.norm(final[i] - final[j]) == pytest.approx(expected, abs=0.02)


def test_eight_robots_cross_without_collision(tmp_path: Path) -> None:
    # Every robot heads for the antipode of a 1 m circle: all paths meet at the centre.
    scenario = Path(__file__).resolve().parents[2] / "bench" / "scenarios" / "crossing8.toml"
    # In the in-process engine: the same agents, world and leader on a simulated clock. This
    # measures the crowd behaviour of the safety filter; eight agent processes and a world
    # on two loaded cores measure the CPU budget instead (bench/results/scale.md).
    m = run_sim(
        tmp_path / "run",
        "--engine",
        "inproc",
        "--robots",
        "8",
        "--formation",
        str(scenario),
        "--duration",
        "70",
    )
    assert m["summary"]["min_separation_m"] >= 0.2
    assert m["summary"]["collisions"] == 0
    # Every robot gets through the knot at the centre and reaches its antipode.
    assert all(p["final_error_m"] <= 0.05 for p in m["per_robot"].values()), m["per_robot"]
