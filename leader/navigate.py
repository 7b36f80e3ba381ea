"""Formations that navigate: the frame's path through the map for the formation's footprint.

A formation file's `path` segment may give a goal instead of points (`planner = "astar"`,
`to = [x, y]`). The formation is then a disc for planning: its footprint at scale s is
s * rho + the robot's radius + a margin, rho the template's radius (its farthest offset).

1. The largest footprint that has a way through is found by bisection between the footprint
   at the smallest scale allowed and the one at the current scale: A* (`nav.astar`, exact
   clearance, shortened and filleted) inflated by that footprint. None at the smallest scale:
   the segment is refused with A*'s reason. The smallest scale is `min_scale`, raised where
   two robots would come closer than the spacing they can hold while driving
   (`leader.shapes.moving_spacing`) or than `leader.shapes.SAFE_SPACING_M`.
2. Along the planned path the allowed scale is (clearance - robot radius - margin) / rho,
   capped at the current scale. Each stretch where it dips below the current scale is a
   passage; the scale is held at the stretch's smallest allowed value through it and blended
   (quintic smoothstep, at rest at both ends) down before it and back up after it, over a
   length that keeps the robots' radial motion at most about half the frame's speed. Passages
   too close for two blends between them are merged.
3. The frame origin follows a quintic interpolating spline (`leader.motions.Waypoints`)
   through the path sampled every 5 cm, with that scale profile (`ScaledPath`). The spline is
   checked against the map: every robot's disc keeps at least half the margin, or the segment
   is refused with where it comes closest.

The spacing robots can hold while driving. Each agent's safety filter (agent/safety.py, a
control barrier function h = |q_i - q_j|^2 - D^2 on points ahead of the axles) takes its
share of every pair's condition, 2 d . u_i >= -gamma h / 2, d = q_i - q_j, loosened by the
other's measured retreat. Without that credit (a neighbour whose retreat is not measured
yet, one that is slowing) a robot driving at v behind a neighbour c away (d against its
motion) is held back unless 2 c v <= gamma (c^2 - D^2) / 2, i.e. c >= 2 v / gamma +
sqrt((2 v / gamma)^2 + D^2): 0.42 m at 0.12 m/s with the shipped gamma 2 and D 0.28 m. The
plan keeps to it, which the credit makes conservative. A formation
shrunk below that spacing lags behind its targets, and a converging ring of 8 turns into the
filter's roundabout (its deadlock escape) in the door; so the plan keeps that spacing, plus
`SPACING_SLACK_M` for the tracking error, at the segment's speed.

The caller retimes the result against the robots' limits like every other segment. Pure: no
I/O. Imports `nav` (maps, A*) and swarm's geometry and configuration model.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from leader.motions import SCALE, Jet, Waypoints, _quintic
from leader.reference import Vec4
from leader.shapes import following_spacing
from nav import astar
from nav.map import ObstacleMap
from swarm.config import ArenaSection, SafetySection
from swarm.geometry import BURGER, FloatArray

# Waypoints for the spline: the planned path sampled this often (m).
WAYPOINT_STEP_M = 0.05
# A blend of the scale is at least this long (m of the frame's travel) ...
MIN_BLEND_M = 0.3
# ... and long enough that the robots' radial speed (rho * dscale/ds, the smoothstep's peak
# slope being 1.875 times its mean) stays under this fraction of the frame's speed.
RADIAL_TO_FORWARD = 0.5
# Bisection on the footprint stops when the bracket is this narrow (m).
FOOTPRINT_TOLERANCE_M = 0.005


class NavigationError(ValueError):
    """No path for the formation, with the reason."""


@dataclass(frozen=True)
class Passage:
    """A stretch of the path (arc length, m) where the formation runs at `scale`."""

    start_m: float
    end_m: float
    scale: float


@dataclass(frozen=True)
class ScaleBlend:
    """The scale goes from `a` to `b` over progress [u0, u1] (smoothstep)."""

    u0: float
    u1: float
    a: float
    b: float


@dataclass(frozen=True)
class ScaledPath:
    """A `Waypoints` path whose scale follows blends instead of staying constant."""

    inner: Waypoints
    start_scale: float
    blends: tuple[ScaleBlend, ...]

    @property
    def length(self) -> float:
        return self.inner.length

    def scale_jet(self, u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        s = np.full(len(u), self.start_scale)
        s1 = np.zeros(len(u))
        s2 = np.zeros(len(u))
        for b in self.blends:
            span = b.u1 - b.u0
            g, g1, g2 = _quintic((np.asarray(u) - b.u0) / span)
            d = b.b - b.a
            s += d * g
            s1 += d * g1 / span
            s2 += d * g2 / span**2
        return s, s1, s2

    def at(self, u: FloatArray) -> Jet:
        jet = self.inner.at(u)
        s, s1, s2 = self.scale_jet(np.clip(u, 0.0, self.length))
        jet.value[:, SCALE], jet.d1[:, SCALE], jet.d2[:, SCALE] = s, s1, s2
        return jet


@dataclass(frozen=True)
class FramePlan:
    path: ScaledPath
    length_m: float
    passages: tuple[Passage, ...]
    min_body_clearance_m: float  # robots' discs to the nearest obstacle, over the spline
    footprint_m: float  # the largest footprint that had a way through
    notes: tuple[str, ...]


def template_radius(offsets: dict[str, tuple[float, float]]) -> float:
    return max((math.hypot(*o) for o in offsets.values()), default=0.0)


def closest_pair(offsets: dict[str, tuple[float, float]]) -> float:
    """The smallest distance between two offsets at scale 1 (inf for one robot)."""
    pts = list(offsets.values())
    return min((math.dist(a, b) for a, b in combinations(pts, 2)), default=math.inf)


def plan_frame_path(
    arena: ArenaSection,
    start: Vec4,
    goal: tuple[float, float],
    offsets: dict[str, tuple[float, float]],
    speed_mps: float,
    heading: str,
    min_scale: float,
    margin_m: float,
    resolution_m: float,
    safe_spacing_m: float,
    safety: SafetySection,
) -> FramePlan:
    """The frame's path from `start` to `goal` through `arena`, shrinking where it must."""
    obstacles = ObstacleMap.from_arena(arena)
    rho = template_radius(offsets)
    scale0 = start[3]
    body = BURGER.robot_radius_m
    notes: list[str] = []
    if min_scale > scale0:
        raise NavigationError(f"min_scale {min_scale:g} is above the current scale {scale0:g}")
    floor = min_scale
    why = ""
    pair = closest_pair(offsets)
    spacing = max(safe_spacing_m, following_spacing(speed_mps, safety))
    if math.isfinite(pair) and floor * pair < spacing:
        floor = min(scale0, spacing / pair)
        reason = (
            f"two robots need {safe_spacing_m} m"
            if spacing == safe_spacing_m
            else f"two robots driving at {speed_mps:g} m/s need {spacing:.3f} m, or the "
            "safety filter holds them back"
        )
        why = f" (not min_scale {min_scale:g}: {reason})"
        notes.append(f"the scale shrinks to {floor:.3f} at most{why}")

    def footprint(scale: float) -> float:
        return scale * rho + body + margin_m

    origin = (start[0], start[1])
    here = float(obstacles.clearance(np.array([origin]))[0])
    if here < footprint(scale0) - 1e-9:
        raise NavigationError(
            f"at its start ({origin[0]:.3f}, {origin[1]:.3f}) the formation (footprint "
            f"{footprint(scale0):.3f} m at scale {scale0:g}) is {here:.3f} m from an obstacle "
            "or wall: it starts in contact"
        )
    smallest = footprint(floor)
    best = astar.plan(obstacles, origin, goal, smallest, resolution_m)
    if not best.ok:
        raise NavigationError(
            f"no way to ({goal[0]:.3f}, {goal[1]:.3f}) even at scale {floor:.3f}{why} "
            f"(footprint {smallest:.3f} m): {best.reason}"
        )
    low, high = smallest, footprint(scale0)
    full = astar.plan(obstacles, origin, goal, high, resolution_m)
    if full.ok:
        best, low = full, high
    while high - low > FOOTPRINT_TOLERANCE_M:
        mid = 0.5 * (low + high)
        trial = astar.plan(obstacles, origin, goal, mid, resolution_m)
        if trial.ok:
            best, low = trial, mid
        else:
            high = mid
    assert best.path is not None
    samples = best.path
    passages = _passages(
        samples.s,
        obstacles.clearance(samples.points),
        scale0,
        rho,
        body + margin_m,
    )
    step = max(1, round(WAYPOINT_STEP_M / max(float(np.median(np.diff(samples.s))), 1e-6)))
    keep = np.unique(np.concatenate([np.arange(0, len(samples.s), step), [len(samples.s) - 1]]))
    pts, arc = samples.points[keep], samples.s[keep]
    # A sharp corner is sampled twice: one waypoint of it.
    distinct = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-6])
    pts, arc = pts[distinct], arc[distinct]
    if len(pts) < 2:
        raise NavigationError("the goal is where the formation already is")
    inner = Waypoints(start, tuple((float(x), float(y)) for x, y in pts[1:]), speed_mps, heading)
    # The spline's progress is chord length / speed; chords of 5 cm follow the arc closely.
    chord = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])

    def to_u(s_m: float) -> float:
        return float(np.interp(s_m, arc, chord)) / speed_mps

    blends = _blends(passages, scale0, rho, samples.length_m, to_u)
    path = ScaledPath(inner, scale0, blends)
    clearance = _check(path, obstacles, rho, body, margin_m)
    for p in passages:
        notes.append(
            f"a passage narrower than the formation from {p.start_m:.2f} m to {p.end_m:.2f} m "
            f"along the path: scale {scale0:g} -> {p.scale:.3f} -> "
            + (f"{scale0:g}" if p.end_m < samples.length_m - 1e-6 else "(ends there)")
        )
    return FramePlan(
        path, samples.length_m, passages, clearance, low, (f"A*: {best.reason}", *notes)
    )


