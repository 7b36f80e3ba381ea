"""The real Zenoh bus on loopback: delivery on the loop thread, liveliness, bad handlers."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable

import pytest

from swarm.bus import BusProfile, open_bus
from swarm.bus._zenoh import DEFAULT_ZENOH_RUNTIME

pytestmark = pytest.mark.integration


async def _wait(cond, timeout: float = 10.0) -> None:  # type: ignore[no-untyped-def]
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not cond():
        assert loop.time() < deadline, "condition not met in time"
        await asyncio.sleep(0.01)


def _lossless(port: int) -> BusProfile:
    """A client whose puts wait for room instead of dropping (`BusProfile.lossless`).

    The bus drops a sample when a transmission queue stays full for a moment; on a loaded
    machine that loses samples of a burst. Right for poses; a test that counts every sample
    of a burst, or waits for its last one, publishes losslessly instead.
    """
    return dataclasses.replace(BusProfile.local(port), lossless=True)


def test_pubsub_and_liveliness_over_a_router(router_port: int) -> None:
    async def main() -> None:
        a = await open_bus(_lossless(router_port))
        b = await open_bus(BusProfile.local(router_port))
        got: list[tuple[str, bytes, int]] = []
        members: dict[str, bool] = {}
        b.subscribe("t/**", lambda k, p: got.append((k, p, threading.get_ident())))
        b.watch_liveliness("alive/*", lambda k, alive: members.__setitem__(k, alive))
        token = a.declare_token("alive/a")
        await _wait(lambda: members.get("alive/a") is True)
        # Until a's first sample arrives, routes may still be settling: warm the path up
        # on a key of its own, so no warm-up sample can mix into the counted ones.
        warm: list[bytes] = []
        b.subscribe("warm", lambda k, p: warm.append(p))
        await _wait(lambda: (a.put("warm", b"w") or True) and bool(warm))
        for i in range(100):
            a.put(f"t/{i % 3}", bytes([i]))
        await _wait(lambda: len(got) == 100)
        assert {g[2] for g in got} == {threading.get_ident()}, "handlers must run on the loop"
        assert [g[1][0] for g in got] == list(range(100))
        token.close()
        await _wait(lambda: members.get("alive/a") is False)
        await a.close()
        await b.close()

    asyncio.run(main())


def test_a_downsampled_key_is_thinned_before_it_reaches_python(router_port: int) -> None:
    async def main() -> None:
        a = await open_bus(_lossless(router_port))
        b = await open_bus(
            BusProfile(connect=(f"tcp/127.0.0.1:{router_port}",), downsample=(("d/other", 10.0),))
        )
        mine: list[bytes] = []
        other: list[bytes] = []
        b.subscribe("d/mine", lambda k, p: mine.append(p))
        b.subscribe("d/other", lambda k, p: other.append(p))
        await _wait(lambda: (a.put("d/mine", b"warm") or True) and bool(mine))
        start = time.monotonic()
        for i in range(100):  # 100 Hz for about a second
            a.put("d/mine", bytes([i]))
            a.put("d/other", bytes([i]))
            await asyncio.sleep(0.01)
        await _wait(lambda: len([p for p in mine if p != b"warm"]) == 100)
        spent = time.monotonic() - start
        assert 1 <= len(other) <= 10 * spent + 2  # at most 10 Hz got through
        assert other[-1][0] > 80  # and they are spread over the burst, newest included
        await a.close()
        await b.close()

    asyncio.run(main())


def test_a_failing_handler_is_counted_and_delivery_goes_on(router_port: int) -> None:
    async def main() -> None:
        a = await open_bus(BusProfile.local(router_port))
        b = await open_bus(BusProfile.local(router_port))
        good: list[bytes] = []

        def bad(key: str, payload: bytes) -> None:
            raise RuntimeError("boom")

        b.subscribe("x", bad)
        b.subscribe("x", lambda k, p: good.append(p))
        await asyncio.sleep(0)  # let the declarations reach the router before publishing
        await _wait(lambda: (a.put("x", b"1") or True) and len(good) > 0)
        assert b.handler_errors >= 1
        await a.close()
        await b.close()

    asyncio.run(main())


def test_a_latest_subscriber_that_fell_behind_skips_to_the_newest_sample(
    router_port: int,
) -> None:
    async def main() -> None:
        a = await open_bus(_lossless(router_port))
        b = await open_bus(BusProfile.local(router_port))
        newest: list[bytes] = []
        b.subscribe("p/*", lambda k, p: newest.append(p), latest=True)
        await _wait(lambda: (a.put("p/warm", b"w") or True) and b"w" in newest)
        # The loop stays blocked (no await) until Zenoh's thread has handed over the whole
        # burst: a latest subscriber must then get one delivery, the newest, not a backlog.
        for i in range(200):
            a.put("p/1", b"%d" % i)  # lossless: the newest must arrive, whatever the load
        deadline = time.monotonic() + 10
        while b"199" not in b._inbox.pending_latest():
            assert time.monotonic() < deadline, "the burst never reached the inbox"
            time.sleep(0.001)
        await _wait(lambda: newest[-1] == b"199")
        assert [p for p in newest if p != b"w"] == [b"199"]
        assert b.replaced >= 199  # (warm-up samples may have been replaced too)
        await a.close()
        await b.close()

    asyncio.run(main())


def test_a_bus_delivering_on_demand_runs_handlers_only_when_drained(router_port: int) -> None:
    async def main() -> None:
        a = await open_bus(_lossless(router_port))
        b = await open_bus(BusProfile.local(router_port))
        every: list[bytes] = []
        newest: list[bytes] = []
        b.subscribe("q/all", lambda k, p: every.append(p))
        b.subscribe("q/latest", lambda k, p: newest.append(p), latest=True)
        await _wait(lambda: (a.put("q/all", b"w") or True) and b"w" in every)
        drain = b.deliver_on_demand()
        for i in range(20):
            a.put("q/all", b"%d" % i)
            a.put("q/latest", b"%d" % i)
        # Zenoh's thread hands the samples over; the loop is not woken for them.
        deadline = time.monotonic() + 10
        while b"19" not in b._inbox.pending_latest():
            assert time.monotonic() < deadline, "the samples never reached the inbox"
            await asyncio.sleep(0.01)
        await asyncio.sleep(0)
        assert set(every) == {b"w"} and newest == []  # (the warm-up may have sent a few)
        drain()
        # Queued ones in order, for a latest subscription only the newest.
        assert [p for p in every if p != b"w"] == [b"%d" % i for i in range(20)]
        assert newest == [b"19"]
        await a.close()
        await b.close()

    asyncio.run(main())


def test_subscriptions_declared_on_demand_are_polled_by_the_drain_alone(
    router_port: int,
) -> None:
    async def main() -> None:
        a = await open_bus(_lossless(router_port))
        b = await open_bus(BusProfile.local(router_port))
        drain = b.deliver_on_demand()
        draining = False
        outside: list[str] = []
        every: list[bytes] = []
        newest: dict[str, list[bytes]] = {"s/1": [], "s/2": []}

        def on_every(key: str, payload: bytes) -> None:
            if not draining:
                outside.append(key)
            every.append(payload)

        def on_latest(key: str, payload: bytes) -> None:
            if not draining:
                outside.append(key)
            newest[key].append(payload)

        def bad(key: str, payload: bytes) -> None:
            raise RuntimeError("boom")

        # Declared in this order, the warm-up on r/all shows the router has them all.
        b.subscribe("s/*", on_latest, latest=True)
        b.subscribe("r/all", bad)
        b.subscribe("r/all", on_every)

        drains = 0

        async def drain_until(cond: Callable[[], bool]) -> None:
            nonlocal draining, drains
            deadline = asyncio.get_running_loop().time() + 10
            while True:
                draining = True
                drain()
                draining = False
                drains += 1
                if cond():
                    return
                assert asyncio.get_running_loop().time() < deadline, "not delivered in time"
                await asyncio.sleep(0.01)

        await drain_until(lambda: (a.put("r/all", b"w") or True) and b"w" in every)
        before = (b.replaced, drains)
        # 24 samples of the latest subscription: fewer than its ring holds, so none is lost.
        for i in range(12):
            a.put("r/all", b"%d" % i)
            a.put("s/1", b"%d" % i)
            a.put("s/2", b"%d" % (100 + i))
        await drain_until(
            lambda: (
                bool(newest["s/1"])
                and newest["s/1"][-1] == b"11"
                and bool(newest["s/2"])
                and newest["s/2"][-1] == b"111"
                and b"11" in every
            )
        )
        assert outside == [], "a handler ran outside the drain"
        # Every sample in order, the warm-up ones aside.
        assert [p for p in every if p != b"w"] == [b"%d" % i for i in range(12)]
        # Per key, at most one delivery a drain, in order; the rest were replaced, none lost.
        polls = drains - before[1]
        delivered = 0
        for key, start in (("s/1", 0), ("s/2", 100)):
            got = [int(p) for p in newest[key]]
            assert got == sorted(set(got)) and len(got) <= polls
            assert set(got) <= set(range(start, start + 12))
            delivered += len(got)
        assert delivered + (b.replaced - before[0]) == 24
        assert b.handler_errors >= 12  # the failing handler is counted, the others go on
        await a.close()
        await b.close()

    asyncio.run(main())


# A process that opens a bus and reports its ZENOH_RUNTIME and its Zenoh "net" threads,
# once it has as many as argv[1] asks for or 10 s have passed. A worker names itself when
# it first runs, so on a loaded machine a worker can still bear the process's name.
_NET_THREADS = """
import asyncio, json, os, sys, time
from swarm.bus import BusProfile, open_bus
def net_threads():
    task = "/proc/self/task"
    names = []
    for t in os.listdir(task):
        try:
            names.append(open(f"{task}/{t}/comm").read().strip())
        except OSError:
            pass  # the thread ended meanwhile
    return sorted(n for n in names if n.startswith("net-"))
