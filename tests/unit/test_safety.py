"""The CBF safety filter, one call at a time: limits, pass-through, barrier condition, solvers."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog, minimize

from agent.safety import (
    RETREAT_NOISE_MPS,
    MotionTracker,
    Other,
    SafetyParams,
    check_params,
    least_slack,
    project,
    safe_command,
    wheel_halfplanes,
)
from swarm.config import default_config, parse_config
from swarm.geometry import BURGER, saturate_wheels

# The filter a running agent gets from a default swarm file.
P = SafetyParams.from_config(parse_config(default_config(2)))
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
TOL = 1e-7

coord = st.floats(-1.0, 1.0)
angle = st.floats(-math.pi, math.pi)
speed = st.floats(-0.5, 0.5)
turn = st.floats(-5.0, 5.0)
velocity = st.one_of(st.none(), st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2)))
others_st = st.lists(
    st.builds(
        Other,
        name=st.text("abcdefgh", min_size=1, max_size=3),
        x=coord,
        y=coord,
        yaw=angle,
        velocity=velocity,
        cooperative=st.booleans(),
    ),
    max_size=8,
)

# Others around a robot at the origin, mostly near enough for their barriers to bind.
crowd_st = st.lists(
    st.builds(
        lambda k, r, a, yaw, coop: Other(
            f"r{k}", r * math.cos(a), r * math.sin(a), yaw, None, coop
        ),
        k=st.integers(0, 99),
        r=st.floats(0.34, 0.8),
        a=angle,
        yaw=angle,
        coop=st.booleans(),
    ),
    min_size=1,
    max_size=8,
)


def within_wheel_limits(v: float, w: float) -> bool:
    left, right = BURGER.wheel_speeds(v, w)
    lim = BURGER.max_wheel_speed_mps + 1e-9
    return (
        abs(left) <= lim
        and abs(right) <= lim
        and abs(v) <= BURGER.max_linear_mps + 1e-9
        and abs(w) <= BURGER.max_angular_radps + 1e-9
    )


def point(x: float, y: float, yaw: float, ahead: float) -> np.ndarray:
    return np.array([x + ahead * math.cos(yaw), y + ahead * math.sin(yaw)])


def barrier_slack(
    pose: tuple[float, float, float], vw: tuple[float, float], o: Other, p: SafetyParams
) -> float:
    """This robot's share of dh/dt minus its bound, from the definitions (>= 0: it holds)."""
    x, y, th = pose
    ahead = p.look_ahead_m
    d = point(x, y, th, ahead) - point(o.x, o.y, o.yaw, ahead)
    h = float(d @ d) - p.barrier_distance_m**2
    v, w = vw
    u = np.array(
        [v * math.cos(th) - ahead * w * math.sin(th), v * math.sin(th) + ahead * w * math.cos(th)]
    )
    if o.cooperative:
        bound = -0.5 * p.gamma * h
        if o.velocity is not None:
            # Loosened by no more than the other's whole measured retreat (the filter takes
            # less: the noise's part and beyond the top speed are not credited).
            bound += 2.0 * min(0.0, float(d @ np.array(o.velocity)))
    else:
        vel = np.zeros(2) if o.velocity is None else np.array(o.velocity)
        bound = -p.gamma * h + 2.0 * float(d @ vel)
    return 2.0 * float(d @ u) - bound


@SETTINGS
@given(x=coord, y=coord, th=angle, v=speed, w=turn, others=others_st)
def test_output_never_exceeds_the_wheel_limits(
    x: float, y: float, th: float, v: float, w: float, others: list[Other]
) -> None:
    r = safe_command((x, y, th), (v, w), others, P)
    assert within_wheel_limits(r.v, r.w)
    assert math.isfinite(r.v) and math.isfinite(r.w)


@SETTINGS
@given(th=angle, v=speed, w=turn, far=st.lists(st.tuples(angle, angle), max_size=8))
def test_nobody_near_returns_the_nominal(
    th: float, v: float, w: float, far: list[tuple[float, float]]
) -> None:
    others = [
        Other(f"r{k}", 1.5 * math.cos(a), 1.5 * math.sin(a), yaw) for k, (a, yaw) in enumerate(far)
    ]
    r = safe_command((0.0, 0.0, th), (v, w), others, P)
    assert (r.v, r.w) == saturate_wheels(v, w, BURGER)
    assert not r.modified and not r.active and not r.escaping and not r.relaxed


