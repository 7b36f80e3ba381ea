"""The agent process on an in-memory bus with a fake driver: modes, bad input, commands."""

from __future__ import annotations

import asyncio
import itertools
import math
import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

import msgpack
import pytest

from agent.inputs import FRAME_CUT_MARGIN_M
from agent.runtime import AgentRuntime
from swarm.bus import FaultyBus, MemoryBus, MemoryHub
from swarm.config import SwarmConfig, default_config, parse_config
from swarm.protocol import (
    AgentState,
    Command,
    Formation,
    Keys,
    LeaderState,
    Pose,
    PoseFrame,
    Status,
    decode,
    encode,
    pose_frame_messages,
)
from swarm.ticker import wall_clock_at
from tb3_driver.base import Telemetry, Watchdog
from tb3_driver.sim import SimDriver

# tb3_1 is informed; on the 4-ring its neighbours are tb3_2 and tb3_4, tb3_3 is not one.
CONFIG: SwarmConfig = parse_config(default_config(4))
KEYS = Keys(CONFIG.name)
OFFSETS = {"tb3_1": (0.5, 0.0), "tb3_2": (0.0, 0.5), "tb3_3": (-0.5, 0.0), "tb3_4": (0.0, -0.5)}


class FakeDriver:
    def __init__(self, name: str) -> None:
        self.name = name
        self.sends: list[tuple[float, float]] = []
        self.started = False
        self.stopped = False

    async def start(self) -> None:
        self.started = True

    def send(self, v: float, w: float) -> None:
        self.sends.append((v, w))

    async def stop(self) -> None:
        self.stopped = True
        self.sends.append((0.0, 0.0))

    def telemetry(self) -> Telemetry:
        return Telemetry()


async def wait_until(cond: Callable[[], bool], timeout: float = 3.0) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not cond():
        if loop.time() > deadline:
            raise AssertionError("condition not met before the deadline")
        await asyncio.sleep(0.005)


@asynccontextmanager
async def running(
    robot: str = "tb3_1", driver: Any = None
) -> AsyncIterator[tuple[AgentRuntime, Any, MemoryBus]]:
    """An agent running on its own bus; a second bus on the same hub plays everyone else."""
    hub = MemoryHub()
    bus, world = MemoryBus(hub), MemoryBus(hub)
    driver = driver if driver is not None else FakeDriver(robot)
    rt = AgentRuntime(bus, CONFIG, robot, driver)
    stop = asyncio.Event()
    task = asyncio.create_task(rt.run(stop))
    try:
        await wait_until(lambda: rt.ticker.stats.ticks > 0)
        yield rt, driver, world
    finally:
        stop.set()
        await asyncio.wait_for(task, timeout=3.0)
        await world.close()
        await bus.close()


