"""The agent's safety envelope: plausibility of every input, bounded influence, geofence.

Decoding already proves a message well formed (types, finite numbers). The envelope asks
whether it is believable: a formation state inside the arena (or, with no `[arena]`, inside
a generous square), a scale in range, rates and accelerations the robots could follow with
a margin, offsets of a sane size, an own pose inside the arena. A check returns the reason
it failed (a short identifier the agent counts in its status) or None. A rejected message is
dropped before it reaches the estimator or the consensus, so it never moves the robot.

A neighbour's estimate that passes these checks can still be wrong. Its pull on the
consensus is therefore bounded: its state and rate are saturated to within a disagreement
bound of the agent's own before they are averaged in, so however far a faulty or malicious
neighbour claims the formation is, it shifts the agent's estimate by no more than a bounded
rate, and the further off it claims to be than the sources that agree with us, the less (see
`Envelope.bounded`), against which the honest neighbours and the leader keep pulling back.

The geofence turns a command into a stop when the target lies outside the arena, and drops
the linear speed of a robot at the boundary whose motion would carry it outward (turning in
place stays allowed, so it can face back in).

Pure: numbers in, numbers out. Every limit comes from the swarm file's `[envelope]`,
`[limits]` and `[arena]` sections (their models hold the defaults).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agent.consensus import (
    THETA,
    Neighbour,
    Vec4,
    VecLike,
    difference,
    extrapolate,
    rate_now,
    vec4,
)
from swarm.config import ArenaSection, EnvelopeSection, LimitsSection
from swarm.geometry import FloatArray, wrap_angle

# Reasons a message is refused (status counts them as envelope_<reason>).
POSITION = "position"
SCALE = "scale"
RATE = "rate"
ACCEL = "accel"
OFFSET = "offset"
POSE_OUTSIDE = "pose_outside"
REASONS = (POSITION, SCALE, RATE, ACCEL, OFFSET, POSE_OUTSIDE)


@dataclass(frozen=True)
class Box:
    """An axis-aligned rectangle of the floor."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    def contains(self, x: float, y: float, margin_m: float = 0.0) -> bool:
        """Inside the box shrunk by `margin_m` (grown, for a negative margin)."""
        return (
            self.x_min + margin_m <= x <= self.x_max - margin_m
            and self.y_min + margin_m <= y <= self.y_max - margin_m
        )

    def outward(self, x: float, y: float, margin_m: float) -> FloatArray:
        """The outward normals (summed) of the sides within `margin_m` of (x, y)."""
        n = np.zeros(2)
        if x < self.x_min + margin_m:
            n[0] -= 1.0
        if x > self.x_max - margin_m:
            n[0] += 1.0
        if y < self.y_min + margin_m:
            n[1] -= 1.0
        if y > self.y_max - margin_m:
            n[1] += 1.0
        return n


