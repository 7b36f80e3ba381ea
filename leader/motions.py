"""Motions of the formation frame xi_d(t) = (x, y, theta, scale), with exact derivatives.

Theory of operation. A motion is built in two layers so that shape and timing stay apart:

- a *path* gives xi as a closed-form function of a progress variable u in [0, length], with
  dxi/du and d2xi/du2 (`Jet`). Progress is measured in *nominal seconds*: the report's own
  timing, so a rotation of pi/5 every 3 s is the path theta = theta0 + (pi/15) u.
- a *clock* maps trajectory time t to progress u(t), with u' and u''. The chain rule
      xi_rate  = dxi/du * u'
      xi_accel = d2xi/du2 * u'^2 + dxi/du * u''
  gives the time derivatives exactly. `RampClock` starts and stops a path smoothly (u' rises
  from 0 to 1 along a quintic, so xi, its rate and its accel are continuous where segments
  join); `StepClock` is the report's scheme: u jumps by a fixed increment every period and
  every rate is 0 (the increments are exact: u_k = k * period, no accumulation).

A `Segment` is a path with a clock; a `Sequence` lays segments end to end, each starting where
the previous one stopped (the catalogue builds them so). `TimeWarp` composes any of these with
a monotone time scaling sigma(t) (the feasibility retiming, `leader.feasibility`): the same
chain rule with sigma' and sigma''.

Everything is vectorised over an array of times (`sample_many`) because the retiming samples
trajectories densely; `sample(t)` is the one-point form the `Reference` protocol asks for.
Time t < 0 holds the start and t past the end holds the end, both with zero rates.

The flower's |sin(n theta)| (report eq. 4.2) has a cusp wherever sin(n theta) = 0, which no
wheel can follow at any speed; `soft_abs` rounds it: (sqrt(z^2 + eps^2) - eps) normalised to 1
at |z| = 1, so the flower keeps its exact range [base, base + amplitude]. eps = 0 is the
report's exact |z| (used by step mode, which never differentiates it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence as Seq
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from leader.reference import ReferenceSample, Vec4
from swarm.geometry import FloatArray

X, Y, THETA, SCALE = 0, 1, 2, 3


@dataclass(frozen=True)
class Jet:
    """Rows of (value, first derivative, second derivative), each of shape (n, 4)."""

    value: FloatArray
    d1: FloatArray
    d2: FloatArray

    def row(self, i: int) -> ReferenceSample:
        def vec(a: FloatArray) -> Vec4:
            return (float(a[i, 0]), float(a[i, 1]), float(a[i, 2]), float(a[i, 3]))

        return ReferenceSample(vec(self.value), vec(self.d1), vec(self.d2))


def _jet(n: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    return np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 4))


class Path(Protocol):
    """xi as a function of progress u (nominal seconds)."""

    @property
    def length(self) -> float:
        """Progress span; math.inf for a path that goes on for ever."""

    def at(self, u: FloatArray) -> Jet: ...


def start_of(path: Path) -> Vec4:
    return path.at(np.array([0.0])).row(0).xi


def end_of(path: Path) -> Vec4:
    return path.at(np.array([path.length])).row(0).xi


# ---------------------------------------------------------------------------------- paths


@dataclass(frozen=True)
class Still:
    """The frame stays at `xi` for `length` seconds."""

    xi: Vec4
    length: float

    def at(self, u: FloatArray) -> Jet:
        v, d1, d2 = _jet(len(u))
        v[:] = self.xi
        return Jet(v, d1, d2)


def _quintic(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Smoothstep 10x^3 - 15x^4 + 6x^5 on [0, 1] and its derivatives (zero slope and
    curvature at both ends)."""
    x = np.clip(x, 0.0, 1.0)
    g = x**3 * (10 - 15 * x + 6 * x**2)
    g1 = 30 * x**2 * (1 - x) ** 2
    g2 = 60 * x * (1 - x) * (1 - 2 * x)
    return g, g1, g2


@dataclass(frozen=True)
class Blend:
    """From pose `a` to pose `b` in `length` seconds, at rest at both ends (quintic).

    Theta moves by b - a as given (no wrapping): 30 deg to 0 deg turns -30 deg.
    """

    a: Vec4
    b: Vec4
    length: float

    def at(self, u: FloatArray) -> Jet:
        g, g1, g2 = _quintic(u / self.length)
        a, d = np.asarray(self.a), np.asarray(self.b) - np.asarray(self.a)
        return Jet(
            a + np.outer(g, d),
            np.outer(g1 / self.length, d),
            np.outer(g2 / self.length**2, d),
        )


