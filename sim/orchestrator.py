"""`swarm sim`: a whole simulated swarm as real processes on this machine, and its run folder.

Order of a run: pick a free port and start a Zenoh router on 127.0.0.1; ask the leader
(`swarm leader --describe`, a process: the sim never imports the leader) for the formation's
template, graph and starts; write the effective swarm file into the run folder; start the
world, the leader and one `swarm agent` per robot, all clients of that router with scouting
off; wait until every one is alive (liveliness); record ground truth, the leader's xi_d and
the commands for the duration; stop agents first (each sends zero to its robot), then the
leader, world and router; compute metrics and write the run folder. Children get
PR_SET_PDEATHSIG, so even a killed orchestrator leaves no process behind.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from sim.faults import PoseFaults, PoseFaultSpec
from sim.metrics import (
    LeaderSample,
    aggregate_loops,
    build_trace,
    path_deviation,
    settle_time,
    summarize,
)
from sim.plant import random_starts
from sim.rundir import write_figures, write_metrics, write_trace
from swarm.bus import BusProfile, open_bus
from swarm.config import ConfigError, default_config, parse_config
from swarm.geometry import formation_points
from swarm.protocol import (
    Command,
    Fault,
    Formation,
    Keys,
    LeaderState,
    ProtocolError,
    Status,
    Truth,
    decode,
    encode,
)

STARTUP_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 8.0
CONTROL_NICE = -10
SERIAL_EMULATED = "serial-emulated"  # serial driver -> pty -> emulated OpenCR -> world


class SimError(RuntimeError):
    """A run that could not start or finish; the message says which process and why."""


@dataclass
class SimOptions:
    robots: int = 4
    formation: str = "circle"
    config: Path | None = None
    duration_s: float | None = None
    seed: int = 1
    rate_hz: float | None = None
    out: Path = Path("runs/latest")
    steady_after_s: float | None = None
    driver: str | None = None
    mocap: str = "direct"
    natnet_version: str = "3.0"
    leader_args: list[str] = field(default_factory=list)
    world_args: list[str] = field(default_factory=list)
    agent_args: list[str] = field(default_factory=list)
    live: bool = True
    figures: bool = True
    pose_faults: PoseFaultSpec | None = None
    kills: list[tuple[str, float]] = field(default_factory=list)
    partitions: list[tuple[str, float, float]] = field(default_factory=list)


def _pose_fault_args(spec: PoseFaultSpec | None) -> list[str]:
    if spec is None or not spec.active:
        return []
    args = [
        "--frame-loss",
        str(spec.loss),
        "--extra-noise",
        str(spec.extra_noise_m),
        "--latency",
        str(spec.latency_s),
    ]
    if spec.blackout_s > 0:
        args += ["--blackout", f"{spec.blackout_period_s}:{spec.blackout_s}"]
    return args


def _fault_schedule(opts: SimOptions) -> list[tuple[float, str, str, bool]]:
    """(time, kind, target, on) in run time, sorted."""
    events = [(t, "kill", name, True) for name, t in opts.kills]
    for name, t1, t2 in opts.partitions:
        events += [(t1, "partition", name, True), (t2, "partition", name, False)]
    return sorted(events)


def parse_kill(spec: str) -> tuple[str, float]:
    """`NAME@T`: SIGKILL process NAME (a robot, or `leader`) T seconds into the run."""
    name, sep, t = spec.partition("@")
    try:
        if not sep:
            raise ValueError
        return name, float(t)
    except ValueError:
        raise ValueError(f"--kill {spec!r}: expected NAME@SECONDS") from None


def parse_partition(spec: str) -> tuple[str, float, float]:
    """`NAME@T1:T2`: cut robot NAME off the bus from T1 to T2 seconds into the run."""
    name, sep, window = spec.partition("@")
    try:
        t1, t2 = (float(x) for x in window.split(":"))
        if not sep or not t2 > t1:
            raise ValueError
    except ValueError:
        raise ValueError(f"--partition {spec!r}: expected NAME@T1:T2 with T2 > T1") from None
    return name, t1, t2


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _die_with_parent() -> None:
    # Linux prctl(PR_SET_PDEATHSIG, SIGTERM): the child is told to stop if we vanish.
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    os.setpgrp()  # our own group, so a terminal's Ctrl-C reaches only the orchestrator


def swarm_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "swarm", *args]


class Child:
    def __init__(
        self, name: str, argv: list[str], log_dir: Path, nice: int = 0, pipe: bool = False
    ) -> None:
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        self._log = self.log_path.open("w")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}

        def setup() -> None:
            _die_with_parent()
            if nice:
                # Control loops first, as a robot's service unit would run them (Nice=-10);
                # only root may raise priority, and without it the run goes on as it is.
                with contextlib.suppress(OSError):
                    os.nice(nice)

        self.proc = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE if pipe else self._log,
            stderr=self._log if pipe else subprocess.STDOUT,
            preexec_fn=setup,
            env=env,
        )

    async def first_line(self, timeout: float) -> str:
        """The child's first line of output (it announces something), the rest to its log."""
        assert self.proc.stdout is not None
        try:
            raw = await asyncio.wait_for(asyncio.to_thread(self.proc.stdout.readline), timeout)
        except TimeoutError:
            raise SimError(f"{self.name} printed nothing in {timeout:.0f} s") from None
        line = raw.decode().strip()
        if not line:
            raise SimError(f"{self.name} exited before announcing itself:\n{self.tail()}")
        out, log = self.proc.stdout, self._log

        def pump() -> None:
            for chunk in iter(out.readline, b""):
                with contextlib.suppress(ValueError):
                    log.write(chunk.decode(errors="replace"))

        threading.Thread(target=pump, daemon=True).start()
        return line

    def alive(self) -> bool:
        return self.proc.poll() is None

    def tail(self, lines: int = 8) -> str:
        self._log.flush()
        text = self.log_path.read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])

    def terminate(self) -> None:
        if self.alive():
            self.proc.send_signal(signal.SIGTERM)

    async def wait(self, timeout: float) -> int | None:
        deadline = time.monotonic() + timeout
        while self.alive() and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        if self.alive():
            self.proc.kill()
            self.proc.wait()
        self._log.close()
        return self.proc.returncode


