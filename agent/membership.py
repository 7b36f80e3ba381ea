"""Who is informed now: failover of the leader's reference when informed robots disappear.

Theory of operation. Every agent knows the configured graph and informed set, and sees the
same liveliness tokens, so each can compute the same repair without talking to anyone:

1. Take the subgraph of the robots that are alive.
2. An alive robot that is configured informed stays informed.
3. For each connected component of that subgraph with no informed robot, promote the alive
   members that were graph neighbours of a configured-informed robot that is now gone (they
   were one hop from the reference, so the formation's estimate is freshest there); if none
   was, promote the component's first robot in swarm-file order.

The rule is a pure function of (graph, configured informed set, alive set), so all agents
that agree on membership agree on the informed set; while views differ (for the lease time
after a failure) an extra informed agent only adds one more anchor to the same reference.
A promoted agent listens to `leader/state` like a configured one; when the missing robot
returns, rule 2 brings the configuration back by itself.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from swarm import graph
from swarm.geometry import FloatArray


def informed_set(
    names: Sequence[str],
    adjacency: FloatArray,
    configured: Iterable[str],
    alive: Iterable[str],
) -> set[str]:
    """The robots that should follow the leader, given who is alive."""
    index = {n: i for i, n in enumerate(names)}
    alive_set = set(alive)
    live = [n for n in names if n in alive_set]
    configured_set = set(configured)
    informed = {n for n in live if n in configured_set}
    lost = [index[n] for n in configured_set - set(live) if n in index]
    live_idx = [index[n] for n in live]
    mask = np.zeros(len(adjacency), dtype=bool)
    mask[live_idx] = True
    sub = np.where(mask[:, None] & mask[None, :], adjacency, 0.0)
    remaining = set(live_idx)
    while remaining:
        seed = min(remaining)
        component = graph.reachable(sub, [seed]) & set(live_idx)
        remaining -= component
        if any(names[i] in informed for i in component):
            continue
        heirs = [i for i in sorted(component) if any(adjacency[i, j] for j in lost)]
        for i in heirs or [min(component)]:
            informed.add(names[i])
    return informed
