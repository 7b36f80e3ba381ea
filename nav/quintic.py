"""Quintic polynomials (report 3.3.3.1, eqs. 3.16-3.20) and the retiming of any path with them.

A quintic s(t) = a0 + a1 t + ... + a5 t^5 is fixed by six boundary conditions: position,
velocity and acceleration at t = 0 and at t = T (report table 3.3). Among all motions with
those conditions it is the one of minimum integrated squared jerk (eq. 3.20): the Euler-
Lagrange equation of that cost is s^(6) = 0.

`retime` drives a path (`nav.paths.PathSamples`) with a rest-to-rest quintic in arc length
per smooth piece and a quintic turn in place at each sharp corner. The duration of every
quintic is the smallest that keeps, at every sample, the wheel rim speeds |v| + |w| b, the
linear and angular speeds, the linear acceleration and the turn's angular acceleration within
the limits. Because the shape of a rest-to-rest quintic does not depend on T (only its time
scale does), each bound is a closed form in T on the samples: speed T >= L f'(u) / cap and
acceleration T >= sqrt(L |f''(u)| / cap).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nav.paths import PathSamples
from swarm.geometry import BURGER, DiffDriveLimits, FloatArray, wrap_angle

_SHAPE_SAMPLES = 801
_SAMPLING_SLACK = 2e-3


@dataclass(frozen=True)
class Quintic:
    """s(t) on [0, T]; coefficients a0..a5."""

    coefficients: tuple[float, float, float, float, float, float]
    duration_s: float

    @classmethod
    def fit(
        cls,
        start: tuple[float, float, float],
        end: tuple[float, float, float],
        duration_s: float,
    ) -> Quintic:
        """The quintic with (position, velocity, acceleration) `start` at 0 and `end` at T."""
        if not duration_s > 0:
            raise ValueError("a quintic needs a duration > 0")
        t = duration_s
        s0, v0, a0 = start
        s1, v1, a1 = end
        # The first three coefficients follow from t = 0; the other three solve table 3.3's
        # conditions at t = T (a 3x3 system).
        m = np.array(
            [
                [t**3, t**4, t**5],
                [3 * t**2, 4 * t**3, 5 * t**4],
                [6 * t, 12 * t**2, 20 * t**3],
            ]
        )
        rhs = np.array(
            [
                s1 - (s0 + v0 * t + 0.5 * a0 * t * t),
                v1 - (v0 + a0 * t),
                a1 - a0,
            ]
        )
        a3, a4, a5 = np.linalg.solve(m, rhs)
        return cls((s0, v0, 0.5 * a0, float(a3), float(a4), float(a5)), duration_s)

    def derivatives(
        self, t: FloatArray | float
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Position, velocity, acceleration and jerk at t (clamped to [0, T])."""
        tt = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.duration_s)
        a0, a1, a2, a3, a4, a5 = self.coefficients
        s = a0 + tt * (a1 + tt * (a2 + tt * (a3 + tt * (a4 + tt * a5))))
        v = a1 + tt * (2 * a2 + tt * (3 * a3 + tt * (4 * a4 + tt * 5 * a5)))
        a = 2 * a2 + tt * (6 * a3 + tt * (12 * a4 + tt * 20 * a5))
        j = 6 * a3 + tt * (24 * a4 + tt * 60 * a5)
        return s, v, a, j

    def jerk_cost(self) -> float:
        """Eq. 3.20 for one axis: (1/2) * integral of jerk^2 over [0, T] (exact, Simpson)."""
        # jerk is a quadratic, jerk^2 a quartic: Simpson on 2 intervals is exact for cubics,
        # so use Gauss-Legendre with 3 nodes, exact up to degree 5.
        nodes, weights = np.polynomial.legendre.leggauss(3)
        t = 0.5 * self.duration_s * (nodes + 1.0)
        j = self.derivatives(t)[3]
        return float(0.25 * self.duration_s * np.sum(weights * j * j))


