"""Re-planning around a robot that died where it stood. Pure.

Theory of operation.
- An agent that dies (SIGKILL, a crash, a Pi without power) leaves its robot where it was:
  the driver's watchdog stops it, and the motion capture still sees it. Failover keeps the
  survivors on the reference, but a moving formation's slots sweep the floor and a stopped
  robot on their way blocks them. In f4 (a rotating ring) with its informed robot killed,
  the next robot round the ring reached the body 5 s later, and the safety filter rightly
  held it there, 1.2 m behind its slot, for the rest of the run.
- The leader re-plans with the free parameter the formation state already has: its scale
  (xi[3]). Every `check_s` it samples the survivors' slots over the next `horizon_s` of the
  trajectory and asks whether any comes within `clearance_m` of a dead robot, or of another
  survivor, or moves faster than `max_speed_mps`. If the current plan fails, it tries scale
  factors nearest 1 first (`factors`), each reached by a smoothstep over `ramp_s` of wall
  time (continuous derivatives for the agents' feed-forward):
  1. a factor whose ramp keeps the moving formation clear all along: take it, keep moving;
  2. else a factor that is clear once reached, with the trajectory held while the scale
     ramps (the leader's pace goes to rest, the slots move only radially): take it, and
     hold until the ramp is done;
  3. else hold where it is and report who blocks it, rather than drive into the body.
  With no dead robot left (carried out of the arena: its pose went stale) the scale ramps
  back to 1. The template is unchanged: no robot changes slot.
- The derivatives the leader publishes combine the (paced) trajectory's with the ramp's:
  scale s k(t), rate s' k + s k', accel s'' k + 2 s' k' + s k''.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from swarm.config import LimitsSection, SafetySection, SwarmConfig
from swarm.geometry import FloatArray, formation_points

Vec4 = tuple[float, float, float, float]
XiAt = Callable[[float], Vec4]  # xi_d at a trajectory time

# Clear of a dead robot by the safety filter's distance and this margin; slots no faster
# than this share of a wheel's top speed, leaving the rest for turning.
CLEARANCE_MARGIN_M = 0.08
SLOT_SPEED_SHARE = 0.85
# The swarm file's models hold the defaults these derive from.
_SHIPPED_SAFETY = SafetySection()
_SHIPPED_LIMITS = LimitsSection()


@dataclass(frozen=True)
class AvoidRule:
    """Defaults: `for_robots` of the swarm file's defaults; `from_config` of a swarm file."""

    clearance_m: float = _SHIPPED_SAFETY.min_distance_m + CLEARANCE_MARGIN_M
    horizon_s: float = 10.0
    step_s: float = 0.1
    ramp_s: float = 6.0
    check_s: float = 0.5
    max_speed_mps: float = SLOT_SPEED_SHARE * _SHIPPED_LIMITS.max_wheel_speed_mps
    factors: tuple[float, ...] = tuple(round(0.5 + 0.05 * i, 2) for i in range(31))  # 0.5-2

    @classmethod
    def for_robots(cls, min_distance_m: float, max_wheel_speed_mps: float) -> AvoidRule:
        return cls(
            clearance_m=min_distance_m + CLEARANCE_MARGIN_M,
            max_speed_mps=SLOT_SPEED_SHARE * max_wheel_speed_mps,
        )

    @classmethod
    def from_config(cls, config: SwarmConfig) -> AvoidRule:
        return cls.for_robots(config.safety.min_distance_m, config.limits.max_wheel_speed_mps)


@dataclass(frozen=True)
class ScaleRamp:
    """Scale factor k(t): from k_from at start_s to k_to at start_s + ramp_s (smoothstep)."""

    k_from: float = 1.0
    k_to: float = 1.0
    start_s: float = 0.0
    ramp_s: float = 1.0

    def _u(self, t: float) -> float:
        return min(max((t - self.start_s) / self.ramp_s, 0.0), 1.0)

    def factor(self, t: float) -> float:
        return float(self.factors(np.asarray(t)))

    def rate(self, t: float) -> float:
        u = self._u(t)
        return (self.k_to - self.k_from) * 6.0 * u * (1.0 - u) / self.ramp_s

    def accel(self, t: float) -> float:
        if not 0.0 < t - self.start_s < self.ramp_s:
            return 0.0
        u = self._u(t)
        return (self.k_to - self.k_from) * (6.0 - 12.0 * u) / self.ramp_s**2

    def factors(self, t: FloatArray) -> FloatArray:
        u = np.clip((t - self.start_s) / self.ramp_s, 0.0, 1.0)
        return np.asarray(self.k_from + (self.k_to - self.k_from) * u * u * (3.0 - 2.0 * u))

    def done(self, t: float) -> bool:
        return t >= self.start_s + self.ramp_s


def scaled(xi: Vec4, rate: Vec4, accel: Vec4, ramp: ScaleRamp, t: float) -> tuple[Vec4, Vec4, Vec4]:
    """xi_d and its wall-time derivatives with the scale multiplied by k(t)."""
    k, dk, ddk = ramp.factor(t), ramp.rate(t), ramp.accel(t)
    s, ds, dds = xi[3], rate[3], accel[3]
    return (
        (xi[0], xi[1], xi[2], s * k),
        (rate[0], rate[1], rate[2], ds * k + s * dk),
        (accel[0], accel[1], accel[2], dds * k + 2.0 * ds * dk + s * ddk),
    )