@dataclass(frozen=True)
class Orbit:
    """Rotation of the frame about `center` at `rate` rad per nominal second, with its scale
    growing by `growth` per nominal second (a spiral when growth != 0).

    The frame origin c turns about the center too: c(u) = P + R(rate u)(c0 - P), so a frame
    whose origin is the center (the report's formations four to six) only changes theta.
    """

    start: Vec4
    center: tuple[float, float]
    rate: float
    growth: float = 0.0
    length: float = math.inf

    def at(self, u: FloatArray) -> Jet:
        v, d1, d2 = _jet(len(u))
        phi = self.rate * u
        cs, sn = np.cos(phi), np.sin(phi)
        dx, dy = self.start[X] - self.center[0], self.start[Y] - self.center[1]
        rx, ry = cs * dx - sn * dy, sn * dx + cs * dy
        w = self.rate
        v[:, X], v[:, Y] = self.center[0] + rx, self.center[1] + ry
        d1[:, X], d1[:, Y] = -w * ry, w * rx
        d2[:, X], d2[:, Y] = -(w**2) * rx, -(w**2) * ry
        v[:, THETA], d1[:, THETA] = self.start[THETA] + phi, w
        v[:, SCALE], d1[:, SCALE] = self.start[SCALE] + self.growth * u, self.growth
        return Jet(v, d1, d2)