def pose_msg(robot: str, frame: int, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> bytes:
    return encode(Pose(robot=robot, x=x, y=y, yaw=yaw, stamp=1.0, frame=frame))


def state_msg(robot: str, seq: int = 1) -> bytes:
    return encode(
        AgentState(
            robot=robot,
            seq=seq,
            stamp=1.0,
            xi=(0.0, 0.0, 0.0, 1.0),
            xi_rate=(0.0, 0.0, 0.0, 0.0),
            pose=(0.0, 0.0, 0.0),
            target=(0.0, 0.0),
            mode="consensus",
            informed=False,
        )
    )


def leader_msg(seq: int, xi: tuple[float, float, float, float]) -> bytes:
    return encode(
        LeaderState(seq=seq, stamp=1.0, formation="circle", xi=xi, xi_rate=(0.0, 0.0, 0.0, 0.0))
    )


def formation_msg() -> bytes:
    return encode(Formation(formation="circle", version=1, offsets=OFFSETS))


async def publish_poses(
    world: MemoryBus,
    robot: str,
    x: float,
    y: float,
    yaw: float,
    frames: bool = True,
    sent_at: list[float] | None = None,
) -> None:
    """As the mocap bridge does (`frames=False`: a source that publishes only pose/<robot>)."""
    frame = 0
    while True:
        frame += 1
        if sent_at is not None:
            sent_at.append(time.monotonic())
        if frames:
            for key, payload in pose_frame_messages(
                KEYS, "mocap", frame, 1.0, {robot: (x, y, yaw)}
            ):
                world.put(key, payload)
        else:
            world.put(KEYS.pose(robot), pose_msg(robot, frame, x, y, yaw))
        await asyncio.sleep(0.02)


def test_without_a_pose_it_sends_zero_and_says_no_pose() -> None:
    async def main() -> None:
        statuses: list[Status] = []
        async with running() as (rt, driver, world):
            world.subscribe(KEYS.status("tb3_1"), lambda k, p: statuses.append(decode(p, Status)))
            await wait_until(lambda: len(driver.sends) >= 5 and len(statuses) >= 1)
            assert driver.started
            assert rt.mode == "no-pose"
            assert set(driver.sends) == {(0.0, 0.0)}
            assert statuses[-1].fields["mode"] == "no-pose"
            assert statuses[-1].role == "agent"
        assert driver.stopped and driver.sends[-1] == (0.0, 0.0)
        assert rt.mode == "stopped"

    asyncio.run(main())


def test_with_a_pose_but_no_formation_it_waits() -> None:
    async def main() -> None:
        async with running() as (rt, driver, world):
            poses = asyncio.create_task(publish_poses(world, "tb3_1", 0.0, 0.0, 0.0))
            await wait_until(lambda: rt.mode == "no-formation")
            assert set(driver.sends) == {(0.0, 0.0)}
            poses.cancel()

    asyncio.run(main())


def test_malformed_payloads_are_counted_and_the_loop_keeps_ticking() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, world):
            bad_pose = msgpack.packb({"schema": 1, "type": "pose", "robot": "tb3_1", "x": math.nan})
            # Poses, states and the leader's state are latest-only subscriptions: each bad
            # sample on one key is handed in once the one before it was taken.
            world.put(KEYS.pose("tb3_1"), bad_pose)
            await wait_until(lambda: rt.counters.rejected == 1)
            world.put(KEYS.pose("tb3_1"), b"\xc1\xc1 not msgpack")
            world.put(KEYS.state("tb3_2"), encode(Formation(formation="x", version=1, offsets={})))
            world.put(KEYS.leader_state, b"")
            world.put(KEYS.leader_formation, b"\x00" * 70_000)
            await wait_until(lambda: rt.counters.rejected == 5)
            ticks = rt.ticker.stats.ticks
            await wait_until(lambda: rt.ticker.stats.ticks >= ticks + 5)
            assert rt.pose is None and rt.leader is None and rt.states == {}
            assert rt.status_fields(0.0)["rejected"] == 5

    asyncio.run(main())


def test_spoofed_states_and_poses_are_counted() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, world):
            # A neighbour's key carrying another robot's name.
            world.put(KEYS.state("tb3_2"), state_msg("tb3_4"))
            # Someone else's pose on this robot's pose key.
            world.put(KEYS.pose("tb3_1"), pose_msg("tb3_2", 1))
            await wait_until(lambda: rt.counters.spoofed == 2)
            # A non-neighbour is not even subscribed to; handed in directly, it is refused.
            world.put(KEYS.state("tb3_3"), state_msg("tb3_3"))
            rt.on_state(KEYS.state("tb3_3"), state_msg("tb3_3"))
            assert rt.counters.spoofed == 3
            # A genuine neighbour's state is kept.
            world.put(KEYS.state("tb3_2"), state_msg("tb3_2"))
            await wait_until(lambda: "tb3_2" in rt.states)
            assert set(rt.states) == {"tb3_2"} and rt.pose is None
            assert rt.counters.spoofed == 3 and rt.counters.rejected == 0

    asyncio.run(main())


def frame_msg(frame: int, poses: dict[str, tuple[float, float, float]]) -> bytes:
    return encode(PoseFrame(source="mocap", frame=frame, stamp=1.0, poses=poses))


