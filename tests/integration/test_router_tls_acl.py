"""Mutual TLS and per-robot access control, end to end on 127.0.0.1.

Certificates from deploy/zenoh/gen_certs.sh (openssl), configs from deploy/zenoh/gen_acl.py,
a `swarm router` on a free port, and one client per member through the project's bus.
A denied publication fails silently at the publisher, so each "not delivered" assertion is
bounded by a sentinel: an allowed sample sent after the denied ones on the same session and
priority, which arrives after anything sent before it would have.
"""

from __future__ import annotations

import asyncio
import json
import re
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from repo_scripts import load_script

from swarm.bus import Bus, BusProfile, open_bus

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl"),
]

ZENOH = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
ROBOTS = ["tb3_1", "tb3_2"]
MEMBERS = [*ROBOTS, "leader", "mocap", "operator", "observer"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def gen_acl() -> ModuleType:
    return load_script(ZENOH / "gen_acl.py", "gen_acl_it")


def make_certs(certs: Path, *members: str) -> None:
    subprocess.run(
        ["bash", str(ZENOH / "gen_certs.sh"), str(certs), "IP:127.0.0.1", *members],
        check=True,
        capture_output=True,
        timeout=60,
    )


def write_swarm_file(path: Path) -> Path:
    path.write_text(
        'name = "lab"\n'
        + "".join(f'[[robots]]\nname = "{r}"\n' for r in ROBOTS)
        + '[graph]\nedges = [["tb3_1", "tb3_2"]]\ninformed = ["tb3_1"]\n'
    )
    return path


def write_configs(swarm: Path, out: Path, certs: Path, port: int) -> None:
    code = gen_acl().main(
        [
            "--config",
            str(swarm),
            "--out",
            str(out),
            "--certs",
            str(certs),
            "--router-host",
            "127.0.0.1",
            "--port",
            str(port),
            "--listen",
            f"tls/127.0.0.1:{port}",
        ]
    )
    assert code == 0


@contextmanager
def router_running(config: Path, port: int, log: Path) -> Iterator[None]:
    """`swarm router --config CONFIG`, until it listens on 127.0.0.1:PORT; stopped after."""
    with log.open("w") as router_log:
        router = subprocess.Popen(
            [sys.executable, "-m", "swarm", "router", "--config", str(config)],
            stdout=router_log,
            stderr=subprocess.STDOUT,
        )
        try:
            deadline = time.monotonic() + 20
            while True:
                with socket.socket() as s:
                    if s.connect_ex(("127.0.0.1", port)) == 0:
                        break
                assert router.poll() is None, log.read_text()
                assert time.monotonic() < deadline, "the TLS router did not listen"
                time.sleep(0.05)
            yield
        finally:
            router.terminate()
            router.wait(10)


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, int]]:
    root = tmp_path_factory.mktemp("tls")
    certs = root / "certs"
    make_certs(certs, *MEMBERS)
    port = free_port()
    out = root / "secure"
    write_configs(write_swarm_file(root / "swarm.toml"), out, certs, port)
    with router_running(out / "router.json5", port, out / "router.log"):
        yield out, port


def profile(out: Path, member: str) -> BusProfile:
    # Fail fast in a test instead of retrying forever as a robot should.
    return BusProfile(
        config_file=out / f"client-{member}.json5",
        extra={"connect/timeout_ms": "5000", "connect/exit_on_failure": "true"},
    )