@SETTINGS
@given(th=angle, v=st.floats(-0.2, 0.2), w=st.floats(-2.0, 2.0), a=angle, yaw=angle)
def test_a_distant_robot_in_range_leaves_a_feasible_nominal_alone(
    th: float, v: float, w: float, a: float, yaw: float
) -> None:
    # At 0.9 m and standing still, the barrier allows more than any wheel-feasible speed.
    o = Other("r", 0.9 * math.cos(a), 0.9 * math.sin(a), yaw)
    vs, ws = saturate_wheels(v, w, BURGER)
    r = safe_command((0.0, 0.0, th), (v, w), [o], P)
    assert (r.v, r.w) == pytest.approx((vs, ws), abs=1e-12)
    assert r.min_distance_m == pytest.approx(0.9)


@SETTINGS
@given(x=coord, y=coord, th=angle, v=speed, w=turn, others=others_st)
def test_the_result_satisfies_every_barrier(
    x: float, y: float, th: float, v: float, w: float, others: list[Other]
) -> None:
    r = safe_command((x, y, th), (v, w), others, P)
    assume(not r.relaxed)
    for o in others:
        if math.hypot(o.x - x, o.y - y) <= P.sensing_range_m:
            assert barrier_slack((x, y, th), (r.v, r.w), o, P) >= -1e-6


@SETTINGS
@given(x=coord, y=coord, th=angle, v=speed, w=turn, others=others_st)
def test_never_relaxed_while_outside_the_barriers_and_others_hold_still(
    x: float, y: float, th: float, v: float, w: float, others: list[Other]
) -> None:
    still = [Other(o.name, o.x, o.y, o.yaw, None, o.cooperative) for o in others]
    d = P.barrier_distance_m
    for o in still:
        gap = point(x, y, th, P.look_ahead_m) - point(o.x, o.y, o.yaw, P.look_ahead_m)
        assume(float(np.hypot(*gap)) > d)
    r = safe_command((x, y, th), (v, w), still, P)
    assert not r.relaxed


@SETTINGS
@given(th=angle, v=speed, w=turn, others=crowd_st)
def test_filtering_the_filters_own_command_again_gives_it_back(
    th: float, v: float, w: float, others: list[Other]
) -> None:
    # What lets the agent skip its second filtering when the acceleration limit leaves the
    # command as it is (agent.runtime, SAME_COMMAND).
    first = safe_command((0.0, 0.0, th), (v, w), others, P)
    assume(not first.relaxed)
    again = safe_command((0.0, 0.0, th), (first.v, first.w), others, P)
    assert (again.v, again.w) == pytest.approx((first.v, first.w), abs=1e-9)
    assert not again.escaping and set(again.active) == set(first.active)


@SETTINGS
@given(th=angle, v=speed, w=turn, others=crowd_st)
def test_the_result_is_the_closest_admissible_command(
    th: float, v: float, w: float, others: list[Other]
) -> None:
    """Against scipy's SLSQP on the same problem (scipy is fine in tests, not in the agent)."""
    x = y = 0.0
    r = safe_command((x, y, th), (v, w), others, P)
    assume(not r.relaxed and not r.escaping)
    ahead = P.look_ahead_m
    vs, ws = saturate_wheels(v, w, BURGER)
    z_nom = np.array([vs, ahead * ws])
    near = [o for o in others if math.hypot(o.x - x, o.y - y) <= P.sensing_range_m]

    def cons(z: np.ndarray) -> np.ndarray:
        vw = (float(z[0]), float(z[1]) / ahead)
        left, right = BURGER.wheel_speeds(*vw)
        lim = BURGER.max_wheel_speed_mps
        hard = [lim - left, lim + left, lim - right, lim + right]
        hard += [BURGER.max_angular_radps - abs(vw[1]), BURGER.max_linear_mps - abs(vw[0])]
        return np.array(hard + [barrier_slack((x, y, th), vw, o, P) for o in near])

    ours = np.array([r.v, ahead * r.w])
    ref = minimize(
        lambda z: float(np.sum((z - z_nom) ** 2)),
        ours,
        constraints=[{"type": "ineq", "fun": cons}],
        method="SLSQP",
        options={"ftol": 1e-12, "maxiter": 200},
    )
    if ref.success and bool(np.all(cons(ref.x) >= -1e-7)):
        assert np.sum((ours - z_nom) ** 2) <= np.sum((ref.x - z_nom) ** 2) + 1e-8


