"""10 000 random payloads on every key an agent subscribes to, in a running swarm."""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
from collections.abc import Callable
from pathlib import Path

import msgpack
import pytest
from threeswarm import three_robot_swarm, tracking_error, wait_while_alive

from swarm.bus import BusProfile, open_bus
from swarm.config import default_config
from swarm.protocol import AgentState, Keys, ProtocolError, Status, decode

pytestmark = pytest.mark.integration
PER_KEY = 10_000


def hostile(rng: random.Random, kind: str) -> bytes:
    """Garbage of three sorts: raw bytes, msgpack of the wrong shape, near-miss messages."""
    pick = rng.randrange(3)
    if pick == 0:
        return rng.randbytes(rng.randrange(0, 300))
    if pick == 1:
        junk = rng.choice([[1, 2, 3], "text", 3.5, None, {"a": 1}, {"schema": 1}])
        packed: bytes = msgpack.packb(junk)
        return packed
    # Right schema and type, but a poisoned field: never a valid message.
    bad = rng.choice([math.nan, math.inf, "1.0", True, None, [1, 2]])
    packed = msgpack.packb(
        {
            "schema": 1,
            "type": kind,
            "robot": "tb3_1",
            "seq": 1,
            "stamp": 1.0,
            "x": bad,
            "xi": bad,
            "offsets": bad,
        }
    )
    return packed


def test_an_agent_shrugs_off_random_payloads(router_port: int, tmp_path: Path) -> None:
    data = default_config(3)

    async def main() -> None:
        keys = Keys()
        bus = await open_bus(BusProfile.local(router_port))
        states: dict[str, AgentState] = {}
        status: dict[str, dict[str, object]] = {}

        def on_state(key: str, payload: bytes) -> None:
            with contextlib.suppress(ProtocolError):  # the flood reaches this observer too
                states[keys.last_chunk(key)] = decode(payload, AgentState)

        def on_status(key: str, payload: bytes) -> None:
            status["tb3_1"] = dict(decode(payload, Status).fields)

        bus.subscribe(keys.state("*"), on_state)
        bus.subscribe(keys.status("tb3_1"), on_status)

        async def wait(cond: Callable[[], bool], timeout: float, what: str) -> None:
            await wait_while_alive(procs, cond, timeout, what)

        def error(r: str) -> float:
            return tracking_error(states[r])

        robots = ("tb3_1", "tb3_2", "tb3_3")
        await wait(lambda: all(r in states and error(r) < 0.02 for r in robots), 90, "formation")
        await wait(lambda: "ticks" in status.get("tb3_1", {}), 5, "status")
        before = dict(status["tb3_1"])
        targets = {  # every key tb3_1 subscribes to, with the message kind expected there
            keys.pose("tb3_1"): "pose",
            keys.poses("world"): "poses",
            keys.state("tb3_2"): "state",
            keys.state("tb3_3"): "state",
            keys.leader_state: "leader",
            keys.leader_formation: "formation",
        }
        rng = random.Random(7)
        sent = 0
        for i in range(PER_KEY):
            for key, kind in targets.items():
                bus.put(key, hostile(rng, kind))
                sent += 1
            if i % 10 == 0:
                # About 10 000 messages a second: a flood, not a denial of service, so that
                # Zenoh's congestion control (which drops under overload) keeps them all.
                await asyncio.sleep(0.005)

        # Zenoh may drop some of a flood under congestion; nearly all must arrive and be
        # counted: rejected when decoded, or superseded by a newer sample of its key before
        # that (poses, states and the leader's state are latest-only subscriptions).
        def counted() -> int:
            now = status["tb3_1"]
            return sum(
                int(str(now.get(k, 0))) - int(str(before.get(k, 0)))
                for k in ("rejected", "bus_replaced")
            )

        try:
            await wait(lambda: counted() >= 0.95 * sent, 60, "the rejections to be counted")
        except AssertionError as exc:
            raise AssertionError(f"{exc}: {counted()} of {sent} counted") from None

        # The flood on tb3_1's own pose keys came at 14 times the mocap rate, and a latest
        # subscription delivers one sample a key a tick: while it lasted, the garbage could
        # replace most genuine poses before a tick read them, and the agent may have stopped
        # for want of a fresh pose, as it must (mode "no-pose"). Once it ends, the agent is
        # back in the formation, which is where it was.
        def back() -> bool:
            mode = status["tb3_1"].get("mode")
            return mode in ("informed", "consensus") and all(error(r) < 0.02 for r in robots)

        await wait(back, 10, "tb3_1 back in an unchanged formation")
        after = dict(status["tb3_1"])
        assert float(after["period_p50_ms"]) == pytest.approx(20.0, abs=1.0)  # type: ignore[arg-type]
        await bus.close()

    with three_robot_swarm(data, router_port, tmp_path) as procs:
        asyncio.run(main())
