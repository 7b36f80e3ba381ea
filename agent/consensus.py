"""Consensus-based formation-state estimator (report eqs. 3.35 and 3.36), in discrete time.

Theory of operation. Each agent i holds xi_i = (x, y, theta, scale), its understanding of the
virtual formation frame, and its rate. Every tick it takes its neighbours' last published
(xi_j, xi_dot_j), extrapolates each over its age (xi_j + xi_dot_j * age, so a 20 ms old
message is not 20 ms behind), and computes

    informed   (3.35): xi_dot_i = [sum_j a_ij (xi_dot_j - k (xi_i - xi_j))
                                   + xi_dot_d - k (xi_i - xi_d)] / (1 + sum_j a_ij)
    uninformed (3.36): xi_dot_i = sum_j a_ij (xi_dot_j - k (xi_i - xi_j)) / sum_j a_ij

The estimate is always held at the time of the current tick: a tick first propagates the
previous estimate over the time that really elapsed (xi_i += xi_dot_i * elapsed, explicit
Euler: kappa * dt must stay well under 1, and the swarm file enforces <= 0.2), then computes
the new rate from neighbours extrapolated to now. Integrating first and publishing the
result instead would hand out an estimate one tick in the future; every hop of the graph
then adds that tick, and on a rotating formation the swarm runs ahead of the leader (0.16 s
on a 4-ring at 50 Hz, measured). Differences of theta are wrapped to (-pi, pi], so agents on
either side of +-pi agree through the short way round. An agent that hears nobody (no
neighbour, no leader) holds its estimate: xi_dot = 0.

The accel (second derivative) travels the same way without the kappa term. It is a
feed-forward for the tracker, and it carries every message forward to "now" to second
order: a neighbour's rate is its rate plus accel * age. Without that, each hop of the graph
hands on a rate one message old, and while the leader accelerates (the start of a rotating
formation) the averaged rates lag behind it; measured on f4, the estimates trailed the leader
by 1-1.8 cm during its 2 s ramp.

Discrete time needs one change to the averaging. With one-tick-old neighbour rates, the rate
update is the iteration rate(k) = W rate(k-1) with W = D^-1 A (or (D + B)^-1 A): on a
bipartite graph W has the eigenvalue -1, so two agents without a leader swap rates every
tick and the oscillation grows, and a long path informed at one end diverges at 50 Hz. The
agent's own previous rate therefore joins its average with the same weight as a neighbour
(the report's normalisation already counts "the agent itself" as one more term): W becomes
(D + sI)^-1 (A + sI), whose eigenvalues lie in (-1, 1] on any graph for a self weight s > 0.
The fixed point, and so the formation, is unchanged.

The same iteration sets how closely the estimates follow a leader whose rate changes: each
tick is one Jacobi step toward the rates the continuous law would give at once, so the
estimates trail by about dt / (1 - rho(W)). With the report's weights (leader 1, like a
neighbour; s = 1) that was 0.1 s on f4's graph: 1 cm behind when the leader paused for a
mocap blackout. The agent therefore weighs the leader's term more (control.leader_weight,
8: an informed agent nearly adopts xi_d, as a pinning gain does) and its own rate less
(control.self_weight, 0.5: W's eigenvalues stay >= (s - d) / (s + d) > -1 on a d-regular
bipartite graph). Measured offline on f4's graph during the pace's 0.4 s stop and 1 s
restart: the uninformed estimates trail by 2.8 mm instead of 10.9 mm.

Cycles of the graph admit "twisted" equilibria of theta (headings 2 pi / n apart around the
cycle), as any consensus with wrapped differences does; agents start from theta = 0 (see
agent.formation.frame_for), which never puts them there.

This module is pure: arrays in, arrays out, no clocks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm.config import ControlSection
from swarm.geometry import FloatArray, wrap_angle

THETA = 2  # index of the orientation in xi
SELF_WEIGHT = ControlSection().self_weight  # the swarm file's default (control.self_weight)


@dataclass(frozen=True)
class Neighbour:
    """A neighbour's (or the leader's) last message and how old it is now."""

    xi: FloatArray
    xi_rate: FloatArray
    age_s: float
    xi_accel: FloatArray | None = None
    weight: float = 1.0


@dataclass(frozen=True)
class ConsensusResult:
    xi: FloatArray
    xi_rate: FloatArray
    xi_accel: FloatArray


def difference(a: FloatArray, b: FloatArray) -> FloatArray:
    """a - b with the orientation component wrapped."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    d[THETA] = wrap_angle(float(d[THETA]))
    return d


def extrapolate(n: Neighbour) -> FloatArray:
    return propagate(n.xi, n.xi_rate, n.age_s, n.xi_accel)


def consensus_rate(
    xi_i: FloatArray,
    neighbours: Sequence[Neighbour],
    leader: Neighbour | None,
    kappa: float,
) -> tuple[FloatArray, FloatArray]:
    """(xi_dot_i, xi_ddot_i) by eq. 3.35 when `leader` is given, else eq. 3.36."""
    total_w = 0.0
    acc_rate = np.zeros(4)
    acc_accel = np.zeros(4)
    sources = list(neighbours) + ([leader] if leader is not None else [])
    for n in sources:
        w = n.weight
        acc_rate += w * (rate_now(n) - kappa * difference(xi_i, extrapolate(n)))
        if n.xi_accel is not None:
            acc_accel += w * np.asarray(n.xi_accel)
        total_w += w
    if total_w <= 0.0:
        return np.zeros(4), np.zeros(4)
    return acc_rate / total_w, acc_accel / total_w


def propagate(
    xi: FloatArray, xi_rate: FloatArray, elapsed_s: float, xi_accel: FloatArray | None = None
) -> FloatArray:
    """The estimate carried forward over `elapsed_s` (second order), orientation wrapped."""
    out = np.asarray(xi, dtype=np.float64) + np.asarray(xi_rate, dtype=np.float64) * elapsed_s
    if xi_accel is not None:
        out += 0.5 * np.asarray(xi_accel, dtype=np.float64) * elapsed_s**2
    out[THETA] = wrap_angle(float(out[THETA]))
    return out


def rate_now(n: Neighbour) -> FloatArray:
    """A neighbour's rate carried forward by its accel over its age."""
    rate = np.asarray(n.xi_rate, dtype=np.float64)
    if n.xi_accel is None:
        return rate
    return rate + np.asarray(n.xi_accel, dtype=np.float64) * n.age_s


def consensus_step(
    xi_i: FloatArray,
    previous_rate: FloatArray,
    elapsed_s: float,
    neighbours: Sequence[Neighbour],
    leader: Neighbour | None,
    kappa: float,
    previous_accel: FloatArray | None = None,
    self_weight: float = SELF_WEIGHT,
) -> ConsensusResult:
    """One tick: propagate the estimate to now, then its new rate (eq. 3.35 or 3.36).

    The agent's own previous rate joins the average with `self_weight` (its kappa term is
    zero: it agrees with itself). See the module docstring for why.
    """
    xi = propagate(xi_i, previous_rate, elapsed_s, previous_accel)
    if not neighbours and leader is None:
        return ConsensusResult(xi, np.zeros(4), np.zeros(4))
    own_rate = np.asarray(previous_rate, dtype=np.float64)
    if previous_accel is not None:
        own_rate = own_rate + np.asarray(previous_accel, dtype=np.float64) * elapsed_s
    me = Neighbour(xi, own_rate, 0.0, previous_accel, weight=self_weight)
    rate, accel = consensus_rate(xi, [*neighbours, me], leader, kappa)
    return ConsensusResult(xi, rate, accel)