halfplane = st.tuples(angle, st.floats(-0.3, 0.3))


@SETTINGS
@given(
    z0=st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
    inside=st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2)),
    planes=st.lists(halfplane, min_size=1, max_size=12),
)
def test_projection_matches_a_generic_qp(
    z0: tuple[float, float], inside: tuple[float, float], planes: list[tuple[float, float]]
) -> None:
    a = np.array([[math.cos(t), math.sin(t)] for t, _ in planes])
    # Offsets chosen so that `inside` is feasible: the problem always has a solution.
    b = np.array([float(a[k] @ inside) - abs(off) for k, (_, off) in enumerate(planes)])
    found = project(z0, [(float(r[0]), float(r[1]), float(c)) for r, c in zip(a, b, strict=True)])
    assert found is not None
    z = np.array(found)
    assert bool(np.all(a @ z - b >= -1e-8))
    ref = minimize(
        lambda q: float(np.sum((q - z0) ** 2)),
        np.array(inside),
        constraints=[{"type": "ineq", "fun": lambda q: a @ q - b}],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 300},
    )
    assume(ref.success)
    assert np.sum((z - z0) ** 2) <= np.sum((ref.x - z0) ** 2) + 1e-8


def test_projection_reports_infeasible() -> None:
    rows = [(1.0, 0.0, 0.5), (-1.0, 0.0, 0.5)]  # z0 >= 0.5 and z0 <= -0.5
    assert project((0.0, 0.0), rows) is None


@SETTINGS
@given(planes=st.lists(halfplane, min_size=1, max_size=8))
def test_least_slack_matches_linprog(planes: list[tuple[float, float]]) -> None:
    a_h, b_h = wheel_halfplanes(BURGER, P.look_ahead_m)
    a_s = np.array([[math.cos(t), math.sin(t)] for t, _ in planes])
    b_s = np.array([off for _, off in planes])
    s, z = least_slack(a_h, b_h, a_s, b_s)
    # linprog: minimise s subject to -(A z + s) <= -b (soft), -A z <= -b (hard).
    a_ub = np.vstack(
        [np.column_stack([-a_h, np.zeros(len(b_h))]), np.column_stack([-a_s, -np.ones(len(b_s))])]
    )
    b_ub = np.concatenate([-b_h, -b_s])
    ref = linprog([0, 0, 1], A_ub=a_ub, b_ub=b_ub, bounds=[(None, None)] * 3)
    assert ref.success
    assert s == pytest.approx(ref.fun, abs=1e-7)
    assert bool(np.all(a_h @ z - b_h >= -1e-7))
    assert bool(np.all(a_s @ z + s - b_s >= -1e-7))


def test_too_close_and_boxed_in_relaxes_but_keeps_the_wheel_limits() -> None:
    # Four stopped robots 0.2 m away all round, closing at 0.2 m/s: nothing satisfies every
    # barrier, so they are relaxed; the command still respects the wheels.
    others = [
        Other(
            f"r{k}",
            0.2 * math.cos(k * math.pi / 2),
            0.2 * math.sin(k * math.pi / 2),
            k * math.pi / 2 + math.pi,
            velocity=(-0.2 * math.cos(k * math.pi / 2), -0.2 * math.sin(k * math.pi / 2)),
            cooperative=False,
        )
        for k in range(4)
    ]
    r = safe_command((0.0, 0.0, 0.0), (0.2, 0.0), others, P)
    assert r.relaxed
    assert within_wheel_limits(r.v, r.w)
    assert r.min_distance_m == pytest.approx(0.2)


