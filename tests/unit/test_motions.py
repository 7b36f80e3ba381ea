"""Every motion's rate and accel are the exact derivatives of its state; step mode is exact."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from leader.motions import (
    Blend,
    Flower,
    Jet,
    Orbit,
    RampClock,
    Segment,
    Sequence,
    StepClock,
    Still,
    TimeWarp,
    UniformClock,
    Waypoints,
    end_of,
    sample_array,
    soft_abs,
    start_of,
)
from leader.reference import Vec4

H = 1e-5
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

coord = st.floats(-2.0, 2.0)
angle = st.floats(-math.pi, math.pi)
poses = st.tuples(coord, coord, angle, st.floats(0.3, 2.0))
rates = st.floats(-1.0, 1.0).filter(lambda w: abs(w) > 1e-3)
lengths = st.floats(0.5, 20.0)
ramps = st.floats(0.0, 4.0)


def check_derivatives(ref: object, t: np.ndarray, rtol: float = 1e-5) -> None:
    """Central differences of xi and of xi_rate against xi_rate and xi_accel."""
    mid, up, dn = (sample_array(ref, t + d) for d in (0.0, H, -H))
    fd_rate = (up.value - dn.value) / (2 * H)
    fd_accel = (up.d1 - dn.d1) / (2 * H)
    scale_r = 1.0 + np.max(np.abs(mid.d1))
    scale_a = 1.0 + np.max(np.abs(mid.d2))
    np.testing.assert_allclose(fd_rate, mid.d1, atol=rtol * scale_r * 10, rtol=0)
    np.testing.assert_allclose(fd_accel, mid.d2, atol=rtol * scale_a * 100, rtol=0)


def interior_times(duration: float, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.asarray(rng.uniform(10 * H, duration - 10 * H, n))


@SETTINGS
@given(
    poses,
    st.tuples(coord, coord),
    rates,
    st.floats(-0.1, 0.1),
    lengths,
    ramps,
    st.integers(0, 2**31),
)
def test_orbit_derivatives(
    start: Vec4,
    center: tuple[float, float],
    rate: float,
    growth: float,
    length: float,
    ramp: float,
    seed: int,
) -> None:
    seg = Segment("rotate", Orbit(start, center, rate, growth, length), RampClock(length, ramp))
    assert seg.duration_s is not None
    check_derivatives(seg, interior_times(seg.duration_s, 50, seed))


@SETTINGS
@given(
    poses,
    rates,
    st.integers(1, 6),
    st.floats(0.1, 1.0),
    st.floats(0.05, 0.5),
    lengths,
    ramps,
    st.integers(0, 2**31),
)
def test_flower_derivatives(
    start: Vec4,
    rate: float,
    petals: int,
    amp: float,
    soft: float,
    length: float,
    ramp: float,
    seed: int,
) -> None:
    path = Flower(start, rate, petals, 0.5, amp, soft, length)
    seg = Segment("flower", path, RampClock(length, ramp))
    assert seg.duration_s is not None
    check_derivatives(seg, interior_times(seg.duration_s, 50, seed))


@SETTINGS
@given(poses, poses, lengths, st.integers(0, 2**31))
def test_blend_derivatives_and_rest_at_ends(a: Vec4, b: Vec4, length: float, seed: int) -> None:
    seg = Segment("move", Blend(a, b, length), UniformClock(length))
    check_derivatives(seg, interior_times(length, 50, seed))
    ends = seg.sample_many(np.array([0.0, length]))
    np.testing.assert_allclose(ends.value, [a, b], atol=1e-12)
    np.testing.assert_allclose(ends.d1, 0.0, atol=1e-12)
    np.testing.assert_allclose(ends.d2, 0.0, atol=1e-12)


@SETTINGS
@given(
    poses,
    st.lists(st.tuples(coord, coord), min_size=1, max_size=5),
    st.floats(0.05, 0.5),
    st.sampled_from(["fixed", "tangent"]),
    ramps,
    st.integers(0, 2**31),
)
def test_waypoint_derivatives(
    start: Vec4,
    points: list[tuple[float, float]],
    speed: float,
    heading: str,
    ramp: float,
    seed: int,
) -> None:
    pts = [start[:2], *points]
    if min(math.dist(p, q) for p, q in itertools.pairwise(pts)) < 0.05:
        return
    path = Waypoints(start, tuple(points), speed, heading)
    seg = Segment("path", path, RampClock(path.length, ramp))
    assert seg.duration_s is not None
    # The tangent heading is as smooth as the spline's velocity is far from zero.
    sq = np.sum(path.at(np.linspace(0, path.length, 2000)).d1[:, :2] ** 2, axis=1)
    if heading == "tangent" and np.min(sq) < 1e-4:
        return
    check_derivatives(seg, interior_times(seg.duration_s, 50, seed), rtol=1e-4)
    np.testing.assert_allclose(end_of(path)[:2], points[-1], atol=1e-9)
    assert start_of(path)[2] == pytest.approx(start[2], abs=1e-9)


def test_ramp_clock_covers_the_length_and_starts_and_stops_at_rest() -> None:
    clock = RampClock(10.0, 3.0)
    assert clock.duration == 13.0
    u, u1, u2 = clock(np.array([-1.0, 0.0, 3.0, 6.5, 10.0, 13.0, 20.0]))
    np.testing.assert_allclose(u, [0.0, 0.0, 1.5, 5.0, 8.5, 10.0, 10.0], atol=1e-12)
    np.testing.assert_allclose(u1, [0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(u2, 0.0, atol=1e-12)
    short = RampClock(1.0, 5.0)  # the ramp is cut to the length
    assert short.duration == 2.0


def test_endless_ramp_cruises() -> None:
    clock = RampClock(math.inf, 2.0)
    u, u1, _ = clock(np.array([1000.0]))
    assert u[0] == pytest.approx(999.0)
    assert u1[0] == 1.0


def test_soft_abs_keeps_range_and_is_smooth() -> None:
    z = np.linspace(-1, 1, 2001)
    a, a1, _a2 = soft_abs(z, 0.1)
    assert a[1000] == 0.0
    assert a[0] == pytest.approx(1.0) and a[-1] == pytest.approx(1.0)
    assert np.all(np.diff(a1) > 0)  # convex, no cusp
    exact, _, _ = soft_abs(z, 0.0)
    np.testing.assert_array_equal(exact, np.abs(z))


def test_step_clock_increments_are_exact() -> None:
    rate = (math.pi / 5) / 3.0
    seg = Segment(
        "rotate", Orbit((0.0, -0.5, 0.0, 1.0), (0.0, -0.5), rate, 0.0, 60.0), StepClock(60.0, 3.0)
    )
    t = np.arange(0.0, 60.0, 0.25)
    jet = seg.sample_many(t)
    k = np.floor(t / 3.0)
    np.testing.assert_allclose(jet.value[:, 2], k * math.pi / 5, atol=1e-12, rtol=0)
    np.testing.assert_array_equal(jet.d1, 0.0)
    np.testing.assert_array_equal(jet.d2, 0.0)
    np.testing.assert_array_equal(jet.value[:, :2], [[0.0, -0.5]] * len(t))
    assert seg.clock.updates() == 20  # type: ignore[attr-defined]
    last = seg.sample_many(np.array([60.0, 100.0]))
    np.testing.assert_allclose(last.value[:, 2], 4 * math.pi, atol=1e-12)


def test_step_clock_lands_on_a_partial_last_step_and_jumps_when_immediate() -> None:
    u, _, _ = StepClock(10.0, 3.0)(np.array([0.0, 2.9, 3.0, 9.99, 10.0]))
    np.testing.assert_array_equal(u, [0.0, 0.0, 3.0, 9.0, 10.0])
    u, _, _ = StepClock(10.0, 10.0, immediate=True)(np.array([-1.0, 0.0, 5.0]))
    np.testing.assert_array_equal(u, [0.0, 10.0, 10.0])


def test_sequence_joins_continuously_and_holds_the_ends() -> None:
    a: Vec4 = (0.0, -0.5, math.radians(30), 1.0)
    blend = Blend(a, (0.0, -1.0, 0.0, 1.0), 10.0)
    orbit = Orbit(end_of(blend), (0.0, 0.0), 0.2, 0.01, 8.0)
    seq = Sequence(
        "s",
        (
            Segment("hold", Still(a, 2.0), UniformClock(2.0)),
            Segment("move", blend, UniformClock(10.0)),
            Segment("rotate", orbit, RampClock(8.0, 2.0)),
        ),
    )
    assert seq.starts == (0.0, 2.0, 12.0)
    assert seq.duration_s == 22.0
    for t in seq.starts[1:]:
        before, after = seq.sample_many(np.array([t - 1e-9, t + 1e-9])).value
        np.testing.assert_allclose(before, after, atol=1e-6)
    check_derivatives(seq, np.linspace(0.01, 21.99, 400))
    out = seq.sample(-5.0)
    assert out.xi == pytest.approx(a) and out.xi_rate == (0.0, 0.0, 0.0, 0.0)
    end = seq.sample(100.0)
    assert end.xi == pytest.approx(end_of(orbit)) and end.xi_rate == (0.0, 0.0, 0.0, 0.0)


def test_time_warp_chain_rule() -> None:
    from scipy.interpolate import PchipInterpolator

    base = Segment(
        "rotate", Orbit((0.0, 0.0, 0.0, 1.0), (0.5, 0.0), 0.7, 0.02, 10.0), RampClock(10.0, 1.0)
    )
    t = np.linspace(0.0, 30.0, 31)
    rate = 0.3 + 0.5 * np.sin(t / 4) ** 2
    sigma = PchipInterpolator(t, rate).antiderivative()
    warp = TimeWarp("w", base, sigma, 30.0)
    check_derivatives(warp, np.linspace(0.01, 29.99, 500))
    s = warp.sample(10.0)
    direct = base.sample_many(np.array([float(sigma(10.0))]))
    assert s.xi == pytest.approx(tuple(direct.value[0]))


def test_sample_array_falls_back_to_sample() -> None:
    from leader.reference import Rotation

    jet = sample_array(Rotation("r", (0.0, 0.0), 0.5), [0.0, 2.0])
    assert isinstance(jet, Jet)
    assert jet.value[1, 2] == pytest.approx(1.0)
    assert jet.d1[1, 2] == pytest.approx(0.5)
