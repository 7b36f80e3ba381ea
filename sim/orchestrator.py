"""`swarm sim`: a whole simulated swarm as real processes on this machine, and its run folder.

Order of a run (`run_sim`, one method of `_Run` per step):

1. prepare: write the effective swarm file into the run folder; ask the leader
   (`swarm leader --describe`, a process: the sim never imports the leader) for the
   formation's template, graph and starts; choose the duration and the steady window;
2. start: a Zenoh router on a free port of 127.0.0.1, then the world, the mocap bridge (with
   `--mocap natnet`), the leader and one `swarm agent` per robot, all clients of that router
   with scouting off; wait until every one is alive (liveliness);
3. record: ground truth, the leader's xi_d and the commands for the duration, injecting the
   scheduled kills and partitions on the way;
4. stop: agents first (each sends zero to its robot), then the leader, world and router;
5. finish: compute the metrics and write the run folder.

Children live in `sim.processes`, what is collected in `sim.recorder`, the texts and fault
figures in `sim.report`, the files in `sim.rundir`.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import tomli_w

from sim.errors import SimError
from sim.faults import freeze_args
from sim.metrics import aggregate_loops, build_trace, summarize, trace_coverage
from sim.options import SERIAL_EMULATED, SimOptions, fault_schedule, pose_fault_args
from sim.plant import random_starts
from sim.processes import (
    CONTROL_NICE,
    Child,
    free_port,
    free_udp_port,
    port_open,
    process_usage,
    swarm_cmd,
)
from sim.recorder import Recorder
from sim.report import fault_report, gather_report, live_line
from sim.rundir import write_run_folder
from sim.waiting import wait_for
from swarm.bus import Bus, BusProfile, open_bus
from swarm.config import ConfigError, default_config, parse_config
from swarm.protocol import Fault, Keys, encode
from swarm.ticker import wall_time

__all__ = ["SimError", "SimOptions", "describe_formation", "run_sim"]

STARTUP_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 8.0
ROUTER_TIMEOUT_S = 20.0
FINAL_STATUS_TIMEOUT_S = 2.0
DEFAULT_DURATION_S = 40.0
TRUTH_PERIOD_S = 0.01  # the world's ground truth, 100 Hz (sim.world.TRUTH_RATE_HZ)
USAGE_PERIOD_S = 1.0  # how often the children's CPU and memory are read


async def run_sim(opts: SimOptions, stop: asyncio.Event | None = None) -> dict[str, Any]:
    """Run the swarm of `opts` until its duration is over or `stop` is set; its metrics.

    With `opts.engine == "inproc"` this must run on `sim.inproc.SimulatedClockLoop`
    (`sim.inproc.run_inproc` sets it up): the agents and the leader are imported only then.
    """
    run: _Run
    if opts.engine == "inproc":
        from sim.inproc import InprocRun

        run = InprocRun(opts, stop or asyncio.Event())
    elif opts.engine == "process":
        run = _Run(opts, stop or asyncio.Event())
    else:
        raise SimError(f"--engine must be process or inproc, not {opts.engine!r}")
    try:
        await run.start()
        await run.record()
    finally:
        await run.stop()
    return run.finish()


def describe_formation(config_path: Path, formation: str, leader_args: list[str]) -> dict[str, Any]:
    """The leader's own account of a formation (`swarm leader --describe`), as JSON."""
    argv = ["leader", "--config", str(config_path), "--formation", formation, *leader_args]
    res = subprocess.run(
        swarm_cmd(*argv, "--describe"),
        capture_output=True,
        text=True,
        check=False,
    )
    if res.returncode != 0:
        raise SimError(f"formation {formation!r}: {res.stderr.strip() or res.stdout.strip()}")
    plan: dict[str, Any] = json.loads(res.stdout)
    return plan