@dataclass(frozen=True)
class Envelope:
    """Every bound, resolved from the swarm file once."""

    arena: Box
    margin_m: float  # how far outside the arena an input may claim to be (noise, centres)
    robot_radius_m: float
    scale_min: float
    scale_max: float
    max_offset_m: float
    max_speed_mps: float
    max_turn_radps: float
    max_scale_rate: float
    max_accel_mps2: float
    max_turn_accel_radps2: float
    max_scale_accel: float
    disagreement: Vec4  # per component of xi: how far a neighbour may pull
    rate_disagreement: Vec4
    # A neighbour's published rate includes its consensus correction, kappa times its own
    # disagreement, which can be large while the estimates converge: allowed on top.
    consensus_slack: tuple[float, float, float]

    @classmethod
    def from_config(
        cls,
        env: EnvelopeSection,
        limits: LimitsSection,
        arena: ArenaSection | None,
        kappa: float,
    ) -> Envelope:
        if arena is None:
            b = env.no_arena_bound_m
            box = Box(-b, b, -b, b)
        else:
            box = Box(arena.x_min, arena.x_max, arena.y_min, arena.y_max)
        m = env.rate_margin
        span = math.hypot(box.x_max - box.x_min, box.y_max - box.y_min) + 2 * env.arena_margin_m
        return cls(
            arena=box,
            margin_m=env.arena_margin_m,
            robot_radius_m=limits.robot_radius_m,
            scale_min=env.scale_min,
            scale_max=env.scale_max,
            max_offset_m=env.max_offset_m,
            max_speed_mps=m * limits.max_linear_mps,
            max_turn_radps=m * limits.max_angular_radps,
            max_scale_rate=env.max_scale_rate_per_s,
            max_accel_mps2=m * limits.max_linear_accel_mps2,
            max_turn_accel_radps2=m * limits.max_angular_accel_radps2,
            max_scale_accel=env.max_scale_accel_per_s2,
            disagreement=(
                env.disagreement_m,
                env.disagreement_m,
                env.disagreement_rad,
                env.disagreement_scale,
            ),
            consensus_slack=(
                kappa * span,
                kappa * math.pi,
                kappa * (env.scale_max - env.scale_min),
            ),
            rate_disagreement=(
                env.rate_disagreement_mps,
                env.rate_disagreement_mps,
                env.rate_disagreement_radps,
                env.rate_disagreement_scale,
            ),
        )

    # ---- plausibility of inputs ----

    def check_state(
        self,
        xi: tuple[float, float, float, float],
        rate: tuple[float, float, float, float],
        accel: tuple[float, float, float, float],
        neighbour: bool = False,
    ) -> str | None:
        """A formation state (the leader's, or a `neighbour`'s estimate): why it is absurd."""
        if not _finite(xi, rate, accel):
            return POSITION
        if not self.arena.contains(xi[0], xi[1], -self.margin_m):
            return POSITION
        if not self.scale_min <= xi[3] <= self.scale_max:
            return SCALE
        slack = self.consensus_slack if neighbour else (0.0, 0.0, 0.0)
        if (
            math.hypot(rate[0], rate[1]) > self.max_speed_mps + slack[0]
            or abs(rate[2]) > self.max_turn_radps + slack[1]
            or abs(rate[3]) > self.max_scale_rate + slack[2]
        ):
            return RATE
        if (
            math.hypot(accel[0], accel[1]) > self.max_accel_mps2
            or abs(accel[2]) > self.max_turn_accel_radps2
            or abs(accel[3]) > self.max_scale_accel
        ):
            return ACCEL
        return None

    def check_offset(self, offset: tuple[float, float]) -> str | None:
        """This robot's slot in a formation template."""
        if not _finite(offset) or math.hypot(offset[0], offset[1]) > self.max_offset_m:
            return OFFSET
        return None

    def check_pose(self, x: float, y: float) -> str | None:
        """A measured pose (this robot's or another's)."""
        # No finiteness test of its own: every comparison with NaN is false and the arena's
        # bounds are finite (the config refuses infinities), so `contains` refuses both. It
        # runs for every robot of every frame.
        if not self.arena.contains(x, y, -self.margin_m):
            return POSE_OUTSIDE
        return None

    # ---- bounded influence ----

    def assess(self, n: Neighbour, own_xi: VecLike) -> Assessed:
        """`n` brought to now and compared with our own estimate, once for the whole tick."""
        gap = difference(extrapolate(n), own_xi)
        bound = self.disagreement
        beyond = any(abs(g) > b for g, b in zip(gap, bound, strict=True))
        ratio = max(abs(g) / b for g, b in zip(gap, bound, strict=True))
        return Assessed(n, gap, ratio, beyond)

    def bound_sources(
        self,
        heard: Sequence[Neighbour],
        leader: Neighbour | None,
        own_xi: VecLike,
        own_rate: VecLike,
    ) -> tuple[list[Neighbour], int]:
        """This tick's neighbours, each `bounded`, and how many lay beyond the bounds.

        The leader is not bounded (the envelope already checked it), but it counts among
        the sources that agree best.
        """
        own_xi, own_rate = vec4(own_xi), vec4(own_rate)
        assessed = [self.assess(n, own_xi) for n in heard]
        ratios = [a.ratio for a in assessed]
        if leader is not None:
            ratios.append(self.assess(leader, own_xi).ratio)
        best = min(ratios, default=1.0)
        bounded = [self.bounded(a, own_xi, own_rate, best) for a in assessed]
        return bounded, sum(a.beyond for a in assessed)

    def bounded(
        self, a: Assessed, own_xi: VecLike, own_rate: VecLike, best_ratio: float = 1.0
    ) -> Neighbour:
        """The assessed source saturated to within the disagreement bounds of our own.

        The result has age 0 (its state and rate are already carried to now). Within the
        bounds nothing changes. Beyond them, the state is clipped to the bound (one source
        pulls no harder than one at the bound), and the weight falls with the square of
        how much further off it is than the best-agreeing source (`best_ratio`, the least
        ratio among this tick's sources). While every source is far (agents that start
        apart), all keep their weight and the estimates converge; once the honest ones
        agree, a neighbour claiming the formation is elsewhere weighs next to nothing.
        """
        n = a.source
        relative = a.ratio / max(1.0, best_ratio)
        weight = n.weight / relative**2 if relative > 1.0 else n.weight
        own_xi, own_rate = vec4(own_xi), vec4(own_rate)
        xi = [
            x + min(max(g, -b), b) for x, g, b in zip(own_xi, a.gap, self.disagreement, strict=True)
        ]
        xi[THETA] = wrap_angle(xi[THETA])
        rate = [
            r + min(max(q - r, -b), b)
            for r, q, b in zip(own_rate, rate_now(n), self.rate_disagreement, strict=True)
        ]
        return Neighbour(vec4(xi), vec4(rate), 0.0, n.xi_accel, weight)

    # ---- geofence ----

    def target_inside(self, x: float, y: float) -> bool:
        """A target the robot may drive to: inside the arena by the robot's radius."""
        return _finite((x, y)) and self.arena.contains(x, y, self.robot_radius_m)

    def fence(self, x: float, y: float, theta: float, v: float) -> float:
        """The linear speed allowed at (x, y, theta): zero if it carries the robot out.

        Within the robot's radius of a side, a motion with any outward component stops.
        """
        out = self.arena.outward(x, y, self.robot_radius_m)
        if not out.any():
            return v
        along = v * (math.cos(theta) * out[0] + math.sin(theta) * out[1])
        return 0.0 if along > 0.0 else v


