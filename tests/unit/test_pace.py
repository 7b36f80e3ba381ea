"""The leader's pace: ramps, trajectory time, derivatives in wall time, who holds the swarm."""

from __future__ import annotations

import pytest

from leader.pace import Pace, PaceRule, blind_robots


def test_only_robots_late_but_not_given_up_hold_the_swarm() -> None:
    rule = PaceRule(after_s=0.25, ramp_s=0.25, give_up_s=5.0)
    ages = {"a": 0.01, "b": 0.3, "c": 4.9, "d": 6.0}
    assert blind_robots(ages, rule) == ["b", "c"]


def test_pace_ramps_down_holds_and_ramps_back_up_and_counts_the_time_lost() -> None:
    pace = Pace(PaceRule(ramp_s=0.25, resume_s=0.25))
    dt = 0.05
    for _ in range(10):  # 0.5 s running
        pace.advance(dt, hold=False)
    assert pace.tau == pytest.approx(0.5)
    for _ in range(5):  # ramp down: the trajectory moves half the ramp, 0.125 s
        pace.advance(dt, hold=True)
    assert pace.pace == pytest.approx(0.0) and pace.tau == pytest.approx(0.625)
    for _ in range(10):  # at rest
        pace.advance(dt, hold=True)
    assert pace.tau == pytest.approx(0.625) and pace.pace_rate == 0.0
    pace.advance(dt, hold=False)
    assert pace.pace == pytest.approx(0.2) and pace.pace_rate == pytest.approx(4.0)
    for _ in range(4):
        pace.advance(dt, hold=False)
    assert pace.pace == pytest.approx(1.0)
    assert pace.held_s == pytest.approx(0.125 + 0.5 + 0.125)  # wall time minus trajectory time


def test_the_way_back_takes_resume_s() -> None:
    pace = Pace(PaceRule(ramp_s=0.4, resume_s=1.0))
    for _ in range(10):
        pace.advance(0.05, hold=True)
    assert pace.pace == 0.0
    pace.advance(0.5, hold=False)
    assert pace.pace == pytest.approx(0.5) and pace.pace_rate == pytest.approx(1.0)


def test_derivatives_are_those_of_the_slowed_trajectory() -> None:
    pace = Pace(PaceRule(ramp_s=0.25))
    pace.advance(0.05, hold=True)  # pace 0.8, falling at 4 /s
    rate, accel = pace.scale((1.0, 0.0, 2.0, 0.0), (0.5, 0.0, 0.0, 1.0))
    assert rate == pytest.approx((0.8, 0.0, 1.6, 0.0))
    assert accel == pytest.approx((0.64 * 0.5 - 4.0, 0.0, -8.0, 0.64))
