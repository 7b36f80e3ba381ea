"""Barriers against the arena's walls and static obstacles, for the safety filter. Pure numpy.

Theory of operation. The safety filter (agent.safety) keeps robots apart with barriers on
the look-ahead point q = p + l (cos th, sin th), whose velocity u = R(th) z is fully
actuated. A static obstacle is a robot that never moves and never cooperates, so this
robot takes the whole barrier:
- a circle of radius r about c: h = |q - c|^2 - (r + C + l)^2, dh/dt = 2 (q - c) . u;
- a polygon: with o the nearest point of its boundary, h = |q - o|^2 - (C + l)^2 outside
  and -|q - o|^2 - (C + l)^2 inside, whose gradient is 2 (q - o) (outside) or 2 (o - q)
  (inside; pointing out either way). The nearest point slides along the boundary as q
  moves, which leaves the gradient of the distance unchanged, so the condition holds on
  convex and non-convex polygons alike away from points equidistant to two edges;
- a wall of the arena (a half-plane): h = d - (C + l) with d the signed distance of q from
  the wall, inward positive, dh/dt = n . u.
Each gives the half-plane dh/dt >= -gamma h in z, written with a unit normal as the robot
barriers are. C is the clearance kept between the robot's centre and the obstacle (its
radius plus `obstacle_clearance_m`): |p - o| >= |q - o| - l >= C. Only obstacles within the
sensing range count, as for robots.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from swarm.config import ArenaSection
from swarm.geometry import FloatArray


@dataclass(frozen=True, eq=False)
class StaticMap:
    """The walls and obstacles a robot's safety filter keeps clear of (mocap frame)."""

    clearance_m: float  # centre to any obstacle or wall: robot radius + margin
    circles: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))  # x, y, radius
    polygons: tuple[FloatArray, ...] = ()  # each (n, 2), vertices in order
    bounds: tuple[float, float, float, float] | None = None  # x_min, x_max, y_min, y_max

    @classmethod
    def from_arena(
        cls, arena: ArenaSection | None, robot_radius_m: float, margin_m: float
    ) -> StaticMap | None:
        if arena is None:
            return None
        circles = np.array(
            [(c.center[0], c.center[1], c.radius_m) for c in arena.circles], dtype=np.float64
        ).reshape(-1, 3)
        polygons = tuple(np.array(p.points, dtype=np.float64) for p in arena.polygons)
        bounds = (arena.x_min, arena.x_max, arena.y_min, arena.y_max)
        return cls(robot_radius_m + margin_m, circles, polygons, bounds)


@dataclass(frozen=True)
class StaticBarriers:
    a: FloatArray  # unit-normal rows in z: a @ z >= b
    b: FloatArray
    names: list[str]


NONE = StaticBarriers(np.zeros((0, 2)), np.zeros(0), [])


def _inside(point: FloatArray, poly: FloatArray) -> bool:
    """Even-odd rule."""
    x, y = float(point[0]), float(point[1])
    xs, ys = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(xs, -1), np.roll(ys, -1)
    crosses = (ys > y) != (yn > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        at = xs + (y - ys) * (xn - xs) / (yn - ys)
    return bool(np.count_nonzero(crosses & (x < at)) % 2)


def _nearest_on_boundary(point: FloatArray, poly: FloatArray) -> FloatArray:
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    length2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    t = np.clip(np.sum((point - a) * ab, axis=1) / length2, 0.0, 1.0)
    feet = a + t[:, None] * ab
    return np.asarray(feet[int(np.argmin(np.sum((feet - point) ** 2, axis=1)))])


def static_halfplanes(
    pose: FloatArray | Sequence[float],
    smap: StaticMap | None,
    look_ahead_m: float,
    gamma: float,
    sensing_range_m: float,
) -> StaticBarriers:
    """The half-planes in z that keep this robot clear of every wall and obstacle in range."""
    if smap is None:
        return NONE
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    q = np.array([x + look_ahead_m * c, y + look_ahead_m * s])
    keep = smap.clearance_m + look_ahead_m
    # (gradient direction / 2, h, name) of each quadratic barrier in range
    found: list[tuple[FloatArray, float, str]] = []
    for k, (cx, cy, r) in enumerate(smap.circles):
        d = q - (cx, cy)
        if float(np.hypot(*d)) - r <= sensing_range_m:
            found.append((d, float(d @ d) - (r + keep) ** 2, f"obstacle:circle{k}"))
    for k, poly in enumerate(smap.polygons):
        d = q - _nearest_on_boundary(q, poly)
        if float(np.hypot(*d)) > sensing_range_m:
            continue
        if _inside(q, poly):
            found.append((-d, -float(d @ d) - keep**2, f"obstacle:polygon{k}"))
        else:
            found.append((d, float(d @ d) - keep**2, f"obstacle:polygon{k}"))
    rows: list[FloatArray] = []
    rhs: list[float] = []
    names: list[str] = []
    for d, h, name in found:
        normal = 2.0 * np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
        size = float(np.hypot(*normal))
        if size < 1e-9:
            continue  # on the boundary point itself: no direction to push; the walls decide
        rows.append(normal / size)
        rhs.append(-gamma * h / size)
        names.append(name)
    if smap.bounds is not None:
        x_min, x_max, y_min, y_max = smap.bounds
        for label, inward, distance in (
            ("x_min", (1.0, 0.0), q[0] - x_min),
            ("x_max", (-1.0, 0.0), x_max - q[0]),
            ("y_min", (0.0, 1.0), q[1] - y_min),
            ("y_max", (0.0, -1.0), y_max - q[1]),
        ):
            if distance > sensing_range_m:
                continue
            n = np.array([c * inward[0] + s * inward[1], -s * inward[0] + c * inward[1]])
            rows.append(n)
            rhs.append(-gamma * (float(distance) - keep))
            names.append(f"wall:{label}")
    if not rows:
        return NONE
    return StaticBarriers(np.array(rows), np.array(rhs), names)
