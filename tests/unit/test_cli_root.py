"""The `swarm` root: it loads only the component whose command is run, and a component that
fails to load is an error that names it.

What a command imports is read from `sys.modules` of a fresh interpreter that ran the CLI
with the given arguments (in-process, every test's imports would already be there).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import Any

import pytest
import typer

from swarm import cli

GROUP = "swarm.cli"
COMPONENTS = ("agent", "leader", "sim", "mocap_bridge", "tb3_driver", "doctor")

# Runs the CLI with argv[2:], then writes its exit code and every loaded module to argv[1].
# With BROKEN set, the group also holds an entry point whose module does not exist.
SCRIPT = """
import json, os, sys
from importlib.metadata import EntryPoint, entry_points
import swarm.cli as cli

if os.environ.get("BROKEN"):
    cli.entry_points = lambda group: [
        EntryPoint("warp", "no_such_module_here.cli:register", group),
        *entry_points(group=group),
    ]
try:
    cli.main(sys.argv[2:])
    code = 0
except SystemExit as exc:
    code = exc.code
with open(sys.argv[1], "w") as f:
    json.dump({"code": code, "modules": sorted(sys.modules)}, f)
"""


def run_cli(tmp_path: Path, *argv: str, broken: bool = False) -> dict[str, Any]:
    out = tmp_path / "modules.json"
    env = {"BROKEN": "1"} if broken else {}
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(out), *argv],
        capture_output=True,
        text=True,
        timeout=120,
        env={**{k: v for k, v in os.environ.items() if k != "BROKEN"}, **env},
    )
    result: dict[str, Any] = json.loads(out.read_text())
    result["stdout"], result["stderr"] = done.stdout, done.stderr
    return result


def loaded(modules: list[str], packages: tuple[str, ...]) -> list[str]:
    return sorted({m.split(".")[0] for m in modules} & set(packages))


def test_agent_help_loads_no_other_component(tmp_path: Path) -> None:
    res = run_cli(tmp_path, "agent", "--help")
    assert res["code"] == 0, res["stderr"]
    assert "--robot" in res["stdout"]  # the agent's own command answered
    assert "agent.cli" in res["modules"]
    assert loaded(res["modules"], ("leader", "sim", "mocap_bridge", "doctor")) == []
    assert loaded(res["modules"], ("scipy", "matplotlib")) == []


def test_a_kernel_command_loads_no_component(tmp_path: Path) -> None:
    res = run_cli(tmp_path, "check-config", "--help")
    assert res["code"] == 0, res["stderr"]
    assert loaded(res["modules"], COMPONENTS) == []


def test_help_loads_every_component_and_lists_every_command(tmp_path: Path) -> None:
    """The counterpart of the tests above: the same probe does see components load."""
    res = run_cli(tmp_path, "--help")
    assert res["code"] == 0, res["stderr"]
    assert loaded(res["modules"], COMPONENTS) == sorted(COMPONENTS)
    for command in (*(ep.name for ep in entry_points(group=GROUP)), "check-config", "router"):
        assert f" {command} " in res["stdout"], command


def test_a_component_that_fails_to_load_is_an_error_that_names_it(tmp_path: Path) -> None:
    for argv in (("warp", "--help"), ("--help",)):
        res = run_cli(tmp_path, *argv, broken=True)
        assert res["code"] == 1, (argv, res["stderr"])
        assert "'warp' (no_such_module_here.cli:register)" in res["stderr"]
        assert "ModuleNotFoundError" in res["stderr"]
    # Another command does not load it, so it still runs.
    res = run_cli(tmp_path, "agent", "--help", broken=True)
    assert res["code"] == 0, res["stderr"]


def test_each_entry_point_adds_the_command_it_is_named_after() -> None:
    """The key is the command: a module's commands each have their own entry point."""
    by_value: dict[str, set[str]] = {}
    for ep in entry_points(group=GROUP):
        by_value.setdefault(ep.value, set()).add(ep.name)
    for value, names in by_value.items():
        app = typer.Typer()
        EntryPoint("x", value, GROUP).load()(app)
        added = {c.name for c in app.registered_commands} | {g.name for g in app.registered_groups}
        assert added == names, f"{value} adds {sorted(added)}, listed as {sorted(names)}"


# --- the selection, with made-up entry points ---------------------------------------------

EPS = [
    EntryPoint("world", "sim.cli:register", GROUP),
    EntryPoint("sim", "sim.cli:register", GROUP),
    EntryPoint("agent", "agent.cli:register", GROUP),
    EntryPoint("lab-agent", "lab.cli:register", GROUP),
]


@pytest.mark.parametrize(
    ("argv", "command"),
    [
        (["agent", "--config", "f.toml"], "agent"),
        (["--help"], None),
        ([], None),
        (["--install-completion"], None),
        (["mocap", "decode", "--pcap", "x"], "mocap"),
    ],
)
def test_the_command_is_the_first_word_that_is_not_an_option(
    argv: list[str], command: str | None
) -> None:
    assert cli.command_of(argv) == command


def test_only_the_named_component_is_chosen_each_once() -> None:
    assert [ep.name for ep in cli.select_components(EPS, "agent")] == ["agent"]
    assert [ep.value for ep in cli.select_components(EPS, "world")] == ["sim.cli:register"]
    everything = cli.select_components(EPS, None)
    assert sorted(ep.value for ep in everything) == [
        "agent.cli:register",
        "lab.cli:register",
        "sim.cli:register",
    ]
    assert cli.select_components(EPS, "no-such-command") == everything
    assert cli.select_components(EPS, "check-config") == []
    assert cli.select_components(EPS, "router") == []


def register_that_raises(app: typer.Typer) -> None:
    raise ValueError("option --robot declared twice")


def test_a_register_that_raises_is_named_too() -> None:
    ep = EntryPoint("lab-agent", f"{__name__}:register_that_raises", GROUP)
    with pytest.raises(cli.ComponentLoadError, match=r"'lab-agent' \(.*register_that_raises\)"):
        cli.mount_components(typer.Typer(), [ep])
