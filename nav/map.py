"""The obstacle map: exact clearance to circles, polygons and the arena walls, and the grid.

Clearance is the signed distance from a point to the nearest obstacle surface or wall:
positive in free space, negative inside an obstacle or outside the bounds. Every query is
vectorised over points (numpy); circles and polygons are exact, never rasterised.

Most queries only need to know whether the clearance reaches some threshold (a grid's
blocking radius, a path's inflation). They pass it as `cap`: the answer is then
min(clearance, cap), still exact, and a polygon is measured only from the points or segments
inside its bounding box grown by `cap` (the box's distance bounds the polygon's from below).
That is what makes a 10 m x 10 m grid at 5 cm cheap: each polygon sees the few hundred cells
around it instead of all 40 000.

The occupancy grid marks a cell blocked when its centre is closer than the inflation radius
plus half a cell diagonal to anything. The extra half diagonal makes the grid conservative:
clearance is 1-Lipschitz, so every point of a move between two free neighbouring centres
(8-connected) keeps at least the inflation radius, and a grid path is safe as drawn.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from swarm.config import ArenaSection
from swarm.geometry import FloatArray

BoolArray = np.ndarray[tuple[int, ...], np.dtype[np.bool_]]
# Chunk rows so a (points x edges) temporary stays around a few MB.
_CHUNK_CELLS = 400_000


def _as_points(points: FloatArray | Sequence[Sequence[float]]) -> FloatArray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1:
        p = p.reshape(1, 2)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points must have shape (n, 2), not {p.shape}")
    return p


def point_segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """|p - nearest point of segment ab|, broadcasting p (n, 1, 2) against a, b (m, 2)."""
    abx, aby = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    apx, apy = p[..., 0] - a[..., 0], p[..., 1] - a[..., 1]
    length2 = abx * abx + aby * aby
    t = np.clip((apx * abx + apy * aby) / np.where(length2 > 0, length2, 1.0), 0.0, 1.0)
    return np.asarray(np.hypot(apx - t * abx, apy - t * aby), dtype=np.float64)


def _cross(o: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(
        (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1])
        - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0]),
        dtype=np.float64,
    )


def segments_cross(p0: FloatArray, p1: FloatArray, a: FloatArray, b: FloatArray) -> BoolArray:
    """Whether segments p0p1 (n, 1, 2) and ab (m, 2) intersect, touching included."""
    d1 = _cross(a, b, p0)
    d2 = _cross(a, b, p1)
    d3 = _cross(p0, p1, a)
    d4 = _cross(p0, p1, b)
    proper = (d1 * d2 < 0) & (d3 * d4 < 0)

    def on(o: FloatArray, c: FloatArray, q: FloatArray, d: FloatArray) -> BoolArray:
        lo = np.minimum(o, c) - 1e-12
        hi = np.maximum(o, c) + 1e-12
        inside = np.all((q >= lo) & (q <= hi), axis=-1)
        return np.asarray((np.abs(d) < 1e-12) & inside, dtype=np.bool_)

    touching = on(a, b, p0, d1) | on(a, b, p1, d2) | on(p0, p1, a, d3) | on(p0, p1, b, d4)
    return np.asarray(proper | touching, dtype=np.bool_)


@dataclass(frozen=True)
class Polygon:
    """A simple polygon, vertices counter-clockwise (normalised on construction)."""

    vertices: FloatArray

    def __post_init__(self) -> None:
        v = _as_points(self.vertices)
        x, y = v[:, 0], v[:, 1]
        twice_area = float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        if abs(twice_area) < 1e-12:
            raise ValueError("polygon has no area")
        object.__setattr__(self, "vertices", v if twice_area > 0 else v[::-1].copy())

    @cached_property
    def edges(self) -> tuple[FloatArray, FloatArray]:
        return self.vertices, np.roll(self.vertices, -1, axis=0)

    @cached_property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """The bounding box's lower-left and upper-right corners."""
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def contains(self, points: FloatArray) -> BoolArray:
        """Even-odd rule; points on the boundary may go either way (their distance is 0)."""
        p = _as_points(points)[:, None, :]
        a, b = self.edges
        straddles = (a[:, 1] > p[..., 1]) != (b[:, 1] > p[..., 1])
        dy = np.where(b[:, 1] != a[:, 1], b[:, 1] - a[:, 1], 1.0)
        x_at = a[:, 0] + (p[..., 1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / dy
        crossings = straddles & (p[..., 0] < x_at)
        return np.asarray(np.count_nonzero(crossings, axis=1) % 2 == 1, dtype=np.bool_)

    def signed_distance(self, points: FloatArray) -> FloatArray:
        p = _as_points(points)
        a, b = self.edges
        d = point_segment_distance(p[:, None, :], a, b).min(axis=1)
        return np.asarray(np.where(self.contains(p), -d, d), dtype=np.float64)

    def nearest(self, points: FloatArray) -> FloatArray:
        """The nearest boundary point to each point."""
        p = _as_points(points)[:, None, :]
        a, b = self.edges
        ab = b - a
        t = np.clip(np.einsum("nmi,mi->nm", p - a, ab) / np.einsum("mi,mi->m", ab, ab), 0, 1)
        q = a + t[..., None] * ab
        k = np.argmin(np.linalg.norm(p - q, axis=-1), axis=1)
        return np.asarray(q[np.arange(len(k)), k], dtype=np.float64)

    def convex_vertices(self) -> BoolArray:
        """Vertices where the interior angle is under 180 degrees (the ones a path wraps)."""
        v = self.vertices
        return np.asarray(
            _cross(np.roll(v, 1, axis=0), v, np.roll(v, -1, axis=0)) > 0, dtype=np.bool_
        )


@dataclass(frozen=True)
class _PolygonSet:
    """Every polygon's edges in one array, so that a query over all of them is a handful of
    numpy operations (per-polygon results by `reduceat` over each polygon's run of edges)."""

    a: FloatArray  # (E, 2) edge starts, which are the vertices
    b: FloatArray  # (E, 2) edge ends
    starts: np.ndarray[tuple[int, ...], np.dtype[np.intp]]  # (P,) each polygon's first edge
    lo: FloatArray  # (P, 2) bounding boxes
    hi: FloatArray

    @classmethod
    def of(cls, polygons: Sequence[Polygon]) -> _PolygonSet:
        counts = [len(q.vertices) for q in polygons]
        return cls(
            np.vstack([q.edges[0] for q in polygons]),
            np.vstack([q.edges[1] for q in polygons]),
            np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp),
            np.array([q.vertices.min(axis=0) for q in polygons]),
            np.array([q.vertices.max(axis=0) for q in polygons]),
        )

    @property
    def chunk(self) -> int:
        """Rows per chunk, so a (rows x edges) temporary stays around a few MB."""
        return max(1, _CHUNK_CELLS // len(self.a))

    def near_points(self, p: FloatArray, cap: float) -> BoolArray:
        """Points that may be within `cap` of some polygon (its bounding box grown by cap)."""
        x, y = p[:, 0:1], p[:, 1:2]
        lo, hi = self.lo - cap, self.hi + cap
        near = (x >= lo[:, 0]) & (x <= hi[:, 0]) & (y >= lo[:, 1]) & (y <= hi[:, 1])
        return np.asarray(near.any(axis=1), dtype=np.bool_)

    def near_segments(self, a: FloatArray, b: FloatArray, cap: float) -> BoolArray:
        """Segments that may come within `cap` of some polygon."""
        lo, hi = self.lo - cap, self.hi + cap
        top, bottom = np.maximum(a, b), np.minimum(a, b)
        near = (
            (top[:, 0:1] >= lo[:, 0])
            & (bottom[:, 0:1] <= hi[:, 0])
            & (top[:, 1:2] >= lo[:, 1])
            & (bottom[:, 1:2] <= hi[:, 1])
        )
        return np.asarray(near.any(axis=1), dtype=np.bool_)

    def contains(self, p: FloatArray) -> BoolArray:
        """(n, P): even-odd rule per polygon, as `Polygon.contains`."""
        a, b = self.a, self.b
        py = p[:, 1:2]
        straddles = (a[:, 1] > py) != (b[:, 1] > py)
        dy = np.where(b[:, 1] != a[:, 1], b[:, 1] - a[:, 1], 1.0)
        x_at = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / dy
        crossings = (straddles & (p[:, 0:1] < x_at)).astype(np.int32)
        return np.asarray(np.add.reduceat(crossings, self.starts, axis=1) % 2 == 1, dtype=np.bool_)

    def signed_distance(self, p: FloatArray) -> FloatArray:
        """(n,): the smallest signed distance to any polygon."""
        out = np.empty(len(p))
        for i in range(0, len(p), self.chunk):
            q = p[i : i + self.chunk]
            d = np.minimum.reduceat(
                point_segment_distance(q[:, None, :], self.a, self.b), self.starts, axis=1
            )
            out[i : i + self.chunk] = np.where(self.contains(q), -d, d).min(axis=1)
        return out

    def segment_clearance(self, a: FloatArray, b: FloatArray) -> FloatArray:
        """(n,): per segment, the smallest over polygons of: its distance to the polygon, 0 if
        it crosses an edge, minus that distance if an end is inside."""
        out = np.empty(len(a))
        for i in range(0, len(a), self.chunk):
            pa, pb = a[i : i + self.chunk, None, :], b[i : i + self.chunk, None, :]
            hit = np.logical_or.reduceat(
                segments_cross(pa, pb, self.a, self.b), self.starts, axis=1
            )
            d = np.minimum(
                np.minimum(
                    point_segment_distance(pa, self.a, self.b),
                    point_segment_distance(pb, self.a, self.b),
                ),
                point_segment_distance(self.a[None, :, :], pa, pb),
            )
            d = np.minimum.reduceat(d, self.starts, axis=1)
            inside = self.contains(pa[:, 0]) | self.contains(pb[:, 0])
            v = np.where(hit | inside, np.where(inside, -d, 0.0), d)
            out[i : i + self.chunk] = v.min(axis=1)
        return out


@dataclass(frozen=True)
class ObstacleMap:
    """Bounds (the walls) and static obstacles, in metres in the mocap frame."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    circles: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))  # rows cx, cy, r
    polygons: tuple[Polygon, ...] = ()

    def __post_init__(self) -> None:
        if not (self.x_max > self.x_min and self.y_max > self.y_min):
            raise ValueError("bounds need x_min < x_max and y_min < y_max")
        c = np.asarray(self.circles, dtype=np.float64).reshape(-1, 3)
        if np.any(c[:, 2] <= 0):
            raise ValueError("circle radii must be > 0")
        object.__setattr__(self, "circles", c)

    @classmethod
    def from_arena(cls, arena: ArenaSection) -> ObstacleMap:
        return cls(
            arena.x_min,
            arena.x_max,
            arena.y_min,
            arena.y_max,
            np.array([(*c.center, c.radius_m) for c in arena.circles]).reshape(-1, 3),
            tuple(Polygon(np.array(p.points, dtype=np.float64)) for p in arena.polygons),
        )

    def with_circles(self, centres: Iterable[Sequence[float]], radius_m: float) -> ObstacleMap:
        """This map plus round obstacles, e.g. other robots standing at `centres`."""
        extra = np.array([(float(c[0]), float(c[1]), radius_m) for c in centres]).reshape(-1, 3)
        return ObstacleMap(
            self.x_min,
            self.x_max,
            self.y_min,
            self.y_max,
            np.vstack([self.circles, extra]),
            self.polygons,
        )

    @property
    def width(self) -> float:
        return self.x_max - self.x_min

    @property
    def height(self) -> float:
        return self.y_max - self.y_min

    @property
    def obstacle_count(self) -> int:
        return len(self.circles) + len(self.polygons)

    # ---- points ----

    def wall_clearance(self, points: FloatArray) -> FloatArray:
        p = _as_points(points)
        return np.asarray(
            np.minimum(
                np.minimum(p[:, 0] - self.x_min, self.x_max - p[:, 0]),
                np.minimum(p[:, 1] - self.y_min, self.y_max - p[:, 1]),
            ),
            dtype=np.float64,
        )

    @cached_property
    def _polygon_set(self) -> _PolygonSet | None:
        return _PolygonSet.of(self.polygons) if self.polygons else None

    def obstacle_clearance(self, points: FloatArray, cap: float = math.inf) -> FloatArray:
        """Signed distance to the nearest obstacle surface, min'ed with `cap` (module doc)."""
        p = _as_points(points)
        out = np.full(len(p), cap, dtype=np.float64)
        if len(self.circles):
            c = self.circles
            d = np.hypot(p[:, 0:1] - c[:, 0], p[:, 1:2] - c[:, 1]) - c[:, 2]
            out = np.minimum(out, d.min(axis=1))
        polys = self._polygon_set
        if polys is not None and len(p):
            near = polys.near_points(p, cap)
            if near.all():
                out = np.minimum(out, polys.signed_distance(p))
            elif near.any():
                out[near] = np.minimum(out[near], polys.signed_distance(p[near]))
        return out

    def clearance(self, points: FloatArray, cap: float = math.inf) -> FloatArray:
        """Signed distance to the nearest obstacle or wall, min'ed with `cap`; chunked."""
        p = _as_points(points)
        edges = max(1, len(self.circles) + sum(len(q.vertices) for q in self.polygons))
        step = max(1, _CHUNK_CELLS // edges)
        parts = [
            np.minimum(
                self.wall_clearance(p[i : i + step]),
                self.obstacle_clearance(p[i : i + step], cap),
            )
            for i in range(0, len(p), step)
        ]
        return np.concatenate(parts) if parts else np.zeros(0)

    def repulsors(self, point: FloatArray | Sequence[float]) -> tuple[FloatArray, FloatArray]:
        """Per obstacle and per wall: distance from `point` to it, and the unit vector away.

        Rows are the circles, then the polygons, then the four walls (x_min, x_max, y_min,
        y_max). Inside an obstacle the distance is negative and the vector still points out.
        """
        p = np.asarray(point, dtype=np.float64).reshape(2)
        dists: list[float] = []
        dirs: list[FloatArray] = []
        for cx, cy, r in self.circles:
            v = p - (cx, cy)
            n = float(np.hypot(*v))
            dists.append(n - r)
            dirs.append(v / n if n > 1e-12 else np.array([1.0, 0.0]))
        for poly in self.polygons:
            q = poly.nearest(p)[0]
            v = p - q
            n = float(np.hypot(*v))
            inside = bool(poly.contains(p)[0])
            dists.append(-n if inside else n)
            u = v / n if n > 1e-12 else np.array([1.0, 0.0])
            dirs.append(-u if inside else u)
        walls = (
            (p[0] - self.x_min, (1.0, 0.0)),
            (self.x_max - p[0], (-1.0, 0.0)),
            (p[1] - self.y_min, (0.0, 1.0)),
            (self.y_max - p[1], (0.0, -1.0)),
        )
        for d, u in walls:
            dists.append(float(d))
            dirs.append(np.array(u))
        return np.array(dists), np.array(dirs).reshape(-1, 2)

    # ---- segments ----

    def segment_clearance(self, a: FloatArray, b: FloatArray, cap: float = math.inf) -> FloatArray:
        """Smallest clearance along each segment a[k]-b[k], min'ed with `cap` (module doc).

        Exact wherever it is positive; a segment that touches or enters an obstacle gets a
        value <= 0 (the deepest endpoint's, or 0), which is all a collision test needs.
        """
        a = _as_points(a)
        b = _as_points(b)
        # The walls' clearance is linear along a segment, so its minimum is at an end.
        out = np.minimum(np.minimum(self.wall_clearance(a), self.wall_clearance(b)), cap)
        if len(self.circles):
            c = self.circles
            d = point_segment_distance(c[None, :, :2], a[:, None, :], b[:, None, :])
            out = np.minimum(out, (d - c[None, :, 2]).min(axis=1))
        polys = self._polygon_set
        if polys is not None and len(a):
            near = polys.near_segments(a, b, cap)
            if near.all():
                out = np.minimum(out, polys.segment_clearance(a, b))
            elif near.any():
                out[near] = np.minimum(out[near], polys.segment_clearance(a[near], b[near]))
        return out

    def polyline_clearance(self, points: FloatArray) -> float:
        """Smallest clearance along a polyline (exact where positive)."""
        p = _as_points(points)
        if len(p) == 1:
            return float(self.clearance(p)[0])
        return float(self.segment_clearance(p[:-1], p[1:]).min())


@dataclass(frozen=True)
class OccupancyGrid:
    """Cells of `resolution` metres; cell (row, col) has its centre at origin + (col, row) * res."""

    origin: tuple[float, float]
    resolution: float
    inflation_m: float
    # (rows, cols): each cell centre's exact clearance, capped at the blocking radius
    # (inflation + half a cell diagonal): the grid needs nothing above it.
    clearance: FloatArray
    blocked: BoolArray  # (rows, cols)

    @property
    def shape(self) -> tuple[int, int]:
        rows, cols = self.blocked.shape
        return int(rows), int(cols)

    def centre(self, row: int, col: int) -> tuple[float, float]:
        return (
            self.origin[0] + col * self.resolution,
            self.origin[1] + row * self.resolution,
        )

    def centres(self, cells: FloatArray | Sequence[tuple[int, int]]) -> FloatArray:
        rc = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
        return np.column_stack(
            [
                self.origin[0] + rc[:, 1] * self.resolution,
                self.origin[1] + rc[:, 0] * self.resolution,
            ]
        )

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """The cell whose square contains (x, y), clamped to the grid."""
        rows, cols = self.shape
        col = round((x - self.origin[0]) / self.resolution)
        row = round((y - self.origin[1]) / self.resolution)
        return min(max(row, 0), rows - 1), min(max(col, 0), cols - 1)


def build_grid(obstacles: ObstacleMap, resolution: float, inflation_m: float) -> OccupancyGrid:
    """The occupancy grid of `obstacles`, inflated by `inflation_m` (robot radius + margin).

    Each obstacle is measured exactly, but only on the window of cells within the blocking
    radius of its bounding box: a cell outside every window is free of all obstacles, and
    only the walls (two 1-D distances) are computed everywhere.
    """
    if not resolution > 0:
        raise ValueError("grid resolution must be > 0")
    if inflation_m < 0:
        raise ValueError("inflation must be >= 0")
    cols = math.floor(obstacles.width / resolution) + 1
    rows = math.floor(obstacles.height / resolution) + 1
    xs = obstacles.x_min + resolution * np.arange(cols)
    ys = obstacles.y_min + resolution * np.arange(rows)
    blocking = inflation_m + resolution * math.sqrt(0.5)
    wall_x = np.minimum(xs - obstacles.x_min, obstacles.x_max - xs)
    wall_y = np.minimum(ys - obstacles.y_min, obstacles.y_max - ys)
    clearance = np.minimum(np.minimum(wall_y[:, None], wall_x[None, :]), blocking)
    # One cell more than the blocking radius, so rounding at a window's edge loses nothing.
    reach = blocking + resolution

    def window(lo: FloatArray, hi: FloatArray) -> tuple[slice, slice, FloatArray] | None:
        c0 = max(0, math.ceil((lo[0] - reach - obstacles.x_min) / resolution))
        c1 = min(cols, math.floor((hi[0] + reach - obstacles.x_min) / resolution) + 1)
        r0 = max(0, math.ceil((lo[1] - reach - obstacles.y_min) / resolution))
        r1 = min(rows, math.floor((hi[1] + reach - obstacles.y_min) / resolution) + 1)
        if c1 <= c0 or r1 <= r0:
            return None
        gx, gy = np.meshgrid(xs[c0:c1], ys[r0:r1])
        return slice(r0, r1), slice(c0, c1), np.column_stack([gx.ravel(), gy.ravel()])

    for cx, cy, r in obstacles.circles:
        w = window(np.array([cx - r, cy - r]), np.array([cx + r, cy + r]))
        if w is not None:
            rs, cs, pts = w
            d = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) - r
            clearance[rs, cs] = np.minimum(clearance[rs, cs], d.reshape(clearance[rs, cs].shape))
    for poly in obstacles.polygons:
        w = window(*poly.bounds)
        if w is not None:
            rs, cs, pts = w
            d = poly.signed_distance(pts)
            clearance[rs, cs] = np.minimum(clearance[rs, cs], d.reshape(clearance[rs, cs].shape))
    blocked = clearance < blocking
    return OccupancyGrid(
        origin=(obstacles.x_min, obstacles.y_min),
        resolution=resolution,
        inflation_m=inflation_m,
        clearance=clearance,
        blocked=np.asarray(blocked, dtype=np.bool_),
    )
