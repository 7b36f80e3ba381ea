"""A validated formation file into a `Plan` for given robots and mode (see the package
docstring): the template's offsets, the segments laid end to end, retiming or steps, the
graph, the start poses and the notes that say what was changed and why. Pure.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from leader import shapes
from leader.feasibility import Limits, Peaks, TooSlow, kinematics, peaks, retime
from leader.formation_file._schema import (
    MODES,
    CircleTemplate,
    FlowerSegment,
    FormationError,
    FormationFile,
    GatherSpec,
    GraphSpec,
    Hold,
    LineTemplate,
    Move,
    PathSegment,
    Rotate,
    SegmentSpec,
    Spiral,
    StartsSpec,
    TurningSegment,
)
from leader.gather import GatherRule
from leader.motions import (
    Blend,
    Clock,
    Flower,
    ManySampler,
    Orbit,
    RampClock,
    Segment,
    StepClock,
    Still,
    UniformClock,
    Waypoints,
    end_of,
    soft_abs,
)
from leader.motions import Sequence as MotionSequence
from leader.reference import Plan, SegmentSpan, Vec4
from swarm import graph as graphs
from swarm.config import ArenaSection, SafetySection

if TYPE_CHECKING:
    from leader.navigate import FramePlan

MIN_SAFE_SEPARATION_M = shapes.SAFE_SPACING_M


def _template(spec: FormationFile, robots: Sequence[str]) -> shapes.Offsets:
    t = spec.template
    try:
        if isinstance(t, CircleTemplate):
            return shapes.circle(robots, t.radius, math.radians(t.phase_deg))
        if isinstance(t, LineTemplate):
            return shapes.line(robots, t.spacing, math.radians(t.angle_deg), t.first)
        return shapes.explicit(robots, t.points)
    except ValueError as exc:
        raise FormationError(f"template: {exc}") from None


def _with(
    xi: Vec4, x: float | None, y: float | None, theta: float | None, scale: float | None
) -> Vec4:
    return (
        xi[0] if x is None else x,
        xi[1] if y is None else y,
        xi[2] if theta is None else theta,
        xi[3] if scale is None else scale,
    )


@dataclass
class _Map:
    """The arena a planned path goes through, the template, and the plans already made (the
    continuous and the step sequences plan the same segment from the same pose)."""

    arena: ArenaSection | None
    safety: SafetySection
    offsets: shapes.Offsets
    planned: dict[tuple[int, Vec4], FramePlan]

    def plan(self, k: int, where: str, cur: Vec4, seg: PathSegment) -> FramePlan:
        key = (k, cur)
        if key in self.planned:
            return self.planned[key]
        if self.arena is None:
            raise FormationError(
                f"{where}: planner = {seg.planner!r} needs a map: the swarm file has no [arena]"
            )
        assert seg.to is not None
        # The planners (and scipy's graph search) load only for a file that plans a path.
        from leader.navigate import plan_frame_path

        try:
            found = plan_frame_path(
                self.arena,
                cur,
                seg.to,
                self.offsets,
                seg.speed_mps,
                seg.heading,
                seg.min_scale if seg.min_scale is not None else cur[3],
                seg.margin_m,
                seg.resolution_m,
                MIN_SAFE_SEPARATION_M,
                self.safety,
            )
        except ValueError as exc:
            raise FormationError(f"{where}: {exc}") from None
        self.planned[key] = found
        return found


def _segments(
    spec: FormationFile, n_robots: int, mode: str, default_period: float, world: _Map
) -> tuple[list[Segment], list[str]]:
    """The motion segments for `mode`, each starting where the previous one ended."""
    s0 = spec.start
    cur: Vec4 = (s0.x, s0.y, math.radians(s0.theta_deg), s0.scale)
    out: list[Segment] = []
    notes: list[str] = []
    step = mode == "step"
    for k, seg in enumerate(spec.segment, start=1):
        where = f"segment {k} ({seg.type})"
        clock: Clock
        if isinstance(seg, Hold):
            out.append(Segment("hold", Still(cur, seg.duration_s), UniformClock(seg.duration_s)))
            continue
        if isinstance(seg, Move):
            theta = None if seg.theta_deg is None else math.radians(seg.theta_deg)
            path: Any = Blend(cur, _with(cur, seg.x, seg.y, theta, seg.scale), seg.duration_s)
            clock = (
                StepClock(seg.duration_s, seg.duration_s, immediate=True)
                if step
                else UniformClock(seg.duration_s)
            )
            out.append(Segment("move", path, clock))
            cur = end_of(path)
            continue
        length = 0.0 if isinstance(seg, PathSegment) else seg.length_s
        if isinstance(seg, Rotate | Spiral):
            center = seg.center if seg.center is not None else (cur[0], cur[1])
            path = Orbit(cur, center, math.radians(seg.rate_deg_s), seg.grow_per_s, length)
            if cur[3] + seg.grow_per_s * length <= 0:
                raise FormationError(f"{where}: the scale would shrink to zero or below")
        elif isinstance(seg, FlowerSegment):
            petals = seg.petals or n_robots
            # Step mode is the report's scheme, with the exact |sin| of eq. 4.2.
            soft = 0.0 if step else seg.softness
            path = Flower(
                cur, math.radians(seg.rate_deg_s), petals, seg.base, seg.amplitude, soft, length
            )
            want = path.scale_at(cur[2])
            if not step and abs(want - cur[3]) > 1e-6:
                raise FormationError(
                    f"{where}: the flower starts at scale {want:.6g} for theta "
                    f"{math.degrees(cur[2]):.6g} deg but the frame's scale is {cur[3]:.6g}; "
                    "set the start scale or add a move segment"
                )
            if not step and seg.softness > 0:
                z = np.linspace(0.0, 1.0, 20001)
                a, _, _ = soft_abs(z, seg.softness)
                dev = float(np.max(z - a)) * seg.amplitude
                notes.append(
                    f"{where}: the cusps of |sin({petals} theta)| are rounded with a soft "
                    f"absolute value (softness {seg.softness:g}), at most {dev:.3f} scale units "
                    "from eq. 4.2 and only near each cusp"
                )
        elif seg.points is None:
            planned = world.plan(k, where, cur, seg)
            path = planned.path
            length = path.length
            assert seg.to is not None
            notes.append(
                f"{where}: planned to ({seg.to[0]:g}, {seg.to[1]:g}), {planned.length_m:.2f} m; "
                f"the robots keep {planned.min_body_clearance_m:.3f} m from every obstacle"
            )
            notes.extend(f"{where}: {n}" for n in planned.notes)
        else:
            try:
                path = Waypoints(cur, tuple(seg.points), seg.speed_mps, seg.heading)
            except ValueError as exc:
                raise FormationError(f"{where}: {exc}") from None
            length = path.length
        if step:
            clock = StepClock(length, seg.step_period_s or default_period)
        else:
            clock = RampClock(length, seg.ramp_s)
        out.append(Segment(seg.type, path, clock))
        cur = end_of(path)
    return out, notes


def _generated(g: GraphSpec, offsets: shapes.Offsets) -> tuple[list[tuple[int, int]], str]:
    """The edges of a ring lattice, k-nearest or Delaunay graph, and a note on what they are.

    k-nearest and Delaunay are taken on the template's offsets: the frame moves them by a
    rotation, a scale and a translation, which keep both who is nearest and the triangulation,
    so the graph is that of the formation wherever it goes.
    """
    n = len(offsets)
    points = shapes.offsets_array(offsets)
    if g.generator == "ring_lattice":
        assert g.k is not None
        if n < 2 * g.k + 1:
            raise FormationError(
                f"graph.k: {g.k} on each side of the ring needs at least {2 * g.k + 1} robots, "
                f"got {n}"
            )
        return graphs.ring_lattice(n, g.k), f"ring lattice, k = {g.k} on each side"
    if g.generator == "k_nearest":
        assert g.k is not None
        if n < g.k + 1:
            word = "neighbour needs" if g.k == 1 else "neighbours need"
            raise FormationError(f"graph.k: {g.k} {word} at least {g.k + 1} robots, got {n}")
        return graphs.k_nearest(points, g.k), f"{g.k} nearest in the template"
    return graphs.delaunay(points), "Delaunay triangulation of the template"


def _resolve_graph(
    g: GraphSpec, robots: Sequence[str], offsets: shapes.Offsets, name: str
) -> tuple[dict[str, object], list[str]]:
    n = len(robots)
    informed_idx = list(range(n)) if g.informed == "all" else [i - 1 for i in g.informed]
    for i in informed_idx:
        if i >= n:
            raise FormationError(f"graph.informed: agent {i + 1} does not exist with {n} robots")
    informed = [robots[i] for i in sorted(set(informed_idx))]

    def cut_off(edges: Sequence[tuple[int, int]]) -> list[int]:
        ok = graphs.reachable(graphs.adjacency(n, edges), sorted(set(informed_idx)))
        return [i for i in range(n) if i not in ok]

    def explicit(edges: Sequence[tuple[int, int]], field: str) -> dict[str, object]:
        lost = cut_off(edges)
        if lost:
            raise FormationError(
                f"{field}: agents {[i + 1 for i in lost]} have no path to an informed agent"
            )
        return {"edges": [[robots[a], robots[b]] for a, b in edges], "informed": informed}

    if g.generator == "edges":
        assert g.edges is not None
        edges = [(a - 1, b - 1) for a, b in g.edges]
        for a, b in edges:
            if a >= n or b >= n:
                raise FormationError(
                    f"graph.edges: agent {max(a, b) + 1} does not exist with {n} robots"
                )
            if a == b:
                raise FormationError(f"graph.edges: self-loop on agent {a + 1}")
        return explicit(edges, "graph"), []

    if g.generator != "erdos_renyi":
        edges, what = _generated(g, offsets)
        # Generated graphs are connected by construction; the checks stay so that a
        # generator's bug refuses the plan instead of leaving a robot without the reference.
        where = f"graph (kind = {g.generator!r})"
        adj = graphs.adjacency(n, edges)
        if not graphs.is_connected(adj):
            raise FormationError(f"{where}: the generated graph is not connected")
        resolved = explicit(edges, where)
        deg = graphs.degree(adj)
        low, high = int(deg.min()), int(deg.max())
        span = f"{low}" if low == high else f"{low} to {high}"
        return resolved, [f"{name}: graph: {what}: {len(edges)} edges, degree {span}"]

    assert g.p is not None and g.seed is not None
    notes: list[str] = []
    seed = g.seed
    for candidate in range(g.seed, g.seed + 10_000):
        if not cut_off(graphs.erdos_renyi(n, g.p, candidate)):
            seed = candidate
            break
    else:
        raise FormationError(
            f"graph: no seed from {g.seed} connects {n} robots to {informed} with p = {g.p}"
        )
    if seed != g.seed:
        notes.append(
            f"{name}: graph seed {g.seed} leaves robots without a path to an informed one "
            f"for {n} robots; using seed {seed}"
        )
    return {"random": {"p": g.p, "seed": seed}, "informed": informed}, notes


def _gather(spec: FormationFile) -> GatherRule | None:
    """The file's `[gather]`; without one, from random starts, its defaults.

    Random starts put robot i anywhere, not near slot i: in the file's order pairs of robots
    cross the formation through each other, as the built-in shapes avoid by assigning the
    nearest slots. Starts the file gives are already where the file wants the robots.
    """
    if spec.gather is not None:
        return spec.gather.rule()
    if spec.starts.kind == "random":
        return GatherSpec().rule()
    return None


def _heading(vel: np.ndarray[Any, Any]) -> float | None:
    moving = np.flatnonzero(np.hypot(vel[:, 0], vel[:, 1]) > 1e-4)
    if len(moving) == 0:
        return None
    return math.atan2(float(vel[moving[0], 1]), float(vel[moving[0], 0]))


def _starts(
    st: StartsSpec,
    reference: ManySampler,
    offsets: shapes.Offsets,
    duration: float,
) -> dict[str, tuple[float, float, float]] | None:
    robots = list(offsets)
    if st.kind == "random":
        return None
    if st.kind == "explicit":
        assert st.points is not None
        if len(st.points) != len(robots):
            raise FormationError(f"starts.points: {len(st.points)} given for {len(robots)} robots")
        return {r: (p[0], p[1], math.radians(p[2])) for r, p in zip(robots, st.points, strict=True)}
    kin = kinematics(reference, offsets, duration)
    pos, vel = kin.position, kin.velocity
    at_end = st.kind == "final"
    row = -1 if at_end else 0
    out: dict[str, tuple[float, float, float]] = {}
    for j, r in enumerate(robots):
        if st.yaw_deg is not None:
            yaw = math.radians(st.yaw_deg)
        else:
            v = vel[::-1, j] if at_end else vel[:, j]
            yaw = _heading(v) or 0.0
        out[r] = (float(pos[row, j, 0]), float(pos[row, j, 1]), yaw)
    return out


def _limit_words(before: Peaks, limits: Limits) -> str:
    m = limits.margin
    words = []
    if before.wheel_mps > m * limits.max_wheel_mps:
        words.append(f"{limits.max_wheel_mps:g} m/s per wheel")
    if before.accel_mps2 > m * limits.max_accel_mps2:
        words.append(f"{limits.max_accel_mps2:g} m/s^2")
    if before.angular_accel_radps2 > m * limits.max_angular_accel_radps2:
        words.append(f"{limits.max_angular_accel_radps2:g} rad/s^2")
    if not words:
        return "the limits"
    return ", ".join(words[:-1]) + (" and " if len(words) > 1 else "") + words[-1]


def _laps(seg: SegmentSpec) -> str:
    if isinstance(seg, TurningSegment):
        turn = abs(math.degrees(math.radians(seg.rate_deg_s) * seg.length_s))
        laps = turn / 360.0
        if laps >= 1.0 and abs(laps - round(laps)) < 1e-6:
            return " lap" if round(laps) == 1 else f" ({round(laps)} laps)"
    return ""


def _increment(seg: Segment) -> str:
    """What one step update changes, in words."""
    assert isinstance(seg.clock, StepClock)
    jet = seg.path.at(np.array([0.0, min(seg.clock.period, seg.clock.length)]))
    d = jet.value[1] - jet.value[0]
    parts = []
    if abs(d[2]) > 1e-12:
        parts.append(f"{math.degrees(d[2]):+.4g} deg")
    if math.hypot(d[0], d[1]) > 1e-12:
        parts.append(f"{math.hypot(d[0], d[1]):.4g} m")
    if abs(d[3]) > 1e-12 and not isinstance(seg.path, Flower):
        parts.append(f"scale {d[3]:+.4g}")
    if isinstance(seg.path, Flower):
        parts.append("scale from eq. 4.2 (exact |sin|)")
    return ", ".join(parts) or "no change"


@dataclass(frozen=True)
class _Timing:
    """A formation's reference on its clock, for one mode, and what that took."""

    reference: ManySampler
    after: Peaks  # the targets' peaks as they will be followed
    spans: list[SegmentSpan]
    notes: list[str]
    retimed_from: float | None = None


