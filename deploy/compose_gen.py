"""Generates the docker-compose swarm for N robots: deploy/docker-compose.yml and its inputs.

Theory of operation
-------------------
Compose cannot turn a number into N services with distinct names, and each agent needs its
own robot name (`--robot tb3_3`) matching the swarm file. So the number of robots is the
generator's input, and everything that depends on it is written together, from one
description, and checked in for the default of 4:

- `docker-compose.yml`: a router, the world, the leader, one service per robot, and two
  services behind profiles: `mocap` (profile `natnet`: the NatNet bridge, sharing the
  world's network namespace so the world's NatNet stream stays on 127.0.0.1) and
  `recorder` (profile `record`: writes the run folder to /runs for DURATION s: the `runs`
  volume, or the host folder RUNS_DIR names);
- `compose/swarm.toml`: N simulated robots on a ring graph, the first one informed (the
  kernel's `default_config`), or the robots and graph of a swarm file given with
  `--config` (every robot on the `sim` driver); the world's command timeout is 0.3 s
  unless the file sets its own;
- `compose/starts.json`: start poses on a row, 0.6 m apart, facing +y.

What does not depend on N stays a compose variable with a default, read from `.env` or
`--env-file` at `docker compose up` time: FORMATION, DURATION, SEED, MOCAP, NATNET_VERSION,
RUN_NAME, RUNS_DIR, SWARM_IMAGE, BASE_IMAGE. Change ROBOTS and run this script again; `--check`
exits 1 when the files on disk differ from what it would write (the tests run it).

Every container is a client of the `router` service by name (deploy/zenoh/compose-*.json5),
multicast scouting off, on a private (internal) network, and has a health check (its
link to the router; deploy/healthcheck.py). Only the router's service builds the image.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import tomli_w
import yaml

from swarm.config import default_config, parse_config

HERE = Path(__file__).resolve().parent
DEFAULT_ROBOTS = 4
START_SPACING_M = 0.6
START_ROW_Y_M = -1.0

# Paths inside the containers; tests map them to temporary files.
INPUTS = "/etc/swarm/sim"
ZENOH = "/etc/swarm/zenoh"
RUNS = "/runs"
CONFIG = f"{INPUTS}/swarm.toml"
STARTS = f"{INPUTS}/starts.json"
CLIENT = f"{ZENOH}/compose-client.json5"
# The compose network is a private bridge between this host's containers, simulated robots
# only: plain text is accepted there, on purpose (`--insecure`). Real robots use the
# mutual-TLS deployment (docs/security.md).
INSECURE = "--insecure"
ROUTER = f"{ZENOH}/compose-router.json5"
ROUTER_PORT = 7447

# The compose variables and their defaults (also written to .env.example).
VARIABLES: dict[str, str] = {
    "FORMATION": "circle",
    "DURATION": "60",
    "SEED": "1",
    "MOCAP": "direct",
    "NATNET_VERSION": "3.0",
    "RUN_NAME": "latest",
    "RUNS_DIR": "runs",
    "SWARM_IMAGE": "swarm-formation:latest",
    "BASE_IMAGE": "swarm-base:bookworm",
}
# The world zeroes a robot whose commands stop for this long (the driver watchdog's figure,
# `timeouts.watchdog_s`): a killed agent's robot is at rest within 0.3 s of its last command.
COMMAND_TIMEOUT_S = 0.3
# Each container's health: its Zenoh link to the router is up (deploy/healthcheck.py reads
# the container's own /proc/net/tcp; no Zenoh session is opened, so it costs ~20 ms).
HEALTHCHECK = "/usr/local/lib/swarm/healthcheck.py"
# Each check is a `docker exec`, and the engine's work around it costs more than the check:
# one every 2 s in seven containers takes half a core of a two-core machine. A loaded
# machine makes a check slow, not wrong, hence the long timeout (deploy/README.md, "Health").
HEALTH_TIMING = {"interval": "10s", "timeout": "10s", "retries": 3}


def var(name: str) -> str:
    return f"${{{name}:-{VARIABLES[name]}}}"


def swarm_file(robots: int, given: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The kernel's default for N robots, or a given swarm file's own robots and graph.

    A given file must drive every robot with the `sim` driver: in compose the world is the
    robots, and an agent with a serial driver would look for an OpenCR in its container.
    """
    data = dict(given) if given is not None else default_config(robots)
    if given is not None:
        real = [r.get("name") for r in data.get("robots", []) if r.get("driver", "sim") != "sim"]
        if real:
            raise ValueError(f'robots {real}: the compose swarm needs driver = "sim"')
    data["world"] = {"command_timeout_s": COMMAND_TIMEOUT_S, **data.get("world", {})}
    parse_config(data, "generated swarm file")  # a bad file must not reach a container
    return data