def test_too_close_to_one_robot_backs_away() -> None:
    # A stopped robot ahead, facing away, its point 3 cm inside D (h < 0) though the centres
    # are farther apart than min_distance_m: the filter must open the gap even though the
    # nominal drives on.
    ahead = P.barrier_distance_m - 0.03
    assert ahead > P.min_distance_m
    o = Other("r", ahead, 0.0, 0.0, cooperative=False)
    r = safe_command((0.0, 0.0, 0.0), (0.2, 0.0), [o], P)
    assert not r.relaxed
    assert r.v < 0
    assert r.active == ("r",)
    assert barrier_slack((0.0, 0.0, 0.0), (r.v, r.w), o, P) >= -1e-9


def test_a_fast_non_cooperative_robot_is_avoided_by_this_one() -> None:
    # Coming straight at us at 0.2 m/s from 0.45 m: a cooperative partner avoids too, a
    # non-cooperative one leaves it all to us, so we must back away.
    coop = Other("r", 0.45, 0.0, math.pi, velocity=(-0.2, 0.0), cooperative=True)
    blind = Other("r", 0.45, 0.0, math.pi, velocity=(-0.2, 0.0), cooperative=False)
    a = safe_command((0.0, 0.0, 0.0), (0.0, 0.0), [coop], P)
    b = safe_command((0.0, 0.0, 0.0), (0.0, 0.0), [blind], P)
    assert a.v == 0.0 and not a.modified  # static pair, plain half: standing still is fine
    assert b.v < 0 and b.modified
    assert barrier_slack((0.0, 0.0, 0.0), (b.v, b.w), blind, P) >= -1e-9


def test_a_robot_may_follow_a_cooperative_one_that_drives_away() -> None:
    # Both heading +x, 0.4 m apart (points 0.4 m, D 0.28 m): the plain share lets the one
    # behind close in at about 0.1 m/s; the one ahead driving away at 0.17 m/s lets it keep
    # 0.17 m/s, which leaves their distance as it is.
    def behind(velocity: tuple[float, float] | None) -> float:
        o = Other("ahead", 0.4, 0.0, 0.0, velocity=velocity, cooperative=True)
        return safe_command((0.0, 0.0, 0.0), (0.17, 0.0), [o], P).v

    share_only = behind(None)
    assert 0.05 < share_only < 0.12
    assert behind((0.17, 0.0)) == pytest.approx(0.17)
    # Pose noise of a robot standing still buys nothing, and an approaching robot or one
    # crossing sideways does not tighten the share.
    for velocity in ((0.5 * RETREAT_NOISE_MPS, 0.0), (-0.1, 0.0), (0.0, 0.1)):
        assert behind(velocity) == pytest.approx(share_only)


def test_a_follower_keeps_its_distance_when_the_one_ahead_brakes() -> None:
    # Two cooperative robots in a line, both filtered at 50 Hz on what MotionTracker measures
    # from 2 mm-noisy poses: the one ahead drives at 0.17 m/s, then brakes at 1 m/s^2 to a
    # stop; the one behind, 0.36 m back, asks for 0.17 m/s all along. It keeps up while the
    # one ahead drives (the share alone would allow about 0.07 m/s), and their points never
    # come within the barrier's distance, braking included.
    rng = np.random.default_rng(3)
    dt, window = 0.02, parse_config(default_config(2)).safety.velocity_window_s
    tracker = {
        "ahead": MotionTracker(P.look_ahead_m, window),
        "behind": MotionTracker(P.look_ahead_m, window),
    }
    x = {"ahead": 0.36, "behind": 0.0}
    v = {"ahead": 0.17, "behind": 0.17}
    gaps, speeds_behind = [], []
    for k in range(400):
        t = k * dt
        for me, other in (("ahead", "behind"), ("behind", "ahead")):
            tracker[me].observe(
                other, x[other] + rng.normal(0, 0.002), rng.normal(0, 0.002), 0.0, t
            )
        want_ahead = 0.17 if t < 3.0 else max(0.0, v["ahead"] - 1.0 * dt)
        cmd = {}
        for me, other, want in (("ahead", "behind", want_ahead), ("behind", "ahead", 0.17)):
            o = Other(other, x[other], 0.0, 0.0, tracker[me].velocity(other, t), True)
            cmd[me] = safe_command((x[me], 0.0, 0.0), (want, 0.0), [o], P).v
        for me in x:
            v[me] = cmd[me]
            x[me] += v[me] * dt
        gaps.append(x["ahead"] - x["behind"])
        if 1.0 < t < 3.0:
            speeds_behind.append(v["behind"])
    assert min(speeds_behind) > 0.15
    assert v["ahead"] == 0.0 and v["behind"] == pytest.approx(0.0, abs=1e-3)
    assert min(gaps) >= P.barrier_distance_m


