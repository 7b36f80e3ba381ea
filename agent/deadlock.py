"""Leaving a deadlock: when the safety filter keeps a robot from its target, go round.

Theory of operation. Barrier functions keep robots apart but can leave three or more of
them pinned in a knot, each blocking the others' straight paths, with the nominal commands
too small for the safety filter's own escape to act on. This monitor watches progress: if,
while the safety filter is changing the command, the distance to the target has not shrunk
by `progress_m` for `stall_s`, the robot heads for a detour point for `escape_s`: to the
right of the line to its target (every robot keeps right, so a knot unwinds like a
roundabout instead of every robot dodging into the same gap). Pure: times are passed in.
"""

from __future__ import annotations

import math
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


@dataclass(frozen=True)
class DeadlockState:
    best_distance_m: float = math.inf
    since: float = 0.0
    escape_until: float = -math.inf
    detour: tuple[float, float] = (0.0, 0.0)
    escapes: int = 0


def steer(
    now: float,
    position: FloatArray,
    target: FloatArray,
    constrained: bool,
    state: DeadlockState,
    p: DeadlockParams = DeadlockParams(),
) -> tuple[FloatArray | None, DeadlockState]:
    """The detour point to head for instead of the target (None: follow the target)."""
    if now < state.escape_until:
        return np.array(state.detour), state
    to_target = np.asarray(target, dtype=np.float64) - np.asarray(position[:2], dtype=np.float64)
    distance = float(np.hypot(*to_target))
    if distance < p.near_m or not constrained:
        return None, DeadlockState(distance, now, state.escape_until, state.detour, state.escapes)
    if distance < state.best_distance_m - p.progress_m:
        return None, DeadlockState(distance, now, state.escape_until, state.detour, state.escapes)
    if now - state.since < p.stall_s:
        return None, state
    ahead = to_target / distance
    right = np.array([ahead[1], -ahead[0]])
    detour = np.asarray(position[:2]) + p.side_m * right + p.ahead_m * ahead
    escaped = DeadlockState(
        math.inf,
        now + p.escape_s,
        now + p.escape_s,
        (float(detour[0]), float(detour[1])),
        state.escapes + 1,
    )
    return detour, escaped
