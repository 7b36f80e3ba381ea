"""What a `swarm sim` run is asked to do: its options, and the faults it injects on a clock."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from sim.faults import Freeze, PoseFaultSpec

SERIAL_EMULATED = "serial-emulated"  # serial driver -> pty -> emulated OpenCR -> world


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
    allow_close_targets: bool = False
    figures: bool = True
    mcap: bool = True  # run.mcap: every message of the run (observe/, `swarm record`)
    pose_faults: PoseFaultSpec | None = None
    kills: list[tuple[str, float]] = field(default_factory=list)
    partitions: list[tuple[str, float, float]] = field(default_factory=list)
    freezes: list[Freeze] = field(default_factory=list)
    engine: str = "process"  # or "inproc": one process on a simulated clock (sim.inproc)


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


def fault_schedule(opts: SimOptions) -> list[tuple[float, str, str, bool]]:
    """(time, kind, target, on) in run time, sorted."""
    events = [(t, "kill", name, True) for name, t in opts.kills]
    for name, t1, t2 in opts.partitions:
        events += [(t1, "partition", name, True), (t2, "partition", name, False)]
    return sorted(events)


def pose_fault_args(spec: PoseFaultSpec | None) -> list[str]:
    """The `swarm world` options that inject these mocap faults."""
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