def test_head_on_deadlock_escapes_to_the_right() -> None:
    # Exactly head-on, at the barrier's edge: the plain projection would stop dead.
    p = P
    gap = p.barrier_distance_m + 2 * p.look_ahead_m + 1e-4  # centres, points just outside D
    o = Other("r", gap, 0.0, math.pi)
    r = safe_command((0.0, 0.0, 0.0), (0.2, 0.0), [o], p)
    assert r.escaping
    assert r.w < 0  # turns right (clockwise)
    assert within_wheel_limits(r.v, r.w)


def test_an_escape_kept_by_the_caller_turns_right_while_a_barrier_binds() -> None:
    # A partner ahead-left at the barrier's edge: the projection keeps most of the speed, so
    # no escape of its own; an escape the caller began a moment ago goes on, and stays safe.
    gap = P.barrier_distance_m + 2 * P.look_ahead_m + 1e-4
    o = Other("r", gap * math.cos(1.0), gap * math.sin(1.0), math.pi)
    plain = safe_command((0.0, 0.0, 0.0), (0.2, 0.0), [o], P)
    assert plain.active == ("r",) and not plain.escaping
    kept = safe_command((0.0, 0.0, 0.0), (0.2, 0.0), [o], P, keep_escaping=True)
    assert kept.escaping and kept.w < plain.w < 0  # further right
    assert barrier_slack((0.0, 0.0, 0.0), (kept.v, kept.w), o, P) >= -1e-9
    alone = safe_command((0.0, 0.0, 0.0), (0.2, 0.0), [], P, keep_escaping=True)
    assert not alone.escaping and alone.v == pytest.approx(0.2)  # nothing binds: no turn


def test_coincident_robots_push_apart_and_say_so() -> None:
    # Same centre (a bad pose, or a robot mistaken for another): no barrier can hold, the
    # command backs away at full speed and the result is flagged.
    r = safe_command((0.0, 0.0, 0.0), (0.2, 0.0), [Other("twin", 0.0, 0.0, 0.0)], P)
    assert r.relaxed
    assert r.v == pytest.approx(-BURGER.max_wheel_speed_mps)
    assert within_wheel_limits(r.v, r.w)
    # Points coincide but centres do not (facing each other 2 l apart): away from it.
    gap = 2 * P.look_ahead_m
    r = safe_command((0.0, 0.0, 0.0), (0.0, 0.0), [Other("b", gap, 0.0, math.pi)], P)
    assert r.relaxed and r.v < 0


def test_the_filters_do_not_pull_scipy_into_the_agent() -> None:
    code = (
        "import sys, agent.safety, agent.estimator; "
        "sys.exit(1 if any(m.split('.')[0] == 'scipy' for m in sys.modules) else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False, timeout=60).returncode == 0


def test_params_are_checked() -> None:
    assert check_params(P) == []
    assert any("sensing_range_m" in m for m in check_params(replace(P, sensing_range_m=0.25)))
    assert any("gamma" in m for m in check_params(replace(P, gamma=0.1)))
    assert any("deadlock_ratio" in m for m in check_params(replace(P, deadlock_ratio=1.5)))


def test_motion_tracker_differences_over_its_window() -> None:
    m = MotionTracker(look_ahead_m=P.look_ahead_m, window_s=0.1)
    assert m.velocity("a", 0.0) is None
    for k in range(30):
        t = k / 120.0
        m.observe("a", 0.2 * t, 0.0, 0.0, t)
    vel = m.velocity("a", 29 / 120.0)
    assert vel is not None
    assert vel == pytest.approx((0.2, 0.0), abs=1e-9)
    assert m.velocity("a", 1.0) is None  # too old
    m.forget("a")
    assert m.velocity("a", 29 / 120.0) is None
