"""The deadlock monitor: when a stall counts, and which way the detour goes."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agent.deadlock import DeadlockParams, DeadlockState, steer

P = DeadlockParams()
HERE = np.array([0.0, 0.0, 0.0])
TARGET = np.array([1.0, 0.0])  # straight ahead: the right is -y


def run(constrained: list[bool], others: Sequence[tuple[float, float]] = ()) -> list[bool]:
    """Whether a detour was taken at each tick of 0.02 s, the robot never closer."""
    state, out = DeadlockState(), list[bool]()
    for k, bound in enumerate(constrained):
        detour, state = steer(k * 0.02, HERE, TARGET, bound, state, P, others)
        out.append(detour is not None)
    return out


def test_a_barrier_that_lets_go_now_and_then_does_not_end_the_stall() -> None:
    ticks = int(P.stall_s / 0.02) + 10
    flicker = [k % 2 == 0 for k in range(ticks)]  # bound every other tick
    assert any(run(flicker))
    # Free for longer than free_s, the stall starts over.
    free = int(P.free_s / 0.02) + 1
    gap = [True] * (ticks // 2) + [False] * free + [True] * (ticks // 2)
    assert not any(run(gap))


def test_the_detour_keeps_right_unless_a_robot_stands_there_and_none_on_the_left() -> None:
    ticks = int(P.stall_s / 0.02) + 2

    def side(others: list[tuple[float, float]]) -> float:
        state = DeadlockState()
        for k in range(ticks):
            detour, state = steer(k * 0.02, HERE, TARGET, True, state, P, others)
            if detour is not None:
                return float(detour[1])
        raise AssertionError("no detour")

    assert side([]) < 0  # right of the line to the target
    assert side([(P.ahead_m, -P.side_m)]) > 0  # the right is taken, the left free
    both = [(P.ahead_m, -P.side_m), (P.ahead_m, P.side_m)]
    assert side(both) < 0  # both taken: keep right, as every robot does
