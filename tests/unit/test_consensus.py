"""The consensus estimator (report eqs. 3.35, 3.36) in closed loop over a whole graph.

`simulate` runs every agent synchronously with `consensus_step` exactly as agent/runtime.py
calls it: each tick propagates the agent's estimate by its previous rate (and accel) over the
elapsed time, and reads its neighbours' last published (xi, rate, accel), one tick old
(age = dt). The informed agent hears the leader's xi_d, also one tick old.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from agent.consensus import (
    THETA,
    Neighbour,
    consensus_rate,
    consensus_step,
    difference,
    extrapolate,
    propagate,
    rate_now,
)
from swarm import graph
from swarm.config import ControlSection

SHIPPED = ControlSection()  # the swarm file's defaults
KAPPA = SHIPPED.kappa
DT = 1.0 / SHIPPED.rate_hz
WEIGHTS = (SHIPPED.leader_weight, SHIPPED.self_weight)
REPORT_WEIGHTS = (1.0, 1.0)  # eq. 3.35 as the report wrote it (plus the self term)
ZERO = np.zeros(4)


@dataclass
class Run:
    converged_at: float | None  # start of the first `hold_s` with every agent within tolerance
    final_error: float
    max_theta_excursion: float  # largest |wrap(theta_i - theta_ref)| seen, for short-way checks


State = tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]  # xi, rate, accel


def tick_all(
    state: State,
    nbrs: list[list[int]],
    leader: Neighbour,
    informed: int | None,
    weights: tuple[float, float],
    elapsed: float = DT,
    heard: bool = True,
) -> State:
    """Every agent's `consensus_step` at once, each hearing its neighbours' last tick."""
    xi, rate, accel = state
    results = [
        consensus_step(
            xi[i],
            rate[i],
            elapsed,
            [Neighbour(xi[j], rate[j], DT, accel[j]) for j in nbrs[i]] if heard else [],
            leader if i == informed else None,
            KAPPA,
            accel[i],
            weights[1],
        )
        for i in range(len(xi))
    ]
    return [r.xi for r in results], [r.xi_rate for r in results], [r.xi_accel for r in results]


def simulate(
    n: int,
    edges: list[tuple[int, int]],
    informed: int | None,
    xi0: list[np.ndarray],
    xi_d0: np.ndarray,
    rate_d: np.ndarray,
    horizon_s: float = 60.0,
    tol: float = 1e-3,
    theta_ref: float = 0.0,
    hold_s: float = 2.0,
    accel_d: np.ndarray = ZERO,
    weights: tuple[float, float] = WEIGHTS,
) -> Run:
    a = graph.adjacency(n, edges)
    nbrs = [graph.neighbours(a, i) for i in range(n)]
    xi = [np.array(x, dtype=np.float64) for x in xi0]
    rate = [np.zeros(4) for _ in range(n)]
    accel = [np.zeros(4) for _ in range(n)]
    excursion = 0.0
    err = math.inf
    inside_since: float | None = None
    for k in range(int(horizon_s / DT)):
        t = k * DT
        t_sent = t - DT
        leader = Neighbour(
            propagate(xi_d0, rate_d, t_sent, accel_d),
            rate_d + accel_d * t_sent,
            DT,
            accel_d,
            weights[0],
        )
        # The first tick hears no neighbour yet: nothing has been published.
        xi, rate, accel = tick_all(
            (xi, rate, accel), nbrs, leader, informed, weights, DT if k else 0.0, heard=k > 0
        )
        for x in xi:
            excursion = max(excursion, abs(math.remainder(float(x[THETA]) - theta_ref, math.tau)))
        if informed is None:  # leaderless: agreement among the agents
            err = max(float(np.abs(difference(x, xi[0])).max()) for x in xi)
        else:
            xi_d = propagate(xi_d0, rate_d, t, accel_d)
            err = max(float(np.abs(difference(x, xi_d)).max()) for x in xi)
        # An oscillating, diverging estimate crosses zero now and then: demand it stays.
        if err >= tol:
            inside_since = None
        elif inside_since is None:
            inside_since = t
        elif t - inside_since >= hold_s:
            return Run(inside_since, err, excursion)
        if not err < 1e3:  # diverged: stop early, the caller's assertion reports it
            break
    return Run(None, err, excursion)


@st.composite
def connected_graphs(draw: st.DrawFn, min_n: int, max_n: int) -> tuple[int, list[tuple[int, int]]]:
    n = draw(st.integers(min_n, max_n))
    order = draw(st.permutations(list(range(n))))
    # A random spanning tree (each node joins an earlier one) keeps it connected...
    edges = {tuple(sorted((order[i], order[draw(st.integers(0, i - 1))]))) for i in range(1, n)}
    # ...and random extra edges make every connected graph reachable.
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    extra = draw(st.lists(st.booleans(), min_size=len(pairs), max_size=len(pairs)))
    edges |= {p for p, keep in zip(pairs, extra, strict=True) if keep and draw(st.booleans())}
    return n, sorted((int(i), int(j)) for i, j in edges)


def thetas_near_pi_or_anywhere() -> st.SearchStrategy[float]:
    return st.one_of(
        st.floats(-math.pi, math.pi),
        st.floats(math.pi - 0.05, math.pi),
        st.floats(-math.pi, -math.pi + 0.05),
    )


def xi_values(centre: float = 0.0, spread: float = math.pi) -> st.SearchStrategy[np.ndarray]:
    """xi with theta within `spread` of `centre` (wrapped), scale in [0.5, 2]."""
    return st.builds(
        lambda x, y, u, s: np.array([x, y, math.remainder(centre + u, math.tau), s]),
        st.floats(-3, 3),
        st.floats(-3, 3),
        st.floats(-spread, spread),
        st.floats(0.5, 2.0),
    )


def leader_rates() -> st.SearchStrategy[np.ndarray]:
    ramp = st.builds(
        lambda vx, vy, w, s: np.array([vx, vy, w, s]),
        st.floats(-0.1, 0.1),
        st.floats(-0.1, 0.1),
        st.floats(-0.5, 0.5),
        st.floats(-0.01, 0.01),
    )
    return st.one_of(st.just(ZERO), ramp)


# (graph size, edges, informed index, initial xi per agent, xi_d at t = 0, xi_d rate)
Scenario = tuple[int, list[tuple[int, int]], int, list[np.ndarray], np.ndarray, np.ndarray]

# Headings start within a 2-radian arc around a centre that is often at the +-pi seam. A wider
# spread lets a cycle of the graph start "twisted" (test_twisted_triangle below).
ARC = 1.0


@st.composite
def scenarios(draw: st.DrawFn, min_n: int, max_n: int) -> Scenario:
    n, edges = draw(connected_graphs(min_n, max_n))
    informed = draw(st.integers(0, n - 1))
    centre = draw(thetas_near_pi_or_anywhere())
    xi0 = [draw(xi_values(centre, ARC)) for _ in range(n)]
    return n, edges, informed, xi0, draw(xi_values(centre, ARC)), draw(leader_rates())


def _path_example(static: bool) -> Scenario:
    n = 8
    rng = np.random.default_rng(0)
    xi0 = [np.array([*rng.uniform(-1, 1, 3), 1.0]) for _ in range(n)]
    rate = ZERO if static else np.array([0.05, 0.0, 0.2, 0.0])
    return n, [(i, i + 1) for i in range(n - 1)], 0, xi0, np.array([0.0, 0.0, 3.1, 1.0]), rate


def assert_converges(scenario: Scenario) -> None:
    n, edges, informed, xi0, xi_d0, rate_d = scenario
    run = simulate(n, edges, informed, xi0, xi_d0, rate_d)
    assert run.converged_at is not None, f"no convergence: final error {run.final_error:.3g}"


@settings(max_examples=40, deadline=None)
@given(scenarios(2, 5))
def test_converges_to_xi_d_on_random_connected_graphs_up_to_5(scenario: Scenario) -> None:
    assert_converges(scenario)


@settings(max_examples=25, deadline=None)
@given(scenarios(2, 8))
@example(_path_example(static=True))
@example(_path_example(static=False))
def test_converges_to_xi_d_on_random_connected_graphs_up_to_8(scenario: Scenario) -> None:
    assert_converges(scenario)


@pytest.mark.parametrize("informed", [0, 3, 5])
def test_ring_of_six_converges_on_a_ramp(informed: int) -> None:
    n = 6
    xi0 = [np.array([0.5 * i, -0.3 * i, math.pi - 0.1 * i, 1.0 + 0.1 * i]) for i in range(n)]
    run = simulate(
        n,
        [(i, (i + 1) % n) for i in range(n)],
        informed,
        xi0,
        np.array([1.0, 2.0, -3.0, 1.0]),
        np.array([0.05, -0.02, 0.21, 0.0]),
    )
    assert run.converged_at is not None


def test_ring_converges_on_an_accelerating_leader() -> None:
    # The accel feed-forward carries a quadratic xi_d(t) through the graph without lag.
    n = 4
    xi0 = [np.array([0.2 * i, 0.0, 0.1 * i, 1.0]) for i in range(n)]
    run = simulate(
        n,
        [(i, (i + 1) % n) for i in range(n)],
        0,
        xi0,
        np.array([0.0, 0.0, 0.0, 1.0]),
        ZERO,
        horizon_s=30.0,
        accel_d=np.array([0.01, -0.01, 0.02, 0.0]),
    )
    assert run.converged_at is not None


@pytest.mark.parametrize("weights", [WEIGHTS, REPORT_WEIGHTS])
def test_bipartite_graphs_converge_with_either_weighting(weights: tuple[float, float]) -> None:
    # Path and even ring are where a small self weight brings W's eigenvalues near -1.
    for edges in ([(i, i + 1) for i in range(7)], [(i, (i + 1) % 8) for i in range(8)]):
        xi0 = [np.array([0.3 * i, -0.2 * i, 0.1 * i, 1.0]) for i in range(8)]
        run = simulate(8, edges, 0, xi0, np.array([0.0, 0.0, 0.5, 1.0]), ZERO, weights=weights)
        assert run.converged_at is not None


def lag_through_a_stop(weights: tuple[float, float]) -> float:
    """Largest estimate error on a 4-ring while the leader stops, as the pace does it.

    The leader moves xi_d at 0.1 m/s and decelerates linearly to rest over 0.4 s (the
    leader's hold ramp); every agent starts on it. Positions only (x), one tick old messages.
    """
    n, speed, stop_at, ramp = 4, 0.1, 1.0, 0.4
    a = graph.adjacency(n, [(i, (i + 1) % n) for i in range(n)])
    nbrs = [graph.neighbours(a, i) for i in range(n)]

    def reference(t: float) -> tuple[float, float, float]:
        if t < stop_at:
            return speed * t, speed, 0.0
        s = min(t - stop_at, ramp)
        decel = speed / ramp
        x = speed * stop_at + speed * s - 0.5 * decel * s * s
        return x, speed - decel * s, (-decel if t - stop_at < ramp else 0.0)

    state: State = (
        [np.array([0.0, 0.0, 0.0, 1.0]) for _ in range(n)],
        [np.array([speed, 0.0, 0.0, 0.0]) for _ in range(n)],
        [ZERO.copy() for _ in range(n)],
    )
    worst = 0.0
    for k in range(1, int(3.0 / DT)):
        t = k * DT
        x_d, v_d, a_d = reference(t - DT)
        leader = Neighbour(
            np.array([x_d, 0, 0, 1.0]),
            np.array([v_d, 0, 0, 0]),
            DT,
            np.array([a_d, 0, 0, 0]),
            weights[0],
        )
        state = tick_all(state, nbrs, leader, 0, weights)
        xi = state[0]
        worst = max(worst, max(abs(float(x[0]) - reference(t)[0]) for x in xi))
    return worst


def test_the_default_weights_follow_a_stopping_leader_closely() -> None:
    # One Jacobi step of the rate average per tick makes the estimates trail a leader whose
    # rate changes; a heavier leader term and a lighter self term shorten the trail.
    ours, report = lag_through_a_stop(WEIGHTS), lag_through_a_stop(REPORT_WEIGHTS)
    assert ours < 0.4 * report
    assert ours < 0.004


# ---- angle wrapping ----


@settings(max_examples=20, deadline=None)
@given(st.floats(1e-6, 0.5), st.floats(-0.4, 0.4))
def test_informed_pair_across_pi_converges_the_short_way(eps: float, offset: float) -> None:
    # Both agents and the leader sit near +-pi: the way round through 0 is never taken.
    xi0 = [np.array([0.0, 0.0, math.pi - eps, 1.0]), np.array([0.0, 0.0, -math.pi + eps, 1.0])]
    xi_d = np.array([0.0, 0.0, math.remainder(math.pi + offset * eps, math.tau), 1.0])
    run = simulate(2, [(0, 1)], 0, xi0, xi_d, ZERO, theta_ref=math.pi)
    assert run.converged_at is not None
    assert run.max_theta_excursion < 2 * eps + 1e-9


@settings(max_examples=20, deadline=None)
@given(st.floats(1e-6, 0.5))
def test_leaderless_triangle_across_pi_agrees_the_short_way(eps: float) -> None:
    xi0 = [np.array([0.0, 0.0, th, 1.0]) for th in (math.pi - eps, -math.pi + eps, math.pi)]
    run = simulate(3, [(0, 1), (1, 2), (0, 2)], None, xi0, ZERO, ZERO, theta_ref=math.pi)
    assert run.converged_at is not None
    assert run.max_theta_excursion < 2 * eps + 1e-9


def test_leaderless_pair_across_pi_agrees_the_short_way() -> None:
    eps = 0.1
    xi0 = [np.array([0.1, 0.0, math.pi - eps, 1.0]), np.array([-0.1, 0.0, -math.pi + eps, 1.0])]
    run = simulate(2, [(0, 1)], None, xi0, ZERO, ZERO, theta_ref=math.pi)
    assert run.converged_at is not None
    assert run.max_theta_excursion < 2 * eps + 1e-9


@pytest.mark.xfail(
    reason="BUG (design): wrapped linear differences give stable 'twisted' equilibria on "
    "every cycle of the graph: a triangle whose headings start 120 deg apart stays there "
    "(each agent's wrapped differences sum to zero) and never reaches theta_d",
    strict=True,
)
def test_twisted_triangle_still_converges_to_xi_d() -> None:
    third = math.tau / 3
    xi0 = [np.array([0.0, 0.0, th, 1.0]) for th in (0.05, third, -third)]
    run = simulate(3, [(0, 1), (1, 2), (0, 2)], 0, xi0, np.array([0.0, 0.0, 0.0, 1.0]), ZERO)
    assert run.converged_at is not None, f"stuck {run.final_error:.3f} rad from theta_d"


def test_difference_wraps_only_theta() -> None:
    a = np.array([1.0, 2.0, math.pi - 0.1, 3.0])
    b = np.array([-1.0, 0.5, -math.pi + 0.1, 1.0])
    assert difference(a, b) == pytest.approx([2.0, 1.5, -0.2, 2.0])
    assert difference(b, a) == pytest.approx([-2.0, -1.5, 0.2, -2.0])


@settings(max_examples=200, deadline=None)
@given(xi_values(), xi_values())
def test_difference_theta_is_in_range(a: np.ndarray, b: np.ndarray) -> None:
    d = difference(a, b)
    assert -math.pi < d[THETA] <= math.pi
    assert [d[0], d[1], d[3]] == pytest.approx((a - b)[[0, 1, 3]])


def test_propagate_and_extrapolate_wrap_theta() -> None:
    xi = np.array([0.0, 0.0, math.pi - 0.05, 1.0])
    out = propagate(xi, np.array([1.0, 0.0, 1.0, 0.0]), 0.1)
    assert out == pytest.approx([0.1, 0.0, -math.pi + 0.05, 1.0])
    n = Neighbour(xi, np.array([0.0, 0.0, 1.0, 0.0]), 0.1)
    assert extrapolate(n)[THETA] == pytest.approx(-math.pi + 0.05)
    assert xi[THETA] == pytest.approx(math.pi - 0.05)  # inputs are not modified


def test_second_order_propagation_and_rate_now() -> None:
    xi = np.array([0.0, 0.0, 0.0, 1.0])
    rate = np.array([1.0, 0.0, 0.5, 0.0])
    accel = np.array([2.0, 0.0, 0.0, 0.0])
    assert propagate(xi, rate, 0.5, accel) == pytest.approx([0.75, 0.0, 0.25, 1.0])
    n = Neighbour(xi, rate, 0.5, accel)
    assert rate_now(n) == pytest.approx([2.0, 0.0, 0.5, 0.0])
    assert extrapolate(n) == pytest.approx([0.75, 0.0, 0.25, 1.0])
    assert rate_now(Neighbour(xi, rate, 0.5)) == pytest.approx(rate)


# ---- one step, by the equations ----


def test_uninformed_rate_is_eq_3_36() -> None:
    xi_i = np.array([0.0, 0.0, 0.0, 1.0])
    n1 = Neighbour(np.array([1.0, 0.0, 0.0, 1.0]), np.array([0.1, 0.0, 0.0, 0.0]), 0.0)
    n2 = Neighbour(np.array([0.0, 2.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.2, 0.0]), 0.0)
    rate, accel = consensus_rate(xi_i, [n1, n2], None, kappa=2.0)
    # mean over j of [xi_dot_j - kappa (xi_i - xi_j)]
    assert rate == pytest.approx([1.05, 2.0, 0.1, 0.0])
    assert accel == pytest.approx(ZERO)


def test_informed_rate_is_eq_3_35_with_the_leader_counted_once() -> None:
    xi_i = np.array([0.0, 0.0, 0.0, 1.0])
    nb = Neighbour(np.array([1.0, 0.0, 0.0, 1.0]), ZERO, 0.0)
    leader = Neighbour(
        np.array([0.0, 3.0, 0.0, 2.0]),
        np.array([0.0, 0.3, 0.0, 0.0]),
        0.0,
        xi_accel=np.array([0.0, 0.6, 0.0, 0.0]),
    )
    rate, accel = consensus_rate(xi_i, [nb], leader, kappa=1.0)
    # [ (0 - (xi_i - xi_j)) + (xi_dot_d - (xi_i - xi_d)) ] / (1 + 1)
    assert rate == pytest.approx([0.5, 1.65, 0.0, 0.5])
    assert accel == pytest.approx([0.0, 0.3, 0.0, 0.0])


def test_neighbours_are_extrapolated_over_their_age() -> None:
    xi_i = np.array([0.0, 0.0, 0.0, 1.0])
    fresh = Neighbour(np.array([0.2, 0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]), 0.0)
    old = Neighbour(np.array([0.0, 0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]), 0.2)
    assert consensus_rate(xi_i, [fresh], None, 1.5)[0] == pytest.approx(
        consensus_rate(xi_i, [old], None, 1.5)[0]
    )


def test_weights_scale_a_neighbours_influence() -> None:
    xi_i = np.zeros(4)
    a = Neighbour(np.array([1.0, 0, 0, 0]), ZERO, 0.0, weight=3.0)
    b = Neighbour(np.array([-1.0, 0, 0, 0]), ZERO, 0.0, weight=1.0)
    rate, _ = consensus_rate(xi_i, [a, b], None, 1.0)
    assert rate[0] == pytest.approx((3.0 * 1.0 - 1.0) / 4.0)


def test_an_agent_that_hears_nobody_holds_its_estimate() -> None:
    xi = np.array([1.0, 2.0, 3.0, 1.5])
    result = consensus_step(xi, ZERO, 0.02, [], None, KAPPA)
    assert result.xi == pytest.approx(xi)
    assert result.xi_rate == pytest.approx(ZERO)
    assert result.xi_accel == pytest.approx(ZERO)


def test_step_propagates_by_the_previous_rate_before_the_new_rate() -> None:
    xi = np.array([0.0, 0.0, 0.0, 1.0])
    previous = np.array([1.0, 0.0, 0.0, 0.0])
    leader = Neighbour(np.array([0.5, 0.0, 0.0, 1.0]), ZERO, 0.0)
    result = consensus_step(xi, previous, 0.5, [], leader, 1.0)
    assert result.xi == pytest.approx([0.5, 0.0, 0.0, 1.0])  # xi + previous * elapsed
    # Already on the leader, so no kappa correction; the own previous rate is averaged with
    # the leader's (weight 1 here) with the shipped self weight, as the discrete law does.
    s = SHIPPED.self_weight
    assert result.xi_rate == pytest.approx([s * 1.0 / (s + 1.0), 0.0, 0.0, 0.0])


def test_inputs_are_not_modified() -> None:
    xi = np.array([0.0, 0.0, math.pi - 0.01, 1.0])
    rate = np.array([0.0, 0.0, 1.0, 0.0])
    nb = Neighbour(np.array([0.0, 0.0, -math.pi + 0.01, 1.0]), rate.copy(), 0.1)
    consensus_step(xi, rate, 0.1, [nb], None, KAPPA)
    assert xi[THETA] == math.pi - 0.01 and rate[THETA] == 1.0
