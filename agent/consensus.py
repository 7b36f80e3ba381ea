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

This module is pure: numbers in, numbers out, no clocks. A state is four numbers, so the
per-neighbour arithmetic runs on plain floats (at that size each numpy call costs more than
its arithmetic); consensus_step hands the agent numpy arrays.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm.config import ControlSection
from swarm.geometry import FloatArray, wrap_angle

THETA = 2  # index of the orientation in xi
SELF_WEIGHT = ControlSection().self_weight  # the swarm file's default (control.self_weight)


Vec4 = tuple[float, float, float, float]
VecLike = FloatArray | Sequence[float]


@dataclass(frozen=True)
class Neighbour:
    """A neighbour's (or the leader's) last message and how old it is now."""

    xi: VecLike
    xi_rate: VecLike
    age_s: float
    xi_accel: VecLike | None = None
    weight: float = 1.0


@dataclass(frozen=True)
class ConsensusResult:
    xi: FloatArray
    xi_rate: FloatArray
    xi_accel: FloatArray


def vec4(a: VecLike) -> Vec4:
    """Four plain floats (numpy scalars would make every later operation slower)."""
    return float(a[0]), float(a[1]), float(a[2]), float(a[3])


def difference(a: VecLike, b: VecLike) -> Vec4:
    """a - b with the orientation component wrapped."""
    a, b = vec4(a), vec4(b)
    return a[0] - b[0], a[1] - b[1], wrap_angle(a[2] - b[2]), a[3] - b[3]


def extrapolate(n: Neighbour) -> Vec4:
    return propagate(n.xi, n.xi_rate, n.age_s, n.xi_accel)


def consensus_rate(
    xi_i: VecLike,
    neighbours: Sequence[Neighbour],
    leader: Neighbour | None,
    kappa: float,
) -> tuple[Vec4, Vec4]:
    """(xi_dot_i, xi_ddot_i) by eq. 3.35 when `leader` is given, else eq. 3.36."""
    total_w = 0.0
    r0 = r1 = r2 = r3 = 0.0
    c0 = c1 = c2 = c3 = 0.0
    sources = list(neighbours) + ([leader] if leader is not None else [])
    for n in sources:
        w = n.weight
        rate = rate_now(n)
        d = difference(xi_i, extrapolate(n))
        r0 += w * (rate[0] - kappa * d[0])
        r1 += w * (rate[1] - kappa * d[1])
        r2 += w * (rate[2] - kappa * d[2])
        r3 += w * (rate[3] - kappa * d[3])
        if n.xi_accel is not None:
            acc = vec4(n.xi_accel)
            c0 += w * acc[0]
            c1 += w * acc[1]
            c2 += w * acc[2]
            c3 += w * acc[3]
        total_w += w
    if total_w <= 0.0:
        return (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)
    return (
        (r0 / total_w, r1 / total_w, r2 / total_w, r3 / total_w),
        (c0 / total_w, c1 / total_w, c2 / total_w, c3 / total_w),
    )


def propagate(
    xi: VecLike, xi_rate: VecLike, elapsed_s: float, xi_accel: VecLike | None = None
) -> Vec4:
    """The estimate carried forward over `elapsed_s` (second order), orientation wrapped."""
    x, r = vec4(xi), vec4(xi_rate)
    out = [x[k] + r[k] * elapsed_s for k in range(4)]
    if xi_accel is not None:
        a, e2 = vec4(xi_accel), elapsed_s**2
        out = [out[k] + 0.5 * a[k] * e2 for k in range(4)]
    return out[0], out[1], wrap_angle(out[2]), out[3]


def rate_now(n: Neighbour) -> Vec4:
    """A neighbour's rate carried forward by its accel over its age."""
    rate = vec4(n.xi_rate)
    if n.xi_accel is None:
        return rate
    a, age = vec4(n.xi_accel), n.age_s
    return rate[0] + a[0] * age, rate[1] + a[1] * age, rate[2] + a[2] * age, rate[3] + a[3] * age


def consensus_step(
    xi_i: VecLike,
    previous_rate: VecLike,
    elapsed_s: float,
    neighbours: Sequence[Neighbour],
    leader: Neighbour | None,
    kappa: float,
    previous_accel: VecLike | None = None,
    self_weight: float = SELF_WEIGHT,
) -> ConsensusResult:
    """One tick: propagate the estimate to now, then its new rate (eq. 3.35 or 3.36).

    The agent's own previous rate joins the average with `self_weight` (its kappa term is
    zero: it agrees with itself). See the module docstring for why.
    """
    xi = propagate(xi_i, previous_rate, elapsed_s, previous_accel)
    if not neighbours and leader is None:
        return ConsensusResult(np.array(xi), np.zeros(4), np.zeros(4))
    own_rate = vec4(previous_rate)
    if previous_accel is not None:
        a = vec4(previous_accel)
        own_rate = vec4([own_rate[k] + a[k] * elapsed_s for k in range(4)])
    me = Neighbour(xi, own_rate, 0.0, previous_accel, weight=self_weight)
    rate, accel = consensus_rate(xi, [*neighbours, me], leader, kappa)
    return ConsensusResult(np.array(xi), np.array(rate), np.array(accel))
