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

import math
from collections.abc import Mapping, Sequence

import numpy as np

from swarm.config import SafetySection
from swarm.geometry import BURGER, FloatArray

Offsets = dict[str, tuple[float, float]]

# Two Burger footprints side by side and a little air: the least distance two targets of a
# plan may come to without the safety filter, so that the robots holding them never touch.
SAFE_SPACING_M = 2 * BURGER.robot_radius_m + 0.04


def standing_spacing(safety: SafetySection | None = None) -> float:
    """The least distance two targets of a plan may come to, with this safety filter.

    The filter keeps two robots' look-ahead points `min_distance_m + 2 look_ahead_m` apart,
    so robots standing in their slots satisfy it whatever their headings only with their
    centres `2 look_ahead_m` further apart: 0.34 m for the shipped filter. Sized by the
    footprints alone (0.25 m) the 16-robot built-in circle was a ring whose neighbours the
    filter pushed out of their slots: from random starts 9-10 of 16 robots ended more than
    1 cm off. Without the filter, the footprints.
    """
    s = safety if safety is not None else SafetySection()
    if not s.enabled:
        return SAFE_SPACING_M
    return max(SAFE_SPACING_M, round(s.min_distance_m + 4 * s.look_ahead_m, 6))


# Room for the tracking error on top of the spacing the safety filter lets robots hold.
SPACING_SLACK_M = 0.02


def moving_spacing(speed_mps: float, safety: SafetySection) -> float:
    """The least centre distance two robots of a formation driving at `speed_mps` can
    hold without the safety filter holding the trailing one back (0 without the filter).

    The derivation is in leader/navigate.py's docstring: c >= 2 v / gamma +
    sqrt((2 v / gamma)^2 + D^2), D the look-ahead points' distance.
    """
    if not safety.enabled:
        return 0.0
    d = safety.min_distance_m + 2 * safety.look_ahead_m
    a = 2 * speed_mps / safety.gamma
    return a + math.sqrt(a * a + d * d)


def following_spacing(speed_mps: float, safety: SafetySection) -> float:
    """The centre distance a plan keeps between robots driving at `speed_mps` one behind
    the other: `moving_spacing` plus `SPACING_SLACK_M` for the tracking error (0 without
    the filter)."""
    driving = moving_spacing(speed_mps, safety)
    return driving + SPACING_SLACK_M if driving > 0 else 0.0


# Up to this many robots the closest approach is measured over every pair at once.
ALL_PAIRS_UP_TO = 64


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


def too_close(separation_m: float, spacing: float = SAFE_SPACING_M) -> bool:
    """Whether two targets this far apart are closer than two robots may stand (with a
    rounding allowance: a ring sized by `ring_radius` is exactly at the spacing)."""
    return separation_m < spacing - 1e-9


def ring_radius(n: int, least: float, spacing: float = SAFE_SPACING_M) -> float:
    """The radius of a ring of n robots: at least `least`, and large enough that neighbours
    on it keep `spacing` between them (the chord 2 r sin(pi / n))."""
    if n < 2:
        return least
    return max(least, spacing / (2 * math.sin(math.pi / n)))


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


def offsets_array(offsets: Mapping[str, tuple[float, float]]) -> FloatArray:
    """The offsets as an (n, 2) array, in agent order."""
    return np.array(list(offsets.values()), dtype=np.float64).reshape(-1, 2)


def min_separation(offsets: Offsets) -> float:
    """Smallest distance between two template points (inf for a single robot)."""
    return closest_approach(offsets_array(offsets)[None])


def closest_approach(position: FloatArray, all_pairs_up_to: int = ALL_PAIRS_UP_TO) -> float:
    """The smallest distance between two robots' points at any sample; inf for one robot.

    `position` is (samples, robots, 2). A small swarm takes every pair at once; a large one a
    k-d tree per sample (each point's nearest other), O(N log N) instead of O(N^2) a sample.
    """
    n = position.shape[1]
    if n < 2:
        return math.inf
    if n <= all_pairs_up_to:
        i, j = np.triu_indices(n, 1)
        # In chunks of samples: the (samples, pairs, 2) differences stay a few MB.
        rows = max(1, 200_000 // len(i))
        best = math.inf
        for k in range(0, position.shape[0], rows):
            d = position[k : k + rows, i] - position[k : k + rows, j]
            best = min(best, float(np.sqrt(np.min(np.sum(d * d, axis=-1)))))
        return best
    from scipy.spatial import cKDTree  # only for large swarms: the planners load scipy anyway

    best = math.inf
    for sample in position:
        dist, _ = cKDTree(sample).query(sample, k=2)
        best = min(best, float(np.min(dist[:, 1])))
    return best
