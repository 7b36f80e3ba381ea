"""The formation file's schema: TOML into a validated `FormationFile`, every problem named
by its field (see the package docstring and docs/formations.md). Only `load_formation_file`
does I/O.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from leader.feasibility import Limits
from leader.gather import GatherRule

Mode = Literal["continuous", "step"]
MODES: tuple[str, ...] = ("continuous", "step")
DEFAULT_FLOWER_SOFTNESS = 0.1
DEFAULT_RAMP_S = 2.0


class FormationError(ValueError):
    """An unknown formation name or an invalid formation file."""


class _Model(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
# A start at full rate is an acceleration step; half a second is the shortest ramp we take.
Ramp = Annotated[float, Field(ge=0.5)]
Point = tuple[float, float]


class CircleTemplate(_Model):
    shape: Literal["circle"]
    radius: Positive = 0.5
    phase_deg: float = 0.0


class LineTemplate(_Model):
    shape: Literal["line"]
    spacing: Positive
    angle_deg: float = 0.0
    first: float | None = None


class OffsetsTemplate(_Model):
    shape: Literal["offsets"]
    points: Annotated[list[Point], Field(min_length=1)]


Template = Annotated[CircleTemplate | LineTemplate | OffsetsTemplate, Field(discriminator="shape")]


class StartPose(_Model):
    x: float = 0.0
    y: float = 0.0
    theta_deg: float = 0.0
    scale: Positive = 1.0


class Hold(_Model):
    type: Literal["hold"]
    duration_s: Positive


class Move(_Model):
    """To a pose (unset fields keep their value), at rest at both ends."""

    type: Literal["move"]
    duration_s: Positive
    x: float | None = None
    y: float | None = None
    theta_deg: float | None = None
    scale: Positive | None = None


class TurningSegment(_Model):
    rate_deg_s: float
    duration_s: Positive | None = None
    turn_deg: float | None = None
    ramp_s: Ramp = DEFAULT_RAMP_S
    step_period_s: Positive | None = None

    @model_validator(mode="after")
    def _length(self) -> TurningSegment:
        if self.rate_deg_s == 0:
            raise ValueError("rate_deg_s must not be 0")
        if (self.duration_s is None) == (self.turn_deg is None):
            raise ValueError("give exactly one of duration_s or turn_deg")
        if self.turn_deg is not None and (
            self.turn_deg == 0 or (self.turn_deg > 0) != (self.rate_deg_s > 0)
        ):
            raise ValueError("turn_deg must be non-zero and have the sign of rate_deg_s")
        return self

    @property
    def length_s(self) -> float:
        if self.duration_s is not None:
            return self.duration_s
        assert self.turn_deg is not None
        return self.turn_deg / self.rate_deg_s


class Rotate(TurningSegment):
    """About `center` (default: the frame origin), the scale growing by grow_per_s."""

    type: Literal["rotate"]
    center: Point | None = None
    grow_per_s: float = 0.0


class Spiral(TurningSegment):
    type: Literal["spiral"]
    center: Point | None = None
    grow_per_s: float

    @model_validator(mode="after")
    def _grows(self) -> Spiral:
        if self.grow_per_s == 0:
            raise ValueError("a spiral needs grow_per_s != 0 (else use rotate)")
        return self


class FlowerSegment(TurningSegment):
    """Report eq. 4.2: scale = base + amplitude * |sin(petals * theta)|."""

    type: Literal["flower"]
    petals: Annotated[int, Field(ge=1)] | None = None
    base: Positive = 0.5
    amplitude: Positive = 1.0
    softness: NonNegative = DEFAULT_FLOWER_SOFTNESS


class PathSegment(_Model):
    """Through `points`, or planned to `to` through the swarm file's [arena] (`planner`)."""

    type: Literal["path"]
    points: Annotated[list[Point], Field(min_length=1)] | None = None
    speed_mps: Positive
    heading: Literal["fixed", "tangent"] = "fixed"
    ramp_s: Ramp = DEFAULT_RAMP_S
    step_period_s: Positive | None = None
    planner: Literal["astar"] | None = None
    to: Point | None = None
    # The smallest frame scale allowed in a passage narrower than the formation; unset: the
    # scale the segment starts at (no shrinking: a passage too narrow refuses the plan).
    min_scale: Positive | None = None
    margin_m: NonNegative = 0.05
    resolution_m: Annotated[float, Field(gt=0, le=0.5)] = 0.05

    @model_validator(mode="after")
    def _points_or_goal(self) -> PathSegment:
        planned = self.planner is not None or self.to is not None
        if planned == (self.points is not None):
            raise ValueError("give either points, or planner and to")
        if planned and (self.planner is None or self.to is None):
            raise ValueError('a planned path needs both planner (= "astar") and to = [x, y]')
        if not planned and self.min_scale is not None:
            raise ValueError("min_scale goes with a planned path (planner and to)")
        return self


SegmentSpec = Annotated[
    Hold | Move | Rotate | Spiral | FlowerSegment | PathSegment, Field(discriminator="type")
]


