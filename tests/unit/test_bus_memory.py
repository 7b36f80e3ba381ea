"""Key-expression matching and the in-memory bus: delivery, hubs, liveliness with history."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.bus import MemoryBus, MemoryHub, key_matches

# ---- key_matches ----


@pytest.mark.parametrize(
    ("keyexpr", "key", "expected"),
    [
        ("swarm/a/pose/tb3_1", "swarm/a/pose/tb3_1", True),
        ("swarm/a/pose/tb3_1", "swarm/a/pose/tb3_2", False),
        ("swarm/a/pose/*", "swarm/a/pose/tb3_1", True),
        ("swarm/a/pose/*", "swarm/a/pose", False),
        ("swarm/a/pose/*", "swarm/a/pose/tb3_1/extra", False),
        ("swarm/*/pose/*", "swarm/lab/pose/tb3_1", True),
        ("swarm/*/pose/*", "swarm/lab/state/tb3_1", False),
        ("*", "swarm", True),
        ("*", "swarm/a", False),
        ("**", "swarm", True),
        ("**", "swarm/a/b/c", True),
        ("swarm/**", "swarm", True),
        ("swarm/**", "swarm/a", True),
        ("swarm/**", "swarm/a/b/c", True),
        ("swarm/**", "other/a", False),
        ("swarm/**/tb3_1", "swarm/tb3_1", True),
        ("swarm/**/tb3_1", "swarm/a/pose/tb3_1", True),
        ("swarm/**/tb3_1", "swarm/a/pose/tb3_2", False),
        ("swarm/**/pose/*", "swarm/a/b/pose/tb3_1", True),
        ("swarm/**/pose/*", "swarm/a/b/pose", False),
        ("swarm/a", "swarm/a/b", False),
        ("swarm/a/b", "swarm/a", False),
        ("swarm/a/alive/*", "swarm/a/alive/tb3_1", True),
    ],
)
def test_key_matches_table(keyexpr: str, key: str, expected: bool) -> None:
    assert key_matches(keyexpr, key) is expected


chunk = st.from_regex(r"[a-z0-9_]{1,6}", fullmatch=True)
keys = st.lists(chunk, min_size=1, max_size=6)


@settings(max_examples=200, deadline=None)
@given(keys, st.data())
def test_wildcards_match_what_they_replace(chunks: list[str], data: st.DataObject) -> None:
    key = "/".join(chunks)
    assert key_matches(key, key)
    assert key_matches("**", key)
    i = data.draw(st.integers(0, len(chunks) - 1))
    star = [*chunks[:i], "*", *chunks[i + 1 :]]
    assert key_matches("/".join(star), key)
    j = data.draw(st.integers(i, len(chunks)))
    double = [*chunks[:i], "**", *chunks[j:]]
    assert key_matches("/".join(double), key)


@settings(max_examples=200, deadline=None)
@given(keys, chunk)
def test_a_single_star_never_spans_two_chunks(chunks: list[str], extra: str) -> None:
    key = "/".join([*chunks, extra])
    assert not key_matches("/".join(["*"] * len(chunks)), key)
    assert key_matches("/".join(["*"] * (len(chunks) + 1)), key)


@settings(max_examples=200, deadline=None)
@given(keys, chunk)
def test_a_different_chunk_does_not_match(chunks: list[str], other: str) -> None:
    key = "/".join(chunks)
    changed = [*chunks[:-1], other]
    assert key_matches("/".join(changed), key) is (other == chunks[-1])


# ---- MemoryBus ----


async def wait_until(cond: Callable[[], bool], timeout: float = 2.0) -> None:
    """Let the loop run until `cond()` holds; fail after `timeout` seconds."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not cond():
        if loop.time() > deadline:
            raise AssertionError("condition not met before the deadline")
        await asyncio.sleep(0.001)


def test_delivery_is_deferred_to_a_later_loop_turn() -> None:
    async def main() -> None:
        bus = MemoryBus()
        got: list[tuple[str, bytes]] = []
        bus.subscribe("swarm/a/pose/*", lambda k, p: got.append((k, p)))
        bus.put("swarm/a/pose/tb3_1", b"hello")
        assert got == []  # Zenoh samples never arrive inside put()
        await wait_until(lambda: len(got) == 1)
        assert got == [("swarm/a/pose/tb3_1", b"hello")]
        await bus.close()

    asyncio.run(main())


