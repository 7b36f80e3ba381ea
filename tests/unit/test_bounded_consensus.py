"""One neighbour publishing garbage does not pull the formation: consensus on the 4-ring.

Each agent runs the real consensus step on its neighbours' last states, through the
envelope's bounded influence (`Envelope.bound_sources`, as AgentRuntime does); the formation
error of an honest agent is its estimate's distance from the leader's xi_d (the target
follows from it).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.consensus import Neighbour, consensus_step
from agent.envelope import Envelope
from swarm.config import default_config, parse_config

CFG = parse_config(default_config(4))
ENV = Envelope.from_config(CFG.envelope, CFG.limits, CFG.arena, CFG.control.kappa)
DT = 1.0 / CFG.control.rate_hz
NAMES = CFG.robot_names


def leader_at(t: float) -> tuple[np.ndarray, np.ndarray]:
    """A formation centre circling at 0.1 m/s, turning at 0.2 rad/s."""
    w, r = 0.2, 0.5
    xi = np.array([r * math.cos(w * t), r * math.sin(w * t), w * t, 1.0])
    xi[2] = math.atan2(math.sin(xi[2]), math.cos(xi[2]))
    rate = np.array([-r * w * math.sin(w * t), r * w * math.cos(w * t), w, 0.0])
    return xi, rate


def steady_error(liar: str | None, garbage: str) -> float:
    rng = np.random.default_rng(3)
    xi = {n: np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), 0.0, 1.0]) for n in NAMES}
    rate = {n: np.zeros(4) for n in NAMES}
    worst = 0.0
    for k in range(int(40.0 / DT)):
        t = k * DT
        published = {n: (xi[n].copy(), rate[n].copy()) for n in NAMES}
        if liar is not None:
            if garbage == "random":  # anywhere in the generous no-arena square
                bad = np.array([*rng.uniform(-40, 40, 2), rng.uniform(-3, 3), rng.uniform(0.1, 5)])
                published[liar] = (bad, np.zeros(4))
            elif garbage == "absurd":  # 1000 m off and racing: refused by the envelope
                published[liar] = (np.array([1000.0, 0.0, 0.0, 1.0]), np.array([50.0, 0, 0, 0]))
            else:  # a steady, believable lie: 3 m off
                published[liar] = (xi[liar] + np.array([3.0, 0.0, 0.0, 0.0]), rate[liar])
        xd, rd = leader_at(t)
        for n in NAMES:
            if n == liar:
                continue
            believable = [
                j
                for j in CFG.neighbours_of(n)
                if ENV.check_state(
                    tuple(published[j][0]),
                    tuple(published[j][1]),
                    (0.0, 0.0, 0.0, 0.0),
                    neighbour=True,
                )
                is None
            ]
            ns = [Neighbour(*published[j], 0.0) for j in believable]
            lead = (
                Neighbour(xd, rd, 0.0, weight=CFG.control.leader_weight)
                if CFG.is_informed(n)
                else None
            )
            ns, _ = ENV.bound_sources(ns, lead, xi[n], rate[n])
            r = consensus_step(
                xi[n], rate[n], DT, ns, lead, CFG.control.kappa, None, CFG.control.self_weight
            )
            xi[n], rate[n] = r.xi, r.xi_rate
        if t > 30.0:
            xd_next, _ = leader_at(t + DT)
            for n in NAMES:
                if n != liar:
                    worst = max(worst, float(np.hypot(*(xi[n][:2] - xd_next[:2]))))
    return worst


@pytest.mark.parametrize("garbage", ["random", "absurd"])
def test_one_garbage_neighbour_leaves_the_steady_error_within_twice_the_clean_one(
    garbage: str,
) -> None:
    clean = steady_error(None, garbage)
    hostile = steady_error("tb3_3", garbage)
    assert clean > 0.0
    assert hostile <= 2.0 * clean, (clean, hostile)


def test_a_steady_believable_liar_pulls_no_further_than_the_disagreement_bound() -> None:
    # Bounded influence limits, it cannot identify: a neighbour lying consistently by a
    # plausible amount still shifts its uninformed neighbours, but never by the lie.
    hostile = steady_error("tb3_3", "steady")
    assert hostile < CFG.envelope.disagreement_m
