"""The pose filter against a simulated unicycle: accuracy, gaps, outliers, recovery, wrap."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.estimator import (
    Estimate,
    FilterConfig,
    PoseFilter,
    _correct,
    _innovation,
    _predict,
    check_config,
)
from swarm.geometry import unicycle_step, wrap_angle

TICK_HZ = 50.0
POSE_HZ = 120.0
NOISE_M = 0.002
NOISE_RAD = 0.005

Commands = Callable[[float], tuple[float, float]]


def circle(t: float) -> tuple[float, float]:
    """0.1 m/s on a 0.5 m radius circle."""
    return 0.1, 0.2


@dataclass
class Run:
    """What a simulated run produced, sampled at the control ticks."""

    times: list[float]
    truth: list[tuple[float, float, float]]
    estimates: list[Estimate]
    raw_errors: list[float]


def events(duration: float) -> Iterator[tuple[float, str]]:
    """Control ticks and mocap frames in time order (the two clocks are not aligned)."""
    ticks = [(k / TICK_HZ, "tick") for k in range(int(duration * TICK_HZ) + 1)]
    frames = [(k / POSE_HZ, "pose") for k in range(int(duration * POSE_HZ))]
    yield from sorted(ticks + frames)


def simulate(
    f: PoseFilter,
    commands: Commands,
    duration: float,
    start: tuple[float, float, float] = (0.5, 0.0, math.pi / 2),
    drop: Callable[[float], bool] = lambda t: False,
    corrupt: Callable[[float, tuple[float, float, float]], tuple[float, float, float]]
    | None = None,
    seed: int = 0,
    noise_m: float = NOISE_M,
    noise_rad: float = NOISE_RAD,
) -> Run:
    """Exact unicycle truth driven by the commands sent at each tick, noisy poses fed in."""
    rng = np.random.default_rng(seed)
    x, y, th = start
    t_prev = 0.0
    cmd = (0.0, 0.0)
    run = Run([], [], [], [])
    for t, kind in events(duration):
        x, y, th = unicycle_step(x, y, th, *cmd, t - t_prev)
        t_prev = t
        if kind == "pose":
            if drop(t):
                continue
            z = (
                x + rng.normal(0, noise_m),
                y + rng.normal(0, noise_m),
                wrap_angle(th + rng.normal(0, noise_rad)),
            )
            run.raw_errors.append(math.hypot(z[0] - x, z[1] - y))
            if corrupt is not None:
                z = corrupt(t, z)
            f.update(*z, t)
        else:
            run.times.append(t)
            run.truth.append((x, y, th))
            run.estimates.append(f.estimate(t))
            cmd = commands(t)
            f.command(*cmd, t)
    return run


def errors(run: Run, since: float = 0.0) -> np.ndarray:
    return np.array(
        [
            math.hypot(e.x - tx, e.y - ty)
            for t, (tx, ty, _), e in zip(run.times, run.truth, run.estimates, strict=True)
            if t >= since
        ]
    )


def test_estimate_beats_the_raw_noise() -> None:
    def wavy(t: float) -> tuple[float, float]:
        return 0.1 + 0.05 * math.sin(0.7 * t), 0.2 + 0.5 * math.sin(0.3 * t)

    f = PoseFilter()
    run = simulate(f, wavy, 20.0)
    est = errors(run, since=1.0)
    raw_rms = math.sqrt(float(np.mean(np.square(run.raw_errors))))
    est_rms = math.sqrt(float(np.mean(est**2)))
    assert est_rms < 0.7 * raw_rms, (est_rms, raw_rms)
    assert all(e.status == "tracking" for e in run.estimates[1:])
    assert f.stats.rejected_gate + f.stats.rejected_jump == 0
    headings = [
        abs(wrap_angle(e.theta - th))
        for e, (_, _, th) in zip(run.estimates, run.truth, strict=True)
    ]
    assert float(np.mean(headings[50:])) < NOISE_RAD


@pytest.mark.parametrize("factor", [2.5, 5.0])
def test_more_noise_than_configured_is_learnt_not_rejected(factor: float) -> None:
    def wavy(t: float) -> tuple[float, float]:
        return 0.1 + 0.05 * math.sin(0.7 * t), 0.2 + 0.5 * math.sin(0.3 * t)

    f = PoseFilter()  # configured for 2 mm / 5 mrad
    run = simulate(f, wavy, 20.0, noise_m=factor * NOISE_M, noise_rad=factor * NOISE_RAD)
    s = f.stats
    assert s.rejected_gate + s.rejected_jump < 0.03 * s.accepted
    assert s.resets == 0
    assert run.estimates[-1].noise_scale > 0.4 * factor
    est = errors(run, since=2.0)
    raw_rms = math.sqrt(float(np.mean(np.square(run.raw_errors))))
    assert math.sqrt(float(np.mean(est**2))) < 0.7 * raw_rms


def test_noise_scale_stays_near_one_when_the_configuration_is_right() -> None:
    f = PoseFilter()
    run = simulate(f, circle, 20.0)
    assert max(e.noise_scale for e in run.estimates) < 1.3


def test_prediction_through_a_one_second_gap_stays_on_the_circle() -> None:
    gap = (5.0, 6.0)
    f = PoseFilter()
    run = simulate(f, circle, 6.5, drop=lambda t: gap[0] <= t < gap[1])
    inside = [i for i, t in enumerate(run.times) if gap[0] <= t < gap[1]]
    err = errors(run)
    assert float(err[inside].max()) < 0.05
    # The prediction follows the arc: a straight-line guess would be off by ~1 cm here.
    assert float(err[inside].max()) < 0.005
    statuses = [run.estimates[i].status for i in inside]
    assert statuses[0] == "tracking" and "predicting" in statuses and statuses[-1] == "lost"
    stds = [run.estimates[i].std_xy for i in inside]
    assert stds[-1] > stds[0]  # confidence decays through the gap


def test_status_tracking_predicting_lost_and_back() -> None:
    f = PoseFilter(FilterConfig(gap_limit_s=0.5, tracking_age_s=0.1))
    gap = (2.0, 3.0)
    run = simulate(f, circle, 4.0, drop=lambda t: gap[0] <= t < gap[1])
    by_time = dict(zip(run.times, run.estimates, strict=True))

    def at(t: float) -> Estimate:
        return by_time[min(by_time, key=lambda s: abs(s - t))]

    assert at(1.9).status == "tracking"
    assert at(2.3).status == "predicting"
    assert at(2.8).status == "lost"
    assert not at(2.8).usable
    assert at(2.8).age_s > 0.5
    assert at(3.1).status == "tracking"
    assert f.stats.reinits == 1
    assert math.hypot(at(3.1).x - 0, 1) > 0  # a finite pose again
    assert errors(run, since=3.05).max() < 0.01


def test_no_pose_yet_is_lost() -> None:
    f = PoseFilter()
    f.command(0.1, 0.0, 0.0)
    e = f.estimate(1.0)
    assert e.status == "lost"
    assert math.isnan(e.x)
    assert e.age_s == math.inf
    r = f.update(1.0, 2.0, 0.5, 1.0)
    assert r.accepted and r.reason == "init"
    e = f.estimate(1.0)
    assert (e.x, e.y, e.theta, e.status) == (1.0, 2.0, 0.5, "tracking")
    # The command given before the first pose is in effect from it.
    assert f.estimate(1.5).x == pytest.approx(1.0 + 0.1 * 0.5 * math.cos(0.5), abs=1e-9)


def test_a_half_metre_jump_is_rejected_and_ignored() -> None:
    jumps = {round(k * 0.5, 3) for k in range(4, 12)}  # a bad frame every 0.5 s

    def corrupt(t: float, z: tuple[float, float, float]) -> tuple[float, float, float]:
        if any(abs(t - j) < 0.5 / POSE_HZ for j in jumps):
            return z[0] + 0.5, z[1], z[2]
        return z

    f = PoseFilter()
    run = simulate(f, circle, 7.0, corrupt=corrupt)
    assert f.stats.rejected_jump == len(jumps)
    assert f.stats.resets == 0
    assert errors(run, since=0.5).max() < 0.01


def test_a_small_statistical_outlier_is_gated() -> None:
    f = PoseFilter()
    simulate(f, circle, 2.0)
    e = f.estimate(2.0)
    # 2.5 cm off: within what the robot could physically do, but 10 sigma of the noise.
    r = f.update(e.x + 0.025, e.y, e.theta, 2.001)
    assert not r.accepted
    assert r.reason == "gate"
    assert r.mahalanobis2 > 16.27
    assert f.stats.rejected_gate == 1


def test_a_relocated_robot_is_accepted_after_consistent_rejections() -> None:
    n = 10
    f = PoseFilter(FilterConfig(reset_after_rejections=n))

    def carried(t: float, z: tuple[float, float, float]) -> tuple[float, float, float]:
        return (z[0] + 1.0, z[1] - 0.5, z[2]) if t >= 3.0 else z

    run = simulate(f, circle, 4.0, corrupt=carried)
    assert f.stats.resets == 1
    assert f.stats.rejected_jump == n - 1  # the n-th agreeing rejection resets instead
    last = run.estimates[-1]
    tx, ty, _ = run.truth[-1]
    assert math.hypot(last.x - (tx + 1.0), last.y - (ty - 0.5)) < 0.01
    assert last.status == "tracking"


def test_scattered_outliers_never_reset_the_filter() -> None:
    rng = np.random.default_rng(3)
    f = PoseFilter(FilterConfig(reset_after_rejections=3))
    simulate(f, lambda t: (0.0, 0.0), 1.0, start=(0.0, 0.0, 0.0))
    for k in range(50):
        gx, gy = rng.uniform(-3.0, 3.0, size=2)
        r = f.update(float(gx), float(gy), 0.0, 1.0 + 0.01 * (k + 1))
        assert not r.accepted
    assert f.stats.resets == 0
    e = f.estimate(1.5)
    assert math.hypot(e.x, e.y) < 0.005


def test_yaw_flip_is_a_jump() -> None:
    f = PoseFilter()
    simulate(f, lambda t: (0.0, 0.0), 1.0, start=(0.0, 0.0, 0.3))
    r = f.update(0.0, 0.0, 0.3 + math.pi, 1.005)
    assert (r.accepted, r.reason) == (False, "jump")


def test_angle_wrap_across_pi() -> None:
    f = PoseFilter()
    # Turning in place at 1 rad/s through +-pi several times.
    run = simulate(f, lambda t: (0.0, 1.0), 12.0, start=(0.0, 0.0, 2.5))
    assert f.stats.rejected_gate + f.stats.rejected_jump == 0
    wrapped = [
        abs(wrap_angle(e.theta - th))
        for e, (_, _, th) in zip(run.estimates, run.truth, strict=True)
    ]
    assert max(wrapped) < 4 * NOISE_RAD
    assert float(np.mean(wrapped)) < NOISE_RAD
    assert all(-math.pi < e.theta <= math.pi for e in run.estimates)
    crossings = sum(
        1
        for a, b in zip(run.estimates, run.estimates[1:], strict=False)
        if a.theta > 2.5 and b.theta < -2.5
    )
    assert crossings >= 1


def test_late_measurements_applied_at_their_time_beat_receipt_time() -> None:
    latency = 0.05

    def straight(t: float) -> tuple[float, float]:
        return 0.2, 0.0

    def run_with(stamped: bool) -> float:
        f = PoseFilter()
        rng = np.random.default_rng(1)
        x = 0.0
        cmd = (0.0, 0.0)
        pending: list[tuple[float, float]] = []  # (taken at, measured x)
        worst = 0.0
        t_prev = 0.0
        for t, kind in events(4.0):
            x += cmd[0] * (t - t_prev)
            t_prev = t
            if kind == "pose":
                pending.append((t, x + rng.normal(0, NOISE_M)))
                while pending and pending[0][0] <= t - latency:
                    taken, zx = pending.pop(0)
                    f.update(zx, 0.0, 0.0, taken if stamped else t)
            else:
                if t > 1.0:
                    worst = max(worst, abs(f.estimate(t).x - x))
                cmd = straight(t)
                f.command(*cmd, t)
        return worst

    with_stamps, at_receipt = run_with(True), run_with(False)
    assert with_stamps < 0.005
    assert with_stamps < 0.5 * at_receipt


def test_out_of_order_and_invalid_measurements_are_dropped() -> None:
    f = PoseFilter()
    assert f.update(0.0, 0.0, 0.0, 1.0).accepted
    assert f.update(0.0, 0.0, 0.0, 1.1).accepted
    r = f.update(0.0, 0.0, 0.0, 1.05)
    assert (r.accepted, r.reason) == (False, "stale")
    r = f.update(math.nan, 0.0, 0.0, 1.2)
    assert (r.accepted, r.reason) == (False, "invalid")
    assert f.stats.stale == 1 and f.stats.invalid == 1


def test_older_than_history_is_applied_at_the_anchor() -> None:
    f = PoseFilter(FilterConfig(history_s=0.1))
    f.update(0.0, 0.0, 0.0, 0.0)
    for k in range(1, 30):
        f.command(0.0, 0.0, 0.02 * k)  # folds the anchor forward to ~0.48 s
    r = f.update(0.001, 0.0, 0.0, 0.2)
    assert (r.accepted, r.reason) == (True, "late")
    assert f.stats.late == 1


def test_bad_config_is_refused() -> None:
    assert check_config(FilterConfig()) == []
    with pytest.raises(ValueError, match="gap_limit_s"):
        PoseFilter(FilterConfig(gap_limit_s=0.0))
    with pytest.raises(ValueError, match="tracking_age_s"):
        PoseFilter(FilterConfig(tracking_age_s=1.0, gap_limit_s=0.5))
    with pytest.raises(ValueError, match="finite"):
        PoseFilter().command(math.inf, 0.0, 0.0)


@settings(max_examples=60, deadline=None)
@given(
    yaw=st.floats(-10.0, 10.0),
    w=st.floats(-2.5, 2.5),
    v=st.floats(-0.2, 0.2),
)
def test_heading_stays_wrapped_and_close(yaw: float, v: float, w: float) -> None:
    f = PoseFilter()
    run = simulate(f, lambda t: (v, w), 1.0, start=(0.0, 0.0, wrap_angle(yaw)))
    for e, (_, _, th) in zip(run.estimates, run.truth, strict=True):
        assert -math.pi < e.theta <= math.pi
        assert abs(wrap_angle(e.theta - th)) < 0.03
    assert f.stats.rejected_gate + f.stats.rejected_jump == 0


# ---- the hand-written 3x3 arithmetic against numpy's ----

finite = st.floats(-1.0, 1.0, allow_nan=False)


def covariance(entries: list[float], floor: float) -> np.ndarray:
    a = np.array(entries).reshape(3, 3)
    return a @ a.T * 1e-3 + np.eye(3) * floor


def upper(m: np.ndarray) -> tuple[float, ...]:
    return tuple(float(v) for v in m[np.triu_indices(3)])


@settings(max_examples=200, deadline=None)
@given(
    st.lists(finite, min_size=9, max_size=9),
    st.lists(st.floats(1e-8, 1e-2), min_size=3, max_size=3),
    st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3),
    st.lists(finite, min_size=3, max_size=3),
)
def test_the_correction_is_numpys_kalman_update_in_joseph_form(
    entries: list[float], r: list[float], nu: list[float], x: list[float]
) -> None:
    p = covariance(entries, 1e-9)
    big_r = np.diag(r)
    s_inv = np.linalg.inv(p + big_r)
    gain = p @ s_inv
    i_k = np.eye(3) - gain
    want_p = i_k @ p @ i_k.T + gain @ big_r @ gain.T
    want_x = np.array(x) + gain @ np.array(nu)

    d2, s_inv_ours = _innovation(upper(p), (r[0], r[1], r[2]), (nu[0], nu[1], nu[2]))
    post, cov = _correct((x[0], x[1], x[2]), upper(p), (nu[0], nu[1], nu[2]), s_inv_ours, tuple(r))

    # The closed-form inverse (cofactors over the determinant) loses digits as cond(S)^2,
    # LAPACK's as cond(S): found by hypothesis at cond 2.7e5 (r 1e-8 on a rank-one P), off
    # by 2e-7 where numpy was off by 1e-11. The filter's S keeps R >= the mocap noise.
    cond = float(np.linalg.cond(p + big_r))
    rel = max(1e-7, cond * cond * np.finfo(float).eps)
    assert d2 == pytest.approx(float(np.array(nu) @ s_inv @ np.array(nu)), rel=rel, abs=1e-12)
    np.testing.assert_allclose(post[:2], want_x[:2], rtol=1e-9, atol=1e-12)
    assert wrap_angle(post[2] - float(want_x[2])) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(cov, upper(want_p), rtol=1e-6, atol=1e-15)
    assert np.all(
        np.linalg.eigvalsh(
            np.array([[cov[0], cov[1], cov[2]], [cov[1], cov[3], cov[4]], [cov[2], cov[4], cov[5]]])
        )
        > 0
    )


@settings(max_examples=200, deadline=None)
@given(
    st.lists(finite, min_size=9, max_size=9),
    st.floats(-math.pi, math.pi),
    st.floats(-0.3, 0.3),
    st.floats(-3.0, 3.0),
    st.floats(0.0, 0.5),
)
def test_the_prediction_is_the_linearised_arc_of_numpys_matrices(
    entries: list[float], heading: float, v: float, w: float, dt: float
) -> None:
    c = FilterConfig()
    p = covariance(entries, 0.0)
    (x1, y1, th1), cov = _predict((0.2, -0.1, heading), upper(p), v, w, dt, c)
    want_x, want_y, want_th = unicycle_step(0.2, -0.1, heading, v, w, dt)
    assert (x1, y1) == pytest.approx((want_x, want_y))
    assert wrap_angle(th1 - want_th) == pytest.approx(0.0, abs=1e-12)  # -pi and pi alike
    if dt == 0.0:
        assert cov == upper(p)
        return
    f = np.array([[1.0, 0.0, -(y1 + 0.1)], [0.0, 1.0, x1 - 0.2], [0.0, 0.0, 1.0]])
    mid = heading + 0.5 * w * dt
    g = np.array([[math.cos(mid), 0.0], [math.sin(mid), 0.0], [0.0, 1.0]])
    sv = c.speed_noise_mps + c.speed_noise_ratio * abs(v)
    sw = c.turn_noise_radps + c.turn_noise_ratio * abs(w)
    want = f @ p @ f.T + g @ np.diag([sv * sv, sw * sw]) @ g.T * dt
    np.testing.assert_allclose(cov, upper(want), rtol=1e-9, atol=1e-15)