GraphKind = Literal["erdos_renyi", "ring_lattice", "k_nearest", "delaunay", "edges"]
GRAPH_KINDS: tuple[str, ...] = get_args(GraphKind)

# The fields each kind takes, besides `informed`; a kind given a field it does not use is an
# error rather than silently ignored.
_GRAPH_FIELDS: dict[str, tuple[str, ...]] = {
    "erdos_renyi": ("p", "seed"),
    "ring_lattice": ("k",),
    "k_nearest": ("k",),
    "delaunay": (),
    "edges": ("edges",),
}


class GraphSpec(_Model):
    """The robot-to-robot graph, agents by number: Erdős–Rényi (p, seed) as the report did,
    a ring lattice (k on each side), the k nearest in the template, the template's Delaunay
    triangulation, or explicit edges. Without `kind`, p and seed mean Erdős–Rényi and edges
    alone mean explicit edges."""

    kind: GraphKind | None = None
    p: Annotated[float, Field(ge=0, le=1)] | None = None
    seed: int | None = None
    k: Annotated[int, Field(ge=1)] | None = None
    edges: list[tuple[Annotated[int, Field(ge=1)], Annotated[int, Field(ge=1)]]] | None = None
    informed: Annotated[list[Annotated[int, Field(ge=1)]], Field(min_length=1)] | Literal["all"]

    @model_validator(mode="after")
    def _one_source(self) -> GraphSpec:
        given = [f for f in ("p", "seed", "k", "edges") if getattr(self, f) is not None]
        if self.kind is None:
            if "k" in given:
                raise ValueError('k goes with kind = "ring_lattice" or "k_nearest"')
            random = self.p is not None or self.seed is not None
            if random == (self.edges is not None):
                raise ValueError("give either p and seed, or edges, or a kind")
            if random and (self.p is None or self.seed is None):
                raise ValueError("a random graph needs both p and seed")
            return self
        wanted = _GRAPH_FIELDS[self.kind]
        extra = [f for f in given if f not in wanted]
        if extra:
            raise ValueError(f"kind = {self.kind!r} takes no {' or '.join(extra)}")
        missing = [f for f in wanted if f not in given]
        if missing:
            raise ValueError(f"kind = {self.kind!r} needs {' and '.join(missing)}")
        return self

    @property
    def generator(self) -> str:
        """The kind, the default one filled in."""
        if self.kind is not None:
            return self.kind
        return "edges" if self.edges is not None else "erdos_renyi"


class StartsSpec(_Model):
    kind: Literal["random", "initial", "final", "explicit"] = "random"
    yaw_deg: float | None = None
    points: list[tuple[float, float, float]] | None = None

    @model_validator(mode="after")
    def _points(self) -> StartsSpec:
        if (self.kind == "explicit") != (self.points is not None):
            raise ValueError("points (x, y, yaw_deg) go with kind = 'explicit', and only there")
        return self


class StepSpec(_Model):
    period_s: Positive = 3.0


class LimitsSpec(_Model):
    retime: bool = True
    margin: Annotated[float, Field(gt=0, le=1)] = Limits.margin
    max_wheel_mps: Positive = Limits.max_wheel_mps
    half_track_m: Positive = Limits.half_track_m
    max_accel_mps2: Positive = Limits.max_accel_mps2
    max_angular_accel_radps2: Positive = Limits.max_angular_accel_radps2

    def limits(self) -> Limits:
        return Limits(
            max_wheel_mps=self.max_wheel_mps,
            half_track_m=self.half_track_m,
            max_accel_mps2=self.max_accel_mps2,
            max_angular_accel_radps2=self.max_angular_accel_radps2,
            margin=self.margin,
        )


class GatherSpec(_Model):
    tolerance_m: Positive = 0.1
    hold_s: Annotated[float, Field(ge=0)] = 1.0
    timeout_s: Positive = 60.0
    assign: bool = True

    def rule(self) -> GatherRule:
        return GatherRule(self.tolerance_m, self.hold_s, self.timeout_s, self.assign)


class FormationFile(_Model):
    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_\-]{1,64}$")] | None = None
    description: str = ""
    mode: Mode = "continuous"
    template: Template
    start: StartPose = StartPose()
    segment: Annotated[list[SegmentSpec], Field(min_length=1)]
    step: StepSpec = StepSpec()
    graph: GraphSpec | None = None
    starts: StartsSpec = StartsSpec()
    limits: LimitsSpec = LimitsSpec()
    gather: GatherSpec | None = None


def parse_formation(data: dict[str, Any], source: str = "formation file") -> FormationFile:
    try:
        return FormationFile.model_validate(data)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            where = ".".join(str(p) for p in err["loc"]) or "(top level)"
            lines.append(f"{source}: {where}: {err['msg'].removeprefix('Value error, ')}")
        raise FormationError("\n".join(lines)) from None


def load_formation_file(path: str | Path) -> FormationFile:
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise FormationError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FormationError(f"{p}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise FormationError(f"{p}: not valid TOML: {exc}") from None
    spec = parse_formation(data, str(p))
    if spec.name is None:
        spec = spec.model_copy(update={"name": p.stem})
    return spec