def build_plan(
    spec: FormationFile,
    robots: Sequence[str],
    mode: str | None = None,
    arena: ArenaSection | None = None,
    safety: SafetySection | None = None,
) -> Plan:
    """The plan of `spec` for these robots, in `mode` (default: the file's own); a planned
    path segment goes through `arena` (the swarm file's map), keeping the robots as far
    apart as the agents' `safety` filter (the swarm file's) needs while they drive."""
    name = spec.name or "formation"
    mode = mode or spec.mode
    if mode not in MODES:
        raise FormationError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    robots = list(robots)
    if len(set(robots)) != len(robots):
        raise FormationError("robot names must be distinct")
    offsets = _template(spec, robots)
    limits = spec.limits.limits()
    notes: list[str] = []
    world = _Map(arena, safety or SafetySection(), offsets, {})

    try:
        cont_segs, seg_notes = _segments(spec, len(robots), "continuous", spec.step.period_s, world)
        continuous = MotionSequence(name, tuple(cont_segs))
    except ValueError as exc:
        raise FormationError(f"{name}: {exc}") from None
    nominal = continuous.duration_s
    assert nominal is not None

    graph: dict[str, object] | None = None
    if spec.graph is not None:
        graph, graph_notes = _resolve_graph(spec.graph, robots, offsets, name)
        notes.extend(graph_notes)

    if mode == "continuous":
        notes.extend(f"{name}: {n}" for n in seg_notes)
        timing = _continuous_timing(name, spec, cont_segs, continuous, offsets, limits)
    else:
        timing = _step_timing(name, spec, len(robots), continuous, offsets, limits, world)
    notes.extend(timing.notes)

    duration = timing.reference.duration_s
    assert duration is not None
    after = timing.after
    spacing = shapes.standing_spacing(safety)
    if shapes.too_close(after.min_separation_m, spacing):
        notes.append(
            f"{name}: WARNING: two targets come within {after.min_separation_m:.3f} m "
            f"(two robots need {spacing} m)"
        )
    moving_spans = [s for s, seg in zip(timing.spans, cont_segs, strict=True) if seg.moves]
    steady_after = moving_spans[0].start_s if moving_spans else None
    starts = _starts(spec.starts, continuous, offsets, nominal)
    return Plan(
        name=name,
        reference=timing.reference,
        offsets=offsets,
        graph=graph,
        starts=starts,
        duration_s=duration,
        notes=tuple(notes),
        mode=mode,
        steady_after_s=steady_after,
        retimed_from_s=timing.retimed_from,
        segments=tuple(timing.spans),
        description=spec.description,
        gather=_gather(spec),
        min_separation_m=after.min_separation_m,
        safe_spacing_m=spacing,
    )


