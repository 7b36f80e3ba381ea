"""deploy/docker-compose.yml: it parses, it is what the generator writes, and its design holds.

These read the file (PyYAML) and check what compose needs, on any machine;
`test_deploy_commands.py` runs every service's command with `--check`, and
tests/docker/test_compose_swarm.py runs the whole file under a real Docker engine.
"""

from __future__ import annotations

import itertools
import json
import re
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from repo_scripts import load_script

from swarm.config import load_config

yaml = pytest.importorskip("yaml")

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def generator() -> ModuleType:
    return load_script(DEPLOY / "compose_gen.py", "compose_gen")


def load(text: str) -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(text)
    return data


def test_committed_files_are_what_the_generator_writes_for_four_robots() -> None:
    gen = generator()
    for rel, text in gen.render(4).items():
        assert (DEPLOY / rel).read_text() == text, f"{rel} is stale: run deploy/compose_gen.py"
    assert gen.main(["--check", "--out", str(DEPLOY)]) == 0


def test_check_mode_reports_stale_files(tmp_path: Path) -> None:
    gen = generator()
    assert gen.main(["--robots", "3", "--out", str(tmp_path)]) == 0
    assert gen.main(["--robots", "3", "--out", str(tmp_path), "--check"]) == 0
    assert gen.main(["--robots", "5", "--out", str(tmp_path), "--check"]) == 1
    env = tmp_path / "my.env"
    env.write_text("# a comment\nFORMATION=line\nROBOTS=3  # three\n")
    assert gen.main(["--env-file", str(env), "--out", str(tmp_path), "--check"]) == 0
    assert gen.main(["--robots", "0", "--out", str(tmp_path)]) == 2


@pytest.mark.parametrize("robots", [1, 2, 4, 7])
def test_one_agent_service_per_robot_of_the_generated_swarm_file(
    tmp_path: Path, robots: int
) -> None:
    gen = generator()
    assert gen.main(["--robots", str(robots), "--out", str(tmp_path)]) == 0
    doc = load((tmp_path / "docker-compose.yml").read_text())
    cfg = load_config(tmp_path / "compose" / "swarm.toml")
    starts = json.loads((tmp_path / "compose" / "starts.json").read_text())
    assert len(cfg.robot_names) == robots and set(starts) == set(cfg.robot_names)
    agents = {name: svc for name, svc in doc["services"].items() if svc["command"][0] == "agent"}
    assert sorted(agents) == sorted(cfg.robot_names)
    for name, svc in agents.items():
        cmd = svc["command"]
        assert cmd[cmd.index("--robot") + 1] == name
    # The world's starts keep robots further apart than the sim's 0.4 m minimum.
    xs = sorted(p[0] for p in starts.values())
    assert all(b - a >= 0.4 for a, b in itertools.pairwise(xs))


def test_services_reach_the_router_by_name_and_never_scout() -> None:
    doc = load((DEPLOY / "docker-compose.yml").read_text())
    services = doc["services"]
    assert {"router", "world", "leader", "mocap", "recorder"} <= set(services)
    client = (DEPLOY / "zenoh" / "compose-client.json5").read_text()
    assert '"tcp/router:7447"' in client
    for name, svc in services.items():
        cmd = svc["command"]
        if name == "router":
            assert cmd == ["router", "--config", "/etc/swarm/zenoh/compose-router.json5"]
            continue
        assert cmd[cmd.index("--bus") + 1] == "/etc/swarm/zenoh/compose-client.json5", name
        assert svc["depends_on"], name
    zenoh = pytest.importorskip("zenoh")
    for f in ("compose-client.json5", "compose-router.json5"):
        conf = zenoh.Config.from_file(str(DEPLOY / "zenoh" / f))
        assert json.loads(conf.get_json("scouting/multicast/enabled")) is False, f


def test_private_network_volume_profiles_and_variables() -> None:
    text = (DEPLOY / "docker-compose.yml").read_text()
    doc = load(text)
    assert doc["networks"]["swarm"]["internal"] is True
    assert "runs" in doc["volumes"]
    services = doc["services"]
    recorder = services["recorder"]
    assert recorder["profiles"] == ["record"]
    assert "${RUNS_DIR:-runs}:/runs" in recorder["volumes"]
    out = recorder["command"][recorder["command"].index("--out") + 1]
    assert out.startswith("/runs/")
    mocap = services["mocap"]
    assert mocap["profiles"] == ["natnet"]
    # NatNet from the world stays on 127.0.0.1: the bridge shares the world's namespace.
    assert mocap["network_mode"] == "service:world" and "networks" not in mocap
    for name, svc in services.items():
        if name != "mocap":
            assert svc["networks"] == ["swarm"], name
        assert svc["init"] is True and svc["stop_signal"] == "SIGTERM", name
    used = set(re.findall(r"\$\{(\w+):-", text))
    assert {"FORMATION", "DURATION", "SEED", "MOCAP", "RUN_NAME", "SWARM_IMAGE"} <= used


def test_env_example_names_every_variable_with_the_compose_defaults() -> None:
    gen = generator()
    env: dict[str, str] = {}
    for line in (DEPLOY / ".env.example").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            key, _, value = line.partition("=")
            env[key] = value
    text = (DEPLOY / "docker-compose.yml").read_text()
    for key, default in re.findall(r"\$\{(\w+):-([^}]*)\}", text):
        assert env.get(key) == default, key
    assert env["ROBOTS"] == str(gen.DEFAULT_ROBOTS)
    assert "COMPOSE_PROFILES" in env


def test_no_yaml_anchors_or_aliases_in_the_generated_file() -> None:
    text = (DEPLOY / "docker-compose.yml").read_text()
    assert not re.search(r"[&*]id\d+", text)


def test_a_given_swarm_file_gets_one_agent_per_robot_and_must_be_simulated(
    tmp_path: Path,
) -> None:
    gen = generator()
    given = tmp_path / "lab.toml"
    given.write_text(
        'name = "lab"\n'
        + "".join(
            f'[[robots]]\nname = "{n}"\nrigid_body_id = {i}\ndriver = "sim"\n'
            for i, n in enumerate(["red", "green", "blue"], 1)
        )
        + '[graph]\nedges = [["red", "green"], ["green", "blue"]]\ninformed = ["red"]\n'
        + "[world]\ncommand_timeout_s = 0.25\n"
    )
    out = tmp_path / "deploy"
    assert gen.main(["--config", str(given), "--out", str(out)]) == 0
    doc = load((out / "docker-compose.yml").read_text())
    agents = sorted(n for n, svc in doc["services"].items() if svc["command"][0] == "agent")
    assert agents == ["blue", "green", "red"]
    cfg = load_config(out / "compose" / "swarm.toml")
    assert cfg.name == "lab" and cfg.world.command_timeout_s == 0.25  # the file's own wins
    assert set(json.loads((out / "compose" / "starts.json").read_text())) == set(agents)
    given.write_text(given.read_text().replace('driver = "sim"', 'driver = "serial"', 1))
    assert gen.main(["--config", str(given), "--out", str(tmp_path / "no")]) == 2
    assert not (tmp_path / "no").exists()


def test_the_compose_swarm_zeroes_a_silent_robot_within_the_watchdog_time() -> None:
    cfg = load_config(DEPLOY / "compose" / "swarm.toml")
    assert cfg.world.command_timeout_s == cfg.timeouts.watchdog_s == 0.3
