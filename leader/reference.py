"""What the leader publishes, as a pure function of time: the `Reference` interface.

A reference gives xi_d(t) = (x, y, theta, scale) with its first and second time derivatives,
and the formation template (each robot's offset r_iF). Time t is seconds since the
trajectory started; t < 0 and t past the end hold the end points.

A `Plan` is everything a run needs before any process starts: the reference, the template,
the graph and start poses the formation asks for, and notes on what the catalogue did
(retiming, seeds). Shapes, motions and retiming live in `leader.shapes`, `leader.motions`
and `leader.feasibility`; `leader.catalog.resolve` builds plans.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

from leader.gather import GatherRule
from leader.shapes import standing_spacing

Vec4 = tuple[float, float, float, float]
ZERO4: Vec4 = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ReferenceSample:
    xi: Vec4
    xi_rate: Vec4 = ZERO4
    xi_accel: Vec4 = ZERO4


class Reference(Protocol):
    @property
    def name(self) -> str: ...

    @property
    def duration_s(self) -> float | None:
        """Length of the trajectory; None for one that holds or repeats forever."""

    def sample(self, t: float) -> ReferenceSample: ...


@dataclass(frozen=True)
class StaticPose:
    """A formation frame that does not move."""

    name: str
    xi: Vec4
    duration_s: float | None = None

    def sample(self, t: float) -> ReferenceSample:
        return ReferenceSample(self.xi)


@dataclass(frozen=True)
class Rotation:
    """A frame turning about its own origin at a constant rate (continuous, no steps)."""

    name: str
    center: tuple[float, float]
    rate_radps: float
    theta0: float = 0.0
    scale: float = 1.0
    duration_s: float | None = None

    def sample(self, t: float) -> ReferenceSample:
        tt = max(0.0, t if self.duration_s is None else min(t, self.duration_s))
        moving = t >= 0.0 and (self.duration_s is None or t <= self.duration_s)
        rate = self.rate_radps if moving else 0.0
        theta = self.theta0 + self.rate_radps * tt
        return ReferenceSample(
            (self.center[0], self.center[1], theta, self.scale), (0.0, 0.0, rate, 0.0)
        )


@dataclass(frozen=True)
class SegmentSpan:
    """Where one segment of a sequence runs, in trajectory time (after any retiming)."""

    kind: str
    start_s: float
    end_s: float | None


@dataclass(frozen=True)
class Plan:
    """Everything a run needs to know about one formation, before any process starts."""

    name: str
    reference: Reference
    offsets: Mapping[str, tuple[float, float]]
    graph: Mapping[str, object] | None = None
    starts: Mapping[str, tuple[float, float, float]] | None = None
    duration_s: float | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)
    # Added by the formation catalogue; defaults keep hand-built plans valid.
    mode: str = "continuous"
    steady_after_s: float | None = None
    retimed_from_s: float | None = None
    segments: tuple[SegmentSpan, ...] = ()
    description: str = ""
    # Hold xi_d(0) until the robots are in their slots (leader.gather); None: start at once.
    gather: GatherRule | None = None
    # The closest two targets come over the whole plan (inf for one robot), and the least
    # they should (leader.shapes.standing_spacing of the agents' safety filter).
    min_separation_m: float = math.inf
    safe_spacing_m: float = field(default_factory=standing_spacing)