@dataclass(frozen=True)
class PointToPoint:
    """Report eqs. 3.17-3.19: x(t) and y(t) quintics, heading from the velocity."""

    x: Quintic
    y: Quintic

    @property
    def duration_s(self) -> float:
        return self.x.duration_s

    def sample(
        self, t: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """x, y, heading (eq. 3.19), speed and heading rate at times t."""
        x, vx, ax, _ = self.x.derivatives(t)
        y, vy, ay, _ = self.y.derivatives(t)
        speed = np.hypot(vx, vy)
        heading = np.arctan2(vy, vx)
        rate = np.where(speed > 1e-9, (vx * ay - vy * ax) / np.maximum(speed, 1e-9) ** 2, 0.0)
        return x, y, heading, speed, rate


def point_to_point(
    start: tuple[float, float],
    goal: tuple[float, float],
    duration_s: float,
    start_velocity: tuple[float, float] = (0.0, 0.0),
    goal_velocity: tuple[float, float] = (0.0, 0.0),
    start_accel: tuple[float, float] = (0.0, 0.0),
    goal_accel: tuple[float, float] = (0.0, 0.0),
) -> PointToPoint:
    return PointToPoint(
        Quintic.fit(
            (start[0], start_velocity[0], start_accel[0]),
            (goal[0], goal_velocity[0], goal_accel[0]),
            duration_s,
        ),
        Quintic.fit(
            (start[1], start_velocity[1], start_accel[1]),
            (goal[1], goal_velocity[1], goal_accel[1]),
            duration_s,
        ),
    )


# ---- retiming ----


@dataclass(frozen=True)
class MotionLimits:
    """The wheel limits plus the acceleration limits a trajectory must respect."""

    wheels: DiffDriveLimits = BURGER
    max_linear_accel_mps2: float = 0.5
    max_angular_accel_radps2: float = 4.0
    # Plan at this fraction of every limit, so the tracker keeps room to correct errors.
    margin: float = 0.8

    def __post_init__(self) -> None:
        if not 0 < self.margin <= 1:
            raise ValueError("margin must be in (0, 1]")
        if not (self.max_linear_accel_mps2 > 0 and self.max_angular_accel_radps2 > 0):
            raise ValueError("acceleration limits must be > 0")


def _rest_to_rest_shape() -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """u in [0, 1] and f(u), f'(u), f''(u) of the unit rest-to-rest quintic 10u^3-15u^4+6u^5."""
    u = np.linspace(0.0, 1.0, _SHAPE_SAMPLES)
    f = u**3 * (10 - 15 * u + 6 * u * u)
    df = 30 * u**2 * (1 - u) ** 2
    ddf = 60 * u * (1 - u) * (1 - 2 * u)
    return u, f, df, ddf


def drive_duration(length_m: float, curvature_at: FloatArray, limits: MotionLimits) -> float:
    """Smallest T for which a rest-to-rest quintic over `length_m` keeps every limit.

    `curvature_at` is sampled at the shape's arc lengths s = L f(u) on `_SHAPE_SAMPLES`
    points. The angular acceleration is bounded for the kappa s'' part only: where a fillet
    meets a line the curvature steps, so w steps by v / r there, which no time scaling can
    smooth (the tracker's acceleration limiter absorbs it; docs/navigation.md).
    """
    if length_m <= 0:
        return 0.0
    w = limits.wheels
    k = limits.margin
    b = 0.5 * w.wheel_separation_m
    _, _, df, ddf = _rest_to_rest_shape()
    kappa = np.abs(curvature_at)
    # v = (L/T) f'; w = kappa v; the rim speed |v| (1 + kappa b) and |w| each under a cap.
    cap = np.minimum.reduce(
        [
            np.full_like(kappa, k * w.max_wheel_speed_mps) / (1.0 + kappa * b),
            np.full_like(kappa, k * w.max_linear_mps),
            k * w.max_angular_radps / np.maximum(kappa, 1e-12),
        ]
    )
    t_speed = float(np.max(length_m * df / cap))
    t_accel = math.sqrt(length_m * float(np.max(np.abs(ddf))) / (k * limits.max_linear_accel_mps2))
    # dw/dt = kappa s'' on constant curvature: it scales as 1/T^2.
    ang = length_m * np.abs(kappa * ddf)
    t_ang = math.sqrt(float(np.max(ang)) / (k * limits.max_angular_accel_radps2))
    # The bounds hold on the shape samples; the slack covers the peaks between them.
    return (1.0 + _SAMPLING_SLACK) * max(t_speed, t_accel, t_ang)


def turn_duration(angle_rad: float, limits: MotionLimits) -> float:
    """Smallest T for a rest-to-rest quintic turn in place through `angle_rad`."""
    a = abs(angle_rad)
    if a == 0:
        return 0.0
    w = limits.wheels
    k = limits.margin
    _, _, df, ddf = _rest_to_rest_shape()
    w_cap = k * min(w.max_angular_radps, w.max_wheel_speed_mps / (0.5 * w.wheel_separation_m))
    t_speed = a * float(df.max()) / w_cap
    t_accel = math.sqrt(a * float(np.abs(ddf).max()) / (k * limits.max_angular_accel_radps2))
    return max(t_speed, t_accel)


def _times(duration: float, dt: float) -> FloatArray:
    """Sample times in (0, duration], about dt apart, the last one exactly at the end."""
    n = max(1, math.ceil(duration / dt - 1e-9))
    return np.linspace(duration / n, duration, n)


@dataclass(frozen=True)
class Trajectory:
    """A timed path, sampled: t, x, y, heading, v, w (body velocities)."""

    t: FloatArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    v: FloatArray
    w: FloatArray

    @property
    def duration_s(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0

    def at(self, t: float) -> tuple[float, float, float, float, float]:
        """Pose and body velocities at t, linearly interpolated (heading unwrapped first)."""
        tt = min(max(t, 0.0), self.duration_s)
        heading = np.unwrap(self.heading)
        return (
            float(np.interp(tt, self.t, self.x)),
            float(np.interp(tt, self.t, self.y)),
            wrap_angle(float(np.interp(tt, self.t, heading))),
            float(np.interp(tt, self.t, self.v)),
            float(np.interp(tt, self.t, self.w)),
        )


def retime(
    path: PathSamples,
    limits: MotionLimits = MotionLimits(),
    start_heading: float | None = None,
    goal_heading: float | None = None,
    dt: float = 0.01,
) -> Trajectory:
    """Drive `path`: quintic turns in place where its heading jumps, quintic drives between."""
    ts: list[FloatArray] = [np.zeros(1)]
    xs: list[FloatArray] = [path.x[:1]]
    ys: list[FloatArray] = [path.y[:1]]
    hs: list[FloatArray] = []
    vs: list[FloatArray] = [np.zeros(1)]
    ws: list[FloatArray] = [np.zeros(1)]
    heading = path.heading[0] if start_heading is None else start_heading
    hs.append(np.array([heading]))
    clock = 0.0

    def turn_to(target: float, x: float, y: float) -> None:
        nonlocal clock, heading
        delta = wrap_angle(target - heading)
        duration = turn_duration(delta, limits)
        if duration <= 0:
            return
        q = Quintic.fit((0.0, 0.0, 0.0), (delta, 0.0, 0.0), duration)
        t = _times(duration, dt)
        angle, rate, _, _ = q.derivatives(t)
        ts.append(clock + t)
        xs.append(np.full_like(t, x))
        ys.append(np.full_like(t, y))
        hs.append(heading + angle)
        vs.append(np.zeros_like(t))
        ws.append(rate)
        clock += duration
        heading = target

    for piece in path.pieces():
        s = path.s[piece] - path.s[piece][0]
        length = float(s[-1]) if len(s) else 0.0
        turn_to(float(path.heading[piece][0]), float(path.x[piece][0]), float(path.y[piece][0]))
        if length <= 1e-9:
            continue
        kappa = path.curvature[piece]
        _, f, _, _ = _rest_to_rest_shape()
        # The largest curvature next to each shape sample, so that an arc shorter than the
        # spacing of the shape samples still bounds the speed.
        at = np.interp(f * length, s, np.arange(len(s), dtype=np.float64))
        lo = np.floor(at).astype(int)
        hi = np.minimum(lo + 1, len(s) - 1)
        near = np.maximum(np.abs(kappa[lo]), np.abs(kappa[hi]))
        duration = drive_duration(length, near, limits)
        q = Quintic.fit((0.0, 0.0, 0.0), (length, 0.0, 0.0), duration)
        t = _times(duration, dt)
        pos, speed, _, _ = q.derivatives(t)
        heading_piece = np.unwrap(path.heading[piece])
        ts.append(clock + t)
        xs.append(np.interp(pos, s, path.x[piece]))
        ys.append(np.interp(pos, s, path.y[piece]))
        hs.append(np.interp(pos, s, heading_piece))
        vs.append(speed)
        ws.append(speed * np.interp(pos, s, kappa))
        clock += duration
        heading = float(heading_piece[-1])
    if goal_heading is not None:
        turn_to(goal_heading, float(path.x[-1]), float(path.y[-1]))
    return Trajectory(
        t=np.concatenate(ts),
        x=np.concatenate(xs),
        y=np.concatenate(ys),
        heading=np.concatenate(hs),
        v=np.concatenate(vs),
        w=np.concatenate(ws),
    )