@dataclass(frozen=True)
class Decision:
    ramp: ScaleRamp
    hold: bool  # the trajectory must wait (the ramp is under way, or nothing clears)
    blocked_by: tuple[str, ...] = ()
    clearance_m: float = float("inf")  # least distance to a dead robot on the chosen plan


class Avoider:
    """Keeps the chosen plan and re-checks it against the dead robots' positions."""

    def __init__(self, rule: AvoidRule) -> None:
        self.rule = rule
        self.decision = Decision(ScaleRamp(), False)
        self._next_check = 0.0

    def due(self, now: float) -> bool:
        return now >= self._next_check

    def update(
        self,
        now: float,
        tau: float,
        xi_at: XiAt,
        offsets: Mapping[str, tuple[float, float]],
        obstacles: Mapping[str, tuple[float, float]],
    ) -> Decision:
        """Re-plan at wall time `now` and trajectory time `tau`; survivors' `offsets`."""
        self._next_check = now + self.rule.check_s
        self.decision = plan_around(
            now, tau, xi_at, offsets, obstacles, self.decision.ramp, self.rule
        )
        return self.decision


def plan_around(
    now: float,
    tau: float,
    xi_at: XiAt,
    offsets: Mapping[str, tuple[float, float]],
    obstacles: Mapping[str, tuple[float, float]],
    current: ScaleRamp,
    rule: AvoidRule,
) -> Decision:
    """The scale ramp to follow from `now` (see the module docstring for the order)."""
    k_now = current.factor(now)
    if not obstacles or not offsets:
        if current.k_to == 1.0:
            return Decision(current, False)
        return Decision(ScaleRamp(k_now, 1.0, now, rule.ramp_s), False)
    off = np.array(list(offsets.values()), dtype=np.float64)
    obs = np.array(list(obstacles.values()), dtype=np.float64)
    ahead = np.arange(0.0, rule.horizon_s + 1e-9, rule.step_s)
    running = _Frames(xi_at, tau + ahead, off)
    waiting_for = max(current.ramp_s, rule.ramp_s)
    waiting = np.arange(0.0, waiting_for + 1e-9, rule.step_s)
    parked = _Frames(xi_at, np.full(len(waiting), tau), off)

    def moving(ramp: ScaleRamp) -> float:
        """Clearance if the trajectory runs on (at pace 1) while k follows `ramp`."""
        return running.clearance(ramp.factors(now + ahead), obs, rule)

    def held(ramp: ScaleRamp) -> float:
        """Clearance if the trajectory waits at tau until `ramp` is done, then runs on."""
        first = parked.clearance(ramp.factors(now + waiting), obs, rule)
        then = running.clearance(np.full(len(ahead), ramp.k_to), obs, rule)
        return min(first, then)

    c = moving(current)
    if c >= rule.clearance_m:
        return Decision(current, False, clearance_m=c)
    if not current.done(now):
        c = held(current)
        if c >= rule.clearance_m:
            return Decision(current, True, clearance_m=c)
    candidates = [ScaleRamp(k_now, k, now, rule.ramp_s) for k in _by_distance_to_1(rule)]
    for ramp in candidates:
        c = moving(ramp)
        if c >= rule.clearance_m:
            return Decision(ramp, False, clearance_m=c)
    for ramp in candidates:
        c = held(ramp)
        if c >= rule.clearance_m:
            return Decision(ramp, True, clearance_m=c)
    return Decision(ScaleRamp(k_now, k_now, now, rule.ramp_s), True, tuple(sorted(obstacles)))


def _by_distance_to_1(rule: AvoidRule) -> list[float]:
    return sorted({*rule.factors, 1.0}, key=lambda k: (abs(k - 1.0), k))


class _Frames:
    """The formation frame at sampled trajectory times, ready to place the slots at any k."""

    def __init__(self, xi_at: XiAt, taus: FloatArray, offsets: FloatArray) -> None:
        xis = np.array([xi_at(float(t)) for t in taus], dtype=np.float64)
        self.centre = xis[:, None, :2]
        # Slot minus centre at k = 1: eq. 3.37 about the origin.
        self.spread = np.array([formation_points((0.0, 0.0, x[2], x[3]), offsets) for x in xis])

    def clearance(self, factors: FloatArray, obstacles: FloatArray, rule: AvoidRule) -> float:
        """Least distance from a survivor's slot to a dead robot, with the scale times k.

        A plan that brings two survivors within the clearance, or asks a slot to move faster
        than max_speed_mps between samples, scores -inf: it is never chosen.
        """
        paths = self.centre + factors[:, None, None] * self.spread
        n = paths.shape[1]
        if n > 1:
            gaps = np.linalg.norm(paths[:, :, None, :] - paths[:, None, :, :], axis=-1)
            gaps[:, np.arange(n), np.arange(n)] = np.inf
            if float(gaps.min()) < rule.clearance_m:
                return -np.inf
        if len(paths) > 1:
            speeds = np.linalg.norm(np.diff(paths, axis=0), axis=-1) / rule.step_s
            if float(speeds.max()) > rule.max_speed_mps:
                return -np.inf
        to_obstacles = np.linalg.norm(paths[:, :, None, :] - obstacles[None, None, :, :], axis=-1)
        return float(to_obstacles.min())
