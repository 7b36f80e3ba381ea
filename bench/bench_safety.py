"""Cost per control tick of the safety filter and the pose filter, and the 8-robot swap.

Run: `python bench/bench_safety.py`; prints the figures and writes bench/results/safety.md.
Target: `safe_command` under 1 ms with 8 robots in range (p99, one core). The closed-loop
part repeats the issue's acceptance in pure form (8 robots cross a 1 m circle: every pair
>= 0.2 m apart, every robot arrives), with a go-to-goal nominal and with the agent's own
tracker (`agent.tracking.track` + `limit`) as nominal. Every parameter is the shipped one:
what a default swarm file gives a running agent.
"""

from __future__ import annotations

import math
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from agent.estimator import FilterConfig, PoseFilter
from agent.safety import Other, SafetyParams, safe_command
from agent.tracking import TrackerState, TrackGains, limit, track
from swarm.config import default_config, parse_config
from swarm.geometry import rot2, unicycle_step

TARGET_US = 1000.0
RESULT = Path(__file__).resolve().parent / "results" / "safety.md"
SHIPPED = parse_config(default_config(8))
DT = 1.0 / SHIPPED.control.rate_hz
P = SafetyParams.from_config(SHIPPED)
GAINS = TrackGains.from_config(SHIPPED)


Timing = tuple[float, float, float, float, float]


def timed(fn: Callable[[], object], n: int = 3000) -> Timing:
    """Mean, p50 and p99 of one call in wall time, and p50 and p99 in this thread's CPU
    time, microseconds. On a shared, loaded machine the wall time includes the time spent
    waiting for a core; the CPU time is the call's own cost, what one free core would see."""
    for _ in range(200):
        fn()
    wall = np.empty(n)
    cpu = np.empty(n)
    for k in range(n):
        t0, c0 = time.perf_counter(), time.thread_time()
        fn()
        wall[k], cpu[k] = time.perf_counter() - t0, time.thread_time() - c0
    us, cpu_us = wall * 1e6, cpu * 1e6
    return (
        float(us.mean()),
        float(np.percentile(us, 50)),
        float(np.percentile(us, 99)),
        float(np.percentile(cpu_us, 50)),
        float(np.percentile(cpu_us, 99)),
    )


def ring(n: int, radius: float, coop: bool = True) -> list[Other]:
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False) + 0.1
    return [
        Other(f"r{k}", radius * math.cos(t), radius * math.sin(t), t + math.pi, (0.05, 0.0), coop)
        for k, t in enumerate(a)
    ]


def filter_tick() -> Callable[[], object]:
    f = PoseFilter(FilterConfig.from_config(SHIPPED))
    state = {"t": 0.0}
    f.update(0.0, 0.0, 0.0, 0.0)

    def tick() -> object:
        t = state["t"] = state["t"] + DT
        f.update(0.1 * t, 0.0, 0.0, t - 0.004)  # a fresh pose, 4 ms old
        f.update(0.1 * t, 0.0, 0.0, t - 0.001)
        e = f.estimate(t)
        f.command(0.1, 0.0, t)
        return e

    return tick


def timing_rows() -> list[tuple[str, Timing]]:
    pose = np.array([0.0, 0.0, 0.3])
    cases: list[tuple[str, Callable[[], object]]] = [
        ("safe_command, nobody in range", lambda: safe_command(pose, (0.2, 0.5), [], P)),
        (
            "safe_command, 8 in range, none binding",
            lambda: safe_command(pose, (0.1, 0.5), ring(8, 0.9), P),
        ),
        (
            "safe_command, 8 in range, several binding",
            lambda: safe_command(pose, (0.2, 0.5), ring(8, 0.45), P),
        ),
        (
            "safe_command, 1 head-on, deadlock escape",
            lambda: safe_command((0.0, 0.0, 0.0), (0.2, 0.0), [Other("a", 0.42, 0.0, math.pi)], P),
        ),
        (
            "safe_command, 8 too close, relaxed (LP)",
            lambda: safe_command(pose, (0.2, 0.5), ring(8, 0.3, coop=False), P),
        ),
        ("PoseFilter: 2 updates + estimate + command", filter_tick()),
    ]
    rows = []
    for label, fn in cases:
        t = timed(fn)
        rows.append((label, t))
        print(
            f"{label}: wall mean {t[0]:.0f} us, p50 {t[1]:.0f} us, p99 {t[2]:.0f} us; "
            f"CPU p50 {t[3]:.0f} us, p99 {t[4]:.0f} us"
        )
    return rows


Nominal = Callable[
    [int, np.ndarray, np.ndarray, list[TrackerState], tuple[float, float]], tuple[float, float]
]


def point_goal(
    i: int, pose: np.ndarray, goal: np.ndarray, st: list[TrackerState], prev: tuple[float, float]
) -> tuple[float, float]:
    q = pose[:2] + P.look_ahead_m * np.array([math.cos(pose[2]), math.sin(pose[2])])
    u = goal - q
    s = float(np.hypot(*u))
    if s > 0.2:
        u *= 0.2 / s
    z = rot2(float(pose[2])).T @ u
    return float(z[0]), float(z[1]) / P.look_ahead_m


def agent_tracker(
    i: int, pose: np.ndarray, goal: np.ndarray, st: list[TrackerState], prev: tuple[float, float]
) -> tuple[float, float]:
    zero = np.zeros(2)
    v, w, st[i] = track(pose, goal, zero, zero, GAINS, st[i])
    lim = SHIPPED.limits
    return limit(v, w, prev, DT, P.limits, lim.max_linear_accel_mps2, lim.max_angular_accel_radps2)