def test_a_pose_frame_gives_every_robot_and_our_own_pose_once() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, world):
            mine, other = (0.1, 0.2, 0.3), (0.5, 0.0, 1.0)
            world.put(KEYS.poses("mocap"), frame_msg(7, {"tb3_1": mine, "tb3_3": other}))
            await wait_until(lambda: rt.pose is not None and "tb3_3" in rt.others)
            assert rt.pose is not None and isinstance(rt.pose.message, Pose)
            assert (rt.pose.message.x, rt.pose.message.frame) == (0.1, 7)
            assert rt.others["tb3_3"].yaw == 1.0
            # The same frame again by the per-robot key is nothing new, and no fault.
            rt.on_pose(KEYS.pose("tb3_1"), pose_msg("tb3_1", 7, 9.0))
            assert rt.pose.message.x == 0.1 and rt.counters.stale == 0  # type: ignore[attr-defined]
            world.put(KEYS.pose("tb3_1"), pose_msg("tb3_1", 8, 0.15))
            await wait_until(lambda: rt.pose is not None and rt.pose.message.frame == 8)  # type: ignore[attr-defined]
            assert rt.counters.stale == 0
            # A replay on the frame key is stale; a name outside the swarm is spoofed.
            # (One at a time: the subscription is latest-only.)
            world.put(KEYS.poses("mocap"), frame_msg(7, {"tb3_3": other}))
            await wait_until(lambda: rt.counters.stale == 1)
            world.put(KEYS.poses("mocap"), frame_msg(9, {"intruder": other}))
            await wait_until(lambda: rt.counters.spoofed == 1)
            assert "intruder" not in rt.others

    asyncio.run(main())


def test_a_frame_under_another_sources_key_is_spoofed_and_an_unnumbered_one_not_doubled() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, world):
            rt.on_frame(
                KEYS.poses("mocap"),
                encode(
                    PoseFrame(source="world", frame=1, stamp=1.0, poses={"tb3_3": (0.0, 0.0, 0.0)})
                ),
            )
            assert rt.counters.spoofed == 1 and "tb3_3" not in rt.others
            # Frame number 0 cannot be told apart from the per-robot copy: our own pose is
            # taken from pose/<self> only, the others from the frame.
            rt.on_frame(
                KEYS.poses("mocap"),
                encode(
                    PoseFrame(
                        source="mocap",
                        frame=0,
                        stamp=1.0,
                        poses={"tb3_1": (0.1, 0.0, 0.0), "tb3_3": (0.5, 0.0, 0.0)},
                    )
                ),
            )
            assert rt.pose is None and "tb3_3" in rt.others
            # A pose of another robot on its own key does not reach us at all.
            world.put(KEYS.pose("tb3_2"), pose_msg("tb3_2", 1))
            world.put(KEYS.pose("tb3_1"), pose_msg("tb3_1", 0, 0.1))
            await wait_until(lambda: rt.pose is not None)
            assert "tb3_2" not in rt.others

    asyncio.run(main())


def test_the_others_velocities_are_timed_by_when_their_frames_were_taken() -> None:
    # A robot driving at 0.2 m/s, seen in two frames; the second spent 80 ms on its way.
    # Timed by receipt, its velocity would read about a third slow (and frames that arrive
    # in a burst, fast); timed by the frame's stamp (latency bounded), it reads 0.2 m/s.
    # Positions follow the stamps, so a pause of the test between the calls changes nothing.
    async def main() -> None:
        async with running() as (rt, _driver, _world):
            loop = asyncio.get_running_loop()
            first = time.time()
            rt.on_frame(KEYS.poses("mocap"), frame_at(1, 0.5, first))
            start = loop.time()
            while loop.time() < start + 0.25:
                await asyncio.sleep(0.01)
            late = time.time() - 0.08
            rt.on_frame(KEYS.poses("mocap"), frame_at(2, 0.5 + 0.2 * (late - first), late))
            velocity = rt.motion.velocity("tb3_3", loop.time())
            assert velocity is not None
            assert velocity == pytest.approx((0.2, 0.0), abs=0.02)  # by receipt: about 0.14

    asyncio.run(main())


def frame_at(number: int, x: float, stamp: float) -> bytes:
    return encode(
        PoseFrame(source="mocap", frame=number, stamp=stamp, poses={"tb3_3": (x, 0.0, 0.0)})
    )


def test_an_age_adds_the_transit_from_the_stamp_within_its_bound() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, _world):
            loop = asyncio.get_running_loop()
            now = loop.time()
            received = now - 0.05  # held 50 ms since it came
            came = wall_clock_at(received)
            bound = CONFIG.estimator.max_latency_s
            assert rt._age(received, now, came - 0.03) == pytest.approx(0.08, abs=1e-3)
            assert rt._age(received, now, came - 5.0) == pytest.approx(0.05 + bound, abs=1e-3)
            assert rt._age(received, now, came + 5.0) == pytest.approx(0.05, abs=1e-3)

    asyncio.run(main())