def describe_formation(config_path: Path, formation: str, leader_args: list[str]) -> dict[str, Any]:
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


class Recorder:
    """Everything the run folder needs, collected from the bus by this process."""

    def __init__(self, keys: Keys, robots: list[str]) -> None:
        self.keys = keys
        self.robots = robots
        self.alive: set[str] = set()
        self.truth: list[
            tuple[float, dict[str, tuple[float, ...]], dict[str, tuple[float, ...]]]
        ] = []
        self.leader: list[LeaderSample] = []
        self.offsets: dict[str, tuple[float, float]] = {}
        self.commands: dict[str, list[tuple[float, float, float]]] = {r: [] for r in robots}
        self.status: dict[str, dict[str, Any]] = {}
        self.rejected = 0
        self.recording = False
        self.formation_name: str | None = None
        self.latest_truth: Truth | None = None

    def on_alive(self, key: str, alive: bool) -> None:
        who = self.keys.last_chunk(key)
        (self.alive.add if alive else self.alive.discard)(who)

    def on_truth(self, key: str, payload: bytes) -> None:
        try:
            m = decode(payload, Truth)
        except ProtocolError:
            self.rejected += 1
            return
        if self.recording:
            self.truth.append((m.stamp, dict(m.poses), dict(m.velocities)))
        self.latest_truth = m

    def on_leader(self, key: str, payload: bytes) -> None:
        try:
            m = decode(payload, LeaderState)
        except ProtocolError:
            self.rejected += 1
            return
        self.leader.append(LeaderSample(m.stamp, m.xi, m.xi_rate, m.xi_accel))

    def on_formation(self, key: str, payload: bytes) -> None:
        with contextlib.suppress(ProtocolError):
            formation = decode(payload, Formation)
            self.offsets = dict(formation.offsets)
            self.formation_name = formation.formation

    def on_cmd(self, key: str, payload: bytes) -> None:
        try:
            m = decode(payload, Command)
        except ProtocolError:
            self.rejected += 1
            return
        if m.robot in self.commands and self.recording:
            self.commands[m.robot].append((m.stamp, m.v, m.w))

    def on_status(self, key: str, payload: bytes) -> None:
        with contextlib.suppress(ProtocolError):
            m = decode(payload, Status)
            self.status[m.source] = dict(m.fields)

    def live_errors(self) -> dict[str, float]:
        truth = self.latest_truth
        if truth is None or not self.leader or not self.offsets:
            return {}
        s = self.leader[-1]
        dt = truth.stamp - s.stamp
        xi = np.array(s.xi) + np.array(s.xi_rate) * dt
        off = np.array([self.offsets.get(r, (0.0, 0.0)) for r in self.robots])
        tg = formation_points(xi, off)
        return {
            r: float(np.hypot(*(tg[i] - np.array(truth.poses[r][:2]))))
            for i, r in enumerate(self.robots)
            if r in truth.poses
        }


