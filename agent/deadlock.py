"""Leaving a deadlock: when the safety filter keeps a robot from its target, go round.

Theory of operation. Barrier functions keep robots apart but can leave three or more of
them pinned in a knot, each blocking the others' straight paths, with the nominal commands
too small for the safety filter's own escape to act on. This monitor watches progress: if,
while the safety filter is changing the command, the distance to the target has not shrunk
by `progress_m` for `stall_s`, the robot heads for a detour point for `escape_s`: to the
right of the line to its target (every robot keeps right, so a knot unwinds like a
roundabout instead of every robot dodging into the same gap), unless another robot stands
on that detour point and none on its mirror image to the left (a robot outside a settled
ring, whose right is the ring). Pure: times and the others' positions are passed in.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from swarm.geometry import FloatArray


@dataclass(frozen=True)
class DeadlockParams:
    stall_s: float = 3.0
    progress_m: float = 0.02
    escape_s: float = 2.5
    side_m: float = 0.3  # how far right of the line to the target the detour point is
    ahead_m: float = 0.1
    near_m: float = 0.05  # closer than this to the target is arrival, not a deadlock
    # Free of the filter for this long, a stall is over. A barrier that lets go for a tick
    # now and then does not end it: resetting then kept a robot that a settled neighbour
    # bound every other tick from ever taking its detour (16-robot rings from random starts).
    free_s: float = 0.5
    taken_m: float = 0.25  # a detour point this close to another robot's centre is taken


@dataclass(frozen=True)
class DeadlockState:
    best_distance_m: float = math.inf
    since: float = 0.0
    escape_until: float = -math.inf
    detour: tuple[float, float] = (0.0, 0.0)
    escapes: int = 0
    free_since: float | None = None  # when the filter last let go, while it still does


def steer(
    now: float,
    position: FloatArray,
    target: FloatArray,
    constrained: bool,
    state: DeadlockState,
    p: DeadlockParams = DeadlockParams(),
    others: Iterable[tuple[float, float]] = (),
) -> tuple[FloatArray | None, DeadlockState]:
    """The detour point to head for instead of the target (None: follow the target)."""
    if now < state.escape_until:
        return np.array(state.detour), state
    to_target = np.asarray(target, dtype=np.float64) - np.asarray(position[:2], dtype=np.float64)
    distance = float(np.hypot(*to_target))
    fresh = DeadlockState(distance, now, state.escape_until, state.detour, state.escapes)
    if distance < p.near_m or distance < state.best_distance_m - p.progress_m:
        return None, fresh
    if not constrained:
        free_since = now if state.free_since is None else state.free_since
        if now - free_since >= p.free_s:
            return None, fresh
        return None, dataclasses.replace(state, free_since=free_since)
    if state.free_since is not None:
        state = dataclasses.replace(state, free_since=None)
    if now - state.since < p.stall_s:
        return None, state
    ahead = to_target / distance
    right = np.array([ahead[1], -ahead[0]])
    here = np.asarray(position[:2])
    others_xy = list(others)
    sides = [here + side * p.side_m * right + p.ahead_m * ahead for side in (1.0, -1.0)]
    free = [
        d for d in sides if all(math.hypot(x - d[0], y - d[1]) >= p.taken_m for x, y in others_xy)
    ]
    detour = free[0] if free else sides[0]  # right if free, else left if free, else right
    escaped = DeadlockState(
        math.inf,
        now + p.escape_s,
        now + p.escape_s,
        (float(detour[0]), float(detour[1])),
        state.escapes + 1,
    )
    return detour, escaped