def test_a_source_that_restarts_its_frame_numbers_is_followed_once_the_old_ones_are_stale() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, _world):
            loop = asyncio.get_running_loop()
            frame = {"tb3_3": (0.5, 0.0, 0.0)}
            rt.on_frame(KEYS.poses("mocap"), frame_msg(9000, frame))
            rt.on_frame(KEYS.poses("mocap"), frame_msg(1, frame))  # Motive restarted
            assert rt.counters.stale == 1
            restart_at = loop.time() + CONFIG.timeouts.pose_s
            while loop.time() <= restart_at:
                await asyncio.sleep(0.02)
            rt.on_frame(KEYS.poses("mocap"), frame_msg(2, {"tb3_3": (0.6, 0.0, 0.0)}))
            seen = rt.others["tb3_3"]
            assert (seen.frame, seen.x) == (2, 0.6)
            assert rt.counters.stale == 1

    asyncio.run(main())


def test_with_its_own_pose_but_no_frames_the_robot_does_not_move() -> None:
    # A source that publishes only pose/<robot> (or a frame key the access control denies)
    # would leave the safety filter blind to the other robots.
    async def main() -> None:
        async with running() as (rt, driver, world):
            world.put(KEYS.leader_formation, formation_msg())
            world.put(KEYS.leader_state, leader_msg(1, (0.0, 0.0, 0.0, 1.0)))
            poses = asyncio.create_task(publish_poses(world, "tb3_1", 0.0, 0.0, 0.0, frames=False))
            await wait_until(lambda: rt.mode == "no-frames")
            assert "pose frame" in rt.stop_reason
            assert all(v == 0.0 and w == 0.0 for v, w in driver.sends)
            poses.cancel()
            poses = asyncio.create_task(publish_poses(world, "tb3_1", 0.0, 0.0, 0.0))
            await wait_until(
                lambda: rt.mode == "informed" and any(v != 0.0 for v, _ in driver.sends)
            )
            poses.cancel()

    asyncio.run(main())


def test_replayed_messages_are_counted_as_stale() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, world):
            # Latest-only subscriptions: the replay is sent once the original was taken.
            world.put(KEYS.pose("tb3_1"), pose_msg("tb3_1", 5))
            world.put(KEYS.state("tb3_2"), state_msg("tb3_2", seq=3))
            world.put(KEYS.leader_state, leader_msg(4, (0.0, 0.0, 0.0, 1.0)))
            await wait_until(
                lambda: rt.pose is not None and "tb3_2" in rt.states and rt.leader is not None
            )
            world.put(KEYS.pose("tb3_1"), pose_msg("tb3_1", 5))
            world.put(KEYS.state("tb3_2"), state_msg("tb3_2", seq=2))
            world.put(KEYS.leader_state, leader_msg(4, (9.0, 0.0, 0.0, 1.0)))
            await wait_until(lambda: rt.counters.stale == 3)
            assert rt.leader is not None
            assert isinstance(rt.leader.message, LeaderState)
            assert rt.leader.message.xi[0] == 0.0

    asyncio.run(main())


def test_with_pose_formation_and_leader_it_drives_toward_the_target() -> None:
    async def main() -> None:
        states: list[AgentState] = []
        async with running() as (rt, driver, world):
            world.subscribe(KEYS.state("tb3_1"), lambda k, p: states.append(decode(p, AgentState)))
            world.put(KEYS.leader_formation, formation_msg())
            # The robot sits at the origin facing +x; its target (offset (0.5, 0)) about the
            # leader's centre (1, 0) is at (1.5, 0): straight ahead.
            sent_at: list[float] = []
            poses = asyncio.create_task(
                publish_poses(world, "tb3_1", 0.0, 0.0, 0.0, sent_at=sent_at)
            )
            world.put(KEYS.leader_state, leader_msg(1, (1.0, 0.0, 0.0, 1.0)))
            await wait_until(lambda: rt.mode == "informed" and len(driver.sends) > 0)
            await wait_until(lambda: driver.sends[-1][0] > 0.05)
            v, w = driver.sends[-1]
            assert abs(w) < 1e-6
            assert 0.0 < rt.target[0] <= 1.5 + 1e-9
            assert abs(rt.target[1]) < 1e-9
            # The estimate converges on the leader's: the target closes in on (1.5, 0).
            await wait_until(lambda: abs(rt.target[0] - 1.5) < 0.05, timeout=10.0)
            assert rt.xi is not None and abs(rt.xi[0] - 1.0) < 0.05
            assert states and states[-1].informed and states[-1].mode == "informed"
            # The published pose is the filter's estimate. This robot is commanded forward
            # but measured still (a stuck robot), so the estimate runs ahead of the
            # measurements by at most what the commands predict over the longest gap between
            # two poses (a loaded machine stretches the gaps), and no further.
            gap = max(b - a for a, b in itertools.pairwise(sent_at))
            ahead = 0.05 + rt.limits.max_linear_mps * gap
            assert states[-1].pose == pytest.approx((0.0, 0.0, 0.0), abs=ahead)
            # Every command stays inside the Burger's wheel limits.
            for v, w in driver.sends:
                left, right = rt.limits.wheel_speeds(v, w)
                assert max(abs(left), abs(right)) <= rt.limits.max_wheel_speed_mps + 1e-12
            poses.cancel()
        assert driver.sends[-1] == (0.0, 0.0)

    asyncio.run(main())