def _continuous_timing(
    name: str,
    spec: FormationFile,
    cont_segs: list[Segment],
    continuous: MotionSequence,
    offsets: shapes.Offsets,
    limits: Limits,
) -> _Timing:
    """Smooth clocks, retimed against the robots' limits unless the file says not to."""
    nominal = continuous.duration_s
    assert nominal is not None
    notes: list[str] = []
    spans: list[SegmentSpan] = []
    moves = any(s.moves for s in cont_segs)
    if not (spec.limits.retime and moves):
        after = peaks(continuous, offsets, nominal, limits)
        t = 0.0
        for seg in cont_segs:
            spans.append(SegmentSpan(seg.kind, t, t + (seg.duration_s or 0.0)))
            t += seg.duration_s or 0.0
        if moves and after.ratio(limits) > limits.margin:
            notes.append(
                f"{name}: WARNING: not retimed (limits.retime = false) and it needs "
                f"{after.wheel_mps:.2f} m/s per wheel, {after.accel_mps2:.2f} m/s^2"
            )
        return _Timing(continuous, after, spans, notes)

    try:
        rt = retime(name, continuous, offsets, limits)
    except TooSlow as exc:
        raise FormationError(f"{name}: {exc}") from None
    after = rt.after
    for seg, spec_seg, t0 in zip(cont_segs, spec.segment, continuous.starts, strict=True):
        d = seg.duration_s or 0.0
        a, b = rt.retimed(t0), rt.retimed(t0 + d)
        spans.append(SegmentSpan(seg.kind, a, b))
        if seg.moves and b - a > d + 0.05:
            notes.append(
                f"{name}: {seg.kind}{_laps(spec_seg)} {d:.1f} s -> {b - a:.1f} s "
                f"to stay under {_limit_words(rt.before, limits)} "
                f"({limits.margin:.0%} margin)"
            )
    retimed_from: float | None = None
    if rt.changed:
        retimed_from = nominal
        notes.append(
            f"{name}: retimed {nominal:.1f} s -> {rt.duration_s:.1f} s "
            f"(slowest x{rt.slowest:.2f}); unretimed it would need "
            f"{rt.before.wheel_mps:.2f} m/s per wheel, {rt.before.accel_mps2:.2f} m/s^2; "
            f"now at most {after.wheel_mps:.3f} m/s, {after.accel_mps2:.2f} m/s^2, "
            f"{after.angular_accel_radps2:.2f} rad/s^2"
        )
    else:
        notes.append(
            f"{name}: feasible as given, no retiming (at most "
            f"{after.wheel_mps:.3f} m/s per wheel, {after.accel_mps2:.2f} m/s^2)"
        )
    if not rt.within:
        notes.append(
            f"{name}: WARNING: retiming could not bring {after.worst_robot} within "
            f"{limits.margin:.0%} of its limits near t = {after.worst_at_s:.1f} s"
        )
    return _Timing(rt.reference, after, spans, notes, retimed_from)


