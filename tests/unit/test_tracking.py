"""Tracking laws in closed loop with the exact unicycle, and the command limiter."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from agent.formation import target
from agent.tracking import (
    HOLD_CREEP_MPS,
    MoveToPoseGains,
    TrackerState,
    TrackGains,
    limit,
    move_to_pose,
    track,
)
from swarm import config
from swarm.config import ControlSection, LimitsSection
from swarm.geometry import BURGER, DiffDriveLimits, saturate_wheels, unicycle_step, wrap_angle

DT = 1.0 / 50.0
_control = ControlSection()
REPORT = MoveToPoseGains(**_control.move_to_pose.model_dump())
TRACK = TrackGains(**_control.trajectory.model_dump())
_limits = LimitsSection()
ACCEL = (_limits.max_linear_accel_mps2, _limits.max_angular_accel_radps2)


def limited(v: float, w: float, previous: tuple[float, float]) -> tuple[float, float]:
    return limit(v, w, previous, DT, BURGER, *ACCEL)


def drive(pose: np.ndarray, v: float, w: float) -> np.ndarray:
    """One control period of the exact unicycle."""
    x, y, th = unicycle_step(float(pose[0]), float(pose[1]), float(pose[2]), v, w, DT)
    return np.array([x, y, th])


# ---- move_to_pose (report eq. 3.9) ----


def test_report_gains_are_table_4_3_and_stable() -> None:
    assert (REPORT.k_rho, REPORT.k_alpha, REPORT.k_beta) == (0.8, 5.0, -2.5)
    assert REPORT.position_tolerance_m == 0.1
    assert REPORT.heading_tolerance_rad == pytest.approx(math.radians(5))
    defaults = config.MoveToPoseGains()  # the swarm file's defaults are the report's gains
    assert (defaults.k_rho, defaults.k_alpha, defaults.k_beta) == (0.8, 5.0, -2.5)


@pytest.mark.parametrize(
    ("k_rho", "k_alpha", "k_beta", "broken"),
    [
        (0.0, 5.0, -2.5, ["3.10"]),
        (0.8, 5.0, 0.0, ["3.11"]),
        (0.8, 0.8, -2.5, ["3.12"]),
        (-1.0, -2.0, 1.0, ["3.10", "3.11", "3.12"]),
    ],
)
def test_stability_conditions(
    k_rho: float, k_alpha: float, k_beta: float, broken: list[str]
) -> None:
    with pytest.raises(ValidationError) as err:
        config.MoveToPoseGains(k_rho=k_rho, k_alpha=k_alpha, k_beta=k_beta)
    for eq in broken:
        assert eq in str(err.value)


def test_move_to_pose_is_eq_3_9() -> None:
    pose = np.array([0.3, 0.4, math.radians(30)])  # the report's start
    v, w = move_to_pose(pose, np.zeros(2), 0.0, REPORT)
    rho = 0.5
    alpha = wrap_angle(math.atan2(-0.4, -0.3) - math.radians(30))
    beta = wrap_angle(-math.radians(30) - alpha)
    assert v == pytest.approx(0.8 * rho)
    assert w == pytest.approx(5.0 * alpha - 2.5 * beta)


def test_move_to_pose_stops_inside_the_tolerances_and_turns_in_place_otherwise() -> None:
    goal = np.array([1.0, 1.0])
    assert move_to_pose(np.array([1.05, 1.0, 0.02]), goal, 0.0, REPORT) == (0.0, 0.0)
    v, w = move_to_pose(np.array([1.05, 1.0, 0.0]), goal, 1.0, REPORT)
    assert v == 0.0 and w == pytest.approx(5.0)


@settings(max_examples=30, deadline=None)
@given(
    st.floats(-1.0, 1.0),
    st.floats(-1.0, 1.0),
    st.floats(-math.pi, math.pi),
    st.floats(0.3, 2.0),
    st.floats(-math.pi, math.pi),
    st.floats(-math.pi, math.pi),
)
@example(0.0, 0.0, 0.0, 0.5, math.atan2(0.4, 0.3), math.radians(30))  # the report's, reversed
def test_move_to_pose_reaches_the_report_tolerances_from_random_starts(
    gx: float, gy: float, gth: float, distance: float, bearing: float, th: float
) -> None:
    goal = np.array([gx, gy])
    pose = np.array([gx + distance * math.cos(bearing), gy + distance * math.sin(bearing), th])
    command = (0.0, 0.0)
    for _ in range(int(90 / DT)):
        v, w = limited(*move_to_pose(pose, goal, gth, REPORT), command)
        if (v, w) == (0.0, 0.0) and command == (0.0, 0.0):
            break
        command = (v, w)
        pose = drive(pose, v, w)
    assert command == (0.0, 0.0), "still moving after 90 s"
    assert math.hypot(*(goal - pose[:2])) < REPORT.position_tolerance_m
    assert abs(wrap_angle(gth - pose[2])) < REPORT.heading_tolerance_rad


def test_move_to_pose_from_the_reports_start() -> None:
    # Table 4.3 gains, (0.3, 0.4, 30 deg) to (0, 0, 0), unlimited as in the report's simulation.
    pose = np.array([0.3, 0.4, math.radians(30)])
    elapsed = 0.0
    while (command := move_to_pose(pose, np.zeros(2), 0.0, REPORT)) != (0.0, 0.0):
        pose = drive(pose, *command)
        elapsed += DT
        assert elapsed < 15.0, "the report's motion took about 8-14 s"
    assert math.hypot(*pose[:2]) < 0.1 and abs(pose[2]) < math.radians(5)


# ---- track: a moving circle and a static target ----


def circle_target(t: float, omega: float = 0.21, radius: float = 0.5) -> tuple[np.ndarray, ...]:
    xi = np.array([0.0, 0.0, omega * t, 1.0])
    tg = target(xi, np.array([0.0, 0.0, omega, 0.0]), np.zeros(4), np.array([radius, 0.0]))
    return tg.position, tg.velocity, tg.acceleration


def run_track(
    start: tuple[float, float, float],
    goal: object,
    seconds: float,
    noise_m: float = 0.0,
    seed: int = 0,
) -> tuple[np.ndarray, list[tuple[float, float]], list[bool], np.ndarray]:
    """Closed loop at 50 Hz: returns errors, commands, holding flags and the final pose."""
    rng = np.random.default_rng(seed)
    pose = np.array(start, dtype=np.float64)
    state, command = TrackerState(), (0.0, 0.0)
    errors, commands, holding = [], [], []
    for k in range(int(seconds / DT)):
        p_d, v_d, a_d = goal(k * DT)  # type: ignore[operator]
        measured = pose + np.array([*rng.normal(0.0, noise_m, 2), rng.normal(0.0, 2 * noise_m)])
        v, w, state = track(measured, p_d, v_d, a_d, TRACK, state)
        command = limited(v, w, command)
        errors.append(math.hypot(*(p_d - pose[:2])))
        commands.append(command)
        holding.append(state.holding)
        pose = drive(pose, *command)
    return np.array(errors), commands, holding, pose


@pytest.mark.parametrize(
    "start",
    [(0.5, 0.0, math.pi / 2), (0.0, 0.0, 0.0), (1.0, -1.0, 2.0), (-0.3, 0.7, -2.5)],
    ids=["on-path", "centre", "outside", "facing-away"],
)
def test_track_follows_a_moving_circle(start: tuple[float, float, float]) -> None:
    errors, commands, _, _ = run_track(start, circle_target, 40.0)
    steady = errors[int(20 / DT) :]
    assert steady.max() < 0.005
    for v, w in commands:
        left, right = BURGER.wheel_speeds(v, w)
        assert max(abs(left), abs(right)) <= BURGER.max_wheel_speed_mps + 1e-12


def test_track_follows_a_moving_circle_with_pose_noise() -> None:
    errors, _, _, _ = run_track((0.5, 0.0, math.pi / 2), circle_target, 40.0, noise_m=0.001)
    assert errors[int(20 / DT) :].max() < 0.005


def static(point: tuple[float, float]) -> object:
    p = np.array(point)
    return lambda t: (p, np.zeros(2), np.zeros(2))


@pytest.mark.parametrize("start", [(0.3, 0.2, 1.0), (-0.5, 0.4, -2.0), (0.0, -0.6, math.pi)])
def test_track_holds_still_near_a_static_target(start: tuple[float, float, float]) -> None:
    errors, commands, holding, _ = run_track(start, static((0.0, 0.0)), 30.0, noise_m=0.001)
    last = slice(-int(10 / DT), None)
    assert all(holding[last])
    assert all(c == (0.0, 0.0) for c in commands[last])
    assert errors[-1] < TRACK.hold_exit_m


def test_hold_band_hysteresis() -> None:
    goal, zero = np.array([0.0, 0.0]), np.zeros(2)
    near = np.array([TRACK.hold_enter_m * 0.5, 0.0, 0.0])
    between = np.array([(TRACK.hold_enter_m + TRACK.hold_exit_m) / 2, 0.0, 0.0])
    far = np.array([TRACK.hold_exit_m * 2, 0.0, 0.0])

    v, w, s = track(near, goal, zero, zero, TRACK, TrackerState())
    assert (v, w) == (0.0, 0.0) and s.holding
    v, w, s = track(between, goal, zero, zero, TRACK, s)  # inside the exit band: still held
    assert (v, w) == (0.0, 0.0) and s.holding
    v, w, s2 = track(between, goal, zero, zero, TRACK, TrackerState())  # not held yet: moves
    assert (v, w) != (0.0, 0.0) and not s2.holding
    v, w, s = track(far, goal, zero, zero, TRACK, s)  # past the exit band: moves again
    assert (v, w) != (0.0, 0.0) and not s.holding


def test_inside_the_exit_band_a_static_target_is_approached_along_the_heading_only() -> None:
    zero = np.zeros(2)
    gap = (TRACK.hold_enter_m + TRACK.hold_exit_m) / 2
    robot = np.array([0.0, 0.0, 0.3])
    ahead = np.array([gap * math.cos(0.3), gap * math.sin(0.3)])
    v, w, s = track(robot, ahead, zero, zero, TRACK, TrackerState())
    assert v == pytest.approx(TRACK.k_position * gap) and w == 0.0 and not s.holding
    behind = -ahead
    v, w, _ = track(robot, behind, zero, zero, TRACK, TrackerState())
    assert v == pytest.approx(-TRACK.k_position * gap) and w == 0.0
    # A few millimetres to the side: no turn on the spot for it, the robot holds.
    beside = np.array([-gap * math.sin(0.3), gap * math.cos(0.3)])
    v, w, s = track(robot, beside, zero, zero, TRACK, TrackerState())
    assert (v, w) == (0.0, 0.0) and s.holding


def test_inside_the_band_a_small_error_is_crept_out_at_the_command_resolution() -> None:
    # k_position x 2 mm would be 4 mm/s, which an OpenCR (0.01 m/s steps) rounds to zero.
    zero = np.zeros(2)
    robot = np.array([0.0, 0.0, 0.0])
    assert TRACK.k_position * 0.002 < HOLD_CREEP_MPS
    v, w, s = track(robot, np.array([0.002, 0.0]), zero, zero, TRACK, TrackerState())
    assert (v, w) == (HOLD_CREEP_MPS, 0.0) and not s.holding
    v, _, _ = track(robot, np.array([-0.002, 0.0]), zero, zero, TRACK, TrackerState())
    assert v == -HOLD_CREEP_MPS
    # Within hold_enter_m along the heading: it holds.
    v, w, s = track(robot, np.array([TRACK.hold_enter_m / 2, 0.0]), zero, zero, TRACK, s)
    assert (v, w) == (0.0, 0.0) and s.holding


def test_no_hold_for_a_moving_target_even_when_close() -> None:
    p = np.array([0.0, 0.0, 0.0])
    v, _, s = track(
        p, np.array([0.001, 0.0]), np.array([0.1, 0.0]), np.zeros(2), TRACK, TrackerState()
    )
    assert v > 0.09 and not s.holding


def test_track_drives_backwards_to_a_target_behind() -> None:
    p = np.array([0.0, 0.0, 0.0])
    v, w, s = track(p, np.array([-0.3, 0.0]), np.zeros(2), np.zeros(2), TRACK, TrackerState())
    assert s.direction == -1 and v < 0 and w == pytest.approx(0.0, abs=1e-9)
    # Slightly off the current direction: no flip (hysteresis).
    v, w, s = track(p, np.array([0.0, 0.3]), np.zeros(2), np.zeros(2), TRACK, TrackerState())
    assert s.direction == 1 and w > 0


def test_track_feeds_forward_the_target_velocity() -> None:
    p = np.array([0.0, 0.0, 0.0])
    v, w, _ = track(
        p, np.array([0.0, 0.0]), np.array([0.1, 0.0]), np.zeros(2), TRACK, TrackerState()
    )
    assert v == pytest.approx(0.1) and w == pytest.approx(0.0)


# ---- limit ----

commands = st.tuples(st.floats(-2.0, 2.0), st.floats(-20.0, 20.0))
feasible = commands.map(lambda c: saturate_wheels(c[0], c[1], BURGER))


def within_wheel_limits(v: float, w: float, lim: DiffDriveLimits = BURGER) -> bool:
    left, right = lim.wheel_speeds(v, w)
    return (
        max(abs(left), abs(right)) <= lim.max_wheel_speed_mps * (1 + 1e-12)
        and abs(v) <= lim.max_linear_mps * (1 + 1e-12)
        and abs(w) <= lim.max_angular_radps * (1 + 1e-12)
    )


@settings(max_examples=500, deadline=None)
@given(commands, commands, st.floats(0.001, 0.2))
def test_limit_never_exceeds_a_wheel_limit(
    request: tuple[float, float], previous: tuple[float, float], dt: float
) -> None:
    v, w = limit(*request, previous, dt, BURGER, *ACCEL)
    assert within_wheel_limits(v, w)


@settings(max_examples=500, deadline=None)
@given(commands)
def test_limit_keeps_curvature_when_acceleration_does_not_bind(
    request: tuple[float, float],
) -> None:
    # A long dt lets any change through: what is left is the curvature-keeping saturation.
    v, w = limit(*request, (0.0, 0.0), 100.0, BURGER, *ACCEL)
    assert (v, w) == pytest.approx(saturate_wheels(*request, BURGER))
    assert v * request[1] == pytest.approx(w * request[0], abs=1e-9)
    assert v * request[0] >= 0 and w * request[1] >= 0


def at_a_limit(v: float, w: float, lim: DiffDriveLimits = BURGER) -> bool:
    left, right = lim.wheel_speeds(v, w)
    return (
        max(abs(left), abs(right)) >= lim.max_wheel_speed_mps * (1 - 1e-9)
        or abs(v) >= lim.max_linear_mps * (1 - 1e-9)
        or abs(w) >= lim.max_angular_radps * (1 - 1e-9)
    )


@settings(max_examples=500, deadline=None)
@given(commands, feasible)
def test_limit_bounds_the_change_per_tick_unless_a_wheel_limit_wins(
    request: tuple[float, float], previous: tuple[float, float]
) -> None:
    # The wheel limits are applied last and take priority: when they bind, the command is
    # scaled toward zero and may brake harder than the acceleration limit.
    v, w = limit(*request, previous, DT, BURGER, *ACCEL)
    dv, dw = ACCEL[0] * DT, ACCEL[1] * DT
    if abs(v - previous[0]) > dv + 1e-12 or abs(w - previous[1]) > dw + 1e-12:
        assert at_a_limit(v, w)
        assert abs(v) <= abs(previous[0]) + dv and abs(w) <= abs(previous[1]) + dw


@settings(max_examples=200, deadline=None)
@given(commands)
def test_limit_from_rest_ramps_up(request: tuple[float, float]) -> None:
    v, w = limit(*request, (0.0, 0.0), DT, BURGER, *ACCEL)
    assert abs(v) <= ACCEL[0] * DT + 1e-12
    assert abs(w) <= ACCEL[1] * DT + 1e-12


def test_a_static_target_about_to_move_makes_the_robot_face_its_way_first() -> None:
    here = np.array([0.0, 0.0])
    zero = np.zeros(2)
    pose = np.array([0.0, 0.0, 0.0])
    # About to accelerate toward +y: turn left on the spot, forward.
    v, w, s = track(pose, here, zero, np.array([0.0, 0.05]), TRACK, TrackerState(holding=True))
    assert v == 0.0 and w == pytest.approx(TRACK.k_heading * math.pi / 2)
    assert s.direction == 1 and not s.holding
    # About to accelerate toward -x, directly behind: back onto it rather than turn round.
    v, w, s = track(pose, here, zero, np.array([-0.05, 0.0]), TRACK, TrackerState())
    assert v == 0.0 and w == pytest.approx(0.0) and s.direction == -1
    # Far from the target, the usual law applies.
    v, w, s = track(pose, np.array([0.3, 0.0]), zero, np.array([0.0, 0.05]), TRACK, TrackerState())
    assert v > 0
