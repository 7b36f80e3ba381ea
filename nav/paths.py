"""Geometric paths: densely sampled polylines whose corners are rounded where the map allows.

`smooth` replaces each corner of a collision-free polyline by the largest circular fillet
(up to `max_radius_m`) that keeps the required clearance everywhere on the arc; a corner
with no room left (or a U-turn) stays sharp, and the robot turns in place there. The result
has a continuous heading between sharp corners and a curvature of 0 on lines and 1/r on
arcs, which is what `nav.quintic.retime` needs to respect the wheel limits.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from nav.map import ObstacleMap
from swarm.geometry import FloatArray

SAMPLE_STEP_M = 0.01
_MIN_TURN_RAD = 1e-6
# Fillet radii tried, as fractions of the largest that fits: each 20 % below the last.
_RADIUS_LADDER = 0.8 ** np.arange(24)
_MIN_RADIUS_M = 1e-3


@dataclass(frozen=True)
class PathSamples:
    """Arc length s, position, heading and signed curvature, in pieces split at sharp corners.

    `breaks` holds the index where each piece after the first starts; the sample before a
    break and the break itself are the same point with two headings.
    """

    s: FloatArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    curvature: FloatArray
    breaks: tuple[int, ...] = ()

    @property
    def length_m(self) -> float:
        return float(self.s[-1]) if len(self.s) else 0.0

    @property
    def points(self) -> FloatArray:
        return np.column_stack([self.x, self.y])

    @property
    def sharp_corners(self) -> int:
        return len(self.breaks)

    def pieces(self) -> Iterator[slice]:
        starts = [0, *self.breaks]
        ends = [*self.breaks, len(self.s)]
        for a, b in zip(starts, ends, strict=True):
            if b > a:
                yield slice(a, b)


def polyline_length(points: FloatArray) -> float:
    p = np.asarray(points, dtype=np.float64)
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) if len(p) > 1 else 0.0


def _line(a: FloatArray, b: FloatArray, step: float, include_end: bool) -> FloatArray:
    n = max(1, math.ceil(float(np.linalg.norm(b - a)) / step))
    u = np.linspace(0.0, 1.0, n + 1)
    if not include_end:
        u = u[:-1]
    return np.asarray(a + u[:, None] * (b - a), dtype=np.float64)


@dataclass(frozen=True)
class _Fillet:
    t1: FloatArray  # where the arc leaves the incoming line
    t2: FloatArray  # where it joins the outgoing line
    centre: FloatArray
    radius: float
    start_angle: float
    sweep: float  # signed: > 0 counter-clockwise

    def sample(self, step: float) -> FloatArray:
        n = max(2, math.ceil(abs(self.sweep) * self.radius / step) + 1)
        a = self.start_angle + np.linspace(0.0, self.sweep, n)
        return np.column_stack(
            [self.centre[0] + self.radius * np.cos(a), self.centre[1] + self.radius * np.sin(a)]
        )


def _fillets(p_prev: FloatArray, p: FloatArray, p_next: FloatArray, radii: FloatArray) -> _Fillets:
    """The fillets of one corner for each radius: they differ only by scale about the corner."""
    u_in = (p - p_prev) / np.linalg.norm(p - p_prev)
    u_out = (p_next - p) / np.linalg.norm(p_next - p)
    cross = float(u_in[0] * u_out[1] - u_in[1] * u_out[0])
    turn = math.atan2(cross, float(np.dot(u_in, u_out)))
    side = 1.0 if turn > 0 else -1.0
    r = np.asarray(radii, dtype=np.float64).reshape(-1, 1)
    t = r * math.tan(abs(turn) / 2)
    t1 = p - t * u_in
    t2 = p + t * u_out
    normal = side * np.array([-u_in[1], u_in[0]])
    centre = t1 + r * normal
    # The arc starts where the radius from its centre is -normal, whatever the radius.
    start = math.atan2(-normal[1], -normal[0])
    return _Fillets(t1, t2, centre, r[:, 0], start, turn)


@dataclass(frozen=True)
class _Fillets:
    t1: FloatArray  # (k, 2)
    t2: FloatArray
    centre: FloatArray
    radius: FloatArray  # (k,)
    start_angle: float
    sweep: float

    def pick(self, k: int) -> _Fillet:
        return _Fillet(
            self.t1[k],
            self.t2[k],
            self.centre[k],
            float(self.radius[k]),
            self.start_angle,
            self.sweep,
        )


def _fillet(p_prev: FloatArray, p: FloatArray, p_next: FloatArray, radius: float) -> _Fillet:
    return _fillets(p_prev, p, p_next, np.array([radius])).pick(0)


def _turn_angle(p_prev: FloatArray, p: FloatArray, p_next: FloatArray) -> float:
    a, b = p - p_prev, p_next - p
    return abs(math.atan2(float(a[0] * b[1] - a[1] * b[0]), float(np.dot(a, b))))


def smooth(
    points: FloatArray,
    obstacles: ObstacleMap | None,
    clearance_m: float,
    max_radius_m: float = 0.5,
    max_turn_rad: float = math.radians(150.0),
    step_m: float = SAMPLE_STEP_M,
) -> PathSamples:
    """Densely sampled path through `points`, corners filleted within `clearance_m`.

    Without a map (`obstacles=None`) every fillet takes its largest geometric radius.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    keep = np.ones(len(p), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-9
    p = p[keep]
    if len(p) < 2:
        return _assemble([p[:1]], [np.zeros(1)], [], step_m)
    lengths = np.linalg.norm(np.diff(p, axis=0), axis=1)
    fillets: list[_Fillet | None] = []
    for i in range(1, len(p) - 1):
        turn = _turn_angle(p[i - 1], p[i], p[i + 1])
        if turn < _MIN_TURN_RAD:
            fillets.append(None)
            continue
        if turn > max_turn_rad:
            fillets.append(None)
            continue
        # Each segment shared by two corners gives each at most half its length.
        avail_in = lengths[i - 1] * (1.0 if i == 1 else 0.5)
        avail_out = lengths[i] * (1.0 if i == len(p) - 2 else 0.5)
        r_max = min(max_radius_m, min(avail_in, avail_out) / math.tan(turn / 2))
        fillets.append(
            _best_fillet(p[i - 1], p[i], p[i + 1], r_max, obstacles, clearance_m, step_m)
        )
    chunks: list[FloatArray] = []
    curv: list[FloatArray] = []
    break_after: list[int] = []
    cursor = p[0]
    for i in range(1, len(p)):
        f = fillets[i - 1] if i < len(p) - 1 else None
        corner = (
            i < len(p) - 1 and f is None and _turn_angle(p[i - 1], p[i], p[i + 1]) >= _MIN_TURN_RAD
        )
        end = f.t1 if f is not None else p[i]
        line = _line(cursor, end, step_m, include_end=f is None)
        chunks.append(line)
        curv.append(np.zeros(len(line)))
        if f is not None:
            arc = f.sample(step_m)
            chunks.append(arc)
            curv.append(np.full(len(arc), math.copysign(1.0 / f.radius, f.sweep)))
            cursor = f.t2
        else:
            cursor = p[i]
        if corner:
            break_after.append(len(chunks))
    return _assemble(chunks, curv, break_after, step_m)


def _best_fillet(
    p_prev: FloatArray,
    p: FloatArray,
    p_next: FloatArray,
    r_max: float,
    obstacles: ObstacleMap | None,
    clearance_m: float,
    step_m: float,
) -> _Fillet | None:
    """The largest of a geometric ladder of radii (down from r_max) whose arc keeps clear.

    One clearance query for the whole ladder: every candidate arc sampled with the same
    number of points, half a sample step apart on the largest.
    """
    if r_max <= _MIN_RADIUS_M:
        return None
    if obstacles is None:
        return _fillet(p_prev, p, p_next, r_max)
    ladder = r_max * _RADIUS_LADDER
    radii = np.asarray(ladder[ladder > _MIN_RADIUS_M], dtype=np.float64)
    arcs = _fillets(p_prev, p, p_next, radii)
    n = max(2, math.ceil(abs(arcs.sweep) * r_max / (step_m / 2)) + 1)
    angles = arcs.start_angle + np.linspace(0.0, 1.0, n) * arcs.sweep
    pts = np.stack(
        [
            arcs.centre[:, 0:1] + radii[:, None] * np.cos(angles),
            arcs.centre[:, 1:2] + radii[:, None] * np.sin(angles),
        ],
        axis=-1,
    ).reshape(-1, 2)
    # Clearance is 1-Lipschitz: every point of an arc is within half a sample spacing (of
    # arc length) of a checked one, so that much more clearance covers the whole arc.
    spacing = np.abs(arcs.sweep) * radii / (n - 1)
    needed = clearance_m + 0.5 * spacing + 1e-9
    least = obstacles.clearance(pts, cap=float(needed.max())).reshape(len(radii), n).min(axis=1)
    good = np.flatnonzero(least >= needed)
    return arcs.pick(int(good[0])) if len(good) else None


def _assemble(
    chunks: list[FloatArray], curv: list[FloatArray], break_after: list[int], step_m: float
) -> PathSamples:
    """Concatenate the sampled lines and arcs; a sharp corner repeats its point."""
    pts_list: list[FloatArray] = []
    k_list: list[FloatArray] = []
    breaks: list[int] = []
    count = 0
    last: FloatArray | None = None
    for n, (c, k) in enumerate(zip(chunks, curv, strict=True)):
        repeated = last is not None and len(c) and np.linalg.norm(c[0] - last) < 1e-9
        if repeated and n not in break_after:
            c, k = c[1:], k[1:]
        if n in break_after:
            breaks.append(count)
        if len(c):
            pts_list.append(c)
            k_list.append(k)
            count += len(c)
            last = c[-1]
    pts = np.concatenate(pts_list) if pts_list else np.zeros((0, 2))
    kappa = np.concatenate(k_list) if k_list else np.zeros(0)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    heading = _headings(pts, seg, breaks)
    return PathSamples(s, pts[:, 0].copy(), pts[:, 1].copy(), heading, kappa, tuple(breaks))


def _headings(pts: FloatArray, seg: FloatArray, breaks: list[int]) -> FloatArray:
    """Heading of the motion leaving each sample; the last sample of a piece keeps the one
    it arrived with, and a sample with no motion either way keeps the previous heading."""
    n = len(pts)
    is_break = np.zeros(n, dtype=bool)
    is_break[breaks] = True
    moves_on = np.zeros(n, dtype=bool)
    moves_on[:-1] = seg > 1e-12
    came = np.zeros(n, dtype=bool)
    came[1:] = seg > 1e-12
    next_in_piece = np.zeros(n, dtype=bool)
    next_in_piece[:-1] = ~is_break[1:]
    forward = moves_on & next_in_piece
    backward = ~forward & came & ~is_break
    forward |= ~backward & moves_on
    d = np.zeros((n, 2))
    step = np.diff(pts, axis=0)
    d[:-1][forward[:-1]] = step[forward[:-1]]
    d[1:][backward[1:]] = step[backward[1:]]
    known = forward | backward
    own = np.arctan2(d[:, 1], d[:, 0])
    last = np.maximum.accumulate(np.where(known, np.arange(n), -1))
    return np.asarray(np.where(last >= 0, own[np.maximum(last, 0)], 0.0), dtype=np.float64)
