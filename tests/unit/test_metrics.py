"""Run metrics: J_i(t) from ground truth, settle time, separation, and metrics.json fields."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.metrics import (
    COLLISION_DISTANCE_M,
    SETTLE_TOLERANCE_M,
    LeaderSample,
    aggregate_loops,
    build_trace,
    deterministic_part,
    leader_xi_at,
    min_separation,
    settle_time,
    summarize,
    trace_coverage,
)
from sim.report import coverage_problem, lateness_warning
from swarm.geometry import formation_points

T0 = 1_700_000_000.0  # wall-clock stamps, as the world publishes them


# ---- settle_time ----


def test_settle_time_is_the_first_time_after_which_the_error_stays_in() -> None:
    t = np.arange(10.0)
    e = np.array([0.5, 0.04, 0.06, 0.2, 0.05, 0.01, 0.0, 0.03, 0.02, 0.01])
    assert settle_time(t, e) == 4.0  # 0.05 itself counts as settled


def test_settle_time_edge_cases() -> None:
    t = np.arange(5.0)
    assert settle_time(t, np.full(5, 0.01)) == 0.0
    assert settle_time(t, np.array([0.01, 0.01, 0.01, 0.01, 0.2])) is None  # ends outside
    assert settle_time(t, np.full(5, 0.3)) is None
    assert settle_time(np.array([]), np.array([])) is None
    assert settle_time(t, np.array([0.3, 0.3, 0.2, 0.1, 0.1]), tol=0.15) == 3.0
    assert SETTLE_TOLERANCE_M == 0.05


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 0.2), min_size=1, max_size=50))
def test_settle_time_property(errors: list[float]) -> None:
    t = np.arange(len(errors), dtype=np.float64) * 0.1
    e = np.array(errors, dtype=np.float64)
    s = settle_time(t, e)
    if s is None:
        assert e[-1] > SETTLE_TOLERANCE_M
    else:
        assert np.all(e[t >= s - 1e-12] <= SETTLE_TOLERANCE_M)
        before = e[t < s - 1e-12]
        assert len(before) == 0 or before[-1] > SETTLE_TOLERANCE_M


# ---- separation and collisions ----


def test_min_separation_and_collisions() -> None:
    # Three robots over three samples: a and b come within 0.15 m once, c stays away.
    poses = np.array(
        [
            [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]],
            [[0.0, 0.0, 0.0], [0.15, 0.0, 0.0], [0.0, 2.0, 0.0]],
            [[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 2.0, 0.0]],
        ]
    )
    smallest, collisions = min_separation(poses)
    assert smallest == pytest.approx(0.15)
    assert collisions == 1
    # Each pair counts once, however long it stays close.
    poses[2, 1] = [0.1, 0.0, 0.0]
    poses[:, 2] = [0.1, 0.1, 0.0]
    smallest, collisions = min_separation(poses)
    assert smallest == pytest.approx(0.1)
    assert collisions == 3
    assert COLLISION_DISTANCE_M == 0.2


def test_min_separation_of_a_single_robot_is_nan() -> None:
    smallest, collisions = min_separation(np.zeros((4, 1, 3)))
    assert math.isnan(smallest) and collisions == 0


# ---- leader reference and targets ----


def test_leader_xi_is_carried_forward_by_rate_and_accel() -> None:
    samples = [
        LeaderSample(10.0, (0.0, 0.0, 0.0, 1.0), (0.1, 0.0, 0.0, 0.0), (0.0, 0.2, 0.0, 0.0)),
        LeaderSample(20.0, (5.0, 5.0, 1.0, 2.0), (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)),
    ]
    stamps = [s.stamp for s in samples]
    assert leader_xi_at(samples, stamps, 12.0) == pytest.approx([0.2, 0.4, 0.0, 1.0])
    assert leader_xi_at(samples, stamps, 5.0) == pytest.approx([0.0, 0.0, 0.0, 1.0])
    assert leader_xi_at(samples, stamps, 25.0) == pytest.approx([5.0, 5.0, 1.0, 2.0])


def test_formation_points_rotate_and_scale_the_template() -> None:
    xi = np.array([1.0, -0.5, math.pi / 2, 2.0])
    offsets = np.array([[0.5, 0.0], [0.0, 0.5]])
    assert formation_points(xi, offsets) == pytest.approx(np.array([[1.0, 0.5], [0.0, -0.5]]))


# ---- build_trace + summarize: the metrics.json contract ----

OFFSETS = {"tb3_1": (0.5, 0.0), "tb3_2": (-0.5, 0.0)}
STATIC = [LeaderSample(T0 - 1.0, (0.0, 0.0, 0.0, 1.0), (0.0,) * 4, (0.0,) * 4)]


def error_1(t: float) -> float:
    return 0.3 * math.exp(-t)  # settles when 0.3 e^-t <= 0.05: t >= ln 6 = 1.79 s


def error_2(t: float) -> float:
    return 0.1 if t < 5.0 else 0.01


def synthetic_truth(
    seconds: float = 10.0, rate_hz: float = 10.0
) -> list[tuple[float, dict[str, tuple[float, float, float]], dict[str, tuple[float, float]]]]:
    rows = []
    for k in range(int(seconds * rate_hz) + 1):
        t = k / rate_hz
        poses = {
            "tb3_1": (0.5 + error_1(t), 0.0, 0.0),
            "tb3_2": (-0.5, -error_2(t), 0.0),
        }
        applied = {"tb3_1": (-0.1 if t < 5 else 0.0, 0.0), "tb3_2": (0.05, 0.0)}
        rows.append((T0 + t, poses, applied))
    return rows


COMMANDS = {
    "tb3_1": [(T0 + 0.0, 0.1, 0.0), (T0 + 5.0, 0.0, 0.5)],
    "tb3_2": [(T0 + 2.0, 0.05, -0.1)],
}
LOOP = {
    "ticks": 1000,
    "period_p50_ms": 20.0,
    "period_p99_ms": 21.5,
    "tick_compute_p99_ms": 0.4,
    "deadline_misses": 2,
}


def test_build_trace_aligns_truth_leader_and_commands() -> None:
    trace = build_trace(["tb3_1", "tb3_2"], T0, synthetic_truth(), STATIC, OFFSETS, COMMANDS)
    assert trace.robots == ["tb3_1", "tb3_2"]
    assert trace.t[0] == 0.0 and trace.t[-1] == pytest.approx(10.0)
    assert trace.poses.shape == (101, 2, 3)
    assert trace.targets.shape == (101, 2, 2)
    assert trace.errors.shape == (101, 2)
    assert trace.targets[0] == pytest.approx(np.array([[0.5, 0.0], [-0.5, 0.0]]))
    for k, t in enumerate(trace.t):
        assert trace.errors[k, 0] == pytest.approx(error_1(t))
        assert trace.errors[k, 1] == pytest.approx(error_2(t))
    # The last command at or before each truth stamp; none yet is (0, 0).
    assert trace.commands[10, 0] == pytest.approx([0.1, 0.0])
    assert trace.commands[50, 0] == pytest.approx([0.0, 0.5])
    assert trace.commands[19, 1] == pytest.approx([0.0, 0.0])
    assert trace.commands[20, 1] == pytest.approx([0.05, -0.1])
    assert trace.applied[0, 0] == pytest.approx([-0.1, 0.0])


def test_build_trace_uses_the_moving_leader_not_a_belief() -> None:
    # The leader moves at 0.1 m/s in x; robots that stay put fall behind by 0.1 m per s.
    leader = [LeaderSample(T0, (0.0, 0.0, 0.0, 1.0), (0.1, 0.0, 0.0, 0.0), (0.0,) * 4)]
    truth = [
        (
            T0 + t,
            {"tb3_1": (0.5, 0.0, 0.0), "tb3_2": (-0.5, 0.0, 0.0)},
            {"tb3_1": (0, 0), "tb3_2": (0, 0)},
        )
        for t in (0.0, 1.0, 2.0)
    ]
    trace = build_trace(["tb3_1", "tb3_2"], T0, truth, leader, OFFSETS, {})
    assert trace.errors[:, 0] == pytest.approx([0.0, 0.1, 0.2])
    assert trace.errors[:, 1] == pytest.approx([0.0, 0.1, 0.2])


def test_summarize_produces_the_metrics_json_contract() -> None:
    trace = build_trace(["tb3_1", "tb3_2"], T0, synthetic_truth(), STATIC, OFFSETS, COMMANDS)
    m = summarize(
        trace,
        formation="circle",
        duration_s=10.0,
        control_rate_hz=50,
        steady_after_s=5.0,
        loop=LOOP,
        extra={"seed": 7},
    )
    json.dumps(m, allow_nan=False)  # strict JSON: no NaN or infinity anywhere
    assert m["schema"] == 1
    assert m["formation"] == "circle"
    assert m["robots"] == 2
    assert m["duration_s"] == 10.0
    assert m["control_rate_hz"] == 50
    assert m["seed"] == 7
    per_robot_fields = {
        "rms_error_m",
        "max_error_m",
        "final_error_m",
        "settle_time_s",
        "steady_max_error_m",
    }
    assert set(m["per_robot"]) == {"tb3_1", "tb3_2"}
    for fields in m["per_robot"].values():
        assert per_robot_fields <= set(fields)
    assert {
        "rms_error_m",
        "steady_max_error_m",
        "settle_time_s",
        "min_separation_m",
        "collisions",
    } <= set(m["summary"])
    assert {
        "ticks",
        "period_p50_ms",
        "period_p99_ms",
        "tick_compute_p99_ms",
        "deadline_misses",
    } <= set(m["loop"])
    assert m["loop"] == LOOP

    r1, r2 = m["per_robot"]["tb3_1"], m["per_robot"]["tb3_2"]
    e1 = np.array([error_1(t) for t in trace.t])
    e2 = np.array([error_2(t) for t in trace.t])
    assert r1["rms_error_m"] == pytest.approx(np.sqrt(np.mean(e1**2)), abs=1e-4)
    assert r1["max_error_m"] == pytest.approx(0.3, abs=1e-4)
    assert r1["final_error_m"] == pytest.approx(error_1(10.0), abs=1e-4)
    assert r1["settle_time_s"] == pytest.approx(1.8)
    assert r1["steady_max_error_m"] == pytest.approx(error_1(5.0), abs=1e-4)
    assert r2["settle_time_s"] == pytest.approx(5.0)
    assert r2["steady_max_error_m"] == pytest.approx(0.01, abs=1e-4)
    assert r2["max_error_m"] == pytest.approx(0.1, abs=1e-4)

    s = m["summary"]
    assert s["settle_time_s"] == pytest.approx(5.0)  # the latest robot
    assert s["steady_max_error_m"] == pytest.approx(0.01, abs=1e-4)
    both = np.concatenate([e1, e2])
    assert s["rms_error_m"] == pytest.approx(np.sqrt(np.mean(both**2)), abs=1e-4)
    assert s["min_separation_m"] == pytest.approx(1.0, abs=1e-4)
    assert s["collisions"] == 0


def test_a_robot_that_never_settles_makes_the_summary_null() -> None:
    truth = synthetic_truth()
    for _, poses, _ in truth:
        x, y, th = poses["tb3_2"]
        poses["tb3_2"] = (x, y - 0.2, th)  # always 0.2 m off: never within 0.05 m
    trace = build_trace(["tb3_1", "tb3_2"], T0, truth, STATIC, OFFSETS, COMMANDS)
    m = summarize(trace, "circle", 10.0, 50, 5.0, LOOP)
    assert m["per_robot"]["tb3_2"]["settle_time_s"] is None
    assert m["summary"]["settle_time_s"] is None
    json.dumps(m, allow_nan=False)


def test_steady_window_after_the_run_is_null_not_nan() -> None:
    trace = build_trace(["tb3_1", "tb3_2"], T0, synthetic_truth(), STATIC, OFFSETS, COMMANDS)
    m = summarize(trace, "circle", 10.0, 50, 60.0, LOOP)
    assert m["per_robot"]["tb3_1"]["steady_max_error_m"] is None
    assert m["summary"]["steady_max_error_m"] is None
    json.dumps(m, allow_nan=False)


def test_collisions_show_in_the_summary() -> None:
    offsets = {"tb3_1": (0.05, 0.0), "tb3_2": (-0.05, 0.0)}
    truth = [
        (
            T0 + t,
            {"tb3_1": (0.05, 0.0, 0.0), "tb3_2": (-0.05, 0.0, 0.0)},
            {"tb3_1": (0, 0), "tb3_2": (0, 0)},
        )
        for t in (0.0, 0.5, 1.0)
    ]
    trace = build_trace(["tb3_1", "tb3_2"], T0, truth, STATIC, offsets, {})
    m = summarize(trace, "tight", 1.0, 50, 0.5, LOOP)
    assert m["summary"]["min_separation_m"] == pytest.approx(0.1)
    assert m["summary"]["collisions"] == 1


def test_a_stalled_world_shows_as_the_longest_gap_in_ground_truth() -> None:
    still = {"tb3_1": (0.05, 0.0, 0.0), "tb3_2": (-0.05, 0.0, 0.0)}
    offsets = {"tb3_1": (0.05, 0.0), "tb3_2": (-0.05, 0.0)}
    stamps = [0.0, 0.01, 0.02, 0.75, 0.76]  # the world missed 0.02 -> 0.75
    truth = [(T0 + t, still, {"tb3_1": (0, 0), "tb3_2": (0, 0)}) for t in stamps]
    trace = build_trace(["tb3_1", "tb3_2"], T0, truth, STATIC, offsets, {})
    assert summarize(trace, "still", 1.0, 50, 0.5, LOOP)["summary"][
        "world_max_gap_s"
    ] == pytest.approx(0.73)
    one = build_trace(["tb3_1", "tb3_2"], T0, truth[:1], STATIC, offsets, {})
    assert summarize(one, "still", 1.0, 50, 0.5, LOOP)["summary"]["world_max_gap_s"] is None


def test_aggregate_loops_sums_counts_and_takes_worst_percentiles() -> None:
    statuses = {
        "tb3_1": {
            "ticks": 100,
            "deadline_misses": 1,
            "period_p50_ms": 20.0,
            "period_p99_ms": 22.0,
            "period_max_ms": 40.0,
            "tick_compute_p99_ms": 0.3,
        },
        "tb3_2": {
            "ticks": 120.0,  # status ints may arrive as floats
            "deadline_misses": 0,
            "period_p50_ms": 20.1,
            "period_p99_ms": 25.0,
            "tick_compute_p99_ms": 0.9,
        },
        "tb3_3": {},  # never reported
    }
    loop = aggregate_loops(statuses)
    assert loop["ticks"] == 220 and isinstance(loop["ticks"], int)
    assert loop["deadline_misses"] == 1
    assert loop["period_p50_ms"] == pytest.approx(20.05)
    assert loop["period_p99_ms"] == 25.0
    assert loop["period_max_ms"] == 40.0
    assert loop["tick_compute_p99_ms"] == 0.9
    empty = aggregate_loops({})
    assert empty == {
        "ticks": 0,
        "period_p50_ms": 0.0,
        "period_p99_ms": 0.0,
        "tick_compute_p99_ms": 0.0,
        "deadline_misses": 0,
    }


# --- trace coverage ---------------------------------------------------------------------


def test_a_trace_sampled_throughout_covers_the_run() -> None:
    t = np.arange(0.005, 10.0, 0.01)
    assert trace_coverage(t, 10.0, 0.01) == 1.0
    # Late world ticks (15 ms instead of 10) are still within what the metrics resolve.
    assert trace_coverage(np.arange(0.0, 10.0, 0.015), 10.0, 0.01) == 1.0


def test_a_gap_in_the_trace_is_missing_from_its_coverage() -> None:
    t = np.concatenate([np.arange(0.0, 4.0, 0.01), np.arange(6.0, 10.0, 0.01)])
    # From the last sample before the gap (3.99 s) to the first after it (6.0 s), all but
    # the 50 ms the one before covers is missing.
    assert trace_coverage(t, 10.0, 0.01) == pytest.approx(1.0 - (2.01 - 0.05) / 10.0, abs=1e-6)


def test_a_trace_that_stops_early_covers_only_its_part() -> None:
    # The 16-robot ring of the issue: a trace of 1.2 s for a 40 s run.
    t = np.arange(0.0, 1.2, 0.01)
    assert trace_coverage(t, 40.0, 0.01) == pytest.approx(1.25 / 40.0, abs=1e-3)
    assert trace_coverage(np.array([]), 40.0, 0.01) == 0.0


def test_coverage_below_the_bound_is_a_reason_to_refuse_the_figures() -> None:
    assert coverage_problem({"trace_coverage": 1.0}) is None
    assert coverage_problem({"trace_coverage": 0.95}) is None
    why = coverage_problem(
        {"trace_coverage": 0.03, "sim_time_s": 40.0, "summary": {"world_max_gap_s": 38.8}}
    )
    assert why is not None and "3.0% of the 40.0 s run" in why and "38.8 s" in why


def test_a_process_run_whose_agents_ran_late_too_often_says_the_machine_was_short() -> None:
    def run(ticks: int, misses: int, engine: str = "process") -> dict[str, object]:
        loop = {"ticks": ticks, "deadline_misses": misses}
        return {"loop": loop, "engine": engine, "robots": 16, "control_rate_hz": 50.0}

    assert lateness_warning(run(10_000, 100)) is None  # 1 %: it kept its rate
    assert lateness_warning(run(0, 0)) is None
    assert lateness_warning(run(10_000, 5_000, engine="inproc")) is None  # simulated time
    why = lateness_warning(run(19_796, 4_749))
    assert why is not None and why.startswith("24.0% of the agents' control ticks")
    assert "16 agents at 50.0 Hz" in why and "--engine inproc" in why


def test_only_the_wall_clock_fields_are_left_out_of_the_comparison() -> None:
    m = {"summary": {"rms_error_m": 0.1}, "engine": "inproc", "wall_s": 3.2, "processes": {}}
    assert deterministic_part(m) == {"summary": {"rms_error_m": 0.1}, "engine": "inproc"}


def test_the_live_line_estimates_the_time_left_from_the_wall_time_so_far() -> None:
    from sim.recorder import Recorder
    from sim.report import live_line
    from swarm.protocol import Keys

    rec = Recorder(Keys("default"), ["tb3_1"])
    # A quarter of a 60 s run took 5 s of wall time (an engine four times faster than real
    # time): 45 simulated seconds are left, about 15 s of wall time.
    assert live_line(rec, 15.0, 60.0, 5.0).endswith("~15 s left")
    assert "left" not in live_line(rec, 15.0, 60.0)
