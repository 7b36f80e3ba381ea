"""Resolves a `--formation` argument (a built-in name, a shipped file or a path) into a `Plan`.

Lookup order: the two code-defined built-ins ("circle", "rotating-circle"); a formation file
shipped in `leader/formations/` by its name ("f4-rotating-circle") or a unique prefix ("f4");
then a path to the user's own file. Everything else is a `FormationError`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from importlib import resources
from pathlib import Path

from leader import shapes
from leader.formation_file import MODES, FormationError, build_plan, load_formation_file
from leader.gather import GatherRule
from leader.motions import Orbit, RampClock, Segment, StepClock, Still, UniformClock
from leader.motions import Sequence as MotionSequence
from leader.reference import Plan, Rotation, SegmentSpan, StaticPose
from swarm import graph as swarm_graph
from swarm.config import ArenaSection, SafetySection
from swarm.geometry import BURGER

__all__ = ["FormationError", "builtin_names", "resolve", "shipped_files", "shipped_names"]

_ROTATING_RATE = (math.pi / 5) / 3.0
_FOUR_CENTRE = (0.0, -0.5)  # formation four turns about this point, its frame starts on it
_FOUR_START = (*_FOUR_CENTRE, 0.0, 1.0)


def builtin_names() -> list[str]:
    return ["circle", "rotating-circle"]


def shipped_files() -> dict[str, Path]:
    """The formation files shipped with the package, by name (file stem)."""
    root = resources.files("leader") / "formations"
    out: dict[str, Path] = {}
    for entry in root.iterdir():
        if entry.name.endswith(".toml"):
            out[entry.name.removesuffix(".toml")] = Path(str(entry))
    return dict(sorted(out.items()))


def shipped_names() -> list[str]:
    return list(shipped_files())


# The built-ins' ring: the report's 0.5 m, widened for swarms too large to fit on it.
BUILTIN_RADIUS_M = 0.5
# A turning ring too large for the report's rate runs its robots at no more than this (m/s):
# three quarters of a Burger's top speed leaves the wheels room to correct (the scenario
# bench/scenarios/rotating-ring16.toml, retimed to about as fast, turned within 1-2 cm).
TURNING_SPEED_CAP_MPS = 0.75 * BURGER.max_linear_mps
# ... and first holds the start, once its robots have gathered, for this long (s).
TURNING_HOLD_S = 5.0
TURNING_RAMP_S = 10.0
RING_LATTICE_K = 2


def turning_ring(
    n: int, safety: SafetySection | None = None, rate: float = _ROTATING_RATE, step: bool = False
) -> tuple[float, float]:
    """(radius, rate) of a ring of n robots turning about its centre: the report's 0.5 m
    and `rate` while neighbours on it keep the spacing they can hold while driving
    (`shapes.following_spacing` at the ring's speed); otherwise a wider ring, whose speed is
    capped at `TURNING_SPEED_CAP_MPS` (and its rate with it). In `step` mode the robots
    chase each step at their top speed, and the spacing is the one for that speed.

    A ring kept at the standing spacing cannot turn: each robot follows the one ahead at the
    distance where its safety filter holds it back (16 robots ended 2 m off their slots).
    """
    s = safety if safety is not None else SafetySection()
    standing = shapes.standing_spacing(s)
    chord = 2 * math.sin(math.pi / n) if n >= 2 else math.inf

    def needed(radius: float) -> float:
        speed = BURGER.max_linear_mps if step else min(rate * radius, TURNING_SPEED_CAP_MPS)
        return max(standing, shapes.following_spacing(speed, s))

    # The spacing needed grows with the radius only until the speed is capped, so the
    # iteration climbs to the least radius that fits and stops there.
    radius = BUILTIN_RADIUS_M
    for _ in range(1000):
        wider = max(BUILTIN_RADIUS_M, needed(radius) / chord)
        if wider - radius < 1e-9:
            break
        radius = wider
    return radius, min(rate, TURNING_SPEED_CAP_MPS / radius)


def _builtin(spec: str, robots: Sequence[str], mode: str, safety: SafetySection | None) -> Plan:
    spacing = shapes.standing_spacing(safety)
    radius = shapes.ring_radius(len(robots), BUILTIN_RADIUS_M, spacing)
    rate = _ROTATING_RATE
    if spec == "rotating-circle":
        radius, rate = turning_ring(len(robots), safety, step=mode == "step")
    offsets = shapes.circle(robots, radius)
    notes: tuple[str, ...] = ()
    if radius > BUILTIN_RADIUS_M:
        apart = 2 * radius * math.sin(math.pi / len(robots))
        notes = (
            f"{spec}: radius {radius:.3f} m so that {len(robots)} robots keep "
            f"{apart:.2f} m apart"
            + ("" if spec == "circle" else f", turning at {math.degrees(rate):.1f} deg/s"),
        )
    # From random starts, robots take the nearest slots (no paths through the ring) and the
    # leader holds the reference until they are in them.
    plan = Plan(
        name=spec,
        reference=StaticPose("circle", (0.0, 0.0, 0.0, 1.0)),  # the circle's; turned below
        offsets=offsets,
        mode=mode,
        notes=notes,
        gather=GatherRule(),
        min_separation_m=shapes.min_separation(offsets),
        safe_spacing_m=spacing,
    )
    if spec == "circle":
        return plan
    if radius > BUILTIN_RADIUS_M:
        return _widened(plan, robots, rate)
    # The report's formation four (pi/5 rad every 3 s about (0, -0.5)), for ever.
    if mode == "step":
        path = Orbit(_FOUR_START, _FOUR_CENTRE, _ROTATING_RATE)
        steps = MotionSequence(
            "rotating-circle", (Segment("rotate", path, StepClock(math.inf, 3.0)),)
        )
        return replace(
            plan, reference=steps, notes=(*notes, "rotating-circle: step mode, pi/5 every 3 s")
        )
    return replace(plan, reference=Rotation("rotating-circle", _FOUR_CENTRE, _ROTATING_RATE))


def _widened(plan: Plan, robots: Sequence[str], rate: float) -> Plan:
    """A `rotating-circle` too large for the report's ring: it gathers, holds, then turns
    at `rate` (ramped up in continuous mode), as formation files do; its steady error
    counts from the turn.

    It brings its graph, as a file's `[graph]` does: each robot talks to the two on either
    side of it on the ring, agent 1 informed. On the swarm's default ring (one each side)
    32 robots are up to 16 hops from the informed one, and two robots that agreed with each
    other on a wrong start discounted their neighbours (the envelope's bounded influence)
    and drove off for good.
    """
    k = min(RING_LATTICE_K, (len(robots) - 1) // 2) or 1  # as many as the ring has
    edges = swarm_graph.ring_lattice(len(robots), k)
    notes = (*plan.notes, f"rotating-circle: graph a ring lattice, k = {k}, agent 1 informed")
    path = Orbit(_FOUR_START, _FOUR_CENTRE, rate)
    step = plan.mode == "step"
    clock = StepClock(math.inf, 3.0) if step else RampClock(math.inf, TURNING_RAMP_S)
    hold = Segment("hold", Still(_FOUR_START, TURNING_HOLD_S), UniformClock(TURNING_HOLD_S))
    if step:
        notes = (
            *notes,
            f"rotating-circle: step mode, {math.degrees(3.0 * rate):.1f} deg every 3 s",
        )
    return replace(
        plan,
        reference=MotionSequence("rotating-circle", (hold, Segment("rotate", path, clock))),
        graph={"edges": [[robots[a], robots[b]] for a, b in edges], "informed": [robots[0]]},
        notes=notes,
        steady_after_s=TURNING_HOLD_S,
        segments=(
            SegmentSpan("hold", 0.0, TURNING_HOLD_S),
            SegmentSpan("rotate", TURNING_HOLD_S, None),
        ),
    )


def _file_for(spec: str) -> Path | None:
    shipped = shipped_files()
    if spec in shipped:
        return shipped[spec]
    matches = [p for n, p in shipped.items() if n.startswith(spec + "-")]
    if len(matches) == 1:
        return matches[0]
    p = Path(spec)
    if p.suffix == ".toml" or p.exists():
        return p
    return None


def resolve(
    spec: str,
    robots: Sequence[str],
    mode: str | None = None,
    arena: ArenaSection | None = None,
    safety: SafetySection | None = None,
) -> Plan:
    """The plan for `spec`; `mode` ("continuous" or "step") overrides the file's own, and a
    path segment planned to a goal goes through `arena` (the swarm file's map) with the
    robots' `safety` filter in mind (both from the swarm file)."""
    if mode is not None and mode not in MODES:
        raise FormationError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if not robots:
        raise FormationError("a formation needs at least one robot")
    if spec in builtin_names():
        return _builtin(spec, robots, mode or "continuous", safety)
    path = _file_for(spec)
    if path is None:
        known = ", ".join(builtin_names() + shipped_names())
        raise FormationError(
            f"unknown formation {spec!r}: not a built-in ({known}) nor a formation file"
        )
    return build_plan(load_formation_file(path), robots, mode, arena, safety)