def _effective_config(opts: SimOptions) -> dict[str, Any]:
    if opts.config is not None:
        import tomllib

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


async def _wait_for(cond: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise SimError(f"timed out after {timeout:.0f} s waiting for {what}")
        await asyncio.sleep(0.05)


async def run_sim(opts: SimOptions, stop: asyncio.Event | None = None) -> dict[str, Any]:
    stop = stop or asyncio.Event()
    out = opts.out
    out.mkdir(parents=True, exist_ok=True)
    logs = out / "logs"
    logs.mkdir(exist_ok=True)

    data = _effective_config(opts)
    cfg_path = out / "swarm.toml"
    _write_config(cfg_path, data)
    plan = describe_formation(cfg_path, opts.formation, opts.leader_args)
    if plan.get("graph"):
        data["graph"] = plan["graph"]
        _write_config(cfg_path, data)
    cfg = parse_config(data, str(cfg_path))
    robots = cfg.robot_names
    for name, *_ in [*opts.kills, *opts.partitions]:
        if name not in robots and name != "leader":
            raise SimError(f"fault target {name!r} is neither a robot of {robots} nor 'leader'")
    duration = opts.duration_s or plan.get("duration_s") or 40.0
    steady_after = opts.steady_after_s
    if steady_after is None:
        steady_after = plan.get("steady_after_s") or duration / 2.0
    starts_data = plan.get("starts") or random_starts(robots, opts.seed)
    starts_path = out / "starts.json"
    starts_path.write_text(json.dumps({k: list(v) for k, v in starts_data.items()}, indent=1))
    for note in plan.get("notes", []):
        print(note, flush=True)

    port = free_port()
    bus_spec = f"local:{port}"
    children: list[Child] = []
    agents: list[Child] = []
    router = Child("router", swarm_cmd("router", "--listen", f"tcp/127.0.0.1:{port}"), logs)
    children.append(router)
    keys = Keys(cfg.name)
    recorder = Recorder(keys, robots)
    bus = None
    t0 = math.nan
    t_end = math.nan
    gather = plan.get("gather")
    leader_start: float | None = None  # run time at which the leader's clock started
    interrupted = False
    events: list[dict[str, Any]] = []
    try:
        await _wait_for(lambda: _port_open(port) or not router.alive(), 20, "the Zenoh router")
        if not router.alive():
            raise SimError(f"router exited:\n{router.tail()}")
        # run.mcap: every message of the run (observe's `swarm record`), stopped last; at the
        # control loops' priority, as a recorder starved of CPU loses samples.
        record_argv = ["--config", str(cfg_path), "--bus", bus_spec, "--out", str(out / "run.mcap")]
        rec = Child("record", swarm_cmd("record", *record_argv), logs, nice=CONTROL_NICE, pipe=True)
        children.append(rec)
        await rec.first_line(STARTUP_TIMEOUT_S)  # it prints once it is subscribed
        bus = await open_bus(BusProfile.local(port))
        bus.watch_liveliness(keys.alive("*"), recorder.on_alive)
        bus.subscribe(keys.truth, recorder.on_truth)
        bus.subscribe(keys.leader_state, recorder.on_leader)
        bus.subscribe(keys.leader_formation, recorder.on_formation)
        bus.subscribe(keys.cmd("*"), recorder.on_cmd)
        bus.subscribe(keys.status("*"), recorder.on_status)
        if opts.driver == SERIAL_EMULATED:
            await _start_emulated_opencrs(children, logs, bus_spec, cfg.name, data)
            _write_config(cfg_path, data)
        common = ["--config", str(cfg_path), "--bus", bus_spec]
        world_argv = swarm_cmd(
            "world",
            *common,
            "--starts",
            str(starts_path),
            "--seed",
            str(opts.seed),
            "--mocap",
            opts.mocap,
            *opts.world_args,
            *_pose_fault_args(opts.pose_faults),
        )
        members = {"world", "leader", *robots}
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
                "--config",
                str(cfg_path),
                "--bus",
                bus_spec,
                "--server",
                "127.0.0.1",
                "--data-port",
                str(data_port),
                "--command-port",
                str(command_port),
                "--natnet-version",
                opts.natnet_version,
            )
            children.append(Child("mocap", bridge, logs, nice=CONTROL_NICE))
            members.add("mocap")
        elif opts.mocap != "direct":
            raise SimError(f"--mocap must be direct or natnet, not {opts.mocap!r}")
        children.append(Child("world", world_argv, logs, nice=CONTROL_NICE))
        children.append(
            Child(
                "leader",
                swarm_cmd("leader", *common, "--formation", opts.formation, *opts.leader_args),
                logs,
            )
        )
        for r in robots:
            fault_flag = ["--fault-injection"] if opts.partitions else []
            argv = swarm_cmd("agent", *common, "--robot", r, *fault_flag, *opts.agent_args)
            child = Child(r, argv, logs, nice=CONTROL_NICE)
            children.append(child)
            agents.append(child)

        def ready() -> bool:
            dead = [c for c in children if not c.alive()]
            if dead:
                raise SimError(f"{dead[0].name} exited during start-up:\n{dead[0].tail()}")
            return members <= recorder.alive

        await _wait_for(ready, STARTUP_TIMEOUT_S, f"all of {sorted(members)} to be alive")
        recorder.recording = True
        t0 = time.time()
        t_end = t0 + duration
        # A gathering leader starts its clock late: the run then lasts the plan from there.
        plan_timed = opts.duration_s is None and plan.get("duration_s") is not None
        next_line = 0.0
        schedule = _fault_schedule(opts)
        by_name = {c.name: c for c in children}
        killed: set[str] = set()
        while time.time() < t_end and not stop.is_set():
            await asyncio.sleep(0.02)
            t = time.time() - t0
            while schedule and schedule[0][0] <= t:
                _, kind, target, on = schedule.pop(0)
                events.append({"t": round(t, 3), "kind": kind, "target": target, "on": on})
                if kind == "kill":
                    by_name[target].proc.kill()
                    killed.add(target)
                else:
                    fault = Fault(target=target, partitioned=on, stamp=time.time())
                    bus.put(keys.fault(target), encode(fault))
            leader_status = recorder.status.get("leader", {})
            started = leader_status.get("started_stamp")
            if isinstance(started, float):
                leader_start = started - t0
                if plan_timed:
                    # Gathering and holds for blind robots delay the plan: run it to its end.
                    held = leader_status.get("held_s", 0.0)
                    late = float(held) if isinstance(held, int | float) else 0.0
                    # A reference held for good (blocked by a dead robot) must not keep the
                    # run going for ever: at most twice the plan's length.
                    t_end = max(t_end, started + duration + min(late, duration))
            dead = [c for c in children if not c.alive() and c.name not in killed]
            if dead:
                raise SimError(f"{dead[0].name} died during the run:\n{dead[0].tail()}")
            if opts.live and time.monotonic() >= next_line:
                next_line = time.monotonic() + (0.5 if sys.stdout.isatty() else 5.0)
                _live_line(recorder, time.time() - t0, duration)
        interrupted = stop.is_set()
        t_end = min(t_end, time.time())
        recorder.recording = False
    finally:
        # Agents first, so every robot is commanded to zero while the world still runs.
        for c in agents:
            c.terminate()
        for c in agents:
            await c.wait(STOP_TIMEOUT_S)
        if bus is not None:
            with contextlib.suppress(SimError):
                await _wait_for(
                    lambda: all(
                        recorder.status.get(r, {}).get("mode") == "stopped" for r in robots
                    ),
                    2.0,
                    "final agent status",
                )
        for c in reversed(children[1:]):
            if c not in agents:
                c.terminate()
                await c.wait(STOP_TIMEOUT_S)
        if bus is not None:
            await bus.close()
        router.terminate()
        await router.wait(STOP_TIMEOUT_S)
        if opts.live:
            print(flush=True)

    if not recorder.truth or not recorder.offsets or not recorder.leader:
        raise SimError("no ground truth, leader state or formation was recorded")
    truth = [s for s in recorder.truth if s[0] <= t_end]
    gather_report = None
    if gather is not None:
        leader = recorder.status.get("leader", {})
        gather_report = {
            "rule": gather,
            "started_at_s": None if leader_start is None else round(leader_start, 3),
            "waited_s": leader.get("gather_waited_s"),
            "timed_out": leader.get("gather_timed_out"),
        }
        if opts.steady_after_s is None and leader_start is not None:
            steady_after += leader_start  # the plan's times count from the leader's start
    trace = build_trace(robots, t0, truth, recorder.leader, recorder.offsets, recorder.commands)
    metrics = summarize(
        trace,
        formation=plan["formation"],
        duration_s=float(trace.t[-1]) if len(trace.t) else 0.0,
        control_rate_hz=cfg.control.rate_hz,
        steady_after_s=steady_after,
        loop=aggregate_loops({r: recorder.status.get(r, {}) for r in robots}),
        extra={
            "interrupted": interrupted,
            "seed": opts.seed,
            "tracker": cfg.control.tracker,
            "mocap": opts.mocap,
            "driver": opts.driver or cfg.robots[0].driver,
            "notes": plan.get("notes", []),
            "gather": gather_report,
            "faults": _fault_report(opts, recorder, trace, t0, events, steady_after),
        },
    )
    write_metrics(out / "metrics.json", metrics)
    write_trace(out / "trace.csv", trace)
    if opts.figures:
        write_figures(out, trace, plan["formation"])
    return metrics


