"""The tracker steering on the filter's estimate, through frame loss and blackouts (pure).

The issue's blackout acceptance in pure form: with 20 % random frame loss plus a 1 s
blackout every 10 s, the robot never leaves its path by more than 5 cm, stops once the gap
passes the limit, and resumes tracking when the poses come back.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agent.estimator import FilterConfig, PoseFilter
from agent.tracking import TrackerState, TrackGains, limit, track
from swarm.config import default_config, parse_config
from swarm.geometry import unicycle_step, wrap_angle

SHIPPED = parse_config(default_config(1))  # what a running agent gets from a default file
TICK_HZ = SHIPPED.control.rate_hz
POSE_HZ = SHIPPED.world.pose_rate_hz
RADIUS = 0.5
OMEGA = 0.2  # rad/s: 0.1 m/s along the circle
GAINS = TrackGains.from_config(SHIPPED)


def reference(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    c, s = math.cos(OMEGA * t), math.sin(OMEGA * t)
    p = RADIUS * np.array([c, s])
    v = RADIUS * OMEGA * np.array([-s, c])
    a = -RADIUS * OMEGA**2 * np.array([c, s])
    return p, v, a


@dataclass
class Trace:
    t: np.ndarray
    truth: np.ndarray  # (n, 3)
    error: np.ndarray  # distance to the moving target
    off_path: np.ndarray  # distance to the circle itself
    status: list[str]
    command: np.ndarray  # (n, 2)


Reference = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


def run(
    loss: float,
    blackouts: list[tuple[float, float]],
    duration: float,
    seed: int = 0,
    target: Reference = reference,
    start: tuple[float, float, float] = (RADIUS, 0.0, math.pi / 2),
) -> Trace:
    rng = np.random.default_rng(seed)
    f = PoseFilter(FilterConfig.from_config(SHIPPED))
    x, y, th = start
    cmd = (0.0, 0.0)
    state = TrackerState()
    ticks = [(k / TICK_HZ, "tick") for k in range(int(duration * TICK_HZ))]
    frames = [(k / POSE_HZ, "pose") for k in range(int(duration * POSE_HZ))]
    t_prev = 0.0
    out: dict[str, list[object]] = {k: [] for k in ("t", "truth", "err", "off", "st", "cmd")}
    for t, kind in sorted(frames + ticks):
        x, y, th = unicycle_step(x, y, th, *cmd, t - t_prev)
        t_prev = t
        if kind == "pose":
            dark = any(a <= t < b for a, b in blackouts)
            if dark or rng.random() < loss:
                continue
            f.update(
                x + rng.normal(0, 0.002),
                y + rng.normal(0, 0.002),
                wrap_angle(th + rng.normal(0, 0.005)),
                t - 0.003,  # 3 ms of mocap and transport latency, known from the stamp
            )
            continue
        est = f.estimate(t)
        p_d, v_d, a_d = target(t)
        if est.usable:
            v, w, state = track(est.pose(), p_d, v_d, a_d, GAINS, state)
            lim = SHIPPED.limits
            cmd = limit(
                v,
                w,
                cmd,
                1 / TICK_HZ,
                lim.diff_drive(),
                lim.max_linear_accel_mps2,
                lim.max_angular_accel_radps2,
            )
        else:
            cmd = (0.0, 0.0)  # lost: stop
        f.command(*cmd, t)
        out["t"].append(t)
        out["truth"].append((x, y, th))
        out["err"].append(math.hypot(x - p_d[0], y - p_d[1]))
        out["off"].append(abs(math.hypot(x, y) - RADIUS))
        out["st"].append(est.status)
        out["cmd"].append(cmd)
    return Trace(
        np.array(out["t"]),
        np.array(out["truth"]),
        np.array(out["err"]),
        np.array(out["off"]),
        [str(s) for s in out["st"]],
        np.array(out["cmd"]),
    )


def test_blackouts_and_frame_loss_keep_the_robot_on_its_path() -> None:
    blackouts = [(10.0 * k + 5.0, 10.0 * k + 6.0) for k in range(3)]
    faulty = run(0.2, blackouts, 32.0, seed=1)
    clean = run(0.0, [], 32.0, seed=1)

    in_dark = np.zeros(len(faulty.t), dtype=bool)
    for a, b in blackouts:
        in_dark |= (faulty.t >= a) & (faulty.t < b)
    assert float(faulty.off_path[in_dark].max()) < 0.05

    # Past the gap limit the robot is stopped, and says so.
    for a, b in blackouts:
        late = (faulty.t >= a + 0.55) & (faulty.t < b)
        assert {faulty.status[i] for i in np.flatnonzero(late)} == {"lost"}
        assert np.all(faulty.command[late] == 0.0)

    # It resumes, and catches up with the target within a few seconds.
    for _, b in blackouts:
        resumed = (faulty.t > b + 0.1) & (faulty.t < b + 0.5)
        assert {faulty.status[i] for i in np.flatnonzero(resumed)} == {"tracking"}
        back = (faulty.t >= b + 3.0) & (faulty.t < b + 4.0)
        assert float(faulty.error[back].max()) < 0.02

    # Away from the blackouts the 20 % loss costs little against the clean run.
    steady = (faulty.t > 2.0) & ~in_dark
    for _, b in blackouts:
        steady &= ~((faulty.t >= b) & (faulty.t < b + 3.0))
    assert float(faulty.error[steady].max()) < 1.5 * float(clean.error[clean.t > 2.0].max()) + 0.002


def test_a_static_target_is_reached_to_a_millimetre_or_two_through_pose_noise() -> None:
    # 2 mm pose noise leaves the estimate about 1 mm noisy at rest. Holding as soon as the
    # estimated distance dipped under 4 mm left robots 3.7-6.3 mm out (mean 5.0 mm) on these
    # starts; creeping along the heading to 1 mm leaves 0.7-3.1 mm.
    def origin(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.zeros(2), np.zeros(2), np.zeros(2)

    starts = [(0.3, 0.2, 1.0), (-0.5, 0.4, -2.0), (0.1, 0.0, 0.0)]
    finals = []
    for seed in range(3):
        for start in starts:
            trace = run(0.0, [], 20.0, seed=seed, target=origin, start=start)
            assert np.all(trace.command[-50:] == 0.0)  # held still, not dithering
            finals.append(float(trace.error[-1]))
    assert max(finals) < GAINS.hold_exit_m
    assert float(np.mean(finals)) < 0.0025