def swap(nominal: Nominal, jitter: float, seed: int, bound_s: float = 90.0) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    n = 8
    a = 2.0 * math.pi * np.arange(n) / n
    poses = np.column_stack([np.cos(a), np.sin(a), a + math.pi])
    poses[:, :2] += rng.normal(0.0, jitter, (n, 2))
    goals = -poses[:, :2].copy()
    states = [TrackerState() for _ in range(n)]
    cmds = [(0.0, 0.0)] * n
    arrived: list[float | None] = [None] * n
    smallest, relaxed, ticks = math.inf, 0, 0
    for step in range(int(bound_s / DT)):
        t = step * DT
        others = [
            Other(str(j), float(x), float(y), float(th)) for j, (x, y, th) in enumerate(poses)
        ]
        new = []
        for i in range(n):
            r = safe_command(
                poses[i],
                nominal(i, poses[i], goals[i], states, cmds[i]),
                others[:i] + others[i + 1 :],
                P,
            )
            new.append((r.v, r.w))
            relaxed += r.relaxed
            ticks += 1
        cmds = new
        for i in range(n):
            x, y, th = (float(c) for c in poses[i])
            poses[i] = unicycle_step(x, y, th, *cmds[i], DT)
        d = np.hypot(*(poses[:, None, :2] - poses[None, :, :2]).transpose(2, 0, 1))
        smallest = min(smallest, float(d[np.triu_indices(n, 1)].min()))
        for i in range(n):
            if arrived[i] is None and float(np.hypot(*(poses[i, :2] - goals[i]))) < 0.06:
                arrived[i] = t
        if all(x is not None for x in arrived):
            break
    done = [x for x in arrived if x is not None]
    return {
        "min_separation_m": smallest,
        "arrived": len(done),
        "last_arrival_s": max(done) if len(done) == n else math.nan,
        "relaxed_ticks": relaxed,
        "ticks": ticks,
    }


def main() -> int:
    rows = timing_rows()
    worst_p99 = max(t[4] for label, t in rows if label.startswith("safe_command"))
    worst_wall_p99 = max(t[2] for label, t in rows if label.startswith("safe_command"))
    ok_time = worst_p99 < TARGET_US

    runs = []
    for name, nominal in (
        ("go-to-goal (look-ahead point)", point_goal),
        ("agent tracker", agent_tracker),
    ):
        for jitter, seed in ((0.0, 0), (0.01, 1), (0.05, 2), (0.05, 3)):
            r = swap(nominal, jitter, seed)
            runs.append((name, jitter, seed, r))
            print(
                f"swap, {name}, jitter {jitter} m seed {seed}: min separation "
                f"{r['min_separation_m']:.3f} m, {r['arrived']}/8 arrived, last at "
                f"{r['last_arrival_s']:.1f} s, relaxed {r['relaxed_ticks']}"
            )
    ok_swap = all(r["min_separation_m"] >= 0.2 and r["arrived"] == 8 for *_, r in runs)

    lines = [
        "# Safety filter and pose filter",
        "",
        f"`python bench/bench_safety.py`, {time.strftime('%Y-%m-%d')} - one core, Python "
        f"{platform.python_version()} on "
        f"{platform.machine()}, numpy {np.__version__}, load average "
        f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores. 3000 timed calls per case.",
        "",
        f"Parameters: the shipped defaults (a default swarm file): look-ahead "
        f"{P.look_ahead_m * 100:g} cm, min distance {P.min_distance_m:g} m between centres, "
        f"gamma {P.gamma:g} /s, sensing range {P.sensing_range_m:g} m, deadlock escape "
        f"{math.degrees(P.escape_angle_rad):g} deg below {P.deadlock_ratio:g} of the nominal; "
        f"tracker k_position {GAINS.k_position:g} /s, k_heading {GAINS.k_heading:g} /s; "
        f"{SHIPPED.control.rate_hz:g} Hz.",
        "",
        "## Cost per call",
        "",
        "Wall time includes waiting for a core on this shared machine; CPU time (this "
        "thread's) is the call's own cost.",
        "",
        "| case | wall mean us | wall p50 us | wall p99 us | CPU p50 us | CPU p99 us |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
        *[
            f"| {label} | {t[0]:.0f} | {t[1]:.0f} | {t[2]:.0f} | {t[3]:.0f} | {t[4]:.0f} |"
            for label, t in rows
        ],
        "",
        f"Target: `safe_command` p99 < {TARGET_US:.0f} us with 8 robots in range, on one "
        f"core (CPU time): {'met' if ok_time else 'NOT met'} (worst CPU p99 "
        f"{worst_p99:.0f} us; worst wall p99 {worst_wall_p99:.0f} us at this load).",
        "",
        "## 8 robots crossing a 1 m circle to the antipodal points (pure closed loop)",
        "",
        "Start positions jittered by the given std (m). Arrived: centre within 6 cm of the goal "
        f"(the go-to-goal law steers the look-ahead point, {P.look_ahead_m * 100:g} cm ahead of "
        "the centre, onto it).",
        "",
        "| nominal | jitter m | seed | min separation m | arrived | last arrival s | relaxed |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
        *[
            f"| {name} | {j} | {s} | {r['min_separation_m']:.3f} | {r['arrived']}/8 | "
            f"{r['last_arrival_s']:.1f} | {r['relaxed_ticks']} |"
            for name, j, s, r in runs
        ],
        "",
        f"Acceptance (min separation >= 0.2 m, all arrive): {'met' if ok_swap else 'NOT met'}.",
        "",
    ]
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text("\n".join(lines))
    print(f"wrote {RESULT}")
    return 0 if ok_time and ok_swap else 1


if __name__ == "__main__":
    sys.exit(main())
