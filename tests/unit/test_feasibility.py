"""Robot kinematics of a formation motion, and the retiming that keeps every robot in limits."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from leader.feasibility import (
    MAX_RETIMED_S,
    Limits,
    TooSlow,
    kinematics,
    peaks,
    retime,
)
from leader.motions import (
    Blend,
    Flower,
    Orbit,
    RampClock,
    Segment,
    Sequence,
    Still,
    UniformClock,
    Waypoints,
    end_of,
    sample_array,
)
from leader.reference import Vec4
from leader.shapes import closest_approach

LIMITS = Limits()
# The check grid for the hypothesis test is finer than the retimer's own (10 ms).
DENSE_S = 0.004


def wrap(path: object, clock: object, start: Vec4, kind: str = "m") -> Sequence:
    """Hold 1 s, the motion, hold 1 s."""
    motion = Segment(kind, path, clock)  # type: ignore[arg-type]
    return Sequence(
        "x",
        (
            Segment("hold", Still(start, 1.0), UniformClock(1.0)),
            motion,
            Segment("hold", Still(end_of(path), 1.0), UniformClock(1.0)),  # type: ignore[arg-type]
        ),
    )


def test_target_kinematics_match_finite_differences() -> None:
    start: Vec4 = (0.2, -0.1, 0.3, 0.8)
    seq = wrap(Orbit(start, (0.5, 0.5), 0.4, 0.03, 10.0), RampClock(10.0, 2.0), start)
    offsets = {"a": (0.5, 0.0), "b": (-0.3, 0.7)}
    kin = kinematics(seq, offsets, 14.0, step=0.001)
    vel = np.gradient(kin.position, kin.t, axis=0)
    acc = np.gradient(vel, kin.t, axis=0)
    inner = slice(10, -10)
    np.testing.assert_allclose(np.linalg.norm(vel, axis=-1)[inner], kin.speed[inner], atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(acc, axis=-1)[inner], kin.accel[inner], atol=2e-3)
    heading = np.unwrap(np.arctan2(vel[..., 1], vel[..., 0]), axis=0)
    turn = np.gradient(heading, kin.t, axis=0)
    moving = kin.speed > 0.01
    np.testing.assert_allclose(turn[moving], kin.turn_rate[moving], atol=5e-3)
    np.testing.assert_allclose(kin.wheel, kin.speed + 0.08 * np.abs(kin.turn_rate))


def test_a_feasible_motion_is_left_alone() -> None:
    start: Vec4 = (0.0, -0.5, 0.0, 1.0)
    seq = wrap(Orbit(start, (0.0, -0.5), math.pi / 15, 0.0, 30.0), RampClock(30.0, 2.0), start)
    offsets = {
        f"r{k}": (0.5 * math.cos(k * math.pi / 2), 0.5 * math.sin(k * math.pi / 2))
        for k in range(4)
    }
    rt = retime("c", seq, offsets)
    assert not rt.changed
    assert rt.reference is seq
    assert rt.duration_s == rt.nominal_s == 34.0
    assert rt.retimed(10.0) == pytest.approx(10.0)


def test_a_motion_that_fits_the_limits_only_after_hours_is_refused_with_the_time_it_needs() -> None:
    # Half a turn in 10 s, 300 m from the centre: about 94 m/s, some 600 times the wheel limit.
    start: Vec4 = (0.0, 0.0, 0.0, 1.0)
    seq = wrap(Orbit(start, (0.0, 0.0), math.pi / 10, 0.0, 10.0), RampClock(10.0, 2.0), start)
    with pytest.raises(TooSlow, match=f"more than the {MAX_RETIMED_S:.0f} s a plan may last"):
        retime("far", seq, {"a": (300.0, 0.0)})


def test_the_reports_flower_is_slowed_to_the_wheel_limit() -> None:
    start: Vec4 = (0.0, 0.0, 0.0, 0.5)
    flower = Flower(start, math.pi / 20, 4, 0.5, 1.0, 0.1, 40.0)
    seq = wrap(flower, RampClock(40.0, 2.0), start, "flower")
    offsets = {f"r{k}": (math.cos(k * math.pi / 2), math.sin(k * math.pi / 2)) for k in range(4)}
    rt = retime("f7", seq, offsets)
    assert rt.before.wheel_mps > 1.0  # the cusps: impossible as given
    assert rt.changed and rt.within
    assert rt.duration_s > 3 * rt.nominal_s
    assert rt.after.wheel_mps <= (LIMITS.margin + 0.05) * LIMITS.max_wheel_mps
    # Retiming changes when, never where: the lap's end pose is the same.
    a = sample_array(seq, [seq.duration_s or 0.0]).value
    b = sample_array(rt.reference, [rt.duration_s]).value
    np.testing.assert_allclose(a, b, atol=1e-9)
    # Slowed only where needed: the hold before the flower is (nearly) untouched.
    assert rt.retimed(1.0) == pytest.approx(1.0, abs=0.2)


offset_lists = st.lists(
    st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)), min_size=1, max_size=6
)
pose = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-3, 3), st.floats(0.3, 1.5))


@st.composite
def motions(draw: st.DrawFn) -> tuple[object, object, Vec4]:
    start = draw(pose)
    kind = draw(st.sampled_from(["orbit", "spiral", "flower", "move", "path"]))
    length = draw(st.floats(1.0, 20.0))
    # A zero ramp starts at full rate: an acceleration step no retiming can remove.
    ramp = draw(st.floats(0.5, 3.0))
    if kind in ("orbit", "spiral"):
        center = (
            start[:2]
            if draw(st.booleans())
            else draw(st.tuples(st.floats(-1, 1), st.floats(-1, 1)))
        )
        growth = draw(st.floats(-0.02, 0.05)) if kind == "spiral" else 0.0
        rate = draw(st.floats(0.05, 1.5)) * draw(st.sampled_from([-1, 1]))
        return Orbit(start, center, rate, growth, length), RampClock(length, ramp), start
    if kind == "flower":
        petals = draw(st.integers(1, 6))
        amp = draw(st.floats(0.1, 1.0))
        soft = draw(st.floats(0.05, 0.5))
        rate = draw(st.floats(0.05, 0.8))
        probe = Flower(start, rate, petals, 0.5, amp, soft, length)
        start = (start[0], start[1], start[2], probe.scale_at(start[2]))
        path = Flower(start, rate, petals, 0.5, amp, soft, length)
        return path, RampClock(length, ramp), start
    if kind == "move":
        return Blend(start, draw(pose), length), UniformClock(length), start
    pts = draw(st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2)), min_size=1, max_size=3))
    chain = [start[:2], *pts]
    if min(math.dist(p, q) for p, q in itertools.pairwise(chain)) < 0.1:
        pts = [(start[0] + 1.0, start[1])]
    way = Waypoints(start, tuple(pts), draw(st.floats(0.05, 0.4)), "fixed")
    return way, RampClock(way.length, ramp), start


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(offset_lists, motions())
def test_retiming_keeps_every_robot_within_the_limits(
    points: list[tuple[float, float]], motion: tuple[object, object, Vec4]
) -> None:
    path, clock, start = motion
    offsets = {f"r{k}": p for k, p in enumerate(points)}
    seq = wrap(path, clock, start)
    rt = retime("h", seq, offsets)
    assert rt.within
    dense = peaks(rt.reference, offsets, rt.duration_s, step=DENSE_S)
    assert dense.wheel_mps <= LIMITS.max_wheel_mps
    assert dense.accel_mps2 <= LIMITS.max_accel_mps2
    assert dense.angular_accel_radps2 <= LIMITS.max_angular_accel_radps2
    assert rt.duration_s >= rt.nominal_s - 1e-9  # slows down, never speeds up
    # Same start and end poses, and exact derivatives after the warp too.
    ends = sample_array(rt.reference, [0.0, rt.duration_s]).value
    np.testing.assert_allclose(ends, sample_array(seq, [0.0, rt.nominal_s]).value, atol=1e-8)
    t = np.linspace(0.01, rt.duration_s - 0.01, 200)
    h = 1e-5
    mid, up, dn = (sample_array(rt.reference, t + d) for d in (0.0, h, -h))
    np.testing.assert_allclose(
        (up.value - dn.value) / (2 * h), mid.d1, atol=1e-5 * (1 + np.max(np.abs(mid.d1)))
    )


def test_limits_validate() -> None:
    with pytest.raises(ValueError, match="margin"):
        Limits(margin=1.5)
    with pytest.raises(ValueError, match="max_accel"):
        Limits(max_accel_mps2=0.0)


def test_endless_motion_cannot_be_retimed() -> None:
    start: Vec4 = (0.0, 0.0, 0.0, 1.0)
    seg = Segment("rotate", Orbit(start, (0.0, 0.0), 0.1), RampClock(math.inf, 1.0))
    with pytest.raises(ValueError, match="finite"):
        retime("x", Sequence("x", (seg,)), {"a": (1.0, 0.0)})


@settings(max_examples=40, deadline=None)
@given(
    robots=st.integers(1, 12),
    samples=st.integers(1, 6),
    seed=st.integers(0, 2**32 - 1),
    tree=st.booleans(),
)
def test_the_plan_checks_minimum_separation_is_the_closest_pair_at_any_sample(
    robots: int, samples: int, seed: int, tree: bool
) -> None:
    pos = np.random.default_rng(seed).uniform(-2.0, 2.0, (samples, robots, 2))
    brute = min(
        (
            math.dist(pos[t, a], pos[t, b])
            for t in range(samples)
            for a, b in itertools.combinations(range(robots), 2)
        ),
        default=math.inf,
    )
    # Both ways of measuring (every pair at once; a k-d tree per sample) give the same figure.
    got = closest_approach(pos, all_pairs_up_to=0 if tree else 64)
    assert got == pytest.approx(brute, rel=1e-12, abs=1e-12)