async def wait_for(cond: Callable[[], bool], what: str, timeout: float = 15.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        await asyncio.sleep(0.02)


async def publish_until(bus: Bus, key: str, got: list[str], what: str) -> None:
    """Publish an allowed sample until it arrives: routes and ACLs settle asynchronously."""
    deadline = time.monotonic() + 15
    while key not in got:
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        bus.put(key, b"ok")
        await asyncio.sleep(0.05)


def test_each_member_writes_only_its_own_keys(secure: tuple[Path, int]) -> None:
    out, _ = secure

    async def main() -> None:
        buses = {m: await open_bus(profile(out, m)) for m in MEMBERS}
        try:
            # A session of its own that publishes nothing: Zenoh delivers a session's own
            # publications to its own subscribers locally, without the router's ACL.
            watch = await open_bus(profile(out, "observer"))
            buses["watch"] = watch
            got: list[str] = []
            watch.subscribe("swarm/lab/**", lambda k, p: got.append(k))
            t1, leader, mocap, observer = (
                buses["tb3_1"],
                buses["leader"],
                buses["mocap"],
                buses["observer"],
            )
            await publish_until(t1, "swarm/lab/state/tb3_1", got, "tb3_1's own state")
            # Spoofing: another robot's keys, the leader's, a pose; then a sentinel.
            for key in (
                "swarm/lab/state/tb3_2",
                "swarm/lab/leader/state",
                "swarm/lab/pose/tb3_1",
                "swarm/lab/poses/mocap",
                "swarm/lab/goal/tb3_2",  # a robot ordering another robot about
                "other/namespace/x",
            ):
                t1.put(key, b"spoof")
            observer.put("swarm/lab/status/observer", b"spoof")
            await publish_until(t1, "swarm/lab/status/tb3_1", got, "tb3_1's sentinel")
            await publish_until(leader, "swarm/lab/leader/state", got, "the leader's state")
            await publish_until(mocap, "swarm/lab/pose/tb3_2", got, "a mocap pose")
            await publish_until(mocap, "swarm/lab/poses/mocap", got, "a mocap pose frame")
            await publish_until(buses["tb3_2"], "swarm/lab/state/tb3_2", got, "tb3_2's state")
            await publish_until(buses["operator"], "swarm/lab/goal/tb3_1", got, "a goal")
            assert "swarm/lab/goal/tb3_2" not in got
            assert "swarm/lab/status/observer" not in got
            assert got.count("swarm/lab/pose/tb3_1") == 0
            # The frame key arrived, but only after mocap's own put (the spoof came first).
            assert got.index("swarm/lab/poses/mocap") > got.index("swarm/lab/pose/tb3_2")
            assert "other/namespace/x" not in got
            # Before the leader and tb3_2 published, only tb3_1's own keys had arrived.
            first_leader = got.index("swarm/lab/leader/state")
            assert set(got[:first_leader]) <= {"swarm/lab/state/tb3_1", "swarm/lab/status/tb3_1"}
        finally:
            for b in buses.values():
                await b.close()

    asyncio.run(main())
    # The router says so: tb3_1's spoofed put on tb3_2's state key is in its log.
    wait_for_log(out, r"CertCommonName\(tb3_1\).*unauthorized to Put.*swarm/lab/state/tb3_2")


def wait_for_log(out: Path, pattern: str, timeout: float = 10.0) -> None:
    """Until the router's log has a line matching `pattern` (ANSI colours stripped)."""
    deadline = time.monotonic() + timeout
    while True:
        text = re.sub(r"\x1b\[[0-9;]*m", "", (out / "router.log").read_text())
        if re.search(pattern, text):
            return
        assert time.monotonic() < deadline, f"the router log never showed {pattern!r}"
        time.sleep(0.05)


def test_liveliness_tokens_only_under_the_own_name(secure: tuple[Path, int]) -> None:
    out, _ = secure

    async def main() -> None:
        t1, t2 = await open_bus(profile(out, "tb3_1")), await open_bus(profile(out, "tb3_2"))
        try:
            alive: list[str] = []
            t2.watch_liveliness("swarm/lab/alive/*", lambda k, up: alive.append(k) if up else None)
            t1.declare_token("swarm/lab/alive/tb3_2")  # impersonation: denied
            t1.declare_token("swarm/lab/alive/leader")  # denied
            t1.declare_token("swarm/lab/alive/tb3_1")  # the sentinel
            await wait_for(lambda: "swarm/lab/alive/tb3_1" in alive, "tb3_1's token")
            assert alive == ["swarm/lab/alive/tb3_1"]
        finally:
            await t1.close()
            await t2.close()

    asyncio.run(main())


def test_a_client_without_a_certificate_is_refused(
    secure: tuple[Path, int], tmp_path: Path
) -> None:
    out, _ = secure
    conf = json.loads(
        "\n".join(
            line
            for line in (out / "client-tb3_1.json5").read_text().splitlines()
            if not line.startswith("//")
        )
    )
    tls = conf["transport"]["link"]["tls"]
    for key in ("connect_certificate", "connect_private_key"):
        del tls[key]
    tls["enable_mtls"] = False
    anon = tmp_path / "anonymous.json5"
    anon.write_text(json.dumps(conf))
    bad = BusProfile(
        config_file=anon,
        extra={"connect/timeout_ms": "2000", "connect/exit_on_failure": "true"},
    )

    async def main() -> None:
        bus = await open_bus(bad)
        await bus.close()

    with pytest.raises(Exception, match=r"(?i)unable to connect|fail|error"):
        asyncio.run(main())
    wait_for_log(out, r"zenoh_link_tls.*(no certificates|certificate)")


def test_a_robot_cannot_command_another_nor_speak_for_the_leader_nor_use_wildcards(
    secure: tuple[Path, int],
) -> None:
    out, _ = secure

    async def main() -> None:
        t1, t2 = await open_bus(profile(out, "tb3_1")), await open_bus(profile(out, "tb3_2"))
        leader = await open_bus(profile(out, "leader"))
        try:
            # What tb3_2 hears of the swarm: a wildcard put would reach it here.
            got: list[str] = []
            t2.subscribe("swarm/lab/**", lambda k, p: got.append(k))
            await publish_until(t1, "swarm/lab/state/tb3_1", got, "tb3_1's own state")
            for key in (
                "swarm/lab/cmd/tb3_2",  # drive another robot (the sim back end's commands)
                "swarm/lab/leader/formation",  # move the whole formation
                "swarm/lab/leader/state",
                # Wildcards that include keys tb3_1 may write and keys it may not:
                "swarm/lab/**",
                "swarm/lab/state/*",
                "swarm/lab/cmd/*",
                "swarm/lab/*/tb3_2",
                "swarm/*/cmd/tb3_2",
                "**",
            ):
                t1.put(key, b"spoof")
            await publish_until(t1, "swarm/lab/cmd/tb3_1", got, "tb3_1's sentinel")
            assert set(got) == {"swarm/lab/state/tb3_1", "swarm/lab/cmd/tb3_1"}, got
            # The keys themselves are deliverable: the leader's own formation arrives.
            await publish_until(leader, "swarm/lab/leader/formation", got, "the formation")
        finally:
            for b in (t1, t2, leader):
                await b.close()

    asyncio.run(main())
    wait_for_log(out, r"CertCommonName\(tb3_1\).*unauthorized to Put.*swarm/lab/cmd/tb3_2")
    wait_for_log(out, r"CertCommonName\(tb3_1\).*unauthorized to Put.*swarm/lab/\*\*")


def client_conf(out: Path, member: str) -> dict[str, Any]:
    """A generated config as a dict (`member` "router" for the router's)."""
    name = "router.json5" if member == "router" else f"client-{member}.json5"
    text = (out / name).read_text()
    conf: dict[str, Any] = json.loads(
        "\n".join(line for line in text.splitlines() if not line.startswith("//"))
    )
    return conf


def failing_fast(path: Path, conf: dict[str, Any]) -> BusProfile:
    path.write_text(json.dumps(conf))
    return BusProfile(
        config_file=path,
        extra={"connect/timeout_ms": "3000", "connect/exit_on_failure": "true"},
    )


def connects(bus_profile: BusProfile) -> bool:
    async def main() -> None:
        bus = await open_bus(bus_profile)
        await bus.close()

    try:
        asyncio.run(main())
    except Exception as exc:  # zenoh's error type is not importable outside swarm.bus
        assert re.search(r"(?i)unable to connect|fail|error", str(exc)), exc
        return False
    return True


@pytest.fixture(scope="module")
def rogue(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Path, int]]:
    """Another authority's certificates (same names) and a router of its own, a MITM.

    The man in the middle asks no client certificate and has no access rules: it takes
    anyone, so a robot that does not reach it can only have refused the router itself.
    """
    root = tmp_path_factory.mktemp("rogue")
    certs = root / "certs"
    make_certs(certs, *MEMBERS)
    port = free_port()
    out = root / "configs"
    write_configs(write_swarm_file(root / "swarm.toml"), out, certs, port)
    conf = client_conf(out, "router")
    conf["transport"]["link"]["tls"]["enable_mtls"] = False
    del conf["access_control"]
    (out / "router.json5").write_text(json.dumps(conf))
    with router_running(out / "router.json5", port, out / "router.log"):
        yield certs, out, port