def test_the_first_estimate_takes_the_formations_start_heading_and_scale() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, world):
            start = (3.0, -2.0, math.pi / 2, 0.5)
            world.put(
                KEYS.leader_formation,
                encode(Formation(formation="circle", version=1, offsets=OFFSETS, start=start)),
            )
            poses = asyncio.create_task(publish_poses(world, "tb3_1", 1.0, 1.0, 0.0))
            await wait_until(lambda: rt.xi is not None)
            assert rt.xi is not None
            # Only the position comes from the robot's pose: its target is where it stands.
            assert rt.xi[2:] == pytest.approx([math.pi / 2, 0.5])
            assert rt.xi[:2] == pytest.approx([1.0, 0.75], abs=0.01)
            poses.cancel()

    asyncio.run(main())


def test_a_blind_agent_stops_but_keeps_estimating_and_relaying() -> None:
    async def main() -> None:
        states: list[AgentState] = []
        async with running() as (rt, driver, world):
            world.subscribe(KEYS.state("tb3_1"), lambda k, p: states.append(decode(p, AgentState)))
            world.put(KEYS.leader_formation, formation_msg())
            poses = asyncio.create_task(publish_poses(world, "tb3_1", 0.0, 0.0, 0.0))
            world.put(KEYS.leader_state, leader_msg(1, (1.0, 0.0, 0.0, 1.0)))
            await wait_until(lambda: rt.mode == "informed")
            poses.cancel()
            await wait_until(lambda: rt.mode == "no-pose")
            blind_from = len(driver.sends)
            # The leader moves on while the robot is blind: the estimate follows it, and the
            # state the neighbours read says so, while the wheels stay still.
            seq = 2
            while not (states and states[-1].mode == "no-pose" and states[-1].xi[0] > 1.95):
                assert seq < 1000, "the blind agent's estimate did not follow the leader"
                world.put(KEYS.leader_state, leader_msg(seq, (2.0, 0.0, 0.0, 1.0)))
                seq += 1
                await asyncio.sleep(0.02)
            assert rt.mode == "no-pose"
            assert set(driver.sends[blind_from:]) == {(0.0, 0.0)}

    asyncio.run(main())


def test_a_neighbour_counts_only_while_its_liveliness_token_is_up() -> None:
    async def main() -> None:
        async with running(robot="tb3_2") as (rt, _driver, world):
            world.put(KEYS.leader_formation, formation_msg())
            poses = asyncio.create_task(publish_poses(world, "tb3_2", 0.0, 0.5, 0.0))

            async def neighbour_states() -> None:
                seq = 0
                while True:
                    seq += 1
                    world.put(KEYS.state("tb3_1"), state_msg("tb3_1", seq))
                    await asyncio.sleep(0.02)

            states = asyncio.create_task(neighbour_states())
            await wait_until(lambda: rt.mode == "alone")  # heard, but not known to be alive
            token = world.declare_token(KEYS.alive("tb3_1"))
            await wait_until(lambda: rt.mode == "consensus")
            assert rt.status_fields(rt._now())["neighbours_alive"] == 1
            token.close()
            await wait_until(lambda: rt.mode == "alone")
            assert "tb3_1" not in rt.alive
            states.cancel()
            poses.cancel()

    asyncio.run(main())


def test_an_uninformed_agent_ignores_the_leader() -> None:
    async def main() -> None:
        async with running(robot="tb3_3") as (rt, _driver, world):
            world.put(KEYS.leader_state, leader_msg(1, (1.0, 0.0, 0.0, 1.0)))
            world.put(KEYS.leader_formation, formation_msg())
            poses = asyncio.create_task(publish_poses(world, "tb3_3", 0.0, 0.0, 0.0))
            await wait_until(lambda: rt.mode == "alone")
            assert not rt.informed
            # Alone, it holds the bumpless start: its target is where it stands.
            assert abs(rt.target[0]) < 1e-9 and abs(rt.target[1]) < 1e-9
            poses.cancel()

    asyncio.run(main())


