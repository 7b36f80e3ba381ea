"""Run metrics from ground truth: the report's J_i(t) (eq. 4.1) and the metrics.json summary.

The error of robot i at time t is |r_i^d(t) - r_i(t)|, with r_i(t) the world's true position
and r_i^d(t) the target given by the leader's true xi_d(t) and the template, not by any
agent's belief. xi_d(t) between leader messages is the last message carried forward by its
own rate and accel (exact for the continuous reference, and for the step reference, whose
rate is zero). Pure numpy: no I/O.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nav.map import ObstacleMap
from swarm.config import ArenaSection
from swarm.geometry import BURGER, FloatArray, formation_points

SETTLE_TOLERANCE_M = 0.05
COLLISION_DISTANCE_M = 0.2
# metrics.json fields measured on the machine's clock, not the run's: they differ between
# two runs of one seed even in the in-process engine, whose other fields do not.
WALL_CLOCK_FIELDS = ("wall_s", "processes")


@dataclass(frozen=True)
class LeaderSample:
    stamp: float
    xi: tuple[float, float, float, float]
    xi_rate: tuple[float, float, float, float]
    xi_accel: tuple[float, float, float, float]


@dataclass(frozen=True)
class Trace:
    robots: list[str]
    t: FloatArray  # (T,) seconds since the run started
    poses: FloatArray  # (T, N, 3) true poses
    targets: FloatArray  # (T, N, 2)
    errors: FloatArray  # (T, N)
    commands: FloatArray  # (T, N, 2) last commanded (v, w)
    applied: FloatArray  # (T, N, 2) (v, w) the world applied


def leader_xi_at(samples: Sequence[LeaderSample], stamps: Sequence[float], t: float) -> FloatArray:
    i = bisect.bisect_right(stamps, t) - 1
    if i < 0:
        return np.array(samples[0].xi)
    s = samples[i]
    dt = t - s.stamp
    accel = 0.5 * np.array(s.xi_accel) * dt * dt
    xi: FloatArray = np.array(s.xi) + np.array(s.xi_rate) * dt + accel
    return xi


def build_trace(
    robots: list[str],
    t0: float,
    truth: Sequence[tuple[float, Mapping[str, Sequence[float]], Mapping[str, Sequence[float]]]],
    leader: Sequence[LeaderSample],
    offsets: Mapping[str, Sequence[float]],
    commands: Mapping[str, Sequence[tuple[float, float, float]]],
) -> Trace:
    """Align truth samples (stamp, poses, applied) with the leader and the commands."""
    stamps = [s.stamp for s in leader]
    off = np.array([offsets[r] for r in robots], dtype=np.float64)
    cmd_stamps = {r: [c[0] for c in commands.get(r, [])] for r in robots}
    rows_t, rows_p, rows_tg, rows_c, rows_a = [], [], [], [], []
    for stamp, poses, applied in truth:
        xi = leader_xi_at(leader, stamps, stamp)
        rows_t.append(stamp - t0)
        rows_p.append([poses[r] for r in robots])
        rows_a.append([applied[r] for r in robots])
        rows_tg.append(formation_points(xi, off))
        row_c = []
        for r in robots:
            k = bisect.bisect_right(cmd_stamps[r], stamp) - 1
            row_c.append(commands[r][k][1:] if k >= 0 else (0.0, 0.0))
        rows_c.append(row_c)
    poses_arr = np.array(rows_p, dtype=np.float64).reshape(-1, len(robots), 3)
    targets_arr = np.array(rows_tg, dtype=np.float64).reshape(-1, len(robots), 2)
    errors = np.linalg.norm(targets_arr - poses_arr[:, :, :2], axis=2)
    return Trace(
        robots=robots,
        t=np.array(rows_t, dtype=np.float64),
        poses=poses_arr,
        targets=targets_arr,
        errors=errors,
        commands=np.array(rows_c, dtype=np.float64).reshape(-1, len(robots), 2),
        applied=np.array(rows_a, dtype=np.float64).reshape(-1, len(robots), 2),
    )


def path_deviation(
    trace: Trace, windows: Sequence[tuple[float, float]], margin_s: float = 3.0
) -> float | None:
    """Largest distance, inside the windows, from a robot to its own target path.

    Unlike J_i, this does not count being behind or ahead along the path (a robot that stops
    on its path during a mocap blackout has not left it); the path is the target's trace
    from `margin_s` before the window to `margin_s` after it.
    """
    worst: float | None = None
    for a, b in windows:
        inside = (trace.t >= a) & (trace.t < b)
        near = (trace.t >= a - margin_s) & (trace.t <= b + margin_s)
        if not inside.any():
            continue
        for i in range(len(trace.robots)):
            robot = trace.poses[inside, i, :2]
            path = trace.targets[near, i]
            d = np.linalg.norm(robot[:, None, :] - path[None, :, :], axis=2).min(axis=1)
            worst = max(worst or 0.0, float(d.max()))
    return worst


def settle_time(t: FloatArray, e: FloatArray, tol: float = SETTLE_TOLERANCE_M) -> float | None:
    """First time after which e stays <= tol until the end; None if it never does."""
    if len(e) == 0 or e[-1] > tol:
        return None
    above = np.flatnonzero(e > tol)
    if len(above) == 0:
        return float(t[0])
    return float(t[above[-1] + 1])


def min_separation(poses: FloatArray) -> tuple[float, int]:
    """Smallest centre distance over the run, and the number of pairs ever closer than 0.2 m."""
    n = poses.shape[1]
    smallest = math.inf
    collisions = 0
    # Robot i against every j > i at once: N steps of numpy instead of N (N - 1) / 2 of
    # Python (a 1000-robot run's metrics took minutes), the same distances bit for bit.
    for i in range(n - 1):
        d = np.linalg.norm(poses[:, i + 1 :, :2] - poses[:, i : i + 1, :2], axis=2)
        if d.size:
            smallest = min(smallest, float(d.min()))
            collisions += int((d < COLLISION_DISTANCE_M).any(axis=0).sum())
    return (smallest if n > 1 else math.nan), collisions


def world_max_gap(t: FloatArray) -> float | None:
    """The longest wait between two ground-truth samples (the world publishes at 100 Hz).

    The simulated world is one process keeping real time; on a starved machine it can stall
    (or its samples be dropped on the way) for longer than the agents' pose timeout, and the
    agents then coast or stop for want of poses while the reference runs on. The figure lets
    a reader tell such a run from a controller that tracks badly.
    """
    return float(np.diff(t).max()) if len(t) > 1 else None


def trace_coverage(t: FloatArray, run_s: float, period_s: float, slack: float = 5.0) -> float:
    """The fraction of the run [0, run_s] that the trace's samples at times `t` cover.

    A sample covers the time up to the next one, but at most `slack` periods: a gap longer
    than that (a stalled world, a recorder that fell behind, a trace that stops early)
    counts as missing beyond it. The run's start and end count as samples, so a trace that
    begins late or ends early loses that time too. 1.0 for a run sampled throughout.

    Five periods of the world's 100 Hz truth are 50 ms, in which a Burger at full speed
    moves 1.1 cm: shorter gaps (a world tick that came late on a loaded machine) are within
    what the metrics resolve anyway, and count as covered.
    """
    if not run_s > 0:
        return 1.0 if len(t) else 0.0
    inside = np.clip(np.asarray(t, dtype=np.float64), 0.0, run_s)
    points = np.concatenate([[0.0], np.sort(inside), [run_s]])
    covered = float(np.minimum(np.diff(points), slack * period_s).sum())
    if len(t) == 0:
        covered = 0.0
    return min(1.0, covered / run_s)


def deterministic_part(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """metrics.json without the fields that are wall-clock by nature (`WALL_CLOCK_FIELDS`):
    what two in-process runs of one seed give bit for bit."""
    return {k: v for k, v in metrics.items() if k not in WALL_CLOCK_FIELDS}


@dataclass(frozen=True)
class ObstacleContacts:
    """Each robot's body clearance to the arena's walls and obstacles over the run."""

    clearance: FloatArray  # (T, N): distance from the robot's disc (< 0: touching)
    episodes: list[tuple[float, str, float, float]]  # (t, robot, x, y) where a contact began

    @property
    def min_clearance(self) -> float:
        return float(self.clearance.min()) if self.clearance.size else math.nan


def obstacle_contacts(
    trace: Trace, arena: ArenaSection, robot_radius_m: float = BURGER.robot_radius_m
) -> ObstacleContacts:
    """A robot touching an obstacle or crossing a wall is a collision; one per episode."""
    m = ObstacleMap.from_arena(arena)
    t_count, n = trace.poses.shape[:2]
    xy = trace.poses[:, :, :2].reshape(-1, 2)
    body = (m.clearance(xy) - robot_radius_m).reshape(t_count, n) if xy.size else np.zeros((0, n))
    episodes: list[tuple[float, str, float, float]] = []
    touching = body < 0
    for i, name in enumerate(trace.robots):
        starts = np.flatnonzero(touching[:, i] & ~np.concatenate([[False], touching[:-1, i]]))
        for k in starts:
            x, y = trace.poses[k, i, :2]
            episodes.append((float(trace.t[k]), name, float(x), float(y)))
    return ObstacleContacts(body, sorted(episodes))


def _r(x: float | None, digits: int = 4) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), digits)


def summarize(
    trace: Trace,
    formation: str,
    duration_s: float,
    control_rate_hz: float,
    steady_after_s: float,
    loop: Mapping[str, Any],
    extra: Mapping[str, Any] | None = None,
    arena: ArenaSection | None = None,
    robot_radius_m: float = BURGER.robot_radius_m,
) -> dict[str, Any]:
    per_robot: dict[str, dict[str, float | None]] = {}
    steady = trace.t >= steady_after_s
    for i, name in enumerate(trace.robots):
        e = trace.errors[:, i]
        per_robot[name] = {
            "rms_error_m": _r(float(np.sqrt(np.mean(e**2)))) if len(e) else None,
            "max_error_m": _r(float(e.max())) if len(e) else None,
            "final_error_m": _r(float(e[-1])) if len(e) else None,
            "settle_time_s": _r(settle_time(trace.t, e), 2),
            "steady_max_error_m": _r(float(e[steady].max())) if steady.any() else None,
            "max_speed_mps": _r(float(np.abs(trace.applied[:, i, 0]).max())) if len(e) else None,
        }
    settles = [p["settle_time_s"] for p in per_robot.values()]
    steady_max = [p["steady_max_error_m"] for p in per_robot.values()]
    sep, collisions = min_separation(trace.poses)
    all_e = trace.errors
    summary = {
        "rms_error_m": _r(float(np.sqrt(np.mean(all_e**2)))) if all_e.size else None,
        "steady_max_error_m": None if None in steady_max else _r(max(steady_max)),  # type: ignore[type-var]
        "settle_time_s": None if None in settles else _r(max(settles), 2),  # type: ignore[type-var]
        "final_error_max_m": _r(float(all_e[-1].max())) if all_e.size else None,
        "min_separation_m": _r(sep),
        "collisions": collisions,
        "max_speed_mps": _r(float(np.abs(trace.applied[:, :, 0]).max())) if all_e.size else None,
        "world_max_gap_s": _r(world_max_gap(trace.t), 3),
    }
    if arena is not None:
        contacts = obstacle_contacts(trace, arena, robot_radius_m)
        summary["obstacle_collisions"] = len(contacts.episodes)
        summary["min_obstacle_clearance_m"] = _r(contacts.min_clearance)
        for i, name in enumerate(trace.robots):
            body = contacts.clearance[:, i]
            per_robot[name]["min_obstacle_clearance_m"] = (
                _r(float(body.min())) if len(body) else None
            )
    out: dict[str, Any] = {
        "schema": 1,
        "formation": formation,
        "robots": len(trace.robots),
        "duration_s": round(duration_s, 3),
        "control_rate_hz": control_rate_hz,
        "steady_after_s": steady_after_s,
        "per_robot": per_robot,
        "summary": summary,
        "loop": dict(loop),
    }
    if extra:
        out.update(extra)
    return out


def aggregate_loops(statuses: Mapping[str, Mapping[str, Any]]) -> dict[str, float | int]:
    """Swarm-wide loop figures from each agent's last status: sums, worst percentiles."""
    fields = [s for s in statuses.values() if "ticks" in s]
    if not fields:
        return {
            "ticks": 0,
            "period_p50_ms": 0.0,
            "period_p99_ms": 0.0,
            "tick_compute_p99_ms": 0.0,
            "deadline_misses": 0,
        }
    return {
        "ticks": int(sum(f["ticks"] for f in fields)),
        "period_p50_ms": round(float(np.median([f["period_p50_ms"] for f in fields])), 3),
        "period_p99_ms": round(float(max(f["period_p99_ms"] for f in fields)), 3),
        "period_max_ms": round(float(max(f.get("period_max_ms", 0.0) for f in fields)), 3),
        "tick_compute_p99_ms": round(float(max(f["tick_compute_p99_ms"] for f in fields)), 3),
        "deadline_misses": int(sum(f["deadline_misses"] for f in fields)),
    }