@dataclass(frozen=True)
class Assessed:
    """A neighbour's (or the leader's) message brought to now beside our own estimate."""

    source: Neighbour
    gap: Vec4  # its state now minus ours, the orientation wrapped
    ratio: float  # how many disagreement bounds away it is, in its worst component
    beyond: bool  # some component lies beyond its bound


def _finite(*vectors: tuple[float, ...]) -> bool:
    return all(map(math.isfinite, itertools.chain(*vectors)))


def finite_command(v: float, w: float) -> bool:
    """A command the driver may be given (a NaN or infinity anywhere means stop)."""
    return math.isfinite(v) and math.isfinite(w)


class Refusals:
    """What the envelope refused, by reason, and which inputs have stayed implausible.

    An input (`leader`, `formation`, `pose`) that was refused and not accepted since, for
    longer than the configured time, makes the agent stop with the reason.
    """

    def __init__(self, stop_after_s: float) -> None:
        self.stop_after_s = stop_after_s
        self.counts: dict[str, int] = dict.fromkeys(REASONS, 0)
        self._since: dict[str, tuple[float, str]] = {}

    def count(self, reason: str) -> None:
        self.counts[reason] = self.counts.get(reason, 0) + 1

    def refuse(self, source: str, reason: str, now: float) -> None:
        self.count(reason)
        first = self._since.get(source)
        self._since[source] = (now if first is None else first[0], reason)

    def accept(self, source: str) -> None:
        self._since.pop(source, None)

    def implausible(self, now: float) -> str | None:
        """Why the robot must stop (an input refused for too long), or None."""
        for source, (since, reason) in sorted(self._since.items()):
            if now - since > self.stop_after_s:
                return f"implausible {source} input ({reason}) for {now - since:.1f} s"
        return None
