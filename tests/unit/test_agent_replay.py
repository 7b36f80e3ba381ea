"""A running agent refuses replays and rollbacks after any silence, and follows a restart."""

from __future__ import annotations

import asyncio

from test_agent_runtime import CONFIG, KEYS, OFFSETS, publish_poses, running, wait_until

from swarm.freshness import new_epoch
from swarm.protocol import AgentState, Formation, LeaderState, encode

# Longer than every freshness timeout of the agent: the old rule forgot the last seq then.
SILENCE_S = max(CONFIG.timeouts.neighbour_s, CONFIG.timeouts.leader_extrapolate_s) + 0.3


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


def neighbour(seq: int, epoch: int, x: float, robot: str = "tb3_2") -> bytes:
    return encode(
        AgentState(
            robot=robot,
            seq=seq,
            epoch=epoch,
            stamp=1.0,
            xi=(x, 0.0, 0.0, 1.0),
            xi_rate=(0.0, 0.0, 0.0, 0.0),
            pose=(0.0, 0.0, 0.0),
            target=(0.0, 0.0),
            mode="consensus",
            informed=False,
        )
    )


def neighbour_x(rt: object, who: str = "tb3_2") -> float | None:
    rec = rt.states.get(who)  # type: ignore[attr-defined]
    return None if rec is None else float(rec.message.xi[0])


def test_a_replayed_neighbour_state_is_refused_after_silence_and_a_restart_followed() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, world):
            first = new_epoch()
            world.put(KEYS.state("tb3_2"), neighbour(50, first, 0.0))
            await wait_until(lambda: neighbour_x(rt) == 0.0)
            await asyncio.sleep(SILENCE_S)  # the neighbour falls silent
            stale = rt.counters.stale
            # A recording of the same session, older than what was taken: refused.
            world.put(KEYS.state("tb3_2"), neighbour(40, first, 9.0))
            await wait_until(lambda: rt.counters.stale == stale + 1)
            # The same message again: still refused, however long the silence.
            world.put(KEYS.state("tb3_2"), neighbour(50, first, 9.0))
            await wait_until(lambda: rt.counters.stale == stale + 2)
            assert neighbour_x(rt) == 0.0
            # The neighbour restarts (new epoch, numbering from 1): taken at once.
            restarted = new_epoch()
            assert restarted > first
            world.put(KEYS.state("tb3_2"), neighbour(1, restarted, 1.0))
            await wait_until(lambda: neighbour_x(rt) == 1.0)
            # Its previous session, replayed with a higher seq, is refused.
            world.put(KEYS.state("tb3_2"), neighbour(51, first, 9.0))
            await wait_until(lambda: rt.counters.stale == stale + 3)
            assert neighbour_x(rt) == 1.0
            # Each neighbour is judged on its own: tb3_4's first message is taken.
            world.put(KEYS.state("tb3_4"), neighbour(1, first, 4.0, robot="tb3_4"))
            await wait_until(lambda: neighbour_x(rt, "tb3_4") == 4.0)
            assert rt.counters.stale == stale + 3

    asyncio.run(main())


def test_a_replayed_leader_is_refused_after_silence_and_a_restarted_one_followed() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, world):
            first = new_epoch()
            world.put(KEYS.leader_state, leader(50, first, 0.0))
            await wait_until(lambda: rt.leader is not None)
            await asyncio.sleep(SILENCE_S)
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
