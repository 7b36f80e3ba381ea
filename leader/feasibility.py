"""What a formation motion asks of every robot, and the retiming that keeps it within limits.

Theory of operation. Robot i's target is p_i(t) = c + s R(theta) r_iF; its velocity and
acceleration follow from xi's rate and accel (the same formulas the agents use). A Burger
driving along that path forward needs

    v = |p'|,   w = (p' x p'') / (|p'|^2 + v0^2)   (the heading rate of the path; v0 = 0.1 mm/s
                                                 only keeps a target at rest from asking for it),
    wheel rim speed |v| + |w| * b <= 0.21 m/s  (b = half the wheel separation, 0.080 m),

and we also bound the target's acceleration |p''| and the heading acceleration dw/dt.

Retiming runs the nominal trajectory on a slower clock: tau = sigma(t), with
sigma' = f(tau) <= 1 ("slow down only where needed", never speed up). Velocities scale by f
and accelerations by f^2 plus a term in sigma'' = (1/2) d(f^2)/dtau, which gives the classic
time-scaling recipe on u = f^2 over a dense grid of nominal time:

1. caps on u from speed (wheel), from curvature acceleration (|p''| u) and from dw/dtau u,
   each at `margin` times its limit, with half the acceleration budget kept for step 2;
2. a forward and a backward pass bounding |du/dtau|, so speeding up and slowing down use
   at most the other half of the acceleration budget (the tangential part p' sigma'');
3. an erosion followed by a moving average of the same width, which smooths u without ever
   raising it above what steps 1-2 allowed;
4. t(tau) = integral of dtau / f, and sigma'(t) as a monotone C1 interpolant (scipy PCHIP)
   whose exact antiderivative is sigma (so xi_rate and xi_accel stay exact derivatives);
5. a check of every robot on a dense grid of the retimed time; where anything still exceeds
   margin + 5 % of a limit, u is lowered there and the recipe repeats.

Pure: trajectories in, numbers and a `TimeWarp` out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from leader.motions import Jet, ManySampler, TimeWarp, sample_array
from leader.shapes import closest_approach, offsets_array
from swarm.config import LimitsSection
from swarm.geometry import FloatArray

# The retiming aims at `margin` x limit and accepts up to (margin + this) x limit.
CHECK_TOLERANCE = 0.05
NOMINAL_STEP_S = 0.005
CHECK_STEP_S = 0.01
SMOOTH_S = 0.25
MIN_RATE = 1e-4
MAX_ROUNDS = 15
_STILL_MPS = 1e-4
# A retimed plan longer than this is refused: checking it would take hours of samples (and
# gigabytes at a large swarm), and no one waits that long for a formation.
MAX_RETIMED_S = 3600.0
# The reference may use this share of the agent's own acceleration limits, so that a
# tracker still has room to correct errors.
ACCEL_SHARE = 0.5
# The swarm file's models hold the defaults these derive from.
_SHIPPED_LIMITS = LimitsSection()


class TooSlow(ValueError):
    """A motion that only fits the robots' limits slowed to longer than a plan may last."""


@dataclass(frozen=True)
class Limits:
    """What the leader promises the robots: the wheel clamp and half track, and
    `ACCEL_SHARE` of the agent's acceleration limits, all from the swarm file's `limits`
    defaults; a formation file's `[limits]` may set others."""

    max_wheel_mps: float = _SHIPPED_LIMITS.max_wheel_speed_mps
    half_track_m: float = _SHIPPED_LIMITS.wheel_separation_m / 2
    max_accel_mps2: float = ACCEL_SHARE * _SHIPPED_LIMITS.max_linear_accel_mps2
    max_angular_accel_radps2: float = ACCEL_SHARE * _SHIPPED_LIMITS.max_angular_accel_radps2
    margin: float = 0.8

    def __post_init__(self) -> None:
        for name in ("max_wheel_mps", "half_track_m", "max_accel_mps2", "max_angular_accel_radps2"):
            if not getattr(self, name) > 0:
                raise ValueError(f"limits.{name} must be > 0")
        if not 0 < self.margin <= 1:
            raise ValueError("limits.margin must be in (0, 1]")


