"""Re-planning the formation's scale around a dead robot (leader/avoid.py)."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leader.avoid import Avoider, AvoidRule, ScaleRamp, XiAt, plan_around, scaled
from swarm.config import default_config, parse_config
from swarm.geometry import formation_points

RULE = AvoidRule.from_config(parse_config(default_config(4)))  # as `swarm leader` makes it

OMEGA = 0.21  # f4: a ring of radius 0.5 m turning at 0.105 m/s
RING = {"a": (0.5, 0.0), "b": (0.0, 0.5), "c": (-0.5, 0.0), "d": (0.0, -0.5)}


def ring_at(tau: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, OMEGA * tau, 1.0)


def slot_paths(
    xi_at: XiAt,
    offsets: Mapping[str, tuple[float, float]],
    ramp: ScaleRamp,
    now: float,
    tau: float,
    moving: bool,
) -> np.ndarray:
    """The slots every 50 ms for 30 s: the trajectory running on, or waiting at tau."""
    off = np.array(list(offsets.values()))
    out = []
    for a in np.arange(0.0, 30.0, 0.05):
        xi = xi_at(tau + a if moving else tau)
        k = ramp.factor(now + a)
        out.append(formation_points((xi[0], xi[1], xi[2], xi[3] * k), off))
    return np.array(out)


def test_nothing_dead_keeps_the_plan() -> None:
    d = plan_around(0.0, 0.0, ring_at, RING, {}, ScaleRamp(), RULE)
    assert not d.hold and d.ramp.factor(100.0) == 1.0


def test_a_dead_robot_off_every_path_changes_nothing() -> None:
    survivors = {k: v for k, v in RING.items() if k != "a"}
    d = plan_around(0.0, 0.0, ring_at, survivors, {"a": (2.0, 2.0)}, ScaleRamp(), RULE)
    assert not d.hold and d.ramp.k_to == 1.0 and d.clearance_m > 2.0


def clear_of(body: tuple[float, float], paths: np.ndarray, rule: AvoidRule) -> None:
    # The plan samples every step_s; between samples a slot may pass a little closer.
    slack = rule.max_speed_mps * rule.step_s / 2
    assert np.linalg.norm(paths - np.array(body), axis=-1).min() >= rule.clearance_m - slack
    gaps = np.linalg.norm(paths[:, :, None] - paths[:, None, :], axis=-1)
    assert np.sort(gaps, axis=-1)[:, :, 1].min() >= rule.clearance_m - slack


def test_a_dead_robot_on_the_ring_gets_the_ring_widened_while_it_turns() -> None:
    # f4 with "a" killed: its body stays where its slot was at tau = 0, and "d", a quarter
    # turn behind, would reach it in 7.5 s. A 6 s ramp widens the ring in time.
    survivors = {k: v for k, v in RING.items() if k != "a"}
    body = (0.5, 0.0)
    d = Avoider(RULE).update(0.0, 0.0, ring_at, survivors, {"a": body})
    assert not d.hold and d.ramp.k_to != 1.0
    clear_of(body, slot_paths(ring_at, survivors, d.ramp, 0.0, 0.0, moving=True), RULE)


def test_with_no_time_to_widen_on_the_move_the_reference_waits_for_the_ramp() -> None:
    rule = AvoidRule(ramp_s=12.0, horizon_s=15.0)
    survivors = {k: v for k, v in RING.items() if k != "a"}
    body = (0.5, 0.0)
    avoider = Avoider(rule)
    first = avoider.update(0.0, 0.0, ring_at, survivors, {"a": body})
    assert first.hold and first.ramp.k_to != 1.0
    # While the trajectory waits the slots only move radially, clear of the body; once the
    # ramp is done the ring turns on, clear all the way.
    clear_of(body, slot_paths(ring_at, survivors, first.ramp, 0.0, 0.0, moving=False), rule)
    later = avoider.update(rule.ramp_s, 0.0, ring_at, survivors, {"a": body})
    assert not later.hold and later.ramp == first.ramp
    clear_of(body, slot_paths(ring_at, survivors, later.ramp, rule.ramp_s, 0.0, moving=True), rule)


def test_with_time_to_spare_the_ring_rescales_while_it_turns() -> None:
    # The body sits half a turn ahead of the nearest survivor's way: no need to wait.
    survivors = {"c": (-0.5, 0.0)}
    avoider = Avoider(AvoidRule(horizon_s=20.0))
    d = avoider.update(0.0, 0.0, ring_at, survivors, {"a": (0.0, 0.5)})
    assert not d.hold and d.ramp.k_to != 1.0 and d.clearance_m >= RULE.clearance_m


def test_when_no_scale_clears_the_body_the_reference_holds_and_says_who() -> None:
    # A formation driving straight at a body lying on its centre line: a slot at the
    # formation's origin does not move with the scale.
    def line(tau: float) -> tuple[float, float, float, float]:
        return (0.1 * tau, 0.0, 0.0, 1.0)

    d = plan_around(0.0, 0.0, line, {"s": (0.0, 0.0)}, {"x": (0.5, 0.0)}, ScaleRamp(), RULE)
    assert d.hold and d.blocked_by == ("x",) and d.ramp.k_to == 1.0


def test_once_the_body_is_gone_the_scale_returns_to_one() -> None:
    wide = ScaleRamp(1.0, 1.6, 0.0, RULE.ramp_s)
    d = plan_around(10.0, 5.0, ring_at, RING, {}, wide, RULE)
    assert not d.hold and d.ramp.k_from == pytest.approx(1.6) and d.ramp.k_to == 1.0


@settings(max_examples=60, deadline=None)
@given(st.floats(0.3, 2.0), st.floats(0.3, 2.0), st.floats(0.5, 10.0), st.floats(-1.0, 12.0))
def test_ramp_derivatives_match_finite_differences(
    k0: float, k1: float, ramp_s: float, t: float
) -> None:
    r = ScaleRamp(k0, k1, 0.0, ramp_s)
    h = 1e-5
    if abs(t) > 2 * h and abs(t - ramp_s) > 2 * h:  # the accel steps at both ends
        assert r.rate(t) == pytest.approx((r.factor(t + h) - r.factor(t - h)) / (2 * h), abs=1e-6)
        assert r.accel(t) == pytest.approx((r.rate(t + h) - r.rate(t - h)) / (2 * h), abs=1e-4)
    assert r.factor(-1.0) == k0 and r.factor(ramp_s + 1.0) == pytest.approx(k1)
    assert r.rate(-1.0) == 0.0 and r.rate(ramp_s + 1.0) == 0.0


@settings(max_examples=60, deadline=None)
@given(st.floats(0.5, 2.0), st.floats(-0.2, 0.2), st.floats(-0.1, 0.1), st.floats(0.01, 5.99))
def test_scaled_derivatives_are_the_product_rule(s: float, ds: float, dds: float, t: float) -> None:
    r = ScaleRamp(1.0, 1.5, 0.0, 6.0)

    def scale_at(x: float) -> float:
        return (s + ds * (x - t) + 0.5 * dds * (x - t) ** 2) * r.factor(x)

    xi, rate, accel = scaled((1.0, 2.0, 0.3, s), (0.1, 0.0, 0.2, ds), (0.0, 0.0, 0.0, dds), r, t)
    h = 1e-4
    assert xi[:3] == (1.0, 2.0, 0.3) and rate[:3] == (0.1, 0.0, 0.2)
    assert xi[3] == pytest.approx(scale_at(t))
    assert rate[3] == pytest.approx((scale_at(t + h) - scale_at(t - h)) / (2 * h), abs=1e-6)
    if 2 * h < t < 6.0 - 2 * h:
        second = (scale_at(t + h) - 2 * scale_at(t) + scale_at(t - h)) / h**2
        assert accel[3] == pytest.approx(second, abs=1e-3)
    assert math.isfinite(accel[3])
