"""SE(2) geometry and differential-drive kinematics: wrapping, saturation, the unicycle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.geometry import (
    BURGER,
    DiffDriveLimits,
    rot2,
    saturate_wheels,
    unicycle_step,
    wrap_angle,
    wrap_angles,
    yaw_from_quaternion,
)

angles = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
speeds = st.floats(min_value=-5.0, max_value=5.0, allow_nan=False)
turn_rates = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False)
limits = st.builds(
    DiffDriveLimits,
    wheel_radius_m=st.floats(0.01, 0.2),
    wheel_separation_m=st.floats(0.05, 1.0),
    robot_radius_m=st.floats(0.05, 0.5),
    max_wheel_speed_mps=st.floats(0.05, 2.0),
    max_linear_mps=st.floats(0.05, 2.0),
    max_angular_radps=st.floats(0.5, 10.0),
)
EPS = 1e-12


# ---- angles ----


@settings(max_examples=500, deadline=None)
@given(angles)
def test_wrap_angle_range_and_congruence(a: float) -> None:
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    turns = (a - w) / (2.0 * math.pi)
    assert turns == pytest.approx(round(turns), abs=1e-6)
    assert wrap_angle(w) == pytest.approx(w, abs=1e-12)


@pytest.mark.parametrize(
    ("a", "expected"),
    [
        (math.pi, math.pi),
        (-math.pi, math.pi),
        (3 * math.pi, math.pi),
        (-3 * math.pi, math.pi),
        (0.0, 0.0),
        (2 * math.pi, 0.0),
        (math.pi + 0.1, -math.pi + 0.1),
        (-math.pi - 0.1, math.pi - 0.1),
        (math.nextafter(-math.pi, 0.0), math.nextafter(-math.pi, 0.0)),
    ],
)
def test_wrap_angle_edges(a: float, expected: float) -> None:
    assert wrap_angle(a) == pytest.approx(expected, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.lists(angles, min_size=1, max_size=20))
def test_wrap_angles_is_the_vectorised_wrap_angle(values: list[float]) -> None:
    out = wrap_angles(np.array(values))
    assert np.all(out > -math.pi) and np.all(out <= math.pi)
    for a, w in zip(values, out, strict=True):
        assert w == pytest.approx(wrap_angle(a), abs=1e-9)


def test_wrap_angles_edges() -> None:
    out = wrap_angles(np.array([-math.pi, math.pi, 3 * math.pi, 0.0]))
    assert out == pytest.approx([math.pi, math.pi, math.pi, 0.0])


@settings(max_examples=200, deadline=None)
@given(angles)
def test_yaw_from_a_pure_yaw_quaternion(yaw: float) -> None:
    q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    assert wrap_angle(yaw_from_quaternion(*q) - yaw) == pytest.approx(0.0, abs=1e-9)


def test_yaw_from_quaternion_ignores_small_tilt() -> None:
    # 90 deg yaw, then a 5 deg roll about the body x axis: yaw stays 90 deg.
    yaw, roll = math.pi / 2, math.radians(5)
    cy, sy, cr, sr = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(roll / 2), math.sin(roll / 2)
    q = (cy * sr, sy * sr, sy * cr, cy * cr)
    assert yaw_from_quaternion(*q) == pytest.approx(yaw, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(angles, angles)
def test_rot2_is_a_rotation(a: float, b: float) -> None:
    r = rot2(a)
    assert r @ r.T == pytest.approx(np.eye(2), abs=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert rot2(a) @ rot2(b) == pytest.approx(rot2(a + b), abs=1e-6)


# ---- the Burger and wheel kinematics ----


def test_burger_constants_match_the_robot() -> None:
    assert BURGER.wheel_radius_m == 0.033
    assert BURGER.wheel_separation_m == 0.160
    firmware_clamp = 0.033 * 2 * math.pi * 61 / 60
    assert BURGER.max_wheel_speed_mps <= firmware_clamp
    assert BURGER.max_linear_mps <= BURGER.max_wheel_speed_mps
    # Spinning in place with both wheels at the limit.
    spin = 2 * BURGER.max_wheel_speed_mps / BURGER.wheel_separation_m
    assert BURGER.max_angular_radps == pytest.approx(spin, abs=0.01)


@settings(max_examples=200, deadline=None)
@given(speeds, turn_rates)
def test_wheel_speeds_and_body_velocity_are_inverse(v: float, w: float) -> None:
    left, right = BURGER.wheel_speeds(v, w)
    assert right - left == pytest.approx(w * BURGER.wheel_separation_m, abs=1e-9)
    v2, w2 = BURGER.body_velocity(left, right)
    assert (v2, w2) == pytest.approx((v, w), abs=1e-9)


def test_wheel_speeds_of_a_left_turn() -> None:
    left, right = BURGER.wheel_speeds(0.1, 1.0)
    assert left == pytest.approx(0.02)
    assert right == pytest.approx(0.18)


# ---- saturation ----


@settings(max_examples=500, deadline=None)
@given(speeds, turn_rates, limits)
def test_saturation_respects_every_limit_and_keeps_curvature(
    v: float, w: float, lim: DiffDriveLimits
) -> None:
    sv, sw = saturate_wheels(v, w, lim)
    left, right = lim.wheel_speeds(sv, sw)
    assert abs(left) <= lim.max_wheel_speed_mps * (1 + EPS)
    assert abs(right) <= lim.max_wheel_speed_mps * (1 + EPS)
    assert abs(sv) <= lim.max_linear_mps * (1 + EPS)
    assert abs(sw) <= lim.max_angular_radps * (1 + EPS)
    # Scaled together by one factor in [0, 1]: same direction, same curvature w / v.
    assert abs(sv) <= abs(v) and abs(sw) <= abs(w)
    assert sv * v >= 0 and sw * w >= 0
    assert sv * w == pytest.approx(sw * v, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-0.1, 0.1),
    st.floats(-1.0, 1.0),
)
def test_saturation_leaves_feasible_commands_alone(v: float, w: float) -> None:
    assert saturate_wheels(v, w, BURGER) == (v, w)


def test_saturation_examples() -> None:
    assert saturate_wheels(0.0, 0.0, BURGER) == (0.0, 0.0)
    assert saturate_wheels(1.0, 0.0, BURGER) == pytest.approx((0.21, 0.0))
    assert saturate_wheels(-1.0, 0.0, BURGER) == pytest.approx((-0.21, 0.0))
    v, w = saturate_wheels(0.0, 10.0, BURGER)
    assert v == 0.0 and w == pytest.approx(2.625)
    v, w = saturate_wheels(0.2, 2.0, BURGER)  # right wheel would need 0.36 m/s
    assert BURGER.wheel_speeds(v, w)[1] == pytest.approx(0.21)
    assert w / v == pytest.approx(10.0)


# ---- the unicycle ----


def test_unicycle_straight_and_spin() -> None:
    assert unicycle_step(0.0, 0.0, 0.0, 0.1, 0.0, 2.0) == pytest.approx((0.2, 0.0, 0.0))
    assert unicycle_step(1.0, 1.0, math.pi / 2, 0.1, 0.0, 1.0) == pytest.approx(
        (1.0, 1.1, math.pi / 2)
    )
    x, y, th = unicycle_step(0.0, 0.0, 0.0, 0.0, 1.0, math.pi / 2)
    assert (x, y) == pytest.approx((0.0, 0.0)) and th == pytest.approx(math.pi / 2)


def test_unicycle_drives_a_full_circle_back_to_the_start() -> None:
    x, y, th = 0.0, 0.0, 0.0
    for _ in range(100):
        x, y, th = unicycle_step(x, y, th, 0.1, 0.5, 2 * math.pi / 0.5 / 100)
    assert (x, y) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert wrap_angle(th) == pytest.approx(0.0, abs=1e-9)


def test_unicycle_quarter_circle_lands_on_the_circle() -> None:
    # v / w = 0.2 m radius, centred at (0, 0.2) for a robot at the origin facing +x.
    x, y, th = unicycle_step(0.0, 0.0, 0.0, 0.1, 0.5, math.pi)
    assert (x, y, th) == pytest.approx((0.2, 0.2, math.pi / 2))


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-2, 2),
    st.floats(-2, 2),
    st.floats(-math.pi, math.pi),
    st.floats(-0.3, 0.3),
    st.floats(-3, 3),
    st.floats(0.0, 1.0),
    st.floats(0.0, 1.0),
)
def test_unicycle_step_is_exact(
    x: float, y: float, th: float, v: float, w: float, t1: float, t2: float
) -> None:
    # Exact integration composes: two steps equal one step of the summed duration.
    one = unicycle_step(x, y, th, v, w, t1 + t2)
    two = unicycle_step(*unicycle_step(x, y, th, v, w, t1), v, w, t2)
    assert one[:2] == pytest.approx(two[:2], abs=1e-7)
    assert wrap_angle(one[2] - two[2]) == pytest.approx(0.0, abs=1e-9)
    # ...and agrees with a fine Euler integration of eq. 3.2.
    ex, ey, eth = x, y, th
    n = 2000
    h = (t1 + t2) / n
    for _ in range(n):
        ex, ey, eth = ex + v * h * math.cos(eth), ey + v * h * math.sin(eth), eth + w * h
    assert one[:2] == pytest.approx((ex, ey), abs=1e-3)
    assert -math.pi < one[2] <= math.pi or abs(w) < 1e-9
