"""FaultyBus: a partitioned process neither hears nor is heard, and comes back whole."""

from __future__ import annotations

import asyncio

from swarm.bus import FaultyBus, MemoryBus, MemoryHub
from swarm.protocol import Fault, Keys, encode

KEYS = Keys()


async def settle() -> None:
    for _ in range(5):
        await asyncio.sleep(0)


def test_partition_cuts_both_ways_and_heals() -> None:
    async def main() -> None:
        hub = MemoryHub()
        other, control = MemoryBus(hub), MemoryBus(hub)
        cut = FaultyBus(MemoryBus(hub), KEYS.fault("tb3_2"))
        heard_by_cut: list[bytes] = []
        heard_by_other: list[bytes] = []
        members: dict[str, bool] = {}
        seen_by_cut: dict[str, bool] = {}
        cut.subscribe("x/**", lambda k, p: heard_by_cut.append(p))
        other.subscribe("y/**", lambda k, p: heard_by_other.append(p))
        other.watch_liveliness(KEYS.alive("*"), lambda k, a: members.__setitem__(k, a))
        cut.watch_liveliness(KEYS.alive("*"), lambda k, a: seen_by_cut.__setitem__(k, a))
        cut.declare_token(KEYS.alive("tb3_2"))
        other.declare_token(KEYS.alive("tb3_1"))
        await settle()
        assert members[KEYS.alive("tb3_2")] and seen_by_cut[KEYS.alive("tb3_1")]

        control.put(KEYS.fault("tb3_2"), encode(Fault(target="tb3_2", partitioned=True, stamp=0)))
        await settle()
        other.put("x/1", b"lost")
        cut.put("y/1", b"lost")
        await settle()
        assert heard_by_cut == [] and heard_by_other == []
        assert members[KEYS.alive("tb3_2")] is False  # the others see it leave ...
        assert seen_by_cut[KEYS.alive("tb3_1")] is False  # ... and it sees them leave

        control.put(KEYS.fault("tb3_2"), encode(Fault(target="tb3_2", partitioned=False, stamp=0)))
        await settle()
        other.put("x/2", b"back")
        cut.put("y/2", b"back")
        await settle()
        assert heard_by_cut == [b"back"] and heard_by_other == [b"back"]
        assert members[KEYS.alive("tb3_2")] and seen_by_cut[KEYS.alive("tb3_1")]
        assert cut.partitions == 1

    asyncio.run(main())


def test_a_malformed_fault_message_changes_nothing() -> None:
    async def main() -> None:
        hub = MemoryHub()
        cut = FaultyBus(MemoryBus(hub), KEYS.fault("tb3_2"))
        MemoryBus(hub).put(KEYS.fault("tb3_2"), b"\x00garbage")
        await settle()
        assert not cut.partitioned

    asyncio.run(main())