def test_only_matching_subscribers_receive_in_order() -> None:
    async def main() -> None:
        bus = MemoryBus()
        poses: list[str] = []
        everything: list[str] = []
        bus.subscribe("swarm/a/pose/*", lambda k, p: poses.append(p.decode()))
        bus.subscribe("swarm/**", lambda k, p: everything.append(k))
        for i in range(5):
            bus.put(f"swarm/a/pose/tb3_{i}", str(i).encode())
        bus.put("swarm/a/state/tb3_1", b"s")
        bus.put("other/x", b"x")
        await wait_until(lambda: len(everything) == 6)
        assert poses == ["0", "1", "2", "3", "4"]
        assert "other/x" not in everything
        assert bus.hub.published == 7
        await bus.close()

    asyncio.run(main())


def test_buses_on_one_hub_reach_each_other_and_separate_hubs_do_not() -> None:
    async def main() -> None:
        hub = MemoryHub()
        a, b, lonely = MemoryBus(hub), MemoryBus(hub), MemoryBus()
        got_b: list[bytes] = []
        got_lonely: list[bytes] = []
        b.subscribe("k/*", lambda k, p: got_b.append(p))
        lonely.subscribe("k/*", lambda k, p: got_lonely.append(p))
        a.put("k/1", b"from a", attachment=b"meta")
        await wait_until(lambda: got_b == [b"from a"])
        assert got_lonely == []
        assert hub.attachments["k/1"] == b"meta"
        for bus in (a, b, lonely):
            await bus.close()

    asyncio.run(main())


def test_a_closed_subscription_gets_nothing_even_if_already_queued() -> None:
    async def main() -> None:
        bus = MemoryBus()
        got: list[bytes] = []
        witness: list[bytes] = []
        sub = bus.subscribe("k", lambda k, p: got.append(p))
        bus.subscribe("k", lambda k, p: witness.append(p))
        bus.put("k", b"queued")
        sub.close()  # after put, before the loop delivers it
        bus.put("k", b"later")
        await wait_until(lambda: len(witness) == 2)
        assert got == []
        sub.close()  # closing twice is harmless
        await bus.close()

    asyncio.run(main())


def test_a_raising_handler_does_not_stop_other_deliveries() -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        errors: list[object] = []
        loop.set_exception_handler(lambda _loop, ctx: errors.append(ctx.get("exception")))
        bus = MemoryBus()
        got: list[bytes] = []

        def bad(key: str, payload: bytes) -> None:
            raise RuntimeError("handler bug")

        bus.subscribe("k", bad)
        bus.subscribe("k", lambda k, p: got.append(p))
        bus.put("k", b"1")
        bus.put("k", b"2")
        await wait_until(lambda: got == [b"1", b"2"])
        assert len(errors) == 2
        await bus.close()

    asyncio.run(main())


def test_liveliness_arrivals_departures_and_history() -> None:
    async def main() -> None:
        hub = MemoryHub()
        agent, watcher, late = MemoryBus(hub), MemoryBus(hub), MemoryBus(hub)
        seen: list[tuple[str, bool]] = []
        watcher.watch_liveliness("swarm/a/alive/*", lambda k, alive: seen.append((k, alive)))
        t1 = agent.declare_token("swarm/a/alive/tb3_1")
        agent.declare_token("swarm/a/alive/tb3_2")
        agent.declare_token("swarm/b/alive/tb3_9")  # another swarm: not matched
        await wait_until(lambda: len(seen) == 2)
        assert seen == [("swarm/a/alive/tb3_1", True), ("swarm/a/alive/tb3_2", True)]

        # A watcher that starts later gets the tokens already there (history).
        history: list[tuple[str, bool]] = []
        late.watch_liveliness("swarm/a/alive/**", lambda k, alive: history.append((k, alive)))
        await wait_until(lambda: len(history) == 2)
        assert sorted(history) == [("swarm/a/alive/tb3_1", True), ("swarm/a/alive/tb3_2", True)]

        t1.close()
        await wait_until(lambda: len(seen) == 3)
        assert seen[-1] == ("swarm/a/alive/tb3_1", False)
        t1.close()  # a second close sends no second departure

        # Closing the bus withdraws its remaining tokens, like a process exiting.
        await agent.close()
        await wait_until(lambda: len(seen) == 4)
        assert seen[-1] == ("swarm/a/alive/tb3_2", False)
        assert [t.key for t in hub.tokens] == []
        assert history[-1] == ("swarm/a/alive/tb3_2", False)
        assert history.count(("swarm/a/alive/tb3_1", False)) == 1
        await watcher.close()
        await late.close()

    asyncio.run(main())


def test_closed_liveliness_watcher_hears_nothing_more() -> None:
    async def main() -> None:
        hub = MemoryHub()
        a, b = MemoryBus(hub), MemoryBus(hub)
        seen: list[tuple[str, bool]] = []
        witness: list[tuple[str, bool]] = []
        sub = b.watch_liveliness("alive/*", lambda k, v: seen.append((k, v)))
        b.watch_liveliness("alive/*", lambda k, v: witness.append((k, v)))
        sub.close()
        a.declare_token("alive/x")
        await wait_until(lambda: witness == [("alive/x", True)])
        assert seen == []
        await a.close()
        await b.close()

    asyncio.run(main())


