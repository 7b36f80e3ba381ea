"""The sim world's robot plants: independent wheel clipping, integration, random starts."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.plant import Plants, random_starts
from swarm.geometry import BURGER, saturate_wheels


def plants(*names: str) -> Plants:
    return Plants(list(names), {n: (0.0, 0.0, 0.0) for n in names}, BURGER)


@settings(max_examples=300, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-30.0, 30.0))
def test_applied_velocity_never_exceeds_the_wheel_limits(v: float, w: float) -> None:
    av, aw = plants("a").applied_velocity(v, w)
    left, right = BURGER.wheel_speeds(av, aw)
    assert max(abs(left), abs(right)) <= BURGER.max_wheel_speed_mps + 1e-12
    assert abs(av) <= BURGER.max_linear_mps + 1e-12
    assert abs(aw) <= BURGER.max_angular_radps + 1e-12


@settings(max_examples=200, deadline=None)
@given(st.floats(-0.1, 0.1), st.floats(-1.0, 1.0))
def test_feasible_commands_are_applied_unchanged(v: float, w: float) -> None:
    assert plants("a").applied_velocity(v, w) == pytest.approx((v, w), abs=1e-12)


def test_wheels_clip_independently_and_bend_the_path() -> None:
    p = plants("a")
    # Full speed ahead with a turn: the outer wheel clips, the inner one does not.
    av, aw = p.applied_velocity(0.21, 1.0)
    left, right = BURGER.wheel_speeds(av, aw)
    assert right == pytest.approx(0.21)
    assert left == pytest.approx(0.21 - 0.08)
    assert aw / av != pytest.approx(1.0 / 0.21)  # curvature not kept, unlike the agent's limiter
    sv, sw = saturate_wheels(0.21, 1.0, BURGER)
    assert sw / sv == pytest.approx(1.0 / 0.21)


def test_linear_and_angular_clamps() -> None:
    p = plants("a")
    assert p.applied_velocity(1.0, 0.0) == pytest.approx((0.21, 0.0))
    assert p.applied_velocity(-1.0, 0.0) == pytest.approx((-0.21, 0.0))
    av, aw = p.applied_velocity(0.0, 10.0)
    assert av == pytest.approx(0.0) and aw == pytest.approx(2.625)


def test_step_integrates_each_robot_with_its_own_command() -> None:
    p = Plants(["a", "b"], {"a": (0.0, 0.0, 0.0), "b": (1.0, 1.0, math.pi / 2)}, BURGER)
    p.command("a", 0.1, 0.0)
    p.command("b", 5.0, 0.0)  # over the limit: clipped to 0.21 m/s
    for _ in range(100):
        p.step(0.01)
    assert p.poses[0] == pytest.approx([0.1, 0.0, 0.0])
    assert p.poses[1] == pytest.approx([1.0, 1.21, math.pi / 2])
    assert p.applied[1] == pytest.approx([0.21, 0.0])
    assert p.commands[1] == pytest.approx([5.0, 0.0])  # the request is kept as sent


def test_step_turning_in_place() -> None:
    p = plants("a")
    p.command("a", 0.0, 1.0)
    for _ in range(100):
        p.step(0.01)
    assert p.poses[0][:2] == pytest.approx([0.0, 0.0])
    assert p.poses[0][2] == pytest.approx(1.0)


def test_unknown_robot_command_raises() -> None:
    with pytest.raises(KeyError):
        plants("a").command("ghost", 0.1, 0.0)


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 8), st.integers(0, 2**32 - 1))
def test_random_starts_are_separated_inside_the_square_and_seeded(n: int, seed: int) -> None:
    names = [f"tb3_{i}" for i in range(n)]
    starts = random_starts(names, seed)
    assert list(starts) == names
    assert starts == random_starts(names, seed)
    for x, y, th in starts.values():
        assert -1.2 <= x <= 1.2 and -1.2 <= y <= 1.2
        assert -math.pi <= th <= math.pi
    for a, b in itertools.combinations(starts.values(), 2):
        assert math.hypot(a[0] - b[0], a[1] - b[1]) >= 0.4


@pytest.mark.parametrize("n", [32, 100])
def test_a_large_swarm_gets_a_square_wide_enough_for_it(n: int) -> None:
    starts = random_starts([f"tb3_{i}" for i in range(n)], 1)
    points = np.array([p[:2] for p in starts.values()])
    gaps = np.hypot(*(points[:, None, :] - points[None, :, :]).transpose(2, 0, 1))
    assert gaps[np.triu_indices(n, 1)].min() >= 0.4


def test_random_starts_differ_by_seed() -> None:
    names = ["a", "b", "c"]
    assert random_starts(names, 1) != random_starts(names, 2)


def test_impossible_separation_is_refused() -> None:
    with pytest.raises(ValueError, match="cannot place"):
        random_starts([f"r{i}" for i in range(30)], 0, half_width_m=0.3, min_separation_m=0.4)


def test_plants_keep_the_given_order() -> None:
    starts = {"b": (1.0, 0.0, 0.0), "a": (0.0, 1.0, 0.0)}
    p = Plants(["a", "b"], starts, BURGER)
    assert p.names == ["a", "b"]
    assert np.array_equal(p.poses, [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