class _Run:
    """One run's state, from the prepared run folder to the metrics."""

    engine = "process"

    def __init__(self, opts: SimOptions, stop: asyncio.Event) -> None:
        self.wall_start = time.perf_counter()
        self.opts = opts
        self.stop_event = stop
        self.out = opts.out
        self.out.mkdir(parents=True, exist_ok=True)
        self.logs = self.out / "logs"
        self.logs.mkdir(exist_ok=True)

        self.data = _effective_config(opts)
        self.cfg_path = self.out / "swarm.toml"
        _write_config(self.cfg_path, self.data)
        self.plan = self._describe()
        _refuse_close_targets(self.plan, opts.allow_close_targets)
        if self.plan.get("graph"):
            self.data["graph"] = self.plan["graph"]
            _write_config(self.cfg_path, self.data)
        self.cfg = parse_config(self.data, str(self.cfg_path))
        self.robots = self.cfg.robot_names
        for name in [k[0] for k in [*opts.kills, *opts.partitions]] + [
            f.robot for f in opts.freezes
        ]:
            if name not in self.robots and name != "leader":
                raise SimError(
                    f"fault target {name!r} is neither a robot of {self.robots} nor 'leader'"
                )
        self.duration = opts.duration_s or self.plan.get("duration_s") or DEFAULT_DURATION_S
        steady_after = opts.steady_after_s
        if steady_after is None:
            steady_after = self.plan.get("steady_after_s") or self.duration / 2.0
        self.steady_after: float = steady_after
        starts = self.plan.get("starts") or random_starts(self.robots, opts.seed)
        self.starts_path = self.out / "starts.json"
        self.starts_path.write_text(json.dumps({k: list(v) for k, v in starts.items()}, indent=1))
        for note in self.plan.get("notes", []):
            print(note, flush=True)

        self.keys = Keys(self.cfg.name)
        self.recorder = Recorder(self.keys, self.robots)
        self.port = free_port()
        self.bus_spec = f"local:{self.port}"
        self.router: Child | None = None
        self.children: list[Child] = []  # every child but the router, in start order
        self.agents: list[Child] = []
        self.bus: Bus | None = None
        self.t0 = math.nan
        self.t_end = math.nan
        self.leader_start: float | None = None  # run time at which the leader's clock started
        self.interrupted = False
        self.events: list[dict[str, Any]] = []
        self.usage: dict[str, dict[str, float]] = {}  # name -> {cpu_s, rss_mb}, last read

    def _describe(self) -> dict[str, Any]:
        """The formation's plan, from the leader (a process: the sim never imports it)."""
        return describe_formation(self.cfg_path, self.opts.formation, self.opts.leader_args)

    # --- 2. start

    async def start(self) -> None:
        self.router = router = Child(
            "router",
            swarm_cmd("router", "--listen", f"tcp/127.0.0.1:{self.port}"),
            self.logs,
            nice=CONTROL_NICE,
        )
        await wait_for(
            lambda: port_open(self.port) or not router.alive(),
            ROUTER_TIMEOUT_S,
            "the Zenoh router",
        )
        if not router.alive():
            raise SimError(f"router exited:\n{router.tail()}")
        # Other commands (`swarm goto`, `swarm doctor`) join the run with --bus this.
        print(f"sim: bus {self.bus_spec}", flush=True)
        if self.opts.mcap:
            await self._start_recording()
        self.bus = await open_bus(BusProfile.local(self.port))
        self.recorder.attach(self.bus)
        if self.opts.driver == SERIAL_EMULATED:
            await self._start_emulated_opencrs()
            _write_config(self.cfg_path, self.data)
        members = self._start_swarm()

        def ready() -> bool:
            dead = [c for c in self._all_children() if not c.alive()]
            if dead:
                raise SimError(f"{dead[0].name} exited during start-up:\n{dead[0].tail()}")
            return members <= self.recorder.alive

        await wait_for(ready, STARTUP_TIMEOUT_S, f"all of {sorted(members)} to be alive")

    async def _start_recording(self) -> None:
        """run.mcap: every message of the run (`swarm record`), stopped last, at the control
        loops' priority, as a recorder starved of CPU loses samples."""
        argv = swarm_cmd(
            "record",
            "--config",
            str(self.cfg_path),
            "--bus",
            self.bus_spec,
            "--out",
            str(self.out / "run.mcap"),
        )
        rec = Child("record", argv, self.logs, nice=CONTROL_NICE, pipe=True)
        self.children.append(rec)
        await rec.first_line(STARTUP_TIMEOUT_S)  # it prints once it is subscribed

    def _start_swarm(self) -> set[str]:
        """World, bridge, leader and agents; the names that must then be alive."""
        opts = self.opts
        common = ["--config", str(self.cfg_path), "--bus", self.bus_spec]
        world_argv = swarm_cmd(
            "world",
            *common,
            "--starts",
            str(self.starts_path),
            "--seed",
            str(opts.seed),
            "--mocap",
            opts.mocap,
            *opts.world_args,
            *pose_fault_args(opts.pose_faults),
        )
        members = {"world", "leader", *self.robots}
        if opts.mocap == "natnet":
            data_port, command_port = free_udp_port(), free_udp_port()
            world_argv += [
                "--natnet-version",
                opts.natnet_version,
                "--natnet-data-port",
                str(data_port),
                "--natnet-command-port",
                str(command_port),
            ]
            bridge = swarm_cmd(
                "mocap",
                *common,
                "--server",
                "127.0.0.1",
                "--data-port",
                str(data_port),
                "--command-port",
                str(command_port),
                "--natnet-version",
                opts.natnet_version,
            )
            self.children.append(Child("mocap", bridge, self.logs, nice=CONTROL_NICE))
            members.add("mocap")
        elif opts.mocap != "direct":
            raise SimError(f"--mocap must be direct or natnet, not {opts.mocap!r}")
        self.children.append(Child("world", world_argv, self.logs, nice=CONTROL_NICE))
        leader_argv = swarm_cmd("leader", *common, "--formation", opts.formation, *opts.leader_args)
        self.children.append(Child("leader", leader_argv, self.logs, nice=CONTROL_NICE))
        fault_flag = ["--fault-injection"] if opts.partitions else []
        for r in self.robots:
            argv = swarm_cmd(
                "agent",
                *common,
                "--robot",
                r,
                *fault_flag,
                *freeze_args(opts.freezes, r),
                *opts.agent_args,
            )
            child = Child(r, argv, self.logs, nice=CONTROL_NICE)
            self.children.append(child)
            self.agents.append(child)
        return members

    async def _start_emulated_opencrs(self) -> None:
        """One emulated OpenCR per robot on its own pseudo-terminal; robots drive through it."""
        for robot in self.data["robots"]:
            name = robot["name"]
            argv = [
                sys.executable,
                "-m",
                "tb3_driver.emulator",
                "--robot",
                name,
                "--bus",
                self.bus_spec,
                "--swarm",
                self.cfg.name,
            ]
            emulator = Child(f"opencr-{name}", argv, self.logs, nice=CONTROL_NICE, pipe=True)
            self.children.append(emulator)
            robot["driver"] = "serial"
            robot["driver_options"] = {"port": await emulator.first_line(20.0)}

    def _all_children(self) -> list[Child]:
        return ([self.router] if self.router is not None else []) + self.children

    # --- 3. record

    async def record(self) -> None:
        assert self.bus is not None
        opts, recorder = self.opts, self.recorder
        recorder.recording = True
        self.t0 = t0 = wall_time()
        self.t_end = t0 + self.duration
        # A gathering leader starts its clock late: the run then lasts the plan from there.
        plan_timed = opts.duration_s is None and self.plan.get("duration_s") is not None
        next_line = 0.0
        schedule = fault_schedule(opts)
        killed: set[str] = set()
        next_usage = 0.0
        began = time.monotonic()  # the machine's time: the in-process engine runs faster
        while wall_time() < self.t_end and not self.stop_event.is_set():
            await asyncio.sleep(0.02)
            t = wall_time() - t0
            while schedule and schedule[0][0] <= t:
                _, kind, target, on = schedule.pop(0)
                self.events.append({"t": round(t, 3), "kind": kind, "target": target, "on": on})
                if kind == "kill":
                    self._kill(target)
                    killed.add(target)
                else:
                    fault = Fault(target=target, partitioned=on, stamp=wall_time())
                    self.bus.put(self.keys.fault(target), encode(fault))
            started = self._leaders_start()
            if plan_timed and started is not None:
                self._run_the_plan_to_its_end(started)
            self._check_alive(killed)
            if time.monotonic() >= next_usage:
                next_usage = time.monotonic() + USAGE_PERIOD_S
                self._read_usage()
            if opts.live and time.monotonic() >= next_line:
                next_line = time.monotonic() + (0.5 if sys.stdout.isatty() else 5.0)
                elapsed = time.monotonic() - began
                _print_live(live_line(recorder, wall_time() - t0, self.duration, elapsed))
        self.interrupted = self.stop_event.is_set()
        self.t_end = min(self.t_end, wall_time())
        recorder.recording = False
        self._read_usage()

    def _kill(self, name: str) -> None:
        """SIGKILL: the process vanishes without sending its robot anything."""
        {c.name: c for c in self.children}[name].proc.kill()

    def _check_alive(self, killed: set[str]) -> None:
        dead = [c for c in self._all_children() if not c.alive() and c.name not in killed]
        if dead:
            raise SimError(f"{dead[0].name} died during the run:\n{dead[0].tail()}")

    def _read_usage(self) -> None:
        """Each live child's CPU seconds and peak RSS (a killed one keeps its last reading)."""
        for c in self._all_children():
            found = process_usage(c.proc.pid) if c.alive() else None
            if found is not None:
                self.usage[c.name] = found

    def _leaders_start(self) -> float | None:
        """The wall-clock time the leader's plan started, once its status says so."""
        started = self.recorder.status.get("leader", {}).get("started_stamp")
        if not isinstance(started, float):
            return None
        self.leader_start = started - self.t0
        return started

    def _run_the_plan_to_its_end(self, started: float) -> None:
        """Gathering and holds for blind robots delay the plan: the run waits for its end."""
        held = self.recorder.status.get("leader", {}).get("held_s", 0.0)
        late = float(held) if isinstance(held, int | float) else 0.0
        # A reference held for good (blocked by a dead robot) must not keep the run going
        # for ever: at most twice the plan's length.
        self.t_end = max(self.t_end, started + self.duration + min(late, self.duration))

    # --- 4. stop

    async def stop(self) -> None:
        # Agents first, so every robot is commanded to zero while the world still runs.
        for c in self.agents:
            c.terminate()
        for c in self.agents:
            await c.wait(STOP_TIMEOUT_S)
        if self.bus is not None:
            status = self.recorder.status
            with contextlib.suppress(SimError):
                await wait_for(
                    lambda: all(status.get(r, {}).get("mode") == "stopped" for r in self.robots),
                    FINAL_STATUS_TIMEOUT_S,
                    "final agent status",
                )
        for c in reversed(self.children):
            if c not in self.agents:
                c.terminate()
                await c.wait(STOP_TIMEOUT_S)
        if self.bus is not None:
            await self.bus.close()
        if self.router is not None:
            self.router.terminate()
            await self.router.wait(STOP_TIMEOUT_S)
        if self.opts.live:
            print(flush=True)

    # --- 5. finish

    def finish(self) -> dict[str, Any]:
        opts, rec, plan = self.opts, self.recorder, self.plan
        if not rec.truth or not rec.offsets or not rec.leader:
            raise SimError("no ground truth, leader state or formation was recorded")
        truth = [s for s in rec.truth if s[0] <= self.t_end]
        steady_after = self.steady_after
        gather = None
        if plan.get("gather") is not None:
            gather = gather_report(plan["gather"], rec.status.get("leader", {}), self.leader_start)
            if opts.steady_after_s is None and self.leader_start is not None:
                steady_after += self.leader_start  # the plan's times count from its start
        trace = build_trace(self.robots, self.t0, truth, rec.leader, rec.offsets, rec.commands)
        run_s = self.t_end - self.t0
        coverage = trace_coverage(trace.t, run_s, TRUTH_PERIOD_S)
        faults = fault_report(
            opts.pose_faults,
            rec.status.get("world", {}),
            trace,
            self.t0,
            self.events,
            steady_after,
        )
        metrics = summarize(
            trace,
            formation=plan["formation"],
            duration_s=float(trace.t[-1]) if len(trace.t) else 0.0,
            control_rate_hz=self.cfg.control.rate_hz,
            steady_after_s=steady_after,
            loop=aggregate_loops({r: rec.status.get(r, {}) for r in self.robots}),
            arena=self.cfg.arena,
            robot_radius_m=self.cfg.limits.robot_radius_m,
            extra={
                # The wall clock of trace.csv's t = 0, as `swarm record` gives it: events
                # timed elsewhere (an agent's log) can be placed on the trace.
                "started_at": round(self.t0, 6),
                "interrupted": self.interrupted,
                "seed": opts.seed,
                "tracker": self.cfg.control.tracker,
                "mocap": opts.mocap,
                "driver": opts.driver or self.cfg.robots[0].driver,
                "notes": plan.get("notes", []),
                "gather": gather,
                "faults": faults,
                "engine": self.engine,
                "sim_time_s": round(run_s, 3),
                "trace_coverage": round(coverage, 4),
                # Wall-clock by nature (sim.metrics.WALL_CLOCK_FIELDS): last, and the only
                # fields two in-process runs of one seed may differ in.
                "wall_s": round(time.perf_counter() - self.wall_start, 3),
                "processes": self.usage,
            },
        )
        write_run_folder(
            self.out,
            metrics,
            trace,
            plan["formation"],
            opts.figures,
            arena=self.cfg.arena,
            robot_radius_m=self.cfg.limits.robot_radius_m,
        )
        return metrics