@dataclass(frozen=True)
class Kinematics:
    """Per sample (rows) and robot (columns): what the targets ask of the robots."""

    t: FloatArray
    position: FloatArray  # (n, robots, 2)
    velocity: FloatArray  # (n, robots, 2)
    speed: FloatArray
    turn_rate: FloatArray
    wheel: FloatArray
    accel: FloatArray
    angular_accel: FloatArray


def robot_kinematics(jet: Jet, t: FloatArray, offsets: FloatArray, half_track: float) -> Kinematics:
    """Targets of every robot (report eq. 3.37 with the scale) and their derivatives."""
    xi, r1, r2 = jet.value, jet.d1, jet.d2
    th, s = xi[:, 2:3], xi[:, 3:4]
    cs, sn = np.cos(th), np.sin(th)
    ox, oy = offsets[None, :, 0], offsets[None, :, 1]
    rx, ry = cs * ox - sn * oy, sn * ox + cs * oy  # R(theta) r_iF
    jx, jy = -ry, rx  # J R r_iF
    th1, th2, s1, s2 = r1[:, 2:3], r2[:, 2:3], r1[:, 3:4], r2[:, 3:4]
    px, py = xi[:, 0:1] + s * rx, xi[:, 1:2] + s * ry
    vx = r1[:, 0:1] + s1 * rx + s * th1 * jx
    vy = r1[:, 1:2] + s1 * ry + s * th1 * jy
    ax = r2[:, 0:1] + s2 * rx + (2 * s1 * th1 + s * th2) * jx - s * th1**2 * rx
    ay = r2[:, 1:2] + s2 * ry + (2 * s1 * th1 + s * th2) * jy - s * th1**2 * ry
    speed = np.hypot(vx, vy)
    # Regularised so that a target creeping at micrometres per second (a robot next to the
    # rotation centre) asks for no turning: there the heading is no requirement at all.
    turn = (vx * ay - vy * ax) / (speed * speed + _STILL_MPS**2)
    ang = np.gradient(turn, t, axis=0) if len(t) > 1 else np.zeros_like(turn)
    return Kinematics(
        t=t,
        position=np.stack([px, py], axis=-1),
        velocity=np.stack([vx, vy], axis=-1),
        speed=speed,
        turn_rate=turn,
        wheel=speed + half_track * np.abs(turn),
        accel=np.hypot(ax, ay),
        angular_accel=ang,
    )


@dataclass(frozen=True)
class Peaks:
    """The worst a trajectory asks of any robot."""

    wheel_mps: float
    speed_mps: float
    turn_radps: float
    accel_mps2: float
    angular_accel_radps2: float
    min_separation_m: float
    worst_robot: str
    worst_at_s: float

    def ratio(self, limits: Limits) -> float:
        """The largest fraction of a limit used (1.0 = exactly at a limit)."""
        return max(
            self.wheel_mps / limits.max_wheel_mps,
            self.accel_mps2 / limits.max_accel_mps2,
            self.angular_accel_radps2 / limits.max_angular_accel_radps2,
        )


def _grid(duration: float, step: float) -> FloatArray:
    n = max(2, math.ceil(duration / step) + 1)
    return np.linspace(0.0, duration, n)


def peaks_of(kin: Kinematics, robots: list[str], limits: Limits) -> Peaks:
    use = np.maximum(
        np.maximum(kin.wheel / limits.max_wheel_mps, kin.accel / limits.max_accel_mps2),
        np.abs(kin.angular_accel) / limits.max_angular_accel_radps2,
    )
    i, j = np.unravel_index(int(np.argmax(use)), use.shape)
    sep = closest_approach(kin.position)
    return Peaks(
        wheel_mps=float(np.max(kin.wheel)),
        speed_mps=float(np.max(kin.speed)),
        turn_radps=float(np.max(np.abs(kin.turn_rate))),
        accel_mps2=float(np.max(kin.accel)),
        angular_accel_radps2=float(np.max(np.abs(kin.angular_accel))),
        min_separation_m=sep,
        worst_robot=robots[j],
        worst_at_s=float(kin.t[i]),
    )