def test_close_removes_subscriptions_from_the_hub() -> None:
    async def main() -> None:
        hub = MemoryHub()
        bus, other = MemoryBus(hub), MemoryBus(hub)
        got: list[bytes] = []
        bus.subscribe("k", lambda k, p: got.append(p))
        bus.watch_liveliness("alive/*", lambda k, v: None)
        await bus.close()
        assert hub.subs == [] and hub.live_subs == []
        other.put("k", b"x")
        await asyncio.sleep(0)
        await asyncio.sleep(0)
        assert got == []
        await other.close()

    asyncio.run(main())


def test_a_latest_subscription_gets_only_the_newest_undelivered_sample_per_key() -> None:
    async def main() -> None:
        bus = MemoryBus()
        newest: list[tuple[str, bytes]] = []
        every: list[bytes] = []
        bus.subscribe("swarm/a/pose/*", lambda k, p: newest.append((k, p)), latest=True)
        bus.subscribe("swarm/a/pose/*", lambda k, p: every.append(p))
        for i in range(5):  # a burst while the loop is busy elsewhere
            bus.put("swarm/a/pose/tb3_1", b"1-%d" % i)
            bus.put("swarm/a/pose/tb3_2", b"2-%d" % i)
        await wait_until(lambda: len(every) == 10)
        assert sorted(newest) == [("swarm/a/pose/tb3_1", b"1-4"), ("swarm/a/pose/tb3_2", b"2-4")]
        # Once delivered, the next sample is delivered again: nothing is held back.
        bus.put("swarm/a/pose/tb3_1", b"1-5")
        await wait_until(lambda: len(newest) == 3)
        assert newest[-1] == ("swarm/a/pose/tb3_1", b"1-5")
        await bus.close()

    asyncio.run(main())


def test_downsampling_thins_what_a_bus_receives_of_matching_keys_only() -> None:
    async def main() -> None:
        hub = MemoryHub()
        thin = MemoryBus(hub, downsample=(("swarm/a/poses/*", 10.0),))
        full = MemoryBus(hub)
        got_thin: list[str] = []
        got_full: list[str] = []
        thin.subscribe("swarm/a/**", lambda k, p: got_thin.append(p.decode()))
        full.subscribe("swarm/a/**", lambda k, p: got_full.append(p.decode()))
        loop = asyncio.get_running_loop()
        start = loop.time()
        n = 0
        while loop.time() - start < 0.5:  # 0.5 s of 100 Hz frames and 100 Hz own poses
            full.put("swarm/a/poses/world", f"frame{n}".encode())
            full.put("swarm/a/pose/tb3_1", f"pose{n}".encode())
            n += 1
            await asyncio.sleep(0.01)
        await asyncio.sleep(0.02)
        frames_thin = [x for x in got_thin if x.startswith("frame")]
        frames_full = [x for x in got_full if x.startswith("frame")]
        assert len(frames_full) == n
        # At most one frame per 0.1 s (the first is let through); the own pose untouched.
        assert 1 <= len(frames_thin) <= math.ceil((loop.time() - start) / 0.1) + 1
        assert frames_thin[0] == "frame0"
        assert [x for x in got_thin if x.startswith("pose")] == [f"pose{i}" for i in range(n)]

    asyncio.run(main())


def test_a_downsampling_rule_needs_a_positive_frequency() -> None:
    with pytest.raises(ValueError, match="frequency must be > 0"):
        MemoryBus(downsample=(("swarm/a/poses/*", 0.0),))


def test_routes_follow_subscriptions_made_and_closed_after_a_key_was_routed() -> None:
    async def main() -> None:
        hub = MemoryHub()
        bus = MemoryBus(hub)
        got: list[str] = []
        bus.subscribe("swarm/a/pose/tb3_1", lambda k, p: got.append("exact1"))
        bus.put("swarm/a/pose/tb3_1", b"x")  # the key is routed (and remembered) here
        wild = bus.subscribe("swarm/a/pose/*", lambda k, p: got.append("wild"))
        bus.subscribe("swarm/a/pose/tb3_1", lambda k, p: got.append("exact2"))
        await asyncio.sleep(0)
        got.clear()
        bus.put("swarm/a/pose/tb3_1", b"x")
        await asyncio.sleep(0)
        assert got == ["exact1", "wild", "exact2"]  # subscription order, whatever the kind
        wild.close()
        got.clear()
        bus.put("swarm/a/pose/tb3_1", b"x")
        await asyncio.sleep(0)
        assert got == ["exact1", "exact2"]

    asyncio.run(main())
