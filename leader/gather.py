"""The gathering gate: a moving formation starts once its robots are in their slots. Pure.

Theory of operation.
- From random starts the robots need a while to reach their slots of xi_d(0), and how long
  depends on the starts, on the crowd and on the collision-avoidance filter that has to
  sort them out. A fixed hold before the motion either wastes time or, when the robots
  are slow to sort themselves out, starts a rotating ring with one robot still trapped
  inside it, where the moving ring keeps it from ever reaching its slot (docs/formations.md
  has the run that showed it).
- So the leader holds xi_d(0) until every robot has been within `tolerance_m` of its slot
  for `hold_s` without a break, then starts the trajectory clock. It judges from the
  public poses (the same pose frames every agent reads), not from what agents report about
  themselves. A robot with no fresh pose counts as not gathered.
- `timeout_s` bounds the wait: a robot that cannot get there (blocked, lost, broken) must
  not keep the swarm waiting forever; the motion then starts anyway and status says so.
- Slot assignment (`assign`). The file gives robot i the slot i, so from random starts two
  robots may have to cross the whole formation through each other, and a crossing pair in
  the middle of a ring is exactly where the collision-avoidance filter can freeze them:
  two robots that meet head on can hold each other still. Before it
  publishes the template the leader therefore gives the slots to the robots so that the
  sum of the distances to them is least (scipy's linear_sum_assignment). For that
  assignment no two straight paths to the slots cross: if two did, swapping their slots
  would shorten the sum (the triangle inequality on the two halves of each path). The
  squared-distance assignment would not do: it lets paths cross at different times, which
  robots that do not move in lockstep turn into a meeting. Robot names keep their graph
  role (informed or not); only where in the shape each one stands changes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from swarm.geometry import formation_points

Vec4 = tuple[float, float, float, float]


@dataclass(frozen=True)
class GatherRule:
    tolerance_m: float = 0.1
    hold_s: float = 1.0
    timeout_s: float = 60.0
    assign: bool = True


def slot_errors(
    xi: Vec4,
    offsets: Mapping[str, tuple[float, float]],
    positions: Mapping[str, tuple[float, float]],
) -> dict[str, float]:
    """Each robot's distance from its slot; inf for a robot whose position is unknown."""
    names = list(offsets)
    slots = formation_points(xi, np.array([offsets[n] for n in names]))
    out = {}
    for name, (sx, sy) in zip(names, slots, strict=True):
        pos = positions.get(name)
        out[name] = math.inf if pos is None else math.hypot(pos[0] - sx, pos[1] - sy)
    return out


def assign_slots(
    xi: Vec4,
    offsets: Mapping[str, tuple[float, float]],
    positions: Mapping[str, tuple[float, float]],
) -> dict[str, tuple[float, float]]:
    """The offsets given to the robots so that the sum of their slot distances is least.

    Every robot of `offsets` must have a position. Ties go to the file's order.
    """
    # Imported here: every `swarm` process loads the formation catalogue through the CLI,
    # and scipy.optimize would add ~45 MB to each agent that never assigns anything.
    from scipy.optimize import linear_sum_assignment

    names = list(offsets)
    slots = formation_points(xi, np.array([offsets[n] for n in names]))
    where = np.array([positions[n] for n in names], dtype=np.float64)
    cost = np.hypot(*np.moveaxis(where[:, None, :] - slots[None, :, :], 2, 0))
    rows, cols = linear_sum_assignment(cost)
    return {names[int(r)]: offsets[names[int(c)]] for r, c in zip(rows, cols, strict=True)}


class GatherGate:
    """Opens once all errors stay within tolerance for the hold time, or at the timeout."""

    def __init__(self, rule: GatherRule) -> None:
        self.rule = rule
        self._began: float | None = None
        self._within_since: float | None = None
        self.opened_at: float | None = None
        self.timed_out = False
        self.worst_m = math.inf

    @property
    def open(self) -> bool:
        return self.opened_at is not None

    def waited_s(self, now: float) -> float:
        if self._began is None:
            return 0.0
        return (self.opened_at if self.opened_at is not None else now) - self._began

    def update(self, now: float, errors: Mapping[str, float]) -> bool:
        """Feed the current slot errors; True once the gate is open (it stays open)."""
        if self.open:
            return True
        if self._began is None:
            self._began = now
        self.worst_m = max(errors.values(), default=math.inf)
        if self.worst_m <= self.rule.tolerance_m:
            if self._within_since is None:
                self._within_since = now
            if now - self._within_since >= self.rule.hold_s:
                self.opened_at = now
        else:
            self._within_since = None
        if not self.open and now - self._began >= self.rule.timeout_s:
            self.opened_at, self.timed_out = now, True
        return self.open