async def _start_emulated_opencrs(
    children: list[Child], logs: Path, bus_spec: str, swarm: str, data: dict[str, Any]
) -> None:
    """One emulated OpenCR per robot on its own pseudo-terminal; robots drive through it."""
    for robot in data["robots"]:
        name = robot["name"]
        argv = [
            sys.executable,
            "-m",
            "tb3_driver.emulator",
            "--robot",
            name,
            "--bus",
            bus_spec,
            "--swarm",
            swarm,
        ]
        emulator = Child(f"opencr-{name}", argv, logs, nice=CONTROL_NICE, pipe=True)
        children.append(emulator)
        robot["driver"] = "serial"
        robot["driver_options"] = {"port": await emulator.first_line(20.0)}


def _fault_report(
    opts: SimOptions,
    rec: Recorder,
    trace: Any,
    t0: float,
    events: list[dict[str, Any]],
    steady_after_s: float,
) -> dict[str, Any]:
    """What was injected, and the worst error while the motion capture was blacked out."""
    report: dict[str, Any] = {"events": events}
    world = rec.status.get("world", {})
    report["frames_dropped"] = world.get("frames_dropped", 0)
    kills = [e for e in events if e["kind"] == "kill"]
    if kills and len(trace.t):
        gone = {e["target"] for e in kills}
        survivors = [i for i, r in enumerate(trace.robots) if r not in gone]
        t_kill = min(e["t"] for e in kills)
        after = trace.t >= t_kill
        if survivors and after.any():
            worst = trace.errors[:, survivors].max(axis=1)
            settle = settle_time(trace.t[after], worst[after])
            report["survivors"] = [trace.robots[i] for i in survivors]
            report["recovery_time_s"] = None if settle is None else round(settle - t_kill, 3)
            late = trace.t >= t_kill + 5.0
            report["survivors_max_error_5s_after_m"] = (
                round(float(worst[late].max()), 4) if late.any() else None
            )
    spec = opts.pose_faults
    if spec is not None and spec.blackout_s > 0 and world.get("fault_clock_epoch"):
        offset = float(world["fault_clock_epoch"]) - t0
        end = float(trace.t[-1]) if len(trace.t) else 0.0
        windows = [(a + offset, b + offset) for a, b in PoseFaults(spec).blackouts(end - offset)]
        steady = [(a, b) for a, b in windows if a >= steady_after_s]
        inside = np.zeros(len(trace.t), dtype=bool)
        for a, b in steady:
            inside |= (trace.t >= a) & (trace.t < b)
        report["blackouts_s"] = [[round(a, 3), round(b, 3)] for a, b in windows]
        report["blackout_max_error_m"] = (
            round(float(trace.errors[inside].max()), 4) if inside.any() else None
        )
        report["blackout_max_path_deviation_m"] = _round(path_deviation(trace, steady))
    return report


