"""`swarm bench navigation` writes its report and figures for the scenarios it is given."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from sim import cli

# A 2 m floor with one box between start and goal: A* goes round it.
ASTAR = """
name = "nav-box"
description = "A small box in the way."
planner = "astar"
start = [-0.7, 0.0, 0.0]
goal = [0.7, 0.0, 90.0]

[arena]
x_min = -1.0
x_max = 1.0
y_min = -1.0
y_max = 1.0
polygons = [{ points = [[-0.15, -0.5], [0.15, -0.5], [0.15, 0.5], [-0.15, 0.5]] }]
"""

# The potential field's U trap, which it must report as stuck.
TRAP = """
name = "nav-trap"
description = "A U opening towards the robot, the goal behind it."
planner = "potential"
start = [-0.8, 0.0, 0.0]
goal = [0.8, 0.0, 0.0]
expect = "stuck"

[arena]
x_min = -1.0
x_max = 1.0
y_min = -1.0
y_max = 1.0
polygons = [
    { points = [[0.0, -0.5], [0.3, -0.5], [0.3, 0.5], [0.0, 0.5], [0.0, 0.35], [0.15, 0.35],
                [0.15, -0.35], [0.0, -0.35]] },
]
"""


def app() -> typer.Typer:
    a = typer.Typer()
    cli.register(a)
    return a


def test_the_command_writes_a_row_and_a_figure_per_scenario(tmp_path: Path) -> None:
    scenarios = tmp_path / "scenarios"
    scenarios.mkdir()
    (scenarios / "nav-box.toml").write_text(ASTAR)
    (scenarios / "nav-trap.toml").write_text(TRAP)
    out = tmp_path / "results"
    result = CliRunner().invoke(
        app(),
        ["bench", "navigation", "--scenarios", str(scenarios), "--out", str(out), "--repeats", "1"],
    )
    assert result.exit_code == 0, result.output
    text = (out / "navigation.md").read_text()
    rows = {
        line.split(" | ")[0].lstrip("| "): line for line in text.splitlines() if "| nav-" in line
    }
    assert set(rows) == {"nav-box", "nav-trap"}
    box = rows["nav-box"].split(" | ")
    assert box[2] == "planned"
    ratio = float(box[4])  # against the visibility-graph shortest
    assert 1.0 - 2e-3 <= ratio <= 1.05
    assert float(box[5]) >= 0.155 - 1e-9  # the inflation radius kept
    assert int(box[-1].rstrip(" |")) == 0  # no contact on the drive
    assert float(box[-3]) <= 0.02  # within 2 cm of the goal
    assert rows["nav-trap"].split(" | ")[2] == "stuck"
    assert "stuck at (" in text and "all met." in text
    for name in ("nav-box", "nav-trap"):
        assert (out / "navigation" / f"{name}.png").stat().st_size > 1000
        assert f"](navigation/{name}.png)" in text


def test_an_unknown_scenario_is_refused_by_name(tmp_path: Path) -> None:
    (tmp_path / "nav-box.toml").write_text(ASTAR)
    result = CliRunner().invoke(
        app(),
        [
            "bench",
            "navigation",
            "--scenarios",
            str(tmp_path),
            "--out",
            str(tmp_path),
            "--only",
            "x",
        ],
    )
    assert result.exit_code == 2
    assert "no scenario x" in result.output and "nav-box" in result.output


def test_a_missed_expectation_fails_the_command(tmp_path: Path) -> None:
    (tmp_path / "nav-trap.toml").write_text(TRAP.replace('expect = "stuck"', 'expect = "arrive"'))
    result = CliRunner().invoke(
        app(), ["bench", "navigation", "--scenarios", str(tmp_path), "--out", str(tmp_path)]
    )
    assert result.exit_code == 1
    assert "nav-trap: the potential field stuck, expected arrived" in result.output


def fake_run(folder: Path, full_error: float, collisions: int = 0) -> None:
    """A run folder as `swarm sim` leaves it: two robots whose targets close in from t 4 s
    to 6 s (scale 0.6) and open out again, with `full_error` at full size, 5 cm shrunk."""
    folder.mkdir(parents=True)
    summary = {
        "collisions": collisions,
        "obstacle_collisions": 0,
        "min_obstacle_clearance_m": 0.0 if collisions else 0.05,
        "min_separation_m": 0.6,
    }
    (folder / "metrics.json").write_text(json.dumps({"steady_after_s": 1.0, "summary": summary}))
    lines = ["t,a_target_x,a_target_y,a_error,b_target_x,b_target_y,b_error"]
    for k in range(101):
        t = k * 0.1
        half = 0.3 if 4.0 <= t <= 6.0 else 0.5
        e = 0.05 if 4.0 <= t <= 6.0 else full_error
        lines.append(f"{t:.1f},{t * 0.1:.3f},{half},{e},{t * 0.1:.3f},{-half},{e / 2}")
    (folder / "trace.csv").write_text("\n".join(lines) + "\n")


def test_formation_runs_are_read_back_into_their_table(tmp_path: Path) -> None:
    scenarios = tmp_path / "scenarios"
    scenarios.mkdir()
    for name in ("nav-door-a", "nav-door-b"):
        (scenarios / f"{name}.toml").write_text(
            f'name = "{name}"\ndescription = "A door."\n'
            'formation = "f.toml"\nconfig = "swarm.toml"\n'
        )
    out = tmp_path / "results"
    fake_run(out / "navigation-runs" / "nav-door-a", full_error=0.004)
    fake_run(out / "navigation-runs" / "nav-door-b", full_error=0.04, collisions=2)
    argv = ["bench", "navigation", "--scenarios", str(scenarios), "--out", str(out), "--reuse"]
    result = CliRunner().invoke(app(), argv)
    assert result.exit_code == 1, result.output  # nav-door-b misses the acceptance
    text = (out / "navigation.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| nav-door-a |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "2"  # robots
    assert float(cells[2]) == pytest.approx(0.6)  # the smallest scale, from the targets
    assert float(cells[7]) == pytest.approx(0.004)  # error at full size
    assert float(cells[8]) == pytest.approx(0.05)  # error while shrunk
    row_b = next(line for line in text.splitlines() if line.startswith("| nav-door-b |"))
    assert [c.strip() for c in row_b.strip("|").split("|")][5] == "0.000"  # touching, not n/a
    assert "nav-door-b: 2 robot and 0 obstacle collisions" in text
    assert "nav-door-b: error at full size 0.040 m" in text
    assert "nav-door-a:" not in text.split("Acceptance (issue 13; no collision")[1]
