"""The leader's gathering gate: slots of xi_d(0), the hold, the timeout."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leader.gather import GatherGate, GatherRule, assign_slots, slot_errors
from swarm.geometry import formation_points

OFFSETS = {"a": (0.5, 0.0), "b": (0.0, 0.5)}


def test_slot_errors_follow_eq_3_37_with_rotation_and_scale() -> None:
    xi = (1.0, -1.0, math.pi / 2, 2.0)
    errors = slot_errors(
        xi, {"a": (0.5, 0.0), "b": (0.0, 0.5)}, {"a": (1.0, 0.0), "b": (0.0, -1.1)}
    )
    assert errors == pytest.approx({"a": 0.0, "b": 0.1})


def test_an_unseen_robot_is_infinitely_far() -> None:
    errors = slot_errors((0.0, 0.0, 0.0, 1.0), OFFSETS, {"a": (0.5, 0.1)})
    assert errors["a"] == pytest.approx(0.1) and errors["b"] == math.inf


def test_opens_only_after_every_robot_held_its_slot_for_the_hold_time() -> None:
    gate = GatherGate(GatherRule(tolerance_m=0.1, hold_s=1.0, timeout_s=60.0))
    assert not gate.update(0.0, {"a": 0.05, "b": 0.3})
    assert not gate.update(1.0, {"a": 0.05, "b": 0.09})  # all within from t = 1
    assert not gate.update(1.5, {"a": 0.05, "b": 0.11})  # b slips out: the hold restarts
    assert not gate.update(2.0, {"a": 0.05, "b": 0.05})
    assert not gate.update(2.9, {"a": 0.05, "b": 0.05})
    assert gate.update(3.0, {"a": 0.05, "b": 0.05})
    assert gate.opened_at == 3.0 and not gate.timed_out and gate.waited_s(10.0) == 3.0
    assert gate.update(4.0, {"a": 5.0, "b": 5.0})  # once open it stays open


def test_the_timeout_starts_the_motion_anyway_and_says_so() -> None:
    gate = GatherGate(GatherRule(tolerance_m=0.1, hold_s=1.0, timeout_s=5.0))
    assert not gate.update(10.0, {"a": math.inf, "b": 0.0})
    assert not gate.update(14.9, {"a": math.inf, "b": 0.0})
    assert gate.update(15.0, {"a": math.inf, "b": 0.0})
    assert gate.timed_out and gate.waited_s(20.0) == pytest.approx(5.0)


def test_assignment_swaps_two_robots_that_would_cross_and_keeps_the_slot_set() -> None:
    offsets = {"a": (0.5, 0.0), "b": (-0.5, 0.0), "c": (0.0, 0.5)}
    positions = {"a": (-0.6, 0.1), "b": (0.6, -0.1), "c": (0.0, 0.4)}
    got = assign_slots((0.0, 0.0, 0.0, 1.0), offsets, positions)
    assert got == {"a": (-0.5, 0.0), "b": (0.5, 0.0), "c": (0.0, 0.5)}


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-1, 1), st.floats(-1, 1)),
        min_size=2,
        max_size=7,
    ),
    st.floats(-math.pi, math.pi),
)
def test_assigned_straight_paths_never_cross(
    rows: list[tuple[float, float, float, float]], theta: float
) -> None:
    offsets = {f"r{i}": (ox, oy) for i, (_, _, ox, oy) in enumerate(rows)}
    positions = {f"r{i}": (x, y) for i, (x, y, _, _) in enumerate(rows)}
    xi = (0.1, -0.2, theta, 1.0)
    got = assign_slots(xi, offsets, positions)
    assert sorted(got.values()) == sorted(offsets.values())
    segs = [(np.array(positions[n]), formation_points(xi, np.array([got[n]]))[0]) for n in offsets]
    for (p1, q1), (p2, q2) in itertools.combinations(segs, 2):
        assert not _properly_cross(p1, q1, p2, q2)


def _properly_cross(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> float:
        return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    return o1 * o2 < -1e-6 and o3 * o4 < -1e-6  # clear crossings, not round-off ties
