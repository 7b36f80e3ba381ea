"""Quintic polynomials: exact boundary conditions, minimum jerk; retiming within the limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nav.paths import smooth
from nav.quintic import MotionLimits, Quintic, point_to_point, retime
from swarm.geometry import BURGER

values = st.floats(-5.0, 5.0, allow_nan=False)
durations = st.floats(0.2, 20.0)
LIMITS = MotionLimits()
HALF_TRACK = 0.5 * BURGER.wheel_separation_m


@given(values, values, values, values, values, values, durations)
@settings(max_examples=200, deadline=None)
def test_boundary_conditions_are_exact(
    s0: float, v0: float, a0: float, s1: float, v1: float, a1: float, t: float
) -> None:
    q = Quintic.fit((s0, v0, a0), (s1, v1, a1), t)
    s, v, a, _ = q.derivatives(np.array([0.0, t]))
    scale = 1.0 + abs(s0) + abs(s1) + (abs(v0) + abs(v1)) * t + (abs(a0) + abs(a1)) * t * t
    assert s == pytest.approx([s0, s1], abs=1e-9 * scale)
    assert v == pytest.approx([v0, v1], abs=1e-9 * scale / t)
    assert a == pytest.approx([a0, a1], abs=1e-9 * scale / t**2)


@given(values, values, durations, st.floats(-1.0, 1.0), st.floats(0.05, 0.95))
@settings(max_examples=100, deadline=None)
def test_quintic_has_the_least_jerk(
    s0: float, s1: float, t: float, size: float, where: float
) -> None:
    """Adding any motion that keeps the boundary conditions (a bump vanishing to second
    order at both ends) never lowers eq. 3.20's cost."""
    q = Quintic.fit((s0, 0.0, 0.0), (s1, 0.0, 0.0), t)
    poly = np.polynomial.Polynomial
    jerk_q = poly(q.coefficients).deriv(3)
    u = poly([0.0, 1.0 / t])  # u = t / T as a polynomial in t
    bump = size * u**3 * (1 - u) ** 3 * (1 + 4 * (u - where))
    jerk_bump = bump.deriv(3)

    def cost(j: np.polynomial.Polynomial) -> float:
        antiderivative = (0.5 * j * j).integ()
        return float(antiderivative(t) - antiderivative(0.0))

    assert q.jerk_cost() == pytest.approx(cost(jerk_q), rel=1e-9, abs=1e-12)
    # The cross term vanishes for the optimum, so the cost grows by the bump's own cost.
    grown = cost(jerk_q + jerk_bump) - cost(jerk_q)
    assert grown == pytest.approx(cost(jerk_bump), rel=1e-6, abs=1e-9 * (1 + cost(jerk_q)))
    assert grown >= -1e-9 * (1 + cost(jerk_q))


def test_point_to_point_heading_follows_the_velocity() -> None:
    """Report eq. 3.19 from (10, 10) to (30, -10) in the report's fig. 3.13 (units scaled)."""
    p2p = point_to_point((1.0, 1.0), (3.0, -1.0), 10.0, start_velocity=(0.2, 0.0))
    t = np.linspace(0.0, 10.0, 101)
    x, y, heading, speed, _ = p2p.sample(t)
    assert (x[0], y[0], x[-1], y[-1]) == pytest.approx((1.0, 1.0, 3.0, -1.0))
    assert heading[0] == pytest.approx(0.0)
    assert speed[0] == pytest.approx(0.2) and speed[-1] == pytest.approx(0.0, abs=1e-9)
    moving = speed[1:-1] > 1e-6
    vx, vy = np.gradient(x, t), np.gradient(y, t)
    assert np.allclose(
        np.cos(heading[1:-1][moving] - np.arctan2(vy, vx)[1:-1][moving]), 1.0, atol=1e-3
    )


def test_refuses_a_zero_duration() -> None:
    with pytest.raises(ValueError, match="duration"):
        Quintic.fit((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), 0.0)


def check_limits(traj_t: np.ndarray, v: np.ndarray, w: np.ndarray, limits: MotionLimits) -> None:
    wl = limits.wheels
    tol = 1e-6
    assert np.all(
        np.abs(v) + np.abs(w) * HALF_TRACK <= wl.max_wheel_speed_mps * limits.margin + tol
    )
    assert np.all(np.abs(v) <= wl.max_linear_mps * limits.margin + tol)
    assert np.all(np.abs(w) <= wl.max_angular_radps * limits.margin + tol)
    dt = np.diff(traj_t)
    ok = dt > 1e-9
    accel = np.diff(v)[ok] / dt[ok]
    # Finite differences of a smooth profile: allow the discretisation's small overshoot.
    assert np.all(np.abs(accel) <= limits.max_linear_accel_mps2 * limits.margin * 1.02 + 1e-6)


point = st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0))


@given(st.lists(point, min_size=2, max_size=6), st.floats(-math.pi, math.pi))
@settings(max_examples=40, deadline=None)
def test_retimed_paths_respect_the_limits(
    points: list[tuple[float, float]], goal_heading: float
) -> None:
    path = smooth(np.array(points), None, 0.0)
    traj = retime(path, LIMITS, goal_heading=goal_heading)
    check_limits(traj.t, traj.v, traj.w, LIMITS)
    assert np.all(np.diff(traj.t) > 0)
    # It follows the path and ends where and how it should, at rest.
    end = traj.at(traj.duration_s)
    assert end[:2] == pytest.approx((path.x[-1], path.y[-1]), abs=1e-9)
    assert math.cos(end[2] - goal_heading) == pytest.approx(1.0, abs=1e-9)
    assert end[3] == pytest.approx(0.0, abs=1e-9) and end[4] == pytest.approx(0.0, abs=1e-9)
    # The body velocities integrate back to the positions (they describe the same motion).
    x = path.x[0] + np.concatenate(
        [
            [0.0],
            np.cumsum(
                0.5 * (traj.v[1:] + traj.v[:-1]) * np.cos(traj.heading[1:]) * np.diff(traj.t)
            ),
        ]
    )
    assert x[-1] == pytest.approx(path.x[-1], abs=0.02 + 0.01 * path.length_m)


def test_retiming_slows_on_arcs_for_the_wheels() -> None:
    """A 0.1 m fillet: the inner wheel's rim speed bound |v| (1 + b/r) forces a lower speed."""
    corner = smooth(np.array([[0.0, 0.0], [0.5, 0.0], [0.5, 0.5]]), None, 0.0, max_radius_m=0.1)
    straight = smooth(np.array([[0.0, 0.0], [1.0, 0.0]]), None, 0.0)
    tc, ts = retime(corner, LIMITS), retime(straight, LIMITS)
    check_limits(tc.t, tc.v, tc.w, LIMITS)
    assert corner.length_m < straight.length_m
    on_arc = np.abs(tc.w) > 1e-6
    assert on_arc.any()
    rim = np.abs(tc.v) + np.abs(tc.w) * HALF_TRACK
    assert rim.max() == pytest.approx(BURGER.max_wheel_speed_mps * LIMITS.margin, rel=0.01)
    assert tc.duration_s > ts.duration_s
