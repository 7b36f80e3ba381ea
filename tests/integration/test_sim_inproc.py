"""`swarm sim --engine inproc`: the same components in one process on a simulated clock.

Nothing here depends on the machine's speed: the clock is simulated, so a loaded CI machine
only makes the runs take longer, never changes their figures.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import pytest
from simrun import assert_contract

from sim.metrics import WALL_CLOCK_FIELDS, deterministic_part

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]
SIM = [sys.executable, "-m", "swarm", "sim", "--engine", "inproc"]


def inproc(out: Path, *args: str, hash_seed: str = "0") -> dict[str, Any]:
    res = subprocess.run(
        [*SIM, "--out", str(out), "--no-live", *args],
        capture_output=True,
        text=True,
        timeout=540,
        check=False,
        # Each run its own string hashing: the result must not depend on a set's order.
        env={**os.environ, "PYTHONHASHSEED": hash_seed},
    )
    assert res.returncode == 0, res.stderr[-3000:]
    metrics: dict[str, Any] = json.loads((out / "metrics.json").read_text())
    return metrics


@pytest.fixture(scope="module")
def circle(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("inproc")
    args = ("--robots", "4", "--formation", "circle", "--duration", "12", "--steady-after", "8")
    return out, inproc(out, *args)


def test_a_circle_settles_as_in_the_process_engine(circle: tuple[Path, dict[str, Any]]) -> None:
    out, m = circle
    assert_contract(m, out, 4)
    # The process engine's bound for the static circle (test_sim_acceptance).
    assert m["summary"]["steady_max_error_m"] <= 0.02
    assert m["summary"]["collisions"] == 0
    assert all(p["settle_time_s"] is not None for p in m["per_robot"].values())
    assert m["engine"] == "inproc"
    assert m["sim_time_s"] == pytest.approx(12.0, abs=0.05)
    assert m["trace_coverage"] == 1.0
    assert m["wall_s"] > 0
    assert set(m["processes"]) == {"sim"}
    assert m["processes"]["sim"]["cpu_s"] > 0 and m["processes"]["sim"]["rss_mb"] > 0
    # Every agent ticked at its rate on the simulated clock, without a miss.
    assert m["loop"]["deadline_misses"] == 0
    assert m["loop"]["ticks"] >= 4 * 50 * 11


def test_the_same_seed_gives_the_same_metrics(
    circle: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    first_out, first = circle
    again = inproc(
        tmp_path,
        *("--robots", "4", "--formation", "circle", "--duration", "12", "--steady-after", "8"),
        hash_seed="12345",
    )
    assert set(WALL_CLOCK_FIELDS) <= set(again)
    assert json.dumps(deterministic_part(again)) == json.dumps(deterministic_part(first))
    assert (tmp_path / "trace.csv").read_bytes() == (first_out / "trace.csv").read_bytes()


def test_another_seed_gives_another_run(
    circle: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    _, first = circle
    other = inproc(tmp_path, "--robots", "4", "--duration", "3", "--seed", "7")
    assert other["per_robot"] != first["per_robot"]


# Issue 11, formations that scale: a 16-robot ring from random starts on a graph that stays
# sparse (each robot's 3 nearest in the template), its slots assigned from where the robots
# stand since the file gives no [gather].
RING16 = """
name = "ring16-knn"
[template]
shape = "circle"
radius = 1.0        # neighbours 0.39 m apart: two Burgers need 0.25 m
[[segment]]
type = "hold"
duration_s = 60.0
[graph]
kind = "k_nearest"
k = 3
informed = [1]
"""


def test_a_ring_of_16_on_its_nearest_neighbours_settles_from_random_starts(
    tmp_path: Path,
) -> None:
    formation = tmp_path / "ring16.toml"
    formation.write_text(RING16)
    out = tmp_path / "run"
    m = inproc(out, "--robots", "16", "--formation", str(formation))
    assert_contract(m, out, 16)
    assert m["gather"]["rule"]["assign"] is True
    unsettled = [r for r, p in m["per_robot"].items() if p["settle_time_s"] is None]
    assert unsettled == [], m["per_robot"]
    assert m["summary"]["collisions"] == 0
    assert m["summary"]["final_error_max_m"] <= 0.02
    # The run's graph is the generated one, as explicit edges: degree 3 to 4 on the ring.
    graph = tomllib.loads((out / "swarm.toml").read_text())["graph"]
    names = [f"tb3_{i}" for i in range(1, 17)]
    degree = {r: sum(r in e for e in graph["edges"]) for r in names}
    assert set(degree.values()) <= {3, 4} and graph["informed"] == ["tb3_1"]


def test_a_ring_of_16_gathers_then_turns_a_lap_within_3cm(tmp_path: Path) -> None:
    # Issue 11's rotating ring: 16 robots from random starts gather, then the ring turns one
    # lap about its centre and stops. Each robot follows the one ahead of it, 0.47 m away,
    # which the safety filter's share alone would not let it do at the ring's speed.
    scenario = Path(__file__).resolve().parents[2] / "bench" / "scenarios" / "rotating-ring16.toml"
    out = tmp_path / "run"
    m = inproc(out, "--robots", "16", "--formation", str(scenario), "--duration", "85")
    assert_contract(m, out, 16)
    assert m["summary"]["steady_max_error_m"] <= 0.03, m["summary"]
    assert m["summary"]["collisions"] == 0
    assert m["summary"]["min_separation_m"] >= 0.2
    assert m["summary"]["final_error_max_m"] <= 0.01


def test_the_built_in_rotating_circle_of_16_widens_gathers_and_turns_within_3cm(
    tmp_path: Path,
) -> None:
    # At the standing spacing its robots ended 2 m off their slots: the ring is now wide
    # enough for each robot to follow the one ahead at the ring's (capped) speed.
    out = tmp_path / "run"
    m = inproc(out, "--robots", "16", "--formation", "rotating-circle", "--duration", "45")
    assert_contract(m, out, 16)
    assert any("turning at" in n for n in m["notes"]), m["notes"]
    assert m["gather"]["started_at_s"] is not None and not m["gather"]["timed_out"]
    assert m["steady_after_s"] <= 30.0  # so that the steady window has the turn in it
    assert m["summary"]["steady_max_error_m"] <= 0.03, m["summary"]
    assert m["summary"]["collisions"] == 0
    assert m["summary"]["min_separation_m"] >= 0.2


def test_process_only_options_are_refused(tmp_path: Path) -> None:
    res = subprocess.run(
        [*SIM, "--out", str(tmp_path), "--no-live", "--kill", "tb3_1@2"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode == 1
    assert "--kill acts on processes: it needs --engine process" in res.stderr