def kinematics(
    reference: object,
    offsets: Mapping[str, tuple[float, float]],
    duration: float,
    limits: Limits = Limits(),
    step: float = CHECK_STEP_S,
) -> Kinematics:
    t = _grid(duration, step)
    return robot_kinematics(
        sample_array(reference, t), t, offsets_array(offsets), limits.half_track_m
    )


def peaks(
    reference: object,
    offsets: Mapping[str, tuple[float, float]],
    duration: float,
    limits: Limits = Limits(),
    step: float = CHECK_STEP_S,
) -> Peaks:
    """Peaks of a finite trajectory, sampled every `step` seconds."""
    kin = kinematics(reference, offsets, duration, limits, step)
    return peaks_of(kin, list(offsets), limits)


@dataclass(frozen=True)
class Retiming:
    """The outcome: `reference` is the trajectory to publish (the input itself when nothing
    had to slow down), `nominal_s` and `duration_s` its length before and after."""

    reference: ManySampler
    nominal_s: float
    duration_s: float
    slowest: float
    before: Peaks
    after: Peaks
    rounds: int
    within: bool
    _tau: FloatArray
    _t: FloatArray

    @property
    def changed(self) -> bool:
        return self.duration_s > self.nominal_s + 1e-6

    def retimed(self, tau: float) -> float:
        """The retimed time at which nominal time `tau` is reached."""
        return float(np.interp(tau, self._tau, self._t))


def _smooth(u: FloatArray, width: int) -> FloatArray:
    """Erode then average over the same window: smoother, and never above u."""
    from scipy.ndimage import minimum_filter1d, uniform_filter1d

    size = 2 * width + 1
    return np.asarray(
        uniform_filter1d(minimum_filter1d(u, size, mode="nearest"), size, mode="nearest"),
        dtype=np.float64,
    )


def _slope_passes(u: FloatArray, slope: FloatArray, h: float) -> FloatArray:
    # A plain loop: each step depends on the previous one (a running minimum with growth).
    out = u.copy()
    step = np.minimum(slope[:-1], slope[1:]) * h
    for j in range(len(out) - 1):
        out[j + 1] = min(out[j + 1], out[j] + step[j])
    for j in range(len(out) - 2, -1, -1):
        out[j] = min(out[j], out[j + 1] + step[j])
    return out


def _warp(f: FloatArray, tau: FloatArray) -> tuple[object, float]:
    """sigma(t) as an exact PPoly with sigma' = f at the mapped knots; its duration."""
    from scipy.interpolate import PchipInterpolator

    inv = 1.0 / f
    t = np.concatenate([[0.0], np.cumsum(0.5 * (inv[1:] + inv[:-1]) * np.diff(tau))])
    sigma = PchipInterpolator(t, f).antiderivative()
    # The interpolant's integral differs from tau's span by the trapezoid error; stretching
    # the time axis by that tiny factor makes sigma end exactly at the nominal end.
    stretch = float(tau[-1] / sigma(t[-1]))
    t = t * stretch
    sigma = PchipInterpolator(t, f).antiderivative()
    return sigma, float(t[-1])


