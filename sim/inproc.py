"""`swarm sim --engine inproc`: the world, the leader and every agent in this one process.

The same `World`, `LeaderRuntime` and `AgentRuntime` as the processes run, on one
`MemoryHub` (the in-memory bus, same delivery semantics as Zenoh's) and one event loop whose
clock is simulated (`SimulatedClockLoop`): every `loop.time()`, sleep and ticker follows it,
and so does the wall clock the components stamp their messages with
(`swarm.ticker.wall_time`). When nothing is ready to run, the clock jumps to the next timer
instead of waiting, so a run goes as fast as the CPU allows, and its result does not depend
on the machine's speed or load: the same seed gives the same metrics.json (but for
`sim.metrics.WALL_CLOCK_FIELDS`).

What the process engine has that this one does not: the router,
NatNet over UDP, emulated OpenCRs, `--kill` and `--freeze` (they act on processes). The
driver watchdog (`tb3_driver.Watchdog`) runs on the machine's monotonic clock, not the loop's,
so here each agent drives its `SimDriver` directly; the world's own command timeout, on the
simulated clock, is the watchdog of every simulated robot, as in the process engine.

This is the only module of the sim that imports the agent and the leader; `sim.orchestrator`
imports it only when the in-process engine is asked for.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import selectors
import signal
from typing import TYPE_CHECKING, Any

from agent.runtime import AgentRuntime
from leader.avoid import AvoidRule
from leader.catalog import FormationError, resolve
from leader.cli import describe
from leader.pace import PaceRule
from leader.reference import Plan
from leader.runtime import LeaderRuntime
from sim.errors import SimError
from sim.faults import PoseFaultSpec
from sim.options import SERIAL_EMULATED, SimOptions
from sim.orchestrator import STOP_TIMEOUT_S, _Run
from sim.processes import process_usage
from sim.world import World
from swarm.bus import Bus, FaultyBus, MemoryBus, MemoryHub
from swarm.config import parse_config
from swarm.protocol import Keys
from tb3_driver.sim import SimDriver

if TYPE_CHECKING:
    from _typeshed import FileDescriptorLike

    from observe.recording import McapRecording

# The simulated wall clock's origin (2024-01-01 UTC): fixed, so that every stamp, and every
# difference of stamps in the metrics, is the same number in every run.
SIM_EPOCH_S = 1_704_067_200.0
ENGINE = "inproc"


class _InstantSelector(selectors.BaseSelector):
    """A selector that never waits while a timer is pending: it moves the clock to it.

    The loop's own file descriptors (its self-pipe, for signals) are still polled, without
    blocking; with no timer at all it blocks on them as a normal loop would.
    """

    def __init__(self, clock: SimulatedClockLoop) -> None:
        self._inner = selectors.DefaultSelector()
        self._clock = clock

    def register(
        self, fileobj: FileDescriptorLike, events: int, data: Any = None
    ) -> selectors.SelectorKey:
        return self._inner.register(fileobj, events, data)

    def unregister(self, fileobj: FileDescriptorLike) -> selectors.SelectorKey:
        return self._inner.unregister(fileobj)

    def modify(
        self, fileobj: FileDescriptorLike, events: int, data: Any = None
    ) -> selectors.SelectorKey:
        return self._inner.modify(fileobj, events, data)

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        if timeout is None:
            return self._inner.select(None)
        ready = self._inner.select(0)
        if not ready and timeout > 0:
            self._clock.advance(timeout)
        return ready

    def get_map(self) -> Any:
        return self._inner.get_map()

    def close(self) -> None:
        self._inner.close()


class SimulatedClockLoop(asyncio.SelectorEventLoop):
    """An asyncio loop on a simulated clock that starts at 0 and moves only between tasks."""

    def __init__(self, epoch_s: float = SIM_EPOCH_S) -> None:
        self._now = 0.0
        self.epoch_s = epoch_s
        super().__init__(_InstantSelector(self))

    def time(self) -> float:
        return self._now

    def wall_time(self) -> float:
        """The simulated wall clock (read by `swarm.ticker.wall_time`)."""
        return self.epoch_s + self._now

    def advance(self, seconds: float) -> None:
        self._now += seconds


def run_inproc(opts: SimOptions) -> dict[str, Any]:
    """Run `opts` in this process on a simulated clock; its metrics. SIGINT/SIGTERM end the
    run early (it still writes the run folder, marked interrupted)."""
    from sim.orchestrator import run_sim

    loop = SimulatedClockLoop()
    try:
        asyncio.set_event_loop(loop)
        stop = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        return loop.run_until_complete(run_sim(opts, stop))
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
        asyncio.set_event_loop(None)
        loop.close()


class _Member:
    """One component of the swarm: its runtime's task and the event that stops it."""

    def __init__(self, name: str, bus: Bus, run: Any) -> None:
        self.name = name
        self.bus = bus
        self.stop = asyncio.Event()
        self.task = asyncio.ensure_future(run(self.stop))

    async def end(self) -> None:
        self.stop.set()
        try:
            await asyncio.wait_for(self.task, STOP_TIMEOUT_S)
        finally:
            await self.bus.close()


