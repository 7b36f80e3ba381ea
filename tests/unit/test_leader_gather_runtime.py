"""The leader process on a memory bus: slot assignment, the gathering gate, the pace."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

import numpy as np
import pytest

from leader.avoid import AvoidRule
from leader.catalog import resolve
from leader.pace import PaceRule
from leader.runtime import LeaderRuntime
from swarm.bus import Handler, MemoryBus
from swarm.bus._memory import _Sub
from swarm.geometry import formation_points
from swarm.protocol import Formation, Keys, LeaderState, PoseFrame, Status, decode, encode

ROBOTS = ["tb3_1", "tb3_2", "tb3_3", "tb3_4"]
KEYS = Keys("t")


def test_template_waits_for_poses_then_assigns_nearest_slots_and_the_clock_waits_for_them() -> None:
    async def main() -> None:
        bus = MemoryBus()
        templates: list[Formation] = []
        bus.subscribe(KEYS.leader_formation, lambda k, p: templates.append(decode(p, Formation)))
        plan = resolve("f4-rotating-circle", ROBOTS)
        rt = LeaderRuntime(bus, KEYS, plan, ROBOTS, 20.0, wait_for_robots=False)
        xi0 = plan.reference.sample(0.0).xi
        file_slots = {
            r: tuple(formation_points(xi0, np.array([plan.offsets[r]]))[0]) for r in ROBOTS
        }

        rt.tick(0.0)
        await asyncio.sleep(0)
        assert templates == [] and not rt.started  # no poses yet: no template, no clock

        # Every robot stands next to the slot the file gave the robot "after" it.
        for i, r in enumerate(ROBOTS):
            x, y = file_slots[ROBOTS[(i + 1) % 4]]
            rt.positions[r] = (x + 0.3, y, 0.0)
        rt.tick(0.05)
        await asyncio.sleep(0)
        assert len(templates) == 1
        for i, r in enumerate(ROBOTS):
            assert templates[0].offsets[r] == pytest.approx(plan.offsets[ROBOTS[(i + 1) % 4]])
        assert templates[0].start == pytest.approx(tuple(xi0))  # the frame agents start in
        assert not rt.started  # 0.3 m out: not gathered

        # In their (assigned) slots, fresh, for the hold time: the clock starts.
        now = 0.1
        while now < 1.3:
            for i, r in enumerate(ROBOTS):
                x, y = file_slots[ROBOTS[(i + 1) % 4]]
                rt.positions[r] = (x + 0.01, y, now)
            rt.tick(now)
            if now < 1.05:
                assert not rt.started
            now += 0.05
        assert rt.started and rt.gate is not None and not rt.gate.timed_out
        assert rt.gate.waited_s(now) == pytest.approx(1.05, abs=0.06)
        await bus.close()

    asyncio.run(main())


def test_a_plan_without_gathering_starts_at_once_in_file_order() -> None:
    async def main() -> None:
        bus = MemoryBus()
        templates: list[Formation] = []
        bus.subscribe(KEYS.leader_formation, lambda k, p: templates.append(decode(p, Formation)))
        plan = resolve("f5-rotating-line", ROBOTS)
        assert plan.gather is None
        rt = LeaderRuntime(bus, KEYS, plan, ROBOTS, 20.0, wait_for_robots=False)
        rt.tick(0.0)
        await asyncio.sleep(0)
        assert rt.started
        for r in ROBOTS:
            assert templates[0].offsets[r] == pytest.approx(plan.offsets[r])
        assert templates[0].start == pytest.approx(tuple(plan.reference.sample(0.0).xi))
        await bus.close()

    asyncio.run(main())


def test_the_reference_comes_to_rest_while_a_robot_is_blind_and_goes_on_after() -> None:
    async def main() -> None:
        bus = MemoryBus()
        plan = resolve("f5-rotating-line", ROBOTS)  # moving, no gathering
        rule = PaceRule(after_s=0.25, ramp_s=0.25, give_up_s=5.0, resume_s=0.25)
        rt = LeaderRuntime(bus, KEYS, plan, ROBOTS, 20.0, wait_for_robots=False, pace=rule)
        assert rt.pace is not None

        def see(robots: list[str], now: float) -> None:
            for r in robots:
                rt.positions[r] = (0.0, 0.0, now)

        now = 0.0
        while now < 2.0:  # everyone seen: the trajectory runs at full pace
            see(ROBOTS, now)
            rt.tick(now)
            now += 0.05
        running = rt.pace.tau
        assert running == pytest.approx(now - 0.05, abs=1e-9)
        while now < 4.0:  # tb3_3 goes blind from t = 2
            see(["tb3_1", "tb3_2", "tb3_4"], now)
            rt.tick(now)
            now += 0.05
        assert rt.holding_for == ["tb3_3"] and rt.pace.pace == 0.0
        # It ran on for the 0.25 s before it noticed and half of the 0.25 s ramp.
        assert rt.pace.tau == pytest.approx(running + 0.05 + 0.25 + 0.125, abs=0.06)
        held = rt.pace.tau
        see(ROBOTS, now)
        rt.tick(now)
        assert rt.holding_for == [] and rt.pace.pace > 0.0 and rt.pace.tau > held
        await bus.close()

    asyncio.run(main())


def test_a_static_formation_starts_once_assigned_without_waiting_for_the_robots() -> None:
    async def main() -> None:
        bus = MemoryBus()
        plan = resolve("f1-circle", ROBOTS)
        rt = LeaderRuntime(bus, KEYS, plan, ROBOTS, 20.0, wait_for_robots=False)
        for i, r in enumerate(ROBOTS):
            rt.positions[r] = (3.0 + i, 3.0, 0.0)  # far from every slot
        rt.tick(0.0)
        assert rt.assignment == "nearest slots" and rt.started
        await bus.close()

    asyncio.run(main())


def test_a_static_plan_is_not_paced() -> None:
    plan = resolve("f1-circle", ROBOTS)
    rt = LeaderRuntime(MemoryBus(), KEYS, plan, ROBOTS, 20.0, pace=PaceRule())
    assert rt.pace is None


def test_a_robot_that_dies_on_the_ring_is_not_waited_for_and_the_ring_widens_round_it() -> None:
    async def main() -> None:
        bus = MemoryBus()
        states: list[LeaderState] = []
        bus.subscribe(KEYS.leader_state, lambda k, p: states.append(decode(p, LeaderState)))
        plan = resolve("f4-rotating-circle", ROBOTS)  # a turning ring: slots sweep the floor
        rt = LeaderRuntime(
            bus, KEYS, plan, ROBOTS, 20.0, wait_for_robots=False, pace=PaceRule(), avoid=AvoidRule()
        )
        for r in ROBOTS:
            rt._on_alive(KEYS.alive(r), True)
        xi0 = plan.reference.sample(0.0).xi
        slots = {r: tuple(formation_points(xi0, np.array([plan.offsets[r]]))[0]) for r in ROBOTS}
        dead = ROBOTS[0]
        now = 0.0
        while now < 12.0:
            if rt.started and not rt.dead:
                rt._on_alive(KEYS.alive(dead), False)  # its agent dies; the body stays in view
                assert rt.dead == {dead}
            for r in ROBOTS:
                # Everyone on their starting slots is good enough here: only the dead body's
                # position matters to the re-planning, and every pose is fresh.
                rt.positions[r] = (slots[r][0], slots[r][1], now)
            rt.tick(now)
            await asyncio.sleep(0)
            now += 0.05
        assert rt.started and rt.holding_for == []  # the dead robot's pose holds nobody
        assert rt.avoider is not None
        plan_now = rt.avoider.decision
        assert plan_now.ramp.k_to != 1.0
        assert plan_now.clearance_m >= AvoidRule().clearance_m
        # The published scale follows the ramp, and its rate carries the ramp's derivative.
        assert states[-1].xi[3] == pytest.approx(xi0[3] * plan_now.ramp.factor(now - 0.05))
        assert any(abs(s.xi_rate[3]) > 0 for s in states)
        await bus.close()

    asyncio.run(main())


def test_the_leader_reads_robot_positions_from_pose_frames() -> None:
    async def main() -> None:
        bus = MemoryBus()
        plan = resolve("f5-rotating-line", ROBOTS)
        rt = LeaderRuntime(bus, KEYS, plan, ROBOTS, 20.0, wait_for_robots=False, pace=PaceRule())
        stop = asyncio.Event()
        task = asyncio.create_task(rt.run(stop))
        spoofed = PoseFrame(source="world", frame=2, stamp=1.0, poses={"tb3_1": (7.0, 7.0, 0.0)})
        rt._on_frame(KEYS.poses("mocap"), encode(spoofed))  # under another source's key
        assert rt.positions == {}
        poses = {"tb3_2": (0.5, -0.25, 1.0), "stranger": (9.0, 9.0, 0.0)}
        frame = PoseFrame(source="mocap", frame=3, stamp=1.0, poses=poses)
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 3.0
        while "tb3_2" not in rt.positions:
            assert loop.time() < deadline, "the frame never reached the leader"
            bus.put(KEYS.poses("mocap"), encode(frame))
            await asyncio.sleep(0.01)
        assert rt.positions["tb3_2"][:2] == (0.5, -0.25)
        assert set(rt.positions) == {"tb3_2"}  # a name outside the swarm is ignored
        stop.set()
        await asyncio.wait_for(task, 3.0)
        await bus.close()

    asyncio.run(main())


class DrainedBus(MemoryBus):
    """Records when the leader asks to read its inputs itself, and each time it does."""

    def __init__(self) -> None:
        super().__init__()
        self.events: list[str] = []

    def deliver_on_demand(self) -> Callable[[], None]:
        self.events.append("on demand")
        return lambda: self.events.append("drain")

    def subscribe(self, keyexpr: str, handler: Handler, latest: bool = False) -> _Sub:
        self.events.append(f"subscribe {keyexpr}")
        return super().subscribe(keyexpr, handler, latest)


def test_the_leader_asks_to_read_its_inputs_before_subscribing_and_reads_them_every_tick() -> None:
    async def main() -> None:
        bus = DrainedBus()
        rt = LeaderRuntime(
            bus, KEYS, resolve("f4-rotating-circle", ROBOTS), ROBOTS, 50.0, wait_for_robots=False
        )
        stop = asyncio.Event()
        task = asyncio.create_task(rt.run(stop))
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 5.0
        while rt.ticker.stats.ticks < 3:
            assert loop.time() < deadline, "the leader did not tick"
            await asyncio.sleep(0.01)
        stop.set()
        await asyncio.wait_for(task, 5.0)
        assert bus.events[:2] == ["on demand", f"subscribe {KEYS.poses('*')}"]
        assert bus.events.count("drain") >= rt.ticker.stats.ticks >= 3

    asyncio.run(main())


class CountingBus(MemoryBus):
    """A memory bus that counts like the Zenoh one (which alone skips or loses samples)."""

    replaced = 5
    overflowed = 2
    handler_errors = 1


def test_the_leaders_status_reports_what_the_bus_skipped_or_lost() -> None:
    async def main() -> None:
        bus = CountingBus()
        statuses: list[Status] = []
        bus.subscribe(KEYS.status("*"), lambda k, p: statuses.append(decode(p, Status)))
        rt = LeaderRuntime(bus, KEYS, resolve("circle", ROBOTS), ROBOTS, 20.0)
        rt.tick(0.0)
        await asyncio.sleep(0)
        assert statuses and statuses[0].role == "leader"
        fields = statuses[0].fields
        assert (fields["bus_replaced"], fields["bus_overflowed"], fields["bus_handler_errors"]) == (
            5,
            2,
            1,
        )

    asyncio.run(main())
