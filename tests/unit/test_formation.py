"""Formation targets (report eq. 3.37 with scale): velocity and accel match finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.formation import frame_for, target


def vec4(
    xy: float, theta: float, scale_lo: float, scale_hi: float
) -> st.SearchStrategy[np.ndarray]:
    return st.builds(
        lambda x, y, th, s: np.array([x, y, th, s]),
        st.floats(-xy, xy),
        st.floats(-xy, xy),
        st.floats(-theta, theta),
        st.floats(scale_lo, scale_hi),
    )


xis = vec4(3.0, math.pi, 0.2, 3.0)
rates = vec4(0.5, 1.0, -0.2, 0.2)
accels = vec4(0.5, 1.0, -0.2, 0.2)
offsets = st.builds(lambda x, y: np.array([x, y]), st.floats(-2, 2), st.floats(-2, 2))


def along(
    xi: np.ndarray, rate: np.ndarray, accel: np.ndarray, t: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """xi(t) on the quadratic through xi with the given rate and constant accel."""
    return xi + rate * t + 0.5 * accel * t * t, rate + accel * t, accel


@settings(max_examples=300, deadline=None)
@given(xis, rates, accels, offsets)
def test_velocity_and_acceleration_match_finite_differences(
    xi: np.ndarray, rate: np.ndarray, accel: np.ndarray, offset: np.ndarray
) -> None:
    h = 1e-4
    now = target(*along(xi, rate, accel, 0.0), offset)
    ahead = target(*along(xi, rate, accel, h), offset)
    behind = target(*along(xi, rate, accel, -h), offset)
    fd_velocity = (ahead.position - behind.position) / (2 * h)
    fd_accel = (ahead.velocity - behind.velocity) / (2 * h)
    assert now.velocity == pytest.approx(fd_velocity, abs=1e-6)
    assert now.acceleration == pytest.approx(fd_accel, abs=1e-6)
    fd2 = (ahead.position - 2 * now.position + behind.position) / h**2
    assert now.acceleration == pytest.approx(fd2, abs=1e-3)


@settings(max_examples=200, deadline=None)
@given(xis, offsets)
def test_position_is_centre_plus_scaled_rotated_offset(xi: np.ndarray, offset: np.ndarray) -> None:
    tg = target(xi, np.zeros(4), np.zeros(4), offset)
    c, s = math.cos(xi[2]), math.sin(xi[2])
    expected = xi[:2] + xi[3] * np.array(
        [c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]]
    )
    assert tg.position == pytest.approx(expected)
    assert tg.velocity == pytest.approx([0.0, 0.0])
    assert tg.acceleration == pytest.approx([0.0, 0.0])
    # The distance to the centre is the scaled offset length, whatever the rotation.
    assert np.hypot(*(tg.position - xi[:2])) == pytest.approx(xi[3] * np.hypot(*offset))


def test_rotating_circle_example() -> None:
    # Radius 0.5 about the origin at 0.21 rad/s: speed 0.105 m/s, centripetal 0.022 m/s^2.
    xi = np.array([0.0, 0.0, math.pi / 2, 1.0])
    tg = target(xi, np.array([0.0, 0.0, 0.21, 0.0]), np.zeros(4), np.array([0.5, 0.0]))
    assert tg.position == pytest.approx([0.0, 0.5])
    assert tg.velocity == pytest.approx([-0.105, 0.0])
    assert tg.acceleration == pytest.approx([0.0, -0.5 * 0.21**2])


def test_scale_rate_moves_targets_radially() -> None:
    xi = np.array([1.0, 1.0, 0.0, 2.0])
    tg = target(xi, np.array([0.0, 0.0, 0.0, 0.5]), np.zeros(4), np.array([0.0, 1.0]))
    assert tg.position == pytest.approx([1.0, 3.0])
    assert tg.velocity == pytest.approx([0.0, 0.5])


@settings(max_examples=200, deadline=None)
@given(
    st.builds(lambda x, y: np.array([x, y, 0.0]), st.floats(-3, 3), st.floats(-3, 3)),
    offsets,
    st.floats(-math.pi, math.pi),
    st.floats(0.1, 3.0),
)
def test_frame_for_gives_a_bumpless_start(
    pose: np.ndarray, offset: np.ndarray, theta: float, scale: float
) -> None:
    xi = frame_for(pose, offset, theta, scale)
    assert xi[2] == theta and xi[3] == scale
    assert target(xi, np.zeros(4), np.zeros(4), offset).position == pytest.approx(pose[:2])