def _passages(
    s: FloatArray, clearance: FloatArray, scale0: float, rho: float, extra: float
) -> tuple[Passage, ...]:
    """Stretches where the allowed scale is under the current one, with their least."""
    if rho <= 0:
        return ()
    allowed = np.minimum(scale0, (clearance - extra) / rho)
    narrow = allowed < scale0 - 1e-9
    out: list[Passage] = []
    i = 0
    n = len(s)
    while i < n:
        if not narrow[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and narrow[j + 1]:
            j += 1
        out.append(Passage(float(s[i]), float(s[j]), float(allowed[i : j + 1].min())))
        i = j + 1
    return tuple(out)


def _blend_length(rho: float, drop: float) -> float:
    return max(MIN_BLEND_M, 1.875 * rho * drop / RADIAL_TO_FORWARD)


def _blends(
    passages: tuple[Passage, ...],
    scale0: float,
    rho: float,
    length_m: float,
    to_u: Callable[[float], float],
) -> tuple[ScaleBlend, ...]:
    """A shrink before and a regrowth after each passage, passages merged when too close."""
    merged: list[Passage] = []
    for p in passages:
        if merged:
            q = merged[-1]
            gap = p.start_m - q.end_m
            need = _blend_length(rho, scale0 - q.scale) + _blend_length(rho, scale0 - p.scale)
            if gap < need:
                merged[-1] = Passage(q.start_m, p.end_m, min(q.scale, p.scale))
                continue
        merged.append(p)
    out: list[ScaleBlend] = []
    level = scale0
    for p in merged:
        blend = _blend_length(rho, scale0 - p.scale)
        # A passage near the start shrinks over what room there is (the retiming slows it).
        down0 = max(0.0, p.start_m - blend)
        if p.start_m - down0 > 1e-6:
            out.append(ScaleBlend(to_u(down0), to_u(p.start_m), level, p.scale))
        else:
            raise NavigationError(
                f"the path meets a passage narrower than the formation right at its start "
                f"(scale {p.scale:.3f} needed there)"
            )
        up1 = min(length_m, p.end_m + blend)
        if up1 - p.end_m > 1e-6:
            out.append(ScaleBlend(to_u(p.end_m), to_u(up1), p.scale, scale0))
            level = scale0
        else:
            level = p.scale
    return tuple(out)


def _check(
    path: ScaledPath, obstacles: ObstacleMap, rho: float, body: float, margin_m: float
) -> float:
    """The robots' least clearance over the spline; refuses below half the margin."""
    u = np.linspace(0.0, path.length, max(200, math.ceil(path.length * 400)))
    jet = path.at(u)
    xy = jet.value[:, :2]
    reach = jet.value[:, SCALE] * rho + body
    gap = obstacles.clearance(xy) - reach
    k = int(np.argmin(gap))
    if gap[k] < 0.5 * margin_m:
        raise NavigationError(
            f"the smoothed path of the formation comes {gap[k]:.3f} m from an obstacle at "
            f"({xy[k, 0]:.3f}, {xy[k, 1]:.3f}) (it must keep {0.5 * margin_m:.3f} m)"
        )
    return float(gap[k])
