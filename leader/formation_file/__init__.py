"""Formation files (TOML): a template, a start pose and segments of motion, into a `Plan`.

Theory of operation. A file is parsed (tomllib) and validated (pydantic, every problem named
by its field, like the swarm file) into a `FormationFile`. `build_plan` then turns it into a
`Plan` for a given list of robots and a mode:

- the template (circle, line or explicit offsets) gives each robot's r_iF, agent k being
  robots[k - 1];
- the segments are laid end to end from the start pose, each beginning where the previous one
  ended: hold, move (to a pose), rotate, spiral, flower, path (waypoints). Offsets never
  change: a "switch of formation" such as the report's formation three is a move of xi_d;
- `continuous` mode runs each moving segment on a smooth ramped clock and then retimes the
  whole sequence against the robots' limits (`leader.feasibility`); `step` mode is the
  report's scheme: every `period_s` the frame jumps by one increment, rates zero, no
  retiming, and a move jumps at its start;
- the graph (Erdős–Rényi p and seed, a ring lattice, the k nearest in the template, the
  template's Delaunay triangulation, or explicit edges, by agent number) is checked to
  connect every robot to an informed one; an Erdős–Rényi seed that does not for this many
  robots is replaced by the next one that does, with a note. The generated graphs go to the
  run as explicit edges, so the swarm file's `[graph]` needs no generators of its own;
- from random starts without a `[gather]`, the leader gathers by the `[gather]` defaults:
  the slots go to the robots nearest them and a moving formation waits for them
  (`[gather] assign = false` keeps the file's order);
- start poses: random (chosen by the sim), the targets at the start or the end of the run
  (yaw along each robot's path, or given), or explicit.

The file format is documented in docs/formations.md. The schema (`_schema`: the pydantic
models, `parse_formation`, `load_formation_file`, the only I/O) and the building of the plan
(`_plan`: `build_plan`) are private modules; import from `leader.formation_file`.
"""

from __future__ import annotations

from leader.formation_file._plan import (
    MIN_SAFE_SEPARATION_M,
    build_plan,
)
from leader.formation_file._schema import (
    DEFAULT_FLOWER_SOFTNESS,
    DEFAULT_RAMP_S,
    GRAPH_KINDS,
    MODES,
    CircleTemplate,
    FlowerSegment,
    FormationError,
    FormationFile,
    GatherSpec,
    GraphKind,
    GraphSpec,
    Hold,
    LimitsSpec,
    LineTemplate,
    Mode,
    Move,
    NonNegative,
    OffsetsTemplate,
    PathSegment,
    Point,
    Positive,
    Ramp,
    Rotate,
    SegmentSpec,
    Spiral,
    StartPose,
    StartsSpec,
    StepSpec,
    Template,
    TurningSegment,
    load_formation_file,
    parse_formation,
)

__all__ = [
    "DEFAULT_FLOWER_SOFTNESS",
    "DEFAULT_RAMP_S",
    "GRAPH_KINDS",
    "MIN_SAFE_SEPARATION_M",
    "MODES",
    "CircleTemplate",
    "FlowerSegment",
    "FormationError",
    "FormationFile",
    "GatherSpec",
    "GraphKind",
    "GraphSpec",
    "Hold",
    "LimitsSpec",
    "LineTemplate",
    "Mode",
    "Move",
    "NonNegative",
    "OffsetsTemplate",
    "PathSegment",
    "Point",
    "Positive",
    "Ramp",
    "Rotate",
    "SegmentSpec",
    "Spiral",
    "StartPose",
    "StartsSpec",
    "StepSpec",
    "Template",
    "TurningSegment",
    "build_plan",
    "load_formation_file",
    "parse_formation",
]
