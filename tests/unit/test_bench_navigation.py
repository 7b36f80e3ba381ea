"""`swarm bench navigation` writes its report and figures for the scenarios it is given."""

from __future__ import annotations

from pathlib import Path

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