async def main():
    bus = await open_bus(BusProfile(mode="peer", listen=("tcp/127.0.0.1:0",)))
    deadline = time.monotonic() + 10
    while len(net_threads()) < int(sys.argv[1]) and time.monotonic() < deadline:
        await asyncio.sleep(0.05)
    print(json.dumps([os.environ.get("ZENOH_RUNTIME"), net_threads()]))
    await bus.close()
asyncio.run(main())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/task")
@pytest.mark.parametrize(
    ("user_setting", "expected_workers"),
    [(None, 2), ("(net: (worker_threads: 3))", 3), ("(net: (worker_threads: 1))", 1)],
)
def test_a_bus_gives_zenohs_net_runtime_a_second_worker_unless_the_user_chose(
    user_setting: str | None, expected_workers: int
) -> None:
    """A link to a vanished peer closes with SO_LINGER and blocks a net worker for seconds:
    with a single one (Zenoh's default) the process stops delivering on every link.

    Tokio names its blocking-pool threads like its workers (`net-N`, one counter), so the
    set is compared exactly: a session this short has started no blocking thread. Without
    the default, the first case waits its 10 s out and finds the one worker.
    """
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    if user_setting is not None:
        env["ZENOH_RUNTIME"] = user_setting
    out = subprocess.run(
        [sys.executable, "-c", _NET_THREADS, str(expected_workers)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    setting, threads = json.loads(out.stdout.strip().splitlines()[-1])
    assert setting == (user_setting or DEFAULT_ZENOH_RUNTIME)
    assert threads == [f"net-{i}" for i in range(expected_workers)]
