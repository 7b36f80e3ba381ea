"""`swarm leader --describe` and `swarm formations`, through typer's test runner."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from typer.testing import CliRunner

from leader import cli

SWARM = """
name = "t"
[[robots]]
name = "tb3_1"
[[robots]]
name = "tb3_2"
[[robots]]
name = "tb3_3"
[[robots]]
name = "tb3_4"
[graph]
edges = [["tb3_1", "tb3_2"], ["tb3_2", "tb3_3"], ["tb3_3", "tb3_4"]]
informed = ["tb3_1"]
"""


def app() -> typer.Typer:
    a = typer.Typer()
    cli.register(a)
    return a


def test_describe_with_mode_override(tmp_path: Path) -> None:
    cfg = tmp_path / "swarm.toml"
    cfg.write_text(SWARM)
    runner = CliRunner()
    out = runner.invoke(
        app(), ["leader", "--config", str(cfg), "--formation", "f4", "--describe", "--mode", "step"]
    )
    assert out.exit_code == 0, out.output
    d = json.loads(out.stdout)
    assert d["formation"] == "f4-rotating-circle"
    assert d["mode"] == "step"
    assert d["duration_s"] == 70.0  # hold 5 + 20 steps of 3 s + hold 5
    assert d["gather"] == {"tolerance_m": 0.12, "hold_s": 1.0, "timeout_s": 60.0, "assign": True}
    assert d["graph"]["informed"] == ["tb3_1"]
    bad = runner.invoke(
        app(), ["leader", "--config", str(cfg), "--formation", "nope", "--describe"]
    )
    assert bad.exit_code == 2
    assert "unknown formation" in bad.output


def test_formations_lists_builtins_shipped_and_user_files(tmp_path: Path) -> None:
    mine = tmp_path / "mine.toml"
    mine.write_text('[template]\nshape = "circle"\n[[segment]]\ntype = "hold"\nduration_s = 4\n')
    out = CliRunner().invoke(app(), ["formations", "--json", str(mine)])
    assert out.exit_code == 0, out.output
    rows = {r["name"]: r for r in json.loads(out.stdout)}
    assert {"circle", "rotating-circle", "f1-circle", "f7-flower", str(mine)} <= set(rows)
    assert rows["f7-flower"]["retimed_from_s"] == 52.0
    assert rows["f7-flower"]["duration_s"] > 150
    assert rows[str(mine)]["duration_s"] == 4.0
    assert rows[str(mine)]["origin"] == "file"
    text = CliRunner().invoke(app(), ["formations"])
    assert "f7-flower  [shipped, continuous]" in text.stdout
    assert "retimed from 52.0 s" in text.stdout


def test_formations_reports_a_broken_file(tmp_path: Path) -> None:
    broken = tmp_path / "broken.toml"
    broken.write_text("[template]\n")
    out = CliRunner().invoke(app(), ["formations", str(broken)])
    assert out.exit_code == 1
    assert "ERROR" in out.stdout