def _refuse_close_targets(plan: dict[str, Any], allowed: bool) -> None:
    """Robots sent to targets closer than the plan's spacing (leader.shapes.standing_spacing:
    two footprints, or more with the safety filter on) collide or hold each other off."""
    sep, need = plan.get("min_separation_m"), plan.get("safe_spacing_m")
    if sep is None or need is None or sep >= need - 1e-9:
        return
    text = (
        f"formation {plan.get('formation')}: two targets come within {sep:.3f} m, and two "
        f"robots need {need:.2f} m"
    )
    if allowed:
        print(f"{text} (going on: --allow-close-targets)", flush=True)
        return
    raise SimError(f"{text}: use a larger formation or fewer robots, or --allow-close-targets")


def _effective_config(opts: SimOptions) -> dict[str, Any]:
    if opts.config is not None:
        try:
            data: dict[str, Any] = tomllib.loads(opts.config.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise SimError(f"--config {opts.config}: {exc}") from None
    else:
        data = default_config(opts.robots)
    if opts.rate_hz is not None:
        data.setdefault("control", {})["rate_hz"] = opts.rate_hz
    if opts.driver is not None:
        for r in data.get("robots", []):
            # Emulated OpenCRs are started later; until their ports exist, validate as sim.
            r["driver"] = "sim" if opts.driver == SERIAL_EMULATED else opts.driver
    return data


def _write_config(path: Path, data: dict[str, Any]) -> None:
    try:
        parse_config(data, str(path))
    except ConfigError as exc:
        raise SimError(str(exc)) from None
    path.write_text(tomli_w.dumps(data))


def _print_live(line: str) -> None:
    if sys.stdout.isatty():
        print("\r" + line.ljust(110), end="", flush=True)
    else:
        print(line, flush=True)