class InprocRun(_Run):
    """`_Run` with its members as tasks of this loop instead of processes."""

    engine = ENGINE

    def __init__(self, opts: SimOptions, stop: asyncio.Event) -> None:
        refused = {
            "--kill": bool(opts.kills),
            "--freeze": bool(opts.freezes),
            "--mocap natnet": opts.mocap != "direct",
            "--driver serial-emulated": opts.driver == SERIAL_EMULATED,
        }
        for option, asked in refused.items():
            if asked:
                raise SimError(f"{option} acts on processes: it needs --engine process")
        if opts.driver not in (None, "sim"):
            raise SimError(f"--engine inproc drives the simulated world only, not {opts.driver}")
        if not isinstance(asyncio.get_running_loop(), SimulatedClockLoop):
            raise SimError("the in-process engine runs on sim.inproc.SimulatedClockLoop")
        self._plan_obj: Plan | None = None
        self.members: list[_Member] = []
        self._mcap: McapRecording | None = None
        self._mcap_bus: MemoryBus | None = None
        super().__init__(opts, stop)
        for robot in self.cfg.robots:
            if robot.driver != "sim":
                raise SimError(
                    f"robot {robot.name}: driver {robot.driver!r}; --engine inproc drives the "
                    "simulated world only (driver 'sim')"
                )

    def _describe(self) -> dict[str, Any]:
        mode = _mode_of(self.opts.leader_args)
        robots = [r["name"] for r in self.data.get("robots", [])]
        cfg = parse_config(self.data, str(self.cfg_path))
        try:
            # The swarm file's map and safety filter, as `swarm leader` plans with them.
            self._plan_obj = resolve(self.opts.formation, robots, mode, cfg.arena, cfg.safety)
        except FormationError as exc:
            raise SimError(f"formation {self.opts.formation!r}: {exc}") from None
        return describe(self._plan_obj)

    async def start(self) -> None:
        hub = MemoryHub()
        self.bus = MemoryBus(hub)
        self.recorder.attach(self.bus)
        cfg = parse_config(self.data, str(self.cfg_path))
        if self.opts.mcap:
            # run.mcap as `swarm record` writes it, on the same bus: nothing can be lost on
            # the way, and its log times are the simulated clock's.
            from observe.record import start_recording

            self._mcap_bus = MemoryBus(hub)
            self._mcap = start_recording(
                self._mcap_bus, cfg, self.out / "run.mcap", self.cfg_path.read_text()
            )
        starts = {
            r: (float(p[0]), float(p[1]), float(p[2]))
            for r, p in _read_starts(self.starts_path).items()
        }
        faults = self.opts.pose_faults or PoseFaultSpec()
        world = World(MemoryBus(hub), cfg, starts, self.opts.seed, faults=faults)
        self._add("world", world.run, world.bus)
        assert self._plan_obj is not None
        lead = cfg.leader
        leader_bus = MemoryBus(hub)
        leader = LeaderRuntime(
            leader_bus,
            Keys(cfg.name),
            self._plan_obj,
            cfg.robot_names,
            cfg.leader.rate_hz,
            pace=PaceRule.from_config(cfg) if lead.hold_for_poses else None,
            avoid=AvoidRule.from_config(cfg) if lead.avoid_dead_robots else None,
            pose_fresh_s=cfg.timeouts.pose_s,
        )
        self._add("leader", leader.run, leader_bus)
        hz = cfg.safety.others_pose_rate_hz
        # As `swarm agent` asks Zenoh: the frames thinned, the agent's own key at full rate.
        downsample = ((self.keys.poses("*"), hz),) if hz > 0 else ()
        for r in self.robots:
            bus: Bus = MemoryBus(hub, downsample)
            if self.opts.partitions:
                bus = FaultyBus(bus, self.keys.fault(r))
            agent = AgentRuntime(bus, cfg, r, SimDriver(r, bus, cfg.name))
            self._add(r, agent.run, bus)
        members = {"world", "leader", *self.robots}

        def ready() -> bool:
            self._check_alive(set())
            return members <= self.recorder.alive

        from sim.orchestrator import STARTUP_TIMEOUT_S
        from sim.waiting import wait_for

        await wait_for(ready, STARTUP_TIMEOUT_S, f"all of {sorted(members)} to be alive")

    def _add(self, name: str, run: Any, bus: Bus) -> None:
        self.members.append(_Member(name, bus, run))

    def _check_alive(self, killed: set[str]) -> None:
        for m in self.members:
            if m.task.done() and not m.stop.is_set():
                exc = m.task.exception() if not m.task.cancelled() else None
                raise SimError(f"{m.name} stopped during the run: {exc!r}")

    def _read_usage(self) -> None:
        found = process_usage(os.getpid())
        if found is not None:
            self.usage = {"sim": found}

    async def stop(self) -> None:
        # Agents first, so every robot is commanded to zero while the world still runs.
        agents = [m for m in self.members if m.name in self.robots]
        others = [m for m in self.members if m.name not in self.robots]
        errors: list[BaseException] = []
        for group in (agents, list(reversed(others))):
            for m in group:
                m.stop.set()
            for m in group:
                try:
                    await m.end()
                except Exception as exc:  # one member's failure must not leave others running
                    errors.append(exc)
        if self.bus is not None:
            await self.bus.close()
        if self._mcap is not None:
            assert self._mcap_bus is not None
            await self._mcap_bus.close()
            self._mcap.close()
        if self.opts.live:
            print(flush=True)
        if errors and not isinstance(errors[0], SimError):
            raise SimError(f"a member failed while stopping: {errors[0]!r}")


def _mode_of(leader_args: list[str]) -> str | None:
    """The `--mode` of the leader arguments: the only one the in-process leader takes."""
    args = list(leader_args)
    mode = None
    while args:
        head = args.pop(0)
        if head == "--mode" and args:
            mode = args.pop(0)
        else:
            raise SimError(f"leader argument {head!r}: --engine inproc takes only --mode")
    return mode


def _read_starts(path: Any) -> dict[str, list[float]]:
    import json

    with contextlib.suppress(OSError):
        data: dict[str, list[float]] = json.loads(path.read_text())
        return data
    raise SimError(f"{path}: the start poses could not be read")
