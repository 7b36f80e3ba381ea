"""Valid-but-absurd inputs to a running agent: refused, counted, and the robot never pushed."""

from __future__ import annotations

import asyncio

import pytest
from test_agent_runtime import (
    KEYS,
    OFFSETS,
    formation_msg,
    publish_poses,
    running,
    wait_until,
)

from agent.runtime import AgentRuntime
from swarm.protocol import AgentState, Formation, LeaderState, encode

Vec4 = tuple[float, float, float, float]
REST: Vec4 = (0.0, 0.0, 0.0, 0.0)


def leader(seq: int, xi: Vec4, rate: Vec4 = REST, accel: Vec4 = REST) -> bytes:
    return encode(
        LeaderState(seq=seq, stamp=1.0, formation="c", xi=xi, xi_rate=rate, xi_accel=accel)
    )


def neighbour(seq: int, xi: Vec4, rate: Vec4 = REST) -> bytes:
    return encode(
        AgentState(
            robot="tb3_2",
            seq=seq,
            stamp=1.0,
            xi=xi,
            xi_rate=rate,
            pose=(0.0, 0.0, 0.0),
            target=(0.0, 0.0),
            mode="consensus",
            informed=False,
        )
    )


def within_limits(rt: AgentRuntime, sends: list[tuple[float, float]]) -> bool:
    for v, w in sends:
        left, right = rt.limits.wheel_speeds(v, w)
        if max(abs(left), abs(right)) > rt.limits.max_wheel_speed_mps + 1e-12:
            return False
    return True


HOSTILE_LEADER = {
    "far": ((1e6, 0.0, 0.0, 1.0), REST, REST, "position"),
    "scale0": ((0.0, 0.0, 0.0, 0.0), REST, REST, "scale"),
    "scale-1": ((0.0, 0.0, 0.0, -1.0), REST, REST, "scale"),
    "scale1e6": ((0.0, 0.0, 0.0, 1e6), REST, REST, "scale"),
    "fast": ((0.0, 0.0, 0.0, 1.0), (100.0, 0.0, 0.0, 0.0), REST, "rate"),
    "1e200": ((0.0, 0.0, 0.0, 1.0), (1e200, 0.0, 0.0, 0.0), REST, "rate"),
    "1e308accel": ((0.0, 0.0, 0.0, 1.0), REST, (1e308, 0.0, 0.0, 0.0), "accel"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE_LEADER))
def test_an_absurd_leader_is_refused_and_the_robot_stops_with_a_reason(case: str) -> None:
    xi, rate, accel, reason = HOSTILE_LEADER[case]

    async def main() -> None:
        async with running() as (rt, driver, world):
            world.put(KEYS.leader_formation, formation_msg())
            poses = asyncio.create_task(publish_poses(world, "tb3_1", 0.5, 0.0, 0.0))
            seq = 0
            # The genuine leader holds the formation where the robot already is.
            seq += 1
            world.put(KEYS.leader_state, leader(seq, (0.0, 0.0, 0.0, 1.0)))
            await wait_until(lambda: rt.mode == "informed")
            start = len(driver.sends)

            async def hostile() -> None:
                nonlocal seq
                while True:
                    seq += 1
                    world.put(KEYS.leader_state, leader(seq, xi, rate, accel))
                    await asyncio.sleep(0.02)

            attack = asyncio.create_task(hostile())
            await wait_until(lambda: rt.refusals.counts[reason] >= 5)
            await wait_until(lambda: rt.mode == "implausible", timeout=5.0)
            assert "leader" in rt.stop_reason and reason in rt.stop_reason
            assert rt.status_fields(0.0)[f"envelope_{reason}"] >= 5
            sends = driver.sends[start:]
            assert within_limits(rt, sends)
            # The robot sits in its slot: nothing refused may have pushed it (the hold band
            # allows a creep of a few mm/s at most).
            assert max(abs(v) for v, _ in sends) <= 0.02
            assert driver.sends[-1] == (0.0, 0.0)
            attack.cancel()
            poses.cancel()

    asyncio.run(main())


