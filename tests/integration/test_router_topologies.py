"""`swarm router` relays between clients in the deploy topologies, on 127.0.0.1 only.

- two routers linked with `--connect` (several rooms, from the command line);
- the lab router config (deploy/zenoh/lab-router.json5) with a robot client config;
- the room A / room B configs linked to each other.

The shipped configs listen on every interface and dial lab host names; each test loads
them with Zenoh's parser, rewrites only the endpoints to free 127.0.0.1 ports, asserts that
nothing else points off this machine, and runs the result. Multicast scouting is off in
all of them (asserted too).
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from swarm.bus import Bus, BusProfile, open_bus

zenoh = pytest.importorskip("zenoh")

pytestmark = pytest.mark.integration

ZENOH = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def wait_until(cond: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.02)


def loopback_copy(
    name: str, tmp: Path, listen: list[str] | None, connect: list[str] | None
) -> Path:
    """The shipped config with its endpoints (and only those) moved to 127.0.0.1."""
    conf = zenoh.Config.from_file(str(ZENOH / name))
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    if listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if connect is not None:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    for key in ("listen/endpoints", "connect/endpoints"):
        value = json.loads(conf.get_json(key))
        endpoints = value if isinstance(value, list) else []
        assert all("/127.0.0.1:" in e for e in endpoints), (name, key, endpoints)
    out = tmp / name
    out.write_text(str(conf))
    return out


class Routers:
    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self, *args: str, port: int) -> None:
        proc = subprocess.Popen(
            [sys.executable, "-m", "swarm", "router", *args],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        self.procs.append(proc)
        wait_until(lambda: port_open(port) or proc.poll() is not None, 20, "the router")
        if proc.poll() is not None:
            err = proc.stderr.read().decode() if proc.stderr else ""
            raise AssertionError(f"router {args} exited: {err}")


@pytest.fixture
def routers() -> Iterator[Routers]:
    r = Routers()
    try:
        yield r
    finally:
        for p in r.procs:
            p.terminate()
        for p in r.procs:
            p.wait(10)


async def crosses(a: BusProfile, b: BusProfile, key: str = "swarm/lab/state/tb3_1") -> None:
    """A sample published by a client of `a` reaches a subscriber that is a client of `b`,
    and a liveliness token declared on one side is seen on the other; both ways."""
    bus_a, bus_b = await open_bus(a), await open_bus(b)
    try:
        await one_way(bus_a, bus_b, key, "from_a")
        await one_way(bus_b, bus_a, key, "from_b")
    finally:
        await bus_a.close()
        await bus_b.close()


async def one_way(src: Bus, dst: Bus, key: str, name: str) -> None:
    got: list[tuple[str, bytes]] = []
    alive: set[str] = set()

    def on_alive(k: str, up: bool) -> None:
        if up:
            alive.add(k)

    sub = dst.subscribe("swarm/lab/**", lambda k, p: got.append((k, p)))
    watch = dst.watch_liveliness("swarm/lab/alive/*", on_alive)
    token = src.declare_token(f"swarm/lab/alive/{name}")
    payload = name.encode()
    deadline = time.monotonic() + 15
    # Routes propagate asynchronously: publish until the sample arrives.
    while (key, payload) not in got:
        assert time.monotonic() < deadline, f"{name} never crossed: {got[:3]}"
        src.put(key, payload)
        await asyncio.sleep(0.05)
    while f"swarm/lab/alive/{name}" not in alive:
        assert time.monotonic() < deadline, f"token {name} never crossed"
        await asyncio.sleep(0.02)
    sub.close()
    watch.close()
    token.close()


def test_two_routers_linked_with_connect(routers: Routers) -> None:
    pa, pb = free_port(), free_port()
    routers.start("--listen", f"tcp/127.0.0.1:{pa}", port=pa)
    routers.start("--listen", f"tcp/127.0.0.1:{pb}", "--connect", f"tcp/127.0.0.1:{pa}", port=pb)
    asyncio.run(crosses(BusProfile.local(pa), BusProfile.local(pb)))


def test_lab_router_config_relays_between_robot_clients(tmp_path: Path, routers: Routers) -> None:
    port = free_port()
    cfg = loopback_copy("lab-router.json5", tmp_path, [f"tcp/127.0.0.1:{port}"], None)
    routers.start("--config", str(cfg), port=port)
    robot = loopback_copy("robot-client.json5", tmp_path, None, [f"tcp/127.0.0.1:{port}"])
    # The robots' own config file as their --bus, next to a plain local: client.
    asyncio.run(crosses(BusProfile.parse(str(robot)), BusProfile.local(port)))


def test_room_routers_link_and_relay(tmp_path: Path, routers: Routers) -> None:
    pa, pb = free_port(), free_port()
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    room_a = loopback_copy("room-a-router.json5", tmp_path / "a", [f"tcp/127.0.0.1:{pa}"], None)
    room_b = loopback_copy(
        "room-b-router.json5",
        tmp_path / "b",
        [f"tcp/127.0.0.1:{pb}"],
        [f"tcp/127.0.0.1:{pa}"],
    )
    # Room B first: its link to room A is retried until A is up (timeout_ms -1).
    routers.start("--config", str(room_b), port=pb)
    routers.start("--config", str(room_a), port=pa)
    asyncio.run(crosses(BusProfile.local(pa), BusProfile.local(pb)))


def test_unlinked_routers_do_not_relay(routers: Routers) -> None:
    """The control case: without the link, nothing crosses (bounded by a sentinel)."""
    pa, pb = free_port(), free_port()
    routers.start("--listen", f"tcp/127.0.0.1:{pa}", port=pa)
    routers.start("--listen", f"tcp/127.0.0.1:{pb}", port=pb)

    async def main() -> None:
        a1, a2, b1 = (
            # Lossless: the burst below must all reach router A, whatever the load.
            await open_bus(dataclasses.replace(BusProfile.local(pa), lossless=True)),
            await open_bus(BusProfile.local(pa)),
            await open_bus(BusProfile.local(pb)),
        )
        try:
            on_a: list[Any] = []
            on_b: list[Any] = []
            a2.subscribe("swarm/lab/**", lambda k, p: on_a.append(k))
            b1.subscribe("swarm/lab/**", lambda k, p: on_b.append(k))
            deadline = time.monotonic() + 15
            while not on_a:  # the same router relays: the publisher works
                assert time.monotonic() < deadline
                a1.put("swarm/lab/state/tb3_1", b"x")
                await asyncio.sleep(0.05)
            # Once router A has delivered ten more to its own client, a linked router
            # would have had them too.
            target = len(on_a) + 10
            for _ in range(10):
                a1.put("swarm/lab/state/tb3_1", b"x")
            deadline = time.monotonic() + 15
            while len(on_a) < target:
                assert time.monotonic() < deadline
                await asyncio.sleep(0.02)
            assert on_b == []
        finally:
            for b in (a1, a2, b1):
                await b.close()

    asyncio.run(main())