def test_sim_driver_behind_a_watchdog_publishes_commands() -> None:
    async def main() -> None:
        hub = MemoryHub()
        bus, world = MemoryBus(hub), MemoryBus(hub)
        commands: list[Command] = []
        world.subscribe(KEYS.cmd("tb3_1"), lambda k, p: commands.append(decode(p, Command)))
        driver = Watchdog(SimDriver("tb3_1", bus, CONFIG.name), timeout_s=0.3)
        rt = AgentRuntime(bus, CONFIG, "tb3_1", driver)
        stop = asyncio.Event()
        task = asyncio.create_task(rt.run(stop))
        await wait_until(lambda: len(commands) >= 3)
        assert all(c.robot == "tb3_1" and (c.v, c.w) == (0.0, 0.0) for c in commands)
        assert [c.seq for c in commands] == sorted(c.seq for c in commands)
        stop.set()
        await asyncio.wait_for(task, timeout=3.0)
        await wait_until(lambda: rt.mode == "stopped")
        n = len(commands)
        await wait_until(lambda: len(commands) >= n)
        assert (commands[-1].v, commands[-1].w) == (0.0, 0.0)
        await world.close()
        await bus.close()

    asyncio.run(main())


def test_a_frame_gives_the_safety_filter_only_the_robots_near_enough_to_matter() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, _world):
            cut = CONFIG.safety.sensing_range_m + FRAME_CUT_MARGIN_M
            me = (1.0, 1.0, 0.0)
            near = (1.0 + cut - 0.01, 1.0, 0.0)
            far = (1.0, 1.0 + cut + 0.01, 0.0)
            rt.on_frame(KEYS.poses("mocap"), frame_msg(1, {"tb3_1": me, "tb3_2": near}))
            rt.on_frame(KEYS.poses("mocap"), frame_msg(2, {"tb3_1": me, "tb3_3": far}))
            assert set(rt.others) == {"tb3_2"}
            # One that leaves the cut is forgotten, not kept where it was last seen.
            rt.on_frame(KEYS.poses("mocap"), frame_msg(3, {"tb3_1": me, "tb3_2": far}))
            assert rt.others == {}
            # Without our own pose in the frame there is nothing to cut by: all are taken.
            rt.on_frame(KEYS.poses("mocap"), frame_msg(4, {"tb3_3": far}))
            assert set(rt.others) == {"tb3_3"}

    asyncio.run(main())


class CountingBus(MemoryBus):
    """A memory bus that counts like the Zenoh one (which alone skips or loses samples)."""

    replaced = 5
    overflowed = 2
    handler_errors = 1


def test_status_reports_what_the_bus_skipped_or_lost_when_it_counts_it() -> None:
    async def main() -> None:
        hub = MemoryHub()
        counted = {"bus_replaced": 5, "bus_overflowed": 2, "bus_handler_errors": 1}
        for bus in (CountingBus(hub), FaultyBus(CountingBus(hub), KEYS.fault("tb3_1"))):
            fields = AgentRuntime(bus, CONFIG, "tb3_1", FakeDriver("tb3_1")).status_fields(0.0)
            assert {k: fields[k] for k in counted} == counted
        plain = AgentRuntime(MemoryBus(hub), CONFIG, "tb3_2", FakeDriver("tb3_2"))
        assert not set(counted) & set(plain.status_fields(0.0))

    asyncio.run(main())  # a FaultyBus subscribes to its fault key on a running loop


def test_a_frame_with_an_absurdly_far_robot_still_gives_the_others() -> None:
    async def main() -> None:
        async with running() as (rt, _driver, world):
            # Finite, so the wire lets it through; squared by a power it would overflow.
            far = {"tb3_1": (0.0, 0.0, 0.0), "tb3_2": (1e200, 0.0, 0.0), "tb3_3": (0.3, 0.3, 0.0)}
            world.put(KEYS.poses("mocap"), frame_msg(1, far))
            await wait_until(lambda: "tb3_3" in rt.others)
            assert "tb3_2" not in rt.others  # beyond the frame cut, as any far robot

    asyncio.run(main())