def starts(names: Sequence[str]) -> dict[str, list[float]]:
    """A row across the floor, 0.6 m apart (more than the 0.4 m the sim asks), facing +y."""
    mid = (len(names) - 1) / 2
    return {
        n: [round((i - mid) * START_SPACING_M, 3), START_ROW_Y_M, round(math.pi / 2, 4)]
        for i, n in enumerate(names)
    }


def _health(check: str) -> dict[str, Any]:
    return {"test": ["CMD", "python", HEALTHCHECK, check, str(ROUTER_PORT)], **HEALTH_TIMING}


def _base(depends: Mapping[str, str] | None = None) -> dict[str, Any]:
    svc: dict[str, Any] = {
        "image": var("SWARM_IMAGE"),
        "init": True,  # tini as PID 1 forwards SIGTERM, so each process stops its robot
        "stop_signal": "SIGTERM",
        "stop_grace_period": "10s",
        "networks": ["swarm"],
        "volumes": [f"./compose:{INPUTS}:ro", f"./zenoh:{ZENOH}:ro"],
        "restart": "on-failure",
        "healthcheck": _health("connected"),
    }
    if depends:
        svc["depends_on"] = {k: {"condition": v} for k, v in depends.items()}
    return svc


def compose(names: Sequence[str]) -> dict[str, Any]:
    router_up = {"router": "service_healthy"}
    services: dict[str, Any] = {
        "router": {
            **_base(),
            # Only the router builds: every service runs this one image, and compose would
            # otherwise build it once per service. The build context is deploy/ itself: the
            # wheelhouse (deploy/compose.py wheelhouse), the Zenoh configs, the health check.
            "build": {
                "context": ".",
                "dockerfile": "Dockerfile",
                "args": {"BASE_IMAGE": var("BASE_IMAGE")},
            },
            "command": ["router", "--config", ROUTER],
            "healthcheck": _health("listening"),
        },
        "world": {
            **_base(router_up),
            "command": [
                "world",
                "--config",
                CONFIG,
                "--starts",
                STARTS,
                "--bus",
                CLIENT,
                INSECURE,
                "--seed",
                var("SEED"),
                "--mocap",
                var("MOCAP"),
                "--natnet-version",
                var("NATNET_VERSION"),
            ],
        },
    }
    mocap = _base({"world": "service_started"})
    del mocap["networks"]  # it lives in the world's network namespace instead
    mocap.update(
        {
            "profiles": ["natnet"],
            "network_mode": "service:world",
            "command": [
                "mocap",
                "--config",
                CONFIG,
                "--bus",
                CLIENT,
                INSECURE,
                "--server",
                "127.0.0.1",
                "--interface",
                "127.0.0.1",
                "--natnet-version",
                var("NATNET_VERSION"),
            ],
        }
    )
    services["mocap"] = mocap
    services["leader"] = {
        **_base(router_up),
        "command": [
            "leader",
            "--config",
            CONFIG,
            "--formation",
            var("FORMATION"),
            "--bus",
            CLIENT,
            INSECURE,
        ],
    }
    # On `down`, compose stops dependents first: agents before the world, as `swarm sim`
    # does, so each one's last zero command still reaches a running world.
    agent_deps = {**router_up, "world": "service_started"}
    for name in names:
        services[name] = {
            **_base(agent_deps),
            "command": ["agent", "--config", CONFIG, "--robot", name, "--bus", CLIENT, INSECURE],
        }
    recorder = _base(router_up)
    # RUNS_DIR: the `runs` volume, or a host folder (an absolute path) to bind-mount instead.
    recorder["volumes"] = [*recorder["volumes"], f"{var('RUNS_DIR')}:{RUNS}"]
    del recorder["healthcheck"]  # it runs for DURATION s and exits: nothing waits on it
    recorder.update(
        {
            "profiles": ["record"],
            "restart": "no",
            "command": [
                "record",
                "--config",
                CONFIG,
                "--bus",
                CLIENT,
                "--duration",
                var("DURATION"),
                "--out",
                f"{RUNS}/{var('RUN_NAME')}",
            ],
        }
    )
    services["recorder"] = recorder
    # No top-level `name`: docker-compose 1.29 rejects it; the project is named with -p.
    return {
        "services": services,
        # internal: no route out of the project network; the swarm talks only to itself.
        "networks": {"swarm": {"driver": "bridge", "internal": True}},
        "volumes": {"runs": {}},
    }


