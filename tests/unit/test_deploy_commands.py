"""Every command the deploy recipes run is a real `swarm` command whose options parse.

Each compose service's command and each systemd unit's ExecStart is taken from the file,
its variables replaced by their defaults, its in-container or on-robot paths mapped to
copies in a temporary folder, and run in-process through the same entry points as the
`swarm` script, with `--check` (or `--describe` for the leader) so that it validates
everything and exits without opening a Zenoh session.
"""

from __future__ import annotations

import configparser
import re
import shlex
import shutil
from importlib.metadata import entry_points
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from swarm import cli as root
from swarm.bus import BusProfile

yaml = pytest.importorskip("yaml")

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
SYSTEMD = DEPLOY / "systemd"


def swarm_app() -> typer.Typer:
    """The `swarm` command as installed: the kernel's commands plus every component's."""
    app = typer.Typer()
    app.command("check-config")(root.check_config)
    app.command("router")(root.router)
    root.mount_components(app, root.select_components(entry_points(group="swarm.cli"), None))
    return app


def command_names(app: typer.Typer) -> set[str]:
    names = {c.name for c in app.registered_commands if c.name}
    names |= {g.name for g in app.registered_groups if g.name}
    return names


def interpolate(text: str, env: dict[str, str]) -> str:
    def sub(m: re.Match[str]) -> str:
        return env.get(m.group(1), m.group(2) or "")

    return re.sub(r"\$\{(\w+)(?::-([^}]*))?\}", sub, text)


@pytest.fixture
def mapped(tmp_path: Path) -> dict[str, str]:
    """In-container and on-robot paths -> copies under tmp_path."""
    sim = tmp_path / "sim"
    shutil.copytree(DEPLOY / "compose", sim)
    zenoh = tmp_path / "zenoh"
    shutil.copytree(DEPLOY / "zenoh", zenoh, ignore=shutil.ignore_patterns("*.py", "*.sh"))
    (tmp_path / "runs").mkdir()
    shutil.copy(sim / "swarm.toml", tmp_path / "swarm.toml")
    return {
        "/etc/swarm/sim": str(sim),
        "/etc/swarm/zenoh": str(zenoh),
        "/etc/swarm/swarm.toml": str(tmp_path / "swarm.toml"),
        "/runs": str(tmp_path / "runs"),
    }


def remap(args: list[str], paths: dict[str, str]) -> list[str]:
    out = []
    for a in args:
        for src in sorted(paths, key=len, reverse=True):
            if a == src or a.startswith(src + "/"):
                a = paths[src] + a[len(src) :]
                break
        out.append(a)
    return out


def validate(app: typer.Typer, args: list[str]) -> str:
    # `swarm leader --describe` stops before it reads --bus: check that one here.
    if "--bus" in args:
        BusProfile.parse(args[args.index("--bus") + 1])
    flag = "--describe" if args[0] == "leader" else "--check"
    result = CliRunner().invoke(app, [*args, flag])
    assert result.exit_code == 0, f"swarm {shlex.join(args)} {flag}:\n{result.output}"
    return result.output


def compose_services() -> dict[str, list[str]]:
    doc = yaml.safe_load((DEPLOY / "docker-compose.yml").read_text())
    return {name: svc["command"] for name, svc in doc["services"].items()}


@pytest.mark.parametrize("service", sorted(compose_services()))
def test_compose_service_command_validates(service: str, mapped: dict[str, str]) -> None:
    app = swarm_app()
    raw = compose_services()[service]
    assert raw[0] in command_names(app), f"{service}: `swarm {raw[0]}` is not a swarm command"
    args = remap([interpolate(a, {}) for a in raw], mapped)
    validate(app, args)


def test_world_validates_with_natnet_poses(mapped: dict[str, str]) -> None:
    """MOCAP=natnet (with the mocap profile): the world must accept --mocap natnet."""
    raw = compose_services()["world"]
    args = remap([interpolate(a, {"MOCAP": "natnet"}) for a in raw], mapped)
    app = swarm_app()
    assert "natnet" in args, "MOCAP=natnet did not reach the world's command"
    result = CliRunner().invoke(app, [*args, "--check"])
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize("formation", ["circle", "f2", "f4"])
def test_leader_takes_the_formation_variable(formation: str, mapped: dict[str, str]) -> None:
    raw = compose_services()["leader"]
    args = remap([interpolate(a, {"FORMATION": formation}) for a in raw], mapped)
    out = validate(swarm_app(), args)
    assert formation.split("-")[0] in out


def test_a_wrong_value_is_caught(mapped: dict[str, str]) -> None:
    """The validation has teeth: the same commands fail on bad input."""
    app = swarm_app()
    agent = remap(compose_services()["tb3_1"], mapped)
    agent[agent.index("--robot") + 1] = "tb3_99"
    assert CliRunner().invoke(app, [*agent, "--check"]).exit_code != 0
    world = remap([interpolate(a, {}) for a in compose_services()["world"]], mapped)
    world[world.index("--bus") + 1] = "nowhere"
    assert CliRunner().invoke(app, [*world, "--check"]).exit_code != 0


def env_file(path: Path) -> dict[str, str]:
    env = {}
    for line in path.read_text().splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            key, _, value = line.partition("=")
            env[key.strip()] = value.strip()
    return env


def exec_lines(unit: Path) -> list[str]:
    parser = configparser.ConfigParser(strict=False, interpolation=None)
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    parser.read(unit)
    lines = [parser["Service"]["ExecStart"]]
    if "ExecStartPre" in parser["Service"]:
        lines.append(parser["Service"]["ExecStartPre"])
    return lines


def systemd_argv(line: str, env: dict[str, str], instance: str) -> list[str]:
    """systemd's expansion: ${X} is one word, $X splits on whitespace, %i the instance."""
    words: list[str] = []
    for word in shlex.split(line.replace("%i", instance)):
        plain = re.fullmatch(r"\$(\w+)", word)
        if plain:
            words += env.get(plain.group(1), "").split()
        else:
            words.append(interpolate(word, env))
    return words


@pytest.mark.parametrize(
    "unit", ["swarm-agent@.service", "swarm-mocap.service", "swarm-router.service"]
)
def test_systemd_exec_lines_are_swarm_commands_that_validate(
    unit: str, mapped: dict[str, str]
) -> None:
    env = env_file(SYSTEMD / "swarm.env")
    app = swarm_app()
    for line in exec_lines(SYSTEMD / unit):
        argv = systemd_argv(line, env, "tb3_1")
        assert argv[0] == "/opt/swarm/venv/bin/swarm", line
        args = remap(argv[1:], mapped)
        assert args[0] in command_names(app)
        if args[-1] == "--check":
            args = args[:-1]
        validate(app, args)