def _step_timing(
    name: str,
    spec: FormationFile,
    n_robots: int,
    continuous: MotionSequence,
    offsets: shapes.Offsets,
    limits: Limits,
    world: _Map,
) -> _Timing:
    """The report's scheme: the frame jumps every period, rates zero, no retiming."""
    nominal = continuous.duration_s
    assert nominal is not None
    try:
        step_segs, _ = _segments(spec, n_robots, "step", spec.step.period_s, world)
        stepped = MotionSequence(name, tuple(step_segs))
    except ValueError as exc:
        raise FormationError(f"{name}: {exc}") from None
    after = peaks(continuous, offsets, nominal, limits)
    notes: list[str] = []
    spans: list[SegmentSpan] = []
    stepped_moves = False
    for seg, t0 in zip(step_segs, stepped.starts, strict=True):
        spans.append(SegmentSpan(seg.kind, t0, t0 + (seg.duration_s or 0.0)))
        if seg.kind == "move":
            notes.append(
                f"{name}: move jumps to its pose at t = {t0:g} s (the report's formation switch)"
            )
        elif isinstance(seg.clock, StepClock):
            stepped_moves = True
            notes.append(
                f"{name}: {seg.kind} in {seg.clock.updates()} step updates every "
                f"{seg.clock.period:g} s of {_increment(seg)} (the report's scheme: "
                "rates 0, not retimed)"
            )
    if stepped_moves:
        notes.append(
            f"{name}: step mode; followed continuously at this pace the targets would "
            f"need {after.speed_mps:.2f} m/s ({after.wheel_mps:.2f} m/s per wheel, limit "
            f"{limits.max_wheel_mps:g})"
        )
    return _Timing(stepped, after, spans, notes)
