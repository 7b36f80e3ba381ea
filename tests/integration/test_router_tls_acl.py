"""Mutual TLS and per-robot access control, end to end on 127.0.0.1.

Certificates from deploy/zenoh/gen_certs.sh (openssl), configs from deploy/zenoh/gen_acl.py,
a `swarm router` on a free port, and one client per member through the project's bus.
A denied publication fails silently at the publisher, so each "not delivered" assertion is
bounded by a sentinel: an allowed sample sent after the denied ones on the same session and
priority, which arrives after anything sent before it would have.
"""

from __future__ import annotations

import asyncio
import importlib.util
import json
import re
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType

import pytest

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
    spec = importlib.util.spec_from_file_location("gen_acl_it", ZENOH / "gen_acl.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["gen_acl_it"] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, int]]:
    root = tmp_path_factory.mktemp("tls")
    certs = root / "certs"
    subprocess.run(
        ["bash", str(ZENOH / "gen_certs.sh"), str(certs), "IP:127.0.0.1", *MEMBERS],
        check=True,
        capture_output=True,
        timeout=60,
    )
    swarm = root / "swarm.toml"
    swarm.write_text(
        'name = "lab"\n'
        + "".join(f'[[robots]]\nname = "{r}"\n' for r in ROBOTS)
        + '[graph]\nedges = [["tb3_1", "tb3_2"]]\ninformed = ["tb3_1"]\n'
    )
    port = free_port()
    out = root / "secure"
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
    router_log = (out / "router.log").open("w")
    router = subprocess.Popen(
        [sys.executable, "-m", "swarm", "router", "--config", str(out / "router.json5")],
        stdout=router_log,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 20
        while True:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert router.poll() is None, (out / "router.log").read_text()
            assert time.monotonic() < deadline, "the TLS router did not listen"
            time.sleep(0.05)
        yield out, port
    finally:
        router.terminate()
        router.wait(10)
        router_log.close()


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
