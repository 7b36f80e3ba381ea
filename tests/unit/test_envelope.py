"""The agent's safety envelope: plausibility checks, bounded influence and the geofence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.consensus import Neighbour, consensus_step
from agent.envelope import ACCEL, OFFSET, POSE_OUTSIDE, POSITION, RATE, SCALE, Envelope, Refusals
from agent.tracking import limit
from swarm.config import ArenaSection, EnvelopeSection, LimitsSection, default_config, parse_config

LIMITS = LimitsSection()
ARENA = ArenaSection(x_min=-2.0, x_max=2.0, y_min=-1.5, y_max=1.5)
ENV = Envelope.from_config(EnvelopeSection(), LIMITS, ARENA, kappa=1.5)
REST = (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("xi", "rate", "accel", "reason"),
    [
        ((1e6, 0.0, 0.0, 1.0), REST, REST, POSITION),
        ((0.0, 0.0, 0.0, 0.0), REST, REST, SCALE),
        ((0.0, 0.0, 0.0, -1.0), REST, REST, SCALE),
        ((0.0, 0.0, 0.0, 1e6), REST, REST, SCALE),
        ((0.0, 0.0, 0.0, 1.0), (100.0, 0.0, 0.0, 0.0), REST, RATE),
        ((0.0, 0.0, 0.0, 1.0), (1e200, 0.0, 0.0, 0.0), REST, RATE),
        ((0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 50.0, 0.0), REST, RATE),
        ((0.0, 0.0, 0.0, 1.0), REST, (1e308, 0.0, 0.0, 0.0), ACCEL),
        ((0.0, 0.0, 0.0, 1.0), REST, (0.0, 0.0, 0.0, 1e3), ACCEL),
        ((math.nan, 0.0, 0.0, 1.0), REST, REST, POSITION),
    ],
)
def test_absurd_formation_states_are_refused_with_their_reason(
    xi: tuple[float, float, float, float],
    rate: tuple[float, float, float, float],
    accel: tuple[float, float, float, float],
    reason: str,
) -> None:
    assert ENV.check_state(xi, rate, accel) == reason


def test_a_followable_state_passes() -> None:
    # Moving at the robot's top speed, turning, the scale growing: all within the margin.
    assert (
        ENV.check_state((1.9, -1.4, 3.0, 0.5), (0.22, 0.0, 0.5, 0.03), (0.5, 0.0, 1.0, 0.0)) is None
    )
    # A centre a little outside the arena (within the margin) is still believable.
    assert ENV.check_state((2.3, 0.0, 0.0, 1.0), REST, REST) is None


def test_offsets_and_poses_have_bounds() -> None:
    assert ENV.check_offset((0.5, 0.0)) is None
    assert ENV.check_offset((1e6, 0.0)) == OFFSET
    assert ENV.check_pose(0.0, 0.0) is None
    assert ENV.check_pose(5.0, 0.0) == POSE_OUTSIDE
    # Not finite: refused by the arena test alone (no comparison with NaN holds).
    for x, y in ((math.nan, 0.0), (0.0, math.nan), (math.inf, 0.0), (0.0, -math.inf)):
        assert ENV.check_pose(x, y) == POSE_OUTSIDE


def test_without_an_arena_the_generous_bound_applies() -> None:
    cfg = parse_config(default_config(2))
    env = Envelope.from_config(cfg.envelope, cfg.limits, cfg.arena, cfg.control.kappa)
    bound = cfg.envelope.no_arena_bound_m
    assert env.check_pose(bound - 1.0, 0.0) is None
    assert env.check_pose(bound + cfg.envelope.arena_margin_m + 1.0, 0.0) == POSE_OUTSIDE


def test_a_far_neighbour_is_saturated_to_the_bound() -> None:
    own = np.array([0.0, 0.0, 0.0, 1.0])
    far = Neighbour(np.array([1000.0, 0.0, 3.0, 1.0]), np.array([0.2, 0.0, 0.0, 0.0]), 0.1)
    assessed = ENV.assess(far, own)
    b = ENV.bounded(assessed, own, np.zeros(4))
    assert assessed.beyond and assessed.ratio > 1.0
    assert b.xi[0] == pytest.approx(EnvelopeSection().disagreement_m)
    assert b.xi[2] == pytest.approx(EnvelopeSection().disagreement_rad)
    assert b.xi_rate[0] == pytest.approx(EnvelopeSection().rate_disagreement_mps)
    near = Neighbour(np.array([0.1, 0.0, 0.0, 1.0]), np.zeros(4), 0.0)
    assert not ENV.assess(near, own).beyond
    np.testing.assert_allclose(ENV.bounded(ENV.assess(near, own), own, np.zeros(4)).xi, near.xi)


def test_bounded_influence_limits_how_fast_one_liar_drags_the_estimate() -> None:
    # One honest neighbour at the origin, one liar 1000 m away, 1.5 s at 50 Hz: unbounded,
    # the liar drags the estimate tens of metres; bounded, by well under the bound.
    dt, kappa = 0.02, 1.5

    def run(bounded: bool) -> float:
        xi, rate = np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(4)
        for _ in range(75):
            honest = Neighbour(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(4), 0.0)
            liar = Neighbour(np.array([1000.0, 0.0, 0.0, 1.0]), np.zeros(4), 0.0)
            ns = [honest, liar]
            if bounded:
                ns, clipped = ENV.bound_sources(ns, None, xi, rate)
                assert clipped == 1
            r = consensus_step(xi, rate, dt, ns, None, kappa)
            xi, rate = r.xi, r.xi_rate
        return float(xi[0])

    assert run(False) > 50.0
    assert run(True) < 0.01


def test_geofence_refuses_outside_targets_and_outward_motion_at_the_edge() -> None:
    assert ENV.target_inside(0.0, 0.0)
    assert not ENV.target_inside(1.95, 0.0)  # within the robot's radius of the side
    assert not ENV.target_inside(1e6, 0.0)
    assert ENV.fence(1.95, 0.0, 0.0, 0.2) == 0.0  # facing out, driving forward
    assert ENV.fence(1.95, 0.0, 0.0, -0.2) == -0.2  # backing in
    assert ENV.fence(1.95, 0.0, math.pi, 0.2) == 0.2  # facing in
    assert ENV.fence(0.0, 1.45, math.pi / 2, 0.1) == 0.0  # top side
    assert ENV.fence(0.0, 0.0, 0.0, 0.2) == 0.2  # well inside


def test_refusals_stop_only_after_staying_implausible() -> None:
    r = Refusals(stop_after_s=1.0)
    r.refuse("leader", RATE, 0.0)
    r.refuse("leader", RATE, 0.5)
    assert r.implausible(0.9) is None
    why = r.implausible(1.2)
    assert why is not None and "leader" in why and RATE in why
    r.accept("leader")
    assert r.implausible(5.0) is None
    assert r.counts[RATE] == 2


def test_a_nan_command_is_a_stop_not_an_acceleration_step() -> None:
    lim = LIMITS.diff_drive()
    assert limit(math.nan, 0.0, (0.1, 0.0), 0.02, lim, 1.0, 8.0) == (0.0, 0.0)
    assert limit(0.0, math.inf, (0.1, 0.5), 0.02, lim, 1.0, 8.0) == (0.0, 0.0)
    v, _w = limit(0.2, 0.0, (0.1, 0.0), 0.02, lim, 1.0, 8.0)
    assert v == pytest.approx(0.12)


def test_sim_freeze_specs_parse_into_agent_options() -> None:
    from agent.cli import parse_freeze
    from sim.faults import Freeze, freeze_args

    f = Freeze.parse("tb3_2@15:3")
    assert (f.robot, f.at_s, f.seconds) == ("tb3_2", 15.0, 3.0)
    assert freeze_args([f], "tb3_2") == ["--freeze", "15.0:3.0"]
    assert freeze_args([f], "tb3_1") == []
    assert parse_freeze("15.0:3.0") == (15.0, 3.0)
    for bad in ("tb3_2", "tb3_2@15", "@15:3", "tb3_2@x:3", "tb3_2@15:0"):
        with pytest.raises(ValueError, match="NAME@T:SECONDS"):
            Freeze.parse(bad)
    with pytest.raises(ValueError, match="T:SECONDS"):
        parse_freeze("3")