def _round(x: float | None) -> float | None:
    return None if x is None else round(x, 4)


def _port_open(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _live_line(rec: Recorder, t: float, duration: float) -> None:
    errors = rec.live_errors()
    rates = [
        1e3 / f["period_p50_ms"]
        for r in rec.robots
        if (f := rec.status.get(r)) and f.get("period_p50_ms")
    ]
    err = " ".join(f"{r}={e:.3f}" for r, e in errors.items())
    rate = f"{min(rates):.1f}-{max(rates):.1f} Hz" if rates else "-"
    misses = sum(int(f.get("deadline_misses", 0)) for r in rec.robots if (f := rec.status.get(r)))
    line = f"t={t:5.1f}/{duration:.0f}s  error[m] {err}  loop {rate}, {misses} deadline misses"
    if sys.stdout.isatty():
        print("\r" + line.ljust(110), end="", flush=True)
    else:
        print(line, flush=True)


def format_summary(metrics: dict[str, Any], out: Path) -> str:
    s = metrics["summary"]
    loop = metrics["loop"]
    lines = [
        f"formation {metrics['formation']}: {metrics['robots']} robots, "
        f"{metrics['duration_s']:.1f} s at {metrics['control_rate_hz']:g} Hz",
        f"  rms error {s['rms_error_m']} m, steady max {s['steady_max_error_m']} m "
        f"(after {metrics['steady_after_s']:g} s), settle {s['settle_time_s']} s",
        f"  min separation {s['min_separation_m']} m, collisions {s['collisions']}, "
        f"max speed {s['max_speed_mps']} m/s",
        f"  loop: {loop['ticks']} ticks, period p50 {loop['period_p50_ms']} ms "
        f"p99 {loop['period_p99_ms']} ms, compute p99 {loop['tick_compute_p99_ms']} ms, "
        f"deadline misses {loop['deadline_misses']}",
    ]
    for r, p in metrics["per_robot"].items():
        lines.append(
            f"  {r}: rms {p['rms_error_m']} max {p['max_error_m']} final {p['final_error_m']} "
            f"settle {p['settle_time_s']} s steady max {p['steady_max_error_m']}"
        )
    lines.append(f"  run folder: {out}  (metrics.json, trace.csv, paths.png, errors.png)")
    return "\n".join(lines)
