"""A running agent refuses replays and rollbacks after any silence, and follows a restart."""

from __future__ import annotations

import asyncio

from test_agent_runtime import KEYS, OFFSETS, publish_poses, running, wait_until

from swarm.freshness import new_epoch
from swarm.protocol import Formation, LeaderState, encode


def leader(seq: int, epoch: int, x: float) -> bytes:
    return encode(
        LeaderState(
            seq=seq,
            epoch=epoch,
            stamp=1.0,
            formation="c",
            xi=(x, 0.0, 0.0, 1.0),
            xi_rate=(0.0, 0.0, 0.0, 0.0),
        )
    )


def test_a_replayed_leader_is_refused_after_silence_and_a_restarted_one_followed() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, world):
            first = new_epoch()
            world.put(KEYS.leader_state, leader(50, first, 0.0))
            await wait_until(lambda: rt.leader is not None)
            # Longer than every freshness timeout: the old rule forgot the last seq here.
            await asyncio.sleep(0.8)
            stale = rt.counters.stale
            world.put(KEYS.leader_state, leader(40, first, 9.0))
            await wait_until(lambda: rt.counters.stale == stale + 1)
            assert rt.leader is not None and rt.leader.message.xi[0] == 0.0  # type: ignore[attr-defined]
            # The leader restarts: a new epoch, numbering from 1 again; taken at once.
            restarted = new_epoch()
            assert restarted > first
            loop = asyncio.get_running_loop()
            sent = loop.time()
            world.put(KEYS.leader_state, leader(1, restarted, 1.0))
            await wait_until(lambda: rt.leader is not None and rt.leader.message.xi[0] == 1.0)  # type: ignore[attr-defined]
            assert loop.time() - sent < 1.0
            # And a replay of the old session is refused, however high its seq.
            world.put(KEYS.leader_state, leader(51, first, 9.0))
            await wait_until(lambda: rt.counters.stale == stale + 2)

    asyncio.run(main())


def test_a_formation_never_goes_back() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, world):
            poses = asyncio.create_task(publish_poses(world, "tb3_1", 0.5, 0.0, 0.0))
            epoch = new_epoch()
            newer = dict(OFFSETS, tb3_1=(0.7, 0.0))
            world.put(
                KEYS.leader_formation,
                encode(Formation(formation="c", version=2, epoch=epoch, offsets=newer)),
            )
            await wait_until(lambda: rt.formation_version == 2)
            await asyncio.sleep(0.8)
            stale = rt.counters.stale
            world.put(
                KEYS.leader_formation,
                encode(Formation(formation="c", version=1, epoch=epoch, offsets=OFFSETS)),
            )
            await wait_until(lambda: rt.counters.stale == stale + 1)
            assert rt.formation_version == 2 and rt.offset is not None and rt.offset[0] == 0.7
            poses.cancel()

    asyncio.run(main())
