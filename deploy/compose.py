"""Builds, starts, records and tears down the docker-compose swarm: one command per step.

    deploy/compose.py up [--robots N | --config SWARM.toml] [--formation F] [--mocap natnet]
    deploy/compose.py record --duration 40 --out runs/compose     # the run folder, from a container
    deploy/compose.py down                                        # nothing left behind
    deploy/compose.py build | wheelhouse | base                   # the steps `up` runs first

`up` writes the compose files for N robots (deploy/compose_gen.py), builds the wheelhouse
(the project's wheel and its dependencies' cp311 manylinux wheels, made on the host, where
the package registry is), the local base image if no other base is named, and the image,
then starts the router, world, leader and one agent per robot (and the NatNet bridge with
--mocap natnet) and waits until every container is healthy. It works with `docker compose`
(v2) and `docker-compose` (1.29): SWARM_COMPOSE="docker-compose" picks one.

Every container is on the project's private bridge network; nothing is published on the
host. The recorder is a container too, writing the run folder to a host folder mounted at
/runs. Standard library only (the generator needs the project's packages: run it with the
project's venv, as `make compose-up` does).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path

DEPLOY = Path(__file__).resolve().parent
ROOT = DEPLOY.parent
COMPOSE_FILE = DEPLOY / "docker-compose.yml"
WHEELHOUSE = DEPLOY / "wheelhouse"
DEFAULT_PROJECT = "swarm"
DEFAULT_IMAGE = "swarm-formation:latest"
DEFAULT_BASE = "swarm-base:bookworm"
PROFILES = ("natnet", "record")
PROJECT_LABEL = "com.docker.compose.project"
SERVICE_LABEL = "com.docker.compose.service"
# The image's Python: the wheelhouse's binary wheels must be built for it, whatever the host has.
TARGET_PYTHON = "3.11"
# Bookworm's glibc is 2.36: every manylinux tag up to it fits (pip takes them as listed).
TARGET_PLATFORMS = [f"manylinux_2_{minor}_x86_64" for minor in range(36, 16, -1)] + [
    "manylinux2014_x86_64"
]
# A fixed wheel timestamp: the same sources give the same wheel bytes, so a second build
# reuses Docker's cached install layer instead of reinstalling everything.
WHEEL_EPOCH = "315532800"
ENGINE_START_TIMEOUT_S = 60.0
HEALTHY_TIMEOUT_S = 180.0
BUILD_STAGE_LABEL = "org.swarm-formation.stage=build"  # set in deploy/Dockerfile
HEALTHCHECK = "/usr/local/lib/swarm/healthcheck.py"  # deploy/healthcheck.py in the image


class ComposeError(RuntimeError):
    """A step of the compose swarm failed; the message says which and why."""


def run(cmd: Sequence[str], env: Mapping[str, str] | None = None, **kw: object) -> str:
    """Run a command, return its stdout; on failure raise with its stderr."""
    proc = subprocess.run(
        list(cmd),
        env={**os.environ, **(env or {})},
        capture_output=True,
        text=True,
        check=False,
        **kw,  # type: ignore[call-overload]
    )
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-15:]
        raise ComposeError(f"{' '.join(cmd)} exited {proc.returncode}:\n" + "\n".join(tail))
    out: str = proc.stdout
    return out


def log(msg: str) -> None:
    print(f"compose: {msg}", file=sys.stderr, flush=True)


# --- the engine ------------------------------------------------------------------------------


def engine_answers() -> bool:
    if shutil.which("docker") is None:
        return False
    probe = subprocess.run(["docker", "info"], capture_output=True, check=False, timeout=30)
    return probe.returncode == 0


def start_engine(log_path: Path) -> subprocess.Popen[bytes] | None:
    """Start dockerd if none answers (root only); the caller stops what this returns.

    --iptables=false: the swarm's network is a private bridge and nothing is published, so
    Docker needs no NAT or forwarding rules on this host, and leaves its firewall alone.
    """
    if engine_answers():
        return None
    if shutil.which("dockerd") is None:
        raise ComposeError(
            "no Docker engine answers and dockerd is not installed "
            "(deploy/ci_docker_setup.sh installs it)"
        )
    if os.geteuid() != 0:
        raise ComposeError("no Docker engine answers, and only root can start dockerd")
    with log_path.open("ab") as out:
        proc = subprocess.Popen(
            ["dockerd", "--iptables=false"], stdout=out, stderr=subprocess.STDOUT
        )
    deadline = time.monotonic() + ENGINE_START_TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise ComposeError(f"dockerd exited {proc.returncode}; see {log_path}")
        if engine_answers():
            return proc
        time.sleep(0.5)
    stop_engine(proc)
    raise ComposeError(f"dockerd did not answer within {ENGINE_START_TIMEOUT_S:g} s")


def stop_engine(proc: subprocess.Popen[bytes] | None) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def compose_command() -> list[str]:
    """`docker compose` (v2) where the plugin exists, else `docker-compose` (1.29)."""
    chosen = os.environ.get("SWARM_COMPOSE")
    if chosen:
        return chosen.split()
    v2 = subprocess.run(["docker", "compose", "version"], capture_output=True, check=False)
    if v2.returncode == 0:
        return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    raise ComposeError("neither `docker compose` nor `docker-compose` is installed")


# --- building ----------------------------------------------------------------------------------


def build_wheelhouse(extras: str = "", out: Path = WHEELHOUSE) -> Path:
    """The project's wheel (from its files, not a stale build/) and every dependency's."""
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("swarm_formation-*.whl"):
        old.unlink()
    files = run(["git", "-C", str(ROOT), "ls-files", "-co", "--exclude-standard", "-z"])
    with tempfile.TemporaryDirectory(prefix="swarm-src-") as src:
        for rel in filter(None, files.split("\0")):
            if (ROOT / rel).is_file():
                (Path(src) / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(ROOT / rel, Path(src) / rel)
        pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
        run(
            [*pip, "wheel", "--quiet", "--no-deps", "-w", str(out), src],
            env={"SOURCE_DATE_EPOCH": WHEEL_EPOCH},
        )
    (wheel,) = out.glob("swarm_formation-*.whl")
    spec = f"{wheel}[{extras}]" if extras else str(wheel)
    run(
        [
            *pip,
            "download",
            "--quiet",
            "--only-binary=:all:",
            "--python-version",
            TARGET_PYTHON,
            "--implementation",
            "cp",
            *(f"--platform={p}" for p in TARGET_PLATFORMS),
            "-d",
            str(out),
            spec,
        ]
    )
    return out


def build_base(name: str = DEFAULT_BASE) -> str:
    return run([str(DEPLOY / "base_image.sh"), name]).strip()


def build_image(image: str = DEFAULT_IMAGE, base: str | None = None, extras: str = "") -> float:
    """Wheelhouse, base (the local one unless named), image; returns the seconds it took."""
    t0 = time.monotonic()
    build_wheelhouse(extras)
    base = base or build_base()
    log(f"building {image} from {base}")
    run(
        [
            "docker",
            "build",
            "--quiet",
            "--build-arg",
            f"BASE_IMAGE={base}",
            "--build-arg",
            f"EXTRAS={extras}",
            "-t",
            image,
            str(DEPLOY),
        ]
    )
    return time.monotonic() - t0


def prune_build_stage() -> None:
    """Drop the untagged build-stage images (the install cache of a warm rebuild)."""
    run(["docker", "image", "prune", "-f", "--filter", f"label={BUILD_STAGE_LABEL}"])


# --- running -----------------------------------------------------------------------------------


class Swarm:
    """One compose project of the swarm: its name, compose file and variables."""

    def __init__(
        self,
        project: str = DEFAULT_PROJECT,
        compose_file: Path = COMPOSE_FILE,
        variables: Mapping[str, str] | None = None,
    ) -> None:
        self.project = project
        self.compose_file = compose_file
        self.variables = dict(variables or {})
        self.command = compose_command()

    def compose(self, *args: str, profiles: Sequence[str] = (), **env: str) -> str:
        cmd = [*self.command, "-p", self.project, "-f", str(self.compose_file)]
        for p in profiles:
            cmd += ["--profile", p]
        return run([*cmd, *args], env={**self.variables, **env})

    def up(self) -> None:
        natnet = self.variables.get("MOCAP") == "natnet"
        self.compose("up", "-d", "--no-build", profiles=("natnet",) if natnet else ())

    def set_formation(self, formation: str) -> None:
        """A new leader with another formation; the agents follow it where they are."""
        self.variables["FORMATION"] = formation
        self.compose("up", "-d", "--no-deps", "--no-build", "leader")

    def containers(self) -> dict[str, dict[str, object]]:
        """Every container of the project, by service name: `docker inspect` of each."""
        ids = run(["docker", "ps", "-aq", "--filter", f"label={PROJECT_LABEL}={self.project}"])
        found = inspect_present(ids.split())
        return {str(c["Config"]["Labels"][SERVICE_LABEL]): c for c in found}  # type: ignore[index]

    def mounted_volumes(self) -> set[str]:
        """The volumes this project's containers mount, anonymous ones too (they carry no
        project label, so `leftovers` alone cannot find them once the containers are gone)."""
        names: set[str] = set()
        for c in self.containers().values():
            mounts: list[dict[str, object]] = c.get("Mounts") or []  # type: ignore[assignment]
            names |= {str(m["Name"]) for m in mounts if m.get("Type") == "volume"}
        return names

    def health(self) -> dict[str, str]:
        """Service -> healthy / starting / unhealthy / exited / running (no check)."""
        out = {}
        for service, c in self.containers().items():
            state: dict[str, object] = c["State"]  # type: ignore[assignment]
            health = state.get("Health")
            if state.get("Status") != "running":
                out[service] = str(state.get("Status"))
            elif isinstance(health, dict):
                out[service] = str(health.get("Status"))
            else:
                out[service] = "running"
        return out

    def wait_healthy(self, services: Sequence[str], timeout_s: float = HEALTHY_TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            health = self.health()
            if all(health.get(s) == "healthy" for s in services):
                return
            if time.monotonic() > deadline:
                raise ComposeError(f"not healthy within {timeout_s:g} s: {health}")
            time.sleep(1.0)

    def record(self, duration_s: float, out: Path, detach: bool = False) -> None:
        """The recorder container writes the run folder into `out` (a host folder)."""
        prepare_run_folder(out)
        env = {"DURATION": f"{duration_s:g}", "RUNS_DIR": str(out.resolve()), "RUN_NAME": "."}
        args = ["run", "--rm", "--no-deps", *(["-d"] if detach else []), "recorder"]
        self.compose(*args, profiles=("record",), **env)
        if not detach:
            give_back(out)

    def down(self) -> None:
        self.compose("down", "--volumes", "--remove-orphans", "--timeout", "10", profiles=PROFILES)

    def leftovers(self) -> dict[str, list[str]]:
        """Containers, networks and volumes still labelled with this project."""
        label = f"label={PROJECT_LABEL}={self.project}"
        return {
            "containers": run(["docker", "ps", "-aq", "--filter", label]).split(),
            "networks": run(["docker", "network", "ls", "-q", "--filter", label]).split(),
            "volumes": run(["docker", "volume", "ls", "-q", "--filter", label]).split(),
        }


def inspect_present(ids: Sequence[str]) -> list[dict[str, object]]:
    """`docker inspect` of the containers that still exist among `ids`.

    A container may go between listing and inspecting it (the recorder runs with --rm), and
    `docker inspect` then fails for the whole list: that one is skipped, any other error raises.
    """
    if not ids:
        return []
    proc = subprocess.run(["docker", "inspect", *ids], capture_output=True, text=True, check=False)
    if proc.returncode == 0:
        found: list[dict[str, object]] = json.loads(proc.stdout)
        return found
    present: list[dict[str, object]] = []
    for cid in ids:
        one = subprocess.run(
            ["docker", "inspect", cid], capture_output=True, text=True, check=False
        )
        if one.returncode == 0:
            present += json.loads(one.stdout)
        elif "no such object" not in one.stderr.lower():
            raise ComposeError(
                f"docker inspect {cid} exited {one.returncode}: {one.stderr.strip()}"
            )
    return present


RECORDER_UID = 10001  # the image's `swarm` user


def prepare_run_folder(out: Path) -> None:
    """A folder the image's unprivileged user may write, and only that one."""
    out.mkdir(parents=True, exist_ok=True)
    if os.geteuid() == 0:
        os.chown(out, RECORDER_UID, RECORDER_UID)
    else:
        out.chmod(0o777)


