"""Resolves a `--formation` argument (a built-in name, a shipped file or a path) into a `Plan`.

Lookup order: the two code-defined built-ins ("circle", "rotating-circle"); a formation file
shipped in `leader/formations/` by its name ("f4-rotating-circle") or a unique prefix ("f4");
then a path to the user's own file. Everything else is a `FormationError`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from leader import shapes
from leader.formation_file import MODES, FormationError, build_plan, load_formation_file
from leader.gather import GatherRule
from leader.motions import Orbit, Segment, StepClock
from leader.motions import Sequence as MotionSequence
from leader.reference import Plan, Rotation, StaticPose
from swarm.config import ArenaSection, SafetySection

__all__ = ["FormationError", "builtin_names", "resolve", "shipped_files", "shipped_names"]

_ROTATING_RATE = (math.pi / 5) / 3.0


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


def _builtin(spec: str, robots: Sequence[str], mode: str, spacing: float) -> Plan:
    radius = shapes.ring_radius(len(robots), BUILTIN_RADIUS_M, spacing)
    offsets = shapes.circle(robots, radius)
    notes: tuple[str, ...] = ()
    if radius > BUILTIN_RADIUS_M:
        notes = (
            f"{spec}: radius {radius:.3f} m so that {len(robots)} robots keep "
            f"{spacing:.2f} m apart",
        )
    # From random starts, robots take the nearest slots (no paths through the ring) and the
    # leader holds the reference until they are in them.
    gather = GatherRule()
    separation = shapes.min_separation(offsets)
    if spec == "circle":
        return Plan(
            name="circle",
            reference=StaticPose("circle", (0.0, 0.0, 0.0, 1.0)),
            offsets=offsets,
            mode=mode,
            notes=notes,
            gather=gather,
            min_separation_m=separation,
            safe_spacing_m=spacing,
        )
    # The report's formation four (pi/5 rad every 3 s about (0, -0.5)), for ever.
    start = (0.0, -0.5, 0.0, 1.0)
    if mode == "step":
        path = Orbit(start, (0.0, -0.5), _ROTATING_RATE)
        reference = MotionSequence(
            "rotating-circle", (Segment("rotate", path, StepClock(math.inf, 3.0)),)
        )
        return Plan(
            name="rotating-circle",
            reference=reference,
            offsets=offsets,
            mode=mode,
            notes=(*notes, "rotating-circle: step mode, pi/5 every 3 s"),
            gather=gather,
            min_separation_m=separation,
            safe_spacing_m=spacing,
        )
    return Plan(
        name="rotating-circle",
        reference=Rotation("rotating-circle", (0.0, -0.5), _ROTATING_RATE),
        offsets=offsets,
        mode=mode,
        notes=notes,
        gather=gather,
        min_separation_m=separation,
        safe_spacing_m=spacing,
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
        return _builtin(spec, robots, mode or "continuous", shapes.standing_spacing(safety))
    path = _file_for(spec)
    if path is None:
        known = ", ".join(builtin_names() + shipped_names())
        raise FormationError(
            f"unknown formation {spec!r}: not a built-in ({known}) nor a formation file"
        )
    return build_plan(load_formation_file(path), robots, mode, arena, safety)
