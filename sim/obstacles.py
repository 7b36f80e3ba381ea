"""The arena's walls and obstacles in the simulated world: body clearance and the bumper stop.

A robot is a disc of the robot radius. It is in contact when its disc touches an obstacle or
crosses a wall (body clearance < 0). A real robot cannot drive through a box, so a step that
would take a robot deeper into contact is undone for its position (it may still turn, and
any move that increases its clearance is allowed, so a robot started in contact can leave).
Pure numpy on top of `nav.map`.
"""

from __future__ import annotations

import numpy as np

from nav.map import BoolArray, ObstacleMap
from swarm.config import ArenaSection
from swarm.geometry import FloatArray


class Bumpers:
    def __init__(self, arena: ArenaSection, robot_radius_m: float) -> None:
        self.map = ObstacleMap.from_arena(arena)
        self.radius = robot_radius_m
        self.in_contact: BoolArray | None = None
        # Contact episodes: a robot that starts touching something counts once.
        self.contacts = 0

    def body_clearance(self, xy: FloatArray) -> FloatArray:
        """Distance from each robot's disc to the nearest obstacle or wall (< 0: contact)."""
        return np.asarray(self.map.clearance(np.asarray(xy)[:, :2]) - self.radius, dtype=np.float64)

    def guard(self, before: FloatArray, after: FloatArray) -> FloatArray:
        """`after` with the position of every robot pushed deeper into contact put back."""
        c_before = self.body_clearance(before)
        c_after = self.body_clearance(after)
        blocked = (c_after < 0) & (c_after < c_before)
        out = after.copy()
        out[blocked, :2] = before[blocked, :2]
        # A robot held back was touching as well: it asked to move into the obstacle.
        touching = c_after < 0
        previous = self.in_contact if self.in_contact is not None else np.zeros_like(touching)
        self.contacts += int(np.count_nonzero(touching & ~previous))
        self.in_contact = touching
        return out
