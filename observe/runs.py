"""A run read back from its MCAP recording: what the plots and the comparison need.

`load_run` decodes the raw channels (never the decoded ones: those are for viewers) into
ground truth, the leader's reference, the template, the commands, each agent's mode and each
process's status over time, and liveliness changes. Pure apart from reading the file.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from observe.channels import KINDS, peek_kind
from observe.recording import RecordingError, iter_raw, read_config_text
from sim.metrics import LeaderSample, Trace, build_trace
from swarm.config import ConfigError, SwarmConfig, parse_config
from swarm.protocol import (
    AgentState,
    Command,
    Formation,
    LeaderState,
    PoseFrame,
    ProtocolError,
    Status,
    Truth,
    decode,
)


@dataclass
class RunData:
    config: SwarmConfig | None = None
    truth: list[tuple[float, dict[str, tuple[float, ...]], dict[str, tuple[float, ...]]]] = field(
        default_factory=list
    )
    # Measured pose frames: the positions of a real swarm, which has no ground truth.
    frames: list[tuple[float, dict[str, tuple[float, ...]], dict[str, tuple[float, ...]]]] = field(
        default_factory=list
    )
    leader: list[LeaderSample] = field(default_factory=list)
    offsets: dict[str, tuple[float, float]] = field(default_factory=dict)
    formation_name: str | None = None
    commands: dict[str, list[tuple[float, float, float]]] = field(default_factory=dict)
    modes: dict[str, list[tuple[float, str]]] = field(default_factory=dict)
    statuses: dict[str, list[tuple[float, dict[str, Any]]]] = field(default_factory=dict)
    alive: dict[str, list[tuple[float, bool]]] = field(default_factory=dict)
    rejected: int = 0

    @property
    def robots(self) -> list[str]:
        if self.config is not None:
            return self.config.robot_names
        names = set(self.truth[0][1]) if self.truth else set(self.modes)
        return sorted(names)


def load_run(path: Path) -> RunData:
    run = RunData()
    text = read_config_text(path)
    if text is not None:
        try:
            run.config = parse_config(tomllib.loads(text), f"{path}:swarm.toml")
        except (ConfigError, tomllib.TOMLDecodeError):
            run.config = None  # robots are then taken from the truth
    for event in iter_raw(path):
        chunks = event.key.split("/")
        if event.alive is not None:
            run.alive.setdefault(chunks[-1], []).append((event.log_ns * 1e-9, event.alive))
            continue
        assert event.payload is not None
        kind = peek_kind(event.payload)
        if kind is None:
            continue
        try:
            m = decode(event.payload, KINDS[kind])
        except ProtocolError:
            run.rejected += 1
            continue
        if isinstance(m, PoseFrame):
            still: dict[str, tuple[float, ...]] = {r: (0.0, 0.0) for r in m.poses}
            run.frames.append((m.stamp, dict(m.poses), still))
        elif isinstance(m, Truth):
            run.truth.append((m.stamp, dict(m.poses), dict(m.velocities)))
        elif isinstance(m, LeaderState):
            run.leader.append(LeaderSample(m.stamp, m.xi, m.xi_rate, m.xi_accel))
        elif isinstance(m, Formation):
            run.offsets = dict(m.offsets)
            run.formation_name = m.formation
        elif isinstance(m, Command):
            run.commands.setdefault(m.robot, []).append((m.stamp, m.v, m.w))
        elif isinstance(m, AgentState):
            run.modes.setdefault(m.robot, []).append((m.stamp, m.mode))
        elif isinstance(m, Status):
            run.statuses.setdefault(m.source, []).append((m.stamp, dict(m.fields)))
    return run


def run_trace(run: RunData, t0: float | None = None) -> Trace:
    """The sim's trace (sim.metrics.build_trace) from a recording; t counts from `t0`.

    Positions are the ground truth where the recording has it (a sim), else the measured
    pose frames (a real swarm), whose errors then include the mocap's own noise.
    """
    samples = run.truth or run.frames
    if not samples:
        raise RecordingError("no ground truth (sim/truth) or pose frames (poses/*) recorded")
    if not run.leader or not run.offsets:
        raise RecordingError("no leader state or formation template in the recording")
    robots = [r for r in run.robots if r in samples[0][1] and r in run.offsets]
    # Like the sim's own run, the trace starts once every robot and the leader are alive.
    begin = all_alive_at(run, [*robots, "leader"]) if t0 is None else t0
    # Frames where a robot was not tracked are skipped: the trace needs every robot.
    complete = [s for s in samples if all(r in s[1] for r in robots) and s[0] >= (begin or 0.0)]
    if not complete:
        raise RecordingError("no sample with every robot's position after they were all alive")
    start = complete[0][0] if begin is None else begin
    return build_trace(robots, start, complete, run.leader, run.offsets, run.commands)


def all_alive_at(run: RunData, members: list[str]) -> float | None:
    """When the last of `members` came alive (None if they never were all alive at once)."""
    events = sorted((t, name, alive) for name, ev in run.alive.items() for t, alive in ev)
    alive: set[str] = set()
    for t, name, up in events:
        (alive.add if up else alive.discard)(name)
        if set(members) <= alive:
            return t
    return None
