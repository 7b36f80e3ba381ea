"""Formation templates: each robot's offset r_iF in the formation frame, for any number of robots.

Theory of operation. A template is an ordered list of points zipped with the robot names, so
the report's agent k is always `robots[k - 1]`. The target of robot i is then

    r_i^d = (x, y) + scale * R(theta) r_iF                       (report eq. 3.37, with the scale)

so a template is drawn once, at scale 1 and orientation 0, and every motion (rotation, spiral,
flower, path) is a motion of xi_d = (x, y, theta, scale) only: agents never see offsets change.

The report's flower (eq. 4.2, r = |sin(n theta)| + 1/2) is therefore not a template: it is the
radius-1 `circle` whose scale the motion sets to 1/2 + |sin(n theta)| (see `leader.motions`).
With n robots evenly spaced and n petals, every robot sees the same radius, as in the report.

Pure functions; a bad argument raises ValueError naming it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

Offsets = dict[str, tuple[float, float]]


def _clean(v: float) -> float:
    # cos(pi/2) is 6e-17: print and compare templates as the exact numbers they stand for.
    return 0.0 if abs(v) < 1e-12 else v


def _need_robots(robots: Sequence[str]) -> None:
    if not robots:
        raise ValueError("a formation needs at least one robot")


def circle(robots: Sequence[str], radius: float, phase: float = 0.0) -> Offsets:
    """Robots evenly spaced counter-clockwise on a circle, agent 1 at angle `phase` (rad)."""
    _need_robots(robots)
    if not radius > 0:
        raise ValueError(f"circle radius must be > 0, got {radius}")
    n = len(robots)
    return {
        name: (
            _clean(radius * math.cos(phase + 2 * math.pi * k / n)),
            _clean(radius * math.sin(phase + 2 * math.pi * k / n)),
        )
        for k, name in enumerate(robots)
    }


def line(
    robots: Sequence[str], spacing: float, angle: float = 0.0, first: float | None = None
) -> Offsets:
    """Robots on a line through the frame origin along `angle` (rad), `spacing` apart.

    With `first` None the line is centred on the origin (agent 1 at the negative end);
    otherwise it is a ray and agent k sits at distance first + (k - 1) * spacing, which is
    the report's rotating line (formation five: one circle per robot, radius growing with k).
    """
    _need_robots(robots)
    if not spacing > 0:
        raise ValueError(f"line spacing must be > 0, got {spacing}")
    n = len(robots)
    ux, uy = math.cos(angle), math.sin(angle)
    out: Offsets = {}
    for k, name in enumerate(robots):
        d = (k - (n - 1) / 2) * spacing if first is None else first + k * spacing
        out[name] = (_clean(d * ux), _clean(d * uy))
    return out


def explicit(robots: Sequence[str], points: Sequence[tuple[float, float]]) -> Offsets:
    """The given points, one per robot, in agent order."""
    _need_robots(robots)
    if len(points) != len(robots):
        raise ValueError(f"{len(points)} offsets given for {len(robots)} robots")
    return {name: (float(p[0]), float(p[1])) for name, p in zip(robots, points, strict=True)}


def min_separation(offsets: Offsets) -> float:
    """Smallest distance between two template points (inf for a single robot)."""
    pts = list(offsets.values())
    return min((math.dist(a, b) for a, b in itertools.combinations(pts, 2)), default=math.inf)