def test_a_client_certificate_from_a_rogue_authority_is_refused(
    secure: tuple[Path, int], rogue: tuple[Path, Path, int], tmp_path: Path
) -> None:
    out, _ = secure
    rogue_certs, _, _ = rogue
    conf = client_conf(out, "tb3_1")
    tls = conf["transport"]["link"]["tls"]
    # Named tb3_1 like the genuine one, signed by another CA; the router's CA is trusted.
    tls["connect_certificate"] = str(rogue_certs / "tb3_1.pem")
    tls["connect_private_key"] = str(rogue_certs / "tb3_1.key")
    assert not connects(failing_fast(tmp_path / "rogue-client.json5", conf))
    wait_for_log(out, r"zenoh_link_tls.*(UnknownIssuer|BadSignature|invalid peer certificate)")


def test_a_robot_refuses_a_router_it_cannot_verify(
    secure: tuple[Path, int], rogue: tuple[Path, Path, int], tmp_path: Path
) -> None:
    out, _ = secure
    rogue_certs, _, rogue_port = rogue
    # The genuine robot's config pointed at the man in the middle (same address, name and
    # member names, another authority): the robot verifies the router and refuses it.
    conf = client_conf(out, "tb3_1")
    conf["connect"]["endpoints"] = [f"tls/127.0.0.1:{rogue_port}"]
    assert not connects(failing_fast(tmp_path / "to-mitm.json5", conf))
    # The same config, trusting the rogue authority instead, connects: the root the robot
    # verifies the router against is the only difference, so that is what refused it.
    conf["transport"]["link"]["tls"]["root_ca_certificate"] = str(rogue_certs / "ca.pem")
    assert connects(failing_fast(tmp_path / "trusting-mitm.json5", conf))