def give_back(out: Path) -> None:
    """The recorder's files to the user who asked for them (root can; others keep 10001's)."""
    if os.geteuid() != 0:
        return
    uid = int(os.environ.get("SUDO_UID", "0"))
    gid = int(os.environ.get("SUDO_GID", "0"))
    for path in [out, *out.rglob("*")]:
        os.chown(path, uid, gid)


# --- the command line ----------------------------------------------------------------------------


def generate(robots: int | None, config: Path | None) -> None:
    gen = [sys.executable, str(DEPLOY / "compose_gen.py")]
    gen += ["--config", str(config)] if config is not None else ["--robots", str(robots)]
    log(run(gen).strip())


def robot_names(swarm_file: Path = DEPLOY / "compose" / "swarm.toml") -> list[str]:
    """The agents' services: one per robot of the compose swarm's swarm file."""
    return [r["name"] for r in tomllib.loads(swarm_file.read_text())["robots"]]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="The docker-compose swarm: build, up, record, down.")
    p.add_argument("--project", default=os.environ.get("COMPOSE_PROJECT", DEFAULT_PROJECT))
    sub = p.add_subparsers(dest="step", required=True)
    sub.add_parser("wheelhouse", help="the project's wheel and its dependencies' wheels")
    sub.add_parser("base", help="the local base image (cached by name)")
    for name in ("build", "up"):
        s = sub.add_parser(name)
        s.add_argument("--base", help="a base image with python3.11 (default: the local one)")
        s.add_argument("--extras", default="", help="the project's extras to install")
        s.add_argument("--image", default=DEFAULT_IMAGE)
        if name == "up":
            s.add_argument("--robots", type=int, help="regenerate the compose files for N robots")
            s.add_argument("--config", type=Path, help="... or for this swarm file's robots")
            s.add_argument("--formation", default="circle")
            s.add_argument("--mocap", choices=("direct", "natnet"), default="direct")
            s.add_argument("--no-build", action="store_true", help="use the image as it is")
    rec = sub.add_parser("record", help="record the running swarm into a run folder")
    rec.add_argument("--duration", type=float, default=60.0)
    rec.add_argument("--out", type=Path, default=ROOT / "runs" / "compose")
    sub.add_parser("down", help="stop and remove every container, network and volume")
    sub.add_parser("status", help="each container's health")
    args = p.parse_args(argv)
    try:
        if args.step == "wheelhouse":
            log(f"wheelhouse in {build_wheelhouse()}")
        elif args.step == "base":
            log(f"base image {build_base()}")
        elif args.step == "build":
            log(f"built {args.image} in {build_image(args.image, args.base, args.extras):.0f} s")
        elif args.step == "up":
            if args.robots is not None or args.config is not None:
                generate(args.robots, args.config)
            if not args.no_build:
                seconds = build_image(args.image, args.base, args.extras)
                log(f"built {args.image} in {seconds:.0f} s")
            swarm = Swarm(
                args.project,
                variables={
                    "SWARM_IMAGE": args.image,
                    "FORMATION": args.formation,
                    "MOCAP": args.mocap,
                },
            )
            swarm.up()
            swarm.wait_healthy(["router", "world", "leader", *robot_names()])
            log(f"up and healthy: {swarm.health()}")
        elif args.step == "record":
            Swarm(args.project).record(args.duration, args.out)
            log(f"run folder {args.out}")
        elif args.step == "down":
            swarm = Swarm(args.project)
            swarm.down()
            left = {k: v for k, v in swarm.leftovers().items() if v}
            if left:
                raise ComposeError(f"left behind after down: {left}")
            log("down: no container, network or volume left")
        elif args.step == "status":
            print(json.dumps(Swarm(args.project).health(), indent=2))
    except ComposeError as exc:
        log(str(exc))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