def retime(
    name: str,
    reference: ManySampler,
    offsets: Mapping[str, tuple[float, float]],
    limits: Limits = Limits(),
) -> Retiming:
    """Slow `reference` (finite) wherever a robot would exceed `limits` x margin."""
    nominal = reference.duration_s
    if nominal is None:
        raise ValueError("only a finite trajectory can be retimed")
    robots = list(offsets)
    off = offsets_array(offsets)
    tau = _grid(nominal, NOMINAL_STEP_S)
    h = float(tau[1] - tau[0])
    kin = robot_kinematics(sample_array(reference, tau), tau, off, limits.half_track_m)
    before = peaks_of(kinematics(reference, offsets, nominal, limits), robots, limits)

    m, b = limits.margin, limits.half_track_m
    big = 1e12
    need_v = np.max(kin.speed + b * np.abs(kin.turn_rate), axis=1)
    need_a = np.max(kin.accel, axis=1)
    need_w = np.max(np.abs(kin.angular_accel), axis=1)
    speed_max = np.max(kin.speed, axis=1)
    turn_max = np.max(np.abs(kin.turn_rate), axis=1)

    def safe_div(num: float, den: FloatArray) -> FloatArray:
        return np.divide(num, den, out=np.full_like(den, big), where=den > 1e-12)

    cap = np.minimum.reduce(
        [
            np.ones_like(tau),
            safe_div(m * limits.max_wheel_mps, need_v) ** 2,
            safe_div(m * limits.max_accel_mps2 / 2, need_a),
            safe_div(m * limits.max_angular_accel_radps2 / 2, need_w),
        ]
    )
    slope = np.minimum(
        safe_div(m * limits.max_accel_mps2, speed_max),
        safe_div(m * limits.max_angular_accel_radps2, turn_max),
    )
    width = max(1, round(SMOOTH_S / h))

    if np.all(cap >= 1.0) and before.ratio(limits) <= m + CHECK_TOLERANCE:
        return Retiming(reference, nominal, nominal, 1.0, before, before, 0, True, tau, tau)

    warp: TimeWarp | None = None
    after = before
    duration = nominal
    u = cap
    rounds = 0
    ok = False
    for attempt in range(1, MAX_ROUNDS + 1):
        rounds = attempt
        u = _smooth(_slope_passes(cap, slope, h), width)
        f = np.clip(np.sqrt(np.maximum(u, 0.0)), MIN_RATE, 1.0)
        sigma, duration = _warp(f, tau)
        if duration > MAX_RETIMED_S:
            raise TooSlow(
                f"within the robots' limits this motion would take {duration:.0f} s "
                f"(slowest x{float(np.min(f)):.2g} of its {nominal:.0f} s), more than the "
                f"{MAX_RETIMED_S:.0f} s a plan may last: give it fewer robots, a smaller "
                "scale or a longer duration"
            )
        warp = TimeWarp(name, reference, sigma, duration)
        check = kinematics(warp, offsets, duration, limits)
        after = peaks_of(check, robots, limits)
        over = np.maximum.reduce(
            [
                np.max(check.wheel, axis=1) / limits.max_wheel_mps,
                np.max(check.accel, axis=1) / limits.max_accel_mps2,
                np.max(np.abs(check.angular_accel), axis=1) / limits.max_angular_accel_radps2,
            ]
        )
        bad = over > m + CHECK_TOLERANCE
        if not np.any(bad):
            ok = True
            break
        # Lower the allowance around each offending nominal instant, in proportion to the
        # excess, and run the recipe again.
        where = warp.warp(check.t[bad])[0]
        hit = np.zeros_like(tau, dtype=bool)
        hit[np.clip(np.searchsorted(tau, where), 0, len(tau) - 1)] = True
        from scipy.ndimage import maximum_filter1d

        hit = maximum_filter1d(hit.astype(np.float64), 4 * width + 1) > 0
        worst = float(np.max(over[bad]))
        cap = np.where(hit, np.minimum(cap, u) * min(0.9, (m / worst) ** 2), cap)
    assert warp is not None
    t_check = _grid(duration, CHECK_STEP_S)
    return Retiming(
        reference=warp,
        nominal_s=nominal,
        duration_s=duration,
        slowest=float(np.min(np.sqrt(np.maximum(u, 0.0)))),
        before=before,
        after=after,
        rounds=rounds,
        within=ok,
        _tau=warp.warp(t_check)[0],
        _t=t_check,
    )