def test_an_absurd_offset_is_refused() -> None:
    async def main() -> None:
        async with running() as (rt, driver, world):
            poses = asyncio.create_task(publish_poses(world, "tb3_1", 0.5, 0.0, 0.0))
            bad = dict(OFFSETS, tb3_1=(1e6, 0.0))
            world.put(
                KEYS.leader_formation, encode(Formation(formation="c", version=1, offsets=bad))
            )
            world.put(KEYS.leader_state, leader(1, (0.0, 0.0, 0.0, 1.0)))
            await wait_until(lambda: rt.refusals.counts["offset"] == 1)
            await wait_until(lambda: rt.mode == "implausible", timeout=5.0)
            assert rt.offset is None
            assert set(driver.sends) == {(0.0, 0.0)}
            poses.cancel()

    asyncio.run(main())


def test_a_neighbour_1000_m_away_neither_drags_the_estimate_nor_stops_the_robot() -> None:
    async def main() -> None:
        async with running() as (rt, driver, world):
            world.put(KEYS.leader_formation, formation_msg())
            poses = asyncio.create_task(publish_poses(world, "tb3_1", 0.5, 0.0, 0.0))
            world.put(KEYS.leader_state, leader(1, (0.0, 0.0, 0.0, 1.0)))
            world.put(KEYS.alive("tb3_2"), b"")
            rt.on_alive(KEYS.alive("tb3_2"), True)
            await wait_until(lambda: rt.mode == "informed")
            for seq in range(1, 76):  # 1.5 s of lies, the neighbour 1000 m off (refused)
                world.put(KEYS.state("tb3_2"), neighbour(seq, (1000.0, 0.0, 0.0, 1.0)))
                await asyncio.sleep(0.02)
            assert rt.refusals.counts["position"] > 0
            # 3 m off (inside the arena bound, so believed): its pull is bounded.
            for seq in range(76, 151):
                world.put(KEYS.state("tb3_2"), neighbour(seq, (3.0, 0.0, 0.0, 1.0)))
                await asyncio.sleep(0.02)
            assert rt.counters.neighbour_clipped > 0
            assert rt.xi is not None and abs(rt.xi[0]) < 0.02
            assert rt.mode == "informed"
            assert within_limits(rt, driver.sends)
            poses.cancel()

    asyncio.run(main())


def test_an_own_pose_that_jumps_5_m_and_stays_holds_the_robot_before_it_drives() -> None:
    async def main() -> None:
        async with running() as (rt, driver, world):
            world.put(KEYS.leader_formation, formation_msg())
            poses = asyncio.create_task(publish_poses(world, "tb3_1", 0.5, 0.0, 0.0))
            world.put(KEYS.leader_state, leader(1, (0.0, 0.0, 0.0, 1.0)))
            await wait_until(lambda: rt.mode == "informed")
            poses.cancel()
            poses = asyncio.create_task(publish_poses(world, "tb3_1", 5.5, 0.0, 0.0))
            await wait_until(lambda: rt.mode == "pose-hold", timeout=5.0)
            at = len(driver.sends)
            await wait_until(lambda: rt.mode != "pose-hold", timeout=5.0)
            # Until the hold ends (the last tick seen may already drive again).
            held = driver.sends[at:-2]
            assert len(held) >= 20 and set(held) == {(0.0, 0.0)}
            assert rt.pose_filter.stats.resets >= 1
            assert within_limits(rt, driver.sends)
            poses.cancel()

    asyncio.run(main())


def test_a_short_re_lock_of_the_pose_filter_does_not_stop_the_robot() -> None:
    # A robot pushed or held by a contact: its measured pose leaves the prediction by a few
    # centimetres and stays there; the filter re-locks onto it, and the robot drives on.
    async def main() -> None:
        async with running() as (rt, _driver, world):
            world.put(KEYS.leader_formation, formation_msg())
            poses = asyncio.create_task(publish_poses(world, "tb3_1", 0.5, 0.0, 0.0))
            world.put(KEYS.leader_state, leader(1, (0.0, 0.0, 0.0, 1.0)))
            await wait_until(lambda: rt.mode == "informed")
            poses.cancel()
            resets = rt.pose_filter.stats.resets
            poses = asyncio.create_task(publish_poses(world, "tb3_1", 0.6, 0.05, 0.0))
            modes: set[str] = set()

            def relocked() -> bool:
                modes.add(rt.mode)
                return rt.pose_filter.stats.resets > resets

            await wait_until(relocked, timeout=5.0)
            for _ in range(25):  # half a second of ticks after the re-lock
                modes.add(rt.mode)
                await asyncio.sleep(0.02)
            assert "pose-hold" not in modes
            poses.cancel()

    asyncio.run(main())