class _Dumper(yaml.SafeDumper):
    """Plain YAML: no &anchors for the dicts that services share."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


HEADER = """\
# The simulated swarm in containers, for {n} robots ({names}).
# GENERATED by deploy/compose_gen.py: change the number of robots with
#   python deploy/compose_gen.py --robots N
# and the rest with variables in deploy/.env (see .env.example) or --env-file:
#   FORMATION, DURATION, SEED, MOCAP (direct|natnet), NATNET_VERSION, RUN_NAME, RUNS_DIR,
#   SWARM_IMAGE, BASE_IMAGE.
# One command builds, starts and stops it (deploy/README.md):
#   make compose-up / make compose-down       (deploy/compose.py up / down)
#   docker compose -f deploy/docker-compose.yml --profile record run --rm recorder
"""


def render(robots: int, given: Mapping[str, Any] | None = None) -> dict[str, str]:
    """Every generated file's text, by path relative to deploy/."""
    data = swarm_file(robots, given)
    names = [r["name"] for r in data["robots"]]
    text = yaml.dump(compose(names), Dumper=_Dumper, sort_keys=False, width=100)
    header = HEADER.format(n=len(names), names=", ".join(names))
    return {
        "docker-compose.yml": header + text,
        "compose/swarm.toml": "# GENERATED by deploy/compose_gen.py\n" + tomli_w.dumps(data),
        "compose/starts.json": _starts_text(starts(names)),
    }


def _starts_text(poses: Mapping[str, list[float]]) -> str:
    """One robot per line: easy to read and to edit by hand."""
    rows = [f"  {json.dumps(name)}: {json.dumps(pose)}" for name, pose in poses.items()]
    return "{\n" + ",\n".join(rows) + "\n}\n"


def robots_from_env(path: Path) -> int | None:
    """ROBOTS=N from an env file (`KEY=VALUE` lines, # comments), if set."""
    for line in path.read_text().splitlines():
        key, eq, value = line.partition("=")
        if eq and key.strip() == "ROBOTS":
            return int(value.split("#", 1)[0].strip())
    return None


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Generate the compose swarm for N robots.")
    p.add_argument("--robots", type=int, help=f"number of robots (default {DEFAULT_ROBOTS})")
    p.add_argument("--env-file", type=Path, help="read ROBOTS from this env file")
    p.add_argument("--config", type=Path, help="a swarm file (sim drivers) instead of N defaults")
    p.add_argument("--out", type=Path, default=HERE, help="deploy folder to write into")
    p.add_argument("--check", action="store_true", help="exit 1 if the files differ")
    args = p.parse_args(argv)
    robots = args.robots
    if robots is None and args.env_file is not None:
        robots = robots_from_env(args.env_file)
    if robots is None:
        robots = DEFAULT_ROBOTS
    if not 1 <= robots <= 64:
        print("compose_gen: --robots must be within 1..64", file=sys.stderr)
        return 2
    given = None
    if args.config is not None:
        try:
            given = tomllib.loads(args.config.read_text())
            files = render(robots, given)
        except (OSError, tomllib.TOMLDecodeError, ValueError) as exc:
            print(f"compose_gen: {args.config}: {exc}", file=sys.stderr)
            return 2
        robots = len(given["robots"])
    else:
        files = render(robots)
    stale = []
    for rel, text in files.items():
        path = args.out / rel
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(rel)
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    if stale:
        print(f"compose_gen: out of date for {robots} robots: {', '.join(stale)}", file=sys.stderr)
        return 1
    print(f"compose_gen: {'checked' if args.check else 'wrote'} {args.out} for {robots} robots")
    return 0


if __name__ == "__main__":
    sys.exit(main())
