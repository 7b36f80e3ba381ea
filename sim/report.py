"""What a finished run says, beyond sim.metrics: faults injected and their effect, the
gathering, the text summary and the live progress line. Pure: no I/O.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sim.faults import PoseFaults, PoseFaultSpec
from sim.metrics import Trace, path_deviation, settle_time

if TYPE_CHECKING:  # the report stays pure: the recorder lives on the bus
    from sim.recorder import Recorder


def gather_report(
    rule: Any, leader: dict[str, Any], leader_start_s: float | None
) -> dict[str, Any]:
    """How the gathering went: `rule` as the plan gave it, `leader` its last status."""
    return {
        "rule": rule,
        "started_at_s": None if leader_start_s is None else round(leader_start_s, 3),
        "waited_s": leader.get("gather_waited_s"),
        "timed_out": leader.get("gather_timed_out"),
    }


def fault_report(
    pose_faults: PoseFaultSpec | None,
    world: dict[str, Any],
    trace: Trace,
    t0: float,
    events: list[dict[str, Any]],
    steady_after_s: float,
) -> dict[str, Any]:
    """What was injected, and the worst error while the motion capture was blacked out.

    `world` is the world's last status; `events` the kills and partitions as they happened,
    in run time; `t0` the wall-clock time the run's time counts from.
    """
    report: dict[str, Any] = {"events": events}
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
    spec = pose_faults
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


def live_line(rec: Recorder, t: float, duration: float, wall_s: float | None = None) -> str:
    """One line of the run's progress: each robot's error now, the loop rates and misses,
    and, given the wall time the run has taken so far, an estimate of the time left."""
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
    if wall_s is not None and t > 0:
        line += f"  ~{wall_s * max(duration - t, 0.0) / t:.0f} s left"
    return line


MIN_TRACE_COVERAGE = 0.95


def coverage_problem(metrics: Mapping[str, Any]) -> str | None:
    """Why the run's figures cannot be trusted for want of samples, or None."""
    coverage = metrics.get("trace_coverage")
    if not isinstance(coverage, int | float) or coverage >= MIN_TRACE_COVERAGE:
        return None
    gap = metrics.get("summary", {}).get("world_max_gap_s")
    return (
        f"the trace covers {coverage:.1%} of the {metrics.get('sim_time_s')} s run (at least "
        f"{MIN_TRACE_COVERAGE:.0%} needed; longest gap between ground-truth samples {gap} s): "
        "the world or the recorder did not keep up, and the metrics would describe a run "
        "it did not see"
    )


MAX_LATE_TICKS = 0.01


def lateness_warning(metrics: Mapping[str, Any]) -> str | None:
    """What a run whose agents ran late too often says of the machine, or None.

    The run's figures stand (the trace saw it), but they are of a swarm starved of CPU,
    not of the controller: a user should not read them as its performance.
    """
    loop = metrics.get("loop", {})
    ticks, misses = loop.get("ticks") or 0, loop.get("deadline_misses") or 0
    if metrics.get("engine") == "inproc" or not ticks or misses <= MAX_LATE_TICKS * ticks:
        return None
    robots = metrics.get("robots")
    return (
        f"{misses / ticks:.1%} of the agents' control ticks were late (at most "
        f"{MAX_LATE_TICKS:.0%} is a swarm that keeps its rate): this machine did not run "
        f"{robots} agents at {metrics.get('control_rate_hz')} Hz in real time, and the figures "
        "are of a swarm short of CPU; `--engine inproc` runs it on simulated time "
        "(docs/scaling.md)"
    )


def format_summary(metrics: dict[str, Any], out: Path) -> str:
    """The run in a few lines of text, as `swarm sim` and `swarm record` print it."""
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