def soft_abs(z: FloatArray, eps: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """|z| with its cusp rounded over |z| < ~eps, normalised to 1 at |z| = 1; derivatives."""
    if eps <= 0.0:
        return np.abs(z), np.sign(z), np.zeros_like(z)
    root = np.sqrt(z * z + eps * eps)
    norm = math.sqrt(1.0 + eps * eps) - eps
    return (root - eps) / norm, z / (root * norm), eps * eps / (root**3 * norm)


@dataclass(frozen=True)
class Flower:
    """Report eq. 4.2: theta turns at `rate` and scale = base + amplitude * |sin(petals theta)|,
    the |.| softened by `softness` (see `soft_abs`); the frame origin stays put."""

    start: Vec4
    rate: float
    petals: int
    base: float = 0.5
    amplitude: float = 1.0
    softness: float = 0.0
    length: float = math.inf

    def scale_at(self, theta: float) -> float:
        a, _, _ = soft_abs(np.array([math.sin(self.petals * theta)]), self.softness)
        return self.base + self.amplitude * float(a[0])

    def at(self, u: FloatArray) -> Jet:
        v, d1, d2 = _jet(len(u))
        n, w = self.petals, self.rate
        theta = self.start[THETA] + w * u
        z = np.sin(n * theta)
        z1 = n * w * np.cos(n * theta)
        z2 = -((n * w) ** 2) * z
        a, a1, a2 = soft_abs(z, self.softness)
        v[:, X], v[:, Y] = self.start[X], self.start[Y]
        v[:, THETA], d1[:, THETA] = theta, w
        v[:, SCALE] = self.base + self.amplitude * a
        d1[:, SCALE] = self.amplitude * a1 * z1
        d2[:, SCALE] = self.amplitude * (a2 * z1 * z1 + a1 * z2)
        return Jet(v, d1, d2)


@dataclass(frozen=True)
class Waypoints:
    """The frame origin runs through `points` (the start pose first) at about `speed`.

    A quintic interpolating spline (scipy, C4) through the points, parametrised by chord
    length / speed, so the corners are rounded and the speed is only approximately `speed`;
    the retiming catches what is too fast. heading "fixed" keeps theta; "tangent" turns the
    frame with the path, keeping its initial offset from the tangent (theta stays continuous).
    """

    start: Vec4
    points: tuple[tuple[float, float], ...]
    speed: float
    heading: str = "fixed"
    _spline: Any = field(init=False, repr=False, compare=False)
    _knots: FloatArray = field(init=False, repr=False, compare=False)
    _theta_table: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        from scipy.interpolate import make_interp_spline

        pts = np.array([(self.start[X], self.start[Y]), *self.points], dtype=np.float64)
        chords = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(chords < 1e-9):
            raise ValueError("path: two consecutive waypoints coincide")
        knots = np.concatenate([[0.0], np.cumsum(chords) / self.speed])
        # Quintic, so the third derivative (in the tangent heading's accel) is continuous;
        # zero curvature and jerk at both ends, which is solvable from two points up.
        ends = [(2, np.zeros(2)), (3, np.zeros(2))]
        spline = make_interp_spline(knots, pts, k=5, bc_type=(ends, ends))
        object.__setattr__(self, "_spline", spline)
        object.__setattr__(self, "_knots", knots)
        if self.heading == "tangent":
            # atan2 alone wraps; a dense unwrapped table picks the right branch at any u.
            grid = np.linspace(0.0, knots[-1], max(200, 50 * len(pts)))
            vel = self._spline(grid, 1)
            table = np.unwrap(np.arctan2(vel[:, 1], vel[:, 0]))
            object.__setattr__(self, "_theta_table", np.vstack([grid, table]))
        elif self.heading != "fixed":
            raise ValueError(f"path heading must be 'fixed' or 'tangent', got {self.heading!r}")

    @property
    def length(self) -> float:
        return float(self._knots[-1])

    def at(self, u: FloatArray) -> Jet:
        v, d1, d2 = _jet(len(u))
        uu = np.clip(u, 0.0, self.length)
        sp = self._spline
        p, p1, p2 = sp(uu), sp(uu, 1), sp(uu, 2)
        v[:, :2], d1[:, :2], d2[:, :2] = p, p1, p2
        v[:, SCALE] = self.start[SCALE]
        v[:, THETA] = self.start[THETA]
        if self.heading == "tangent":
            p3 = sp(uu, 3)
            raw = np.arctan2(p1[:, 1], p1[:, 0])
            near = np.interp(uu, self._theta_table[0], self._theta_table[1])
            branch = raw + 2 * np.pi * np.round((near - raw) / (2 * np.pi))
            offset = self.start[THETA] - self._theta_table[1, 0]
            sq = np.maximum(np.sum(p1 * p1, axis=1), 1e-18)
            cross = p1[:, 0] * p2[:, 1] - p1[:, 1] * p2[:, 0]
            cross1 = p1[:, 0] * p3[:, 1] - p1[:, 1] * p3[:, 0]
            dot = np.sum(p1 * p2, axis=1)
            v[:, THETA] = branch + offset
            d1[:, THETA] = cross / sq
            d2[:, THETA] = cross1 / sq - 2 * cross * dot / sq**2
        return Jet(v, d1, d2)


# --------------------------------------------------------------------------------- clocks


class Clock(Protocol):
    """Progress u(t) with u'(t) and u''(t); zero rates outside [0, duration]."""

    @property
    def duration(self) -> float: ...

    def __call__(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]: ...


@dataclass(frozen=True)
class UniformClock:
    """u = t: for paths that start and stop at rest by themselves (`Still`, `Blend`)."""

    length: float

    @property
    def duration(self) -> float:
        return self.length

    def __call__(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        inside = (t >= 0.0) & (t <= self.length)
        return np.clip(t, 0.0, self.length), inside.astype(np.float64), np.zeros_like(t)


def _ramp_integral(x: FloatArray) -> FloatArray:
    """Integral of the quintic smoothstep from 0 to x (1/2 at x = 1)."""
    return x**4 * (2.5 - 3.0 * x + x**2)


@dataclass(frozen=True)
class RampClock:
    """u' rises from 0 to 1 over `ramp` seconds along the quintic smoothstep, cruises at 1,
    and falls back to 0 over the last `ramp` seconds; duration = length + ramp, so the whole
    length is covered (each ramp loses ramp/2 of progress). A ramp longer than the length is
    shortened to it. Infinite length: ramp up, then cruise for ever. A zero ramp starts at
    full rate: an acceleration step that no retiming can smooth away."""

    length: float
    ramp: float

    @property
    def r(self) -> float:
        return min(self.ramp, self.length)

    @property
    def duration(self) -> float:
        return self.length + self.r

    def __call__(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        r, dur, length = self.r, self.duration, self.length
        if r <= 0.0:
            return UniformClock(length)(t)
        tt = np.clip(t, 0.0, dur)
        u = np.where(tt < r, 0.0, tt - r / 2)
        u1 = np.ones_like(tt)
        u2 = np.zeros_like(tt)
        head = tt < r
        x = tt[head] / r
        g, g1, _ = _quintic(x)
        u[head], u1[head], u2[head] = r * _ramp_integral(x), g, g1 / r
        if math.isfinite(dur):
            tail = tt > dur - r
            x = (dur - tt[tail]) / r
            g, g1, _ = _quintic(x)
            u[tail], u1[tail], u2[tail] = length - r * _ramp_integral(x), g, -g1 / r
        outside = (t < 0.0) | (t > dur)
        u1[outside] = 0.0
        u2[outside] = 0.0
        return u, u1, u2


@dataclass(frozen=True)
class StepClock:
    """The report's scheme: u = period * floor(t / period), capped at length, rates zero.

    `immediate` makes the first update at t = 0 (u = period at once): a formation switch.
    The last update lands on the length itself at t = length, even if it is not a whole
    number of periods.
    """

    length: float
    period: float
    immediate: bool = False

    @property
    def duration(self) -> float:
        return self.length

    def updates(self) -> int:
        """How many increments the segment makes (-1 for an endless one)."""
        return math.ceil(self.length / self.period) if math.isfinite(self.length) else -1

    def __call__(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        k = np.floor(np.maximum(t, 0.0) / self.period) + (1.0 if self.immediate else 0.0)
        u = np.minimum(k * self.period, self.length)
        if math.isfinite(self.length):
            u = np.where(t >= self.length, self.length, u)
        if self.immediate:
            u = np.where(t < 0.0, 0.0, u)
        return u, np.zeros_like(t), np.zeros_like(t)


# ---------------------------------------------------------------------- references in time


class ManySampler(Protocol):
    """A `leader.reference.Reference` that also samples many instants at once."""

    @property
    def name(self) -> str: ...

    @property
    def duration_s(self) -> float | None: ...

    def sample(self, t: float) -> ReferenceSample: ...

    def sample_many(self, t: FloatArray) -> Jet: ...


@dataclass(frozen=True)
class Segment:
    """A path run by a clock; `kind` names it in notes ("hold", "move", "rotate", ...)."""

    kind: str
    path: Path
    clock: Clock

    @property
    def duration_s(self) -> float | None:
        d = self.clock.duration
        return d if math.isfinite(d) else None

    @property
    def name(self) -> str:
        return self.kind

    @property
    def moves(self) -> bool:
        return not isinstance(self.path, Still)

    def sample(self, t: float) -> ReferenceSample:
        return self.sample_many(np.array([t])).row(0)

    def sample_many(self, t: FloatArray) -> Jet:
        u, u1, u2 = self.clock(np.asarray(t, dtype=np.float64))
        j = self.path.at(u)
        # "+ 0.0" turns the -0.0 of a negative derivative times a zero rate into 0.0.
        return Jet(
            j.value,
            j.d1 * u1[:, None] + 0.0,
            j.d2 * (u1 * u1)[:, None] + j.d1 * u2[:, None] + 0.0,
        )


@dataclass(frozen=True)
class Sequence:
    """Segments end to end; the Reference the leader publishes (see `leader.reference`)."""

    name: str
    segments: tuple[Segment, ...]

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("a sequence needs at least one segment")
        for seg in self.segments[:-1]:
            if seg.duration_s is None:
                raise ValueError("only the last segment may go on for ever")

    @property
    def starts(self) -> tuple[float, ...]:
        out, t = [], 0.0
        for seg in self.segments:
            out.append(t)
            t += seg.duration_s or 0.0
        return tuple(out)

    @property
    def duration_s(self) -> float | None:
        last = self.segments[-1].duration_s
        return None if last is None else self.starts[-1] + last

    def sample_many(self, t: FloatArray) -> Jet:
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        v, d1, d2 = _jet(len(t))
        starts = self.starts
        index = np.searchsorted(np.asarray(starts[1:]), t, side="right")
        for k, seg in enumerate(self.segments):
            mask = index == k
            if np.any(mask):
                j = seg.sample_many(t[mask] - starts[k])
                v[mask], d1[mask], d2[mask] = j.value, j.d1, j.d2
        return Jet(v, d1, d2)

    def sample(self, t: float) -> ReferenceSample:
        return self.sample_many(np.array([t])).row(0)


@dataclass(frozen=True)
class TimeWarp:
    """`base` run on the clock sigma(t): xi(t) = base(sigma(t)), sigma monotone, given as a
    scipy PPoly (value) with its derivative polynomials; `duration_s` is where sigma ends."""

    name: str
    base: ManySampler
    sigma: Any
    duration_s: float | None
    _d1: Any = field(init=False, repr=False, compare=False)
    _d2: Any = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_d1", self.sigma.derivative(1))
        object.__setattr__(self, "_d2", self.sigma.derivative(2))

    def warp(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        end = self.duration_s if self.duration_s is not None else math.inf
        tt = np.clip(t, 0.0, end)
        inside = ((t >= 0.0) & (t <= end)).astype(np.float64)
        return self.sigma(tt), self._d1(tt) * inside, self._d2(tt) * inside

    def sample_many(self, t: FloatArray) -> Jet:
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        s, s1, s2 = self.warp(t)
        j = self.base.sample_many(s)
        return Jet(
            j.value,
            j.d1 * s1[:, None],
            j.d2 * (s1 * s1)[:, None] + j.d1 * s2[:, None],
        )

    def sample(self, t: float) -> ReferenceSample:
        return self.sample_many(np.array([t])).row(0)


def sample_array(reference: object, t: Seq[float] | FloatArray) -> Jet:
    """Dense samples of any Reference: vectorised when it offers `sample_many`."""
    ts = np.atleast_1d(np.asarray(t, dtype=np.float64))
    many = getattr(reference, "sample_many", None)
    if many is not None:
        jet: Jet = many(ts)
        return jet
    v, d1, d2 = _jet(len(ts))
    for i, ti in enumerate(ts):
        s: ReferenceSample = reference.sample(float(ti))  # type: ignore[attr-defined]
        v[i], d1[i], d2[i] = s.xi, s.xi_rate, s.xi_accel
    return Jet(v, d1, d2)
