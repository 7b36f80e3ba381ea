"""The leader's pace: its trajectory clock slows to a stop while a robot is blind. Pure.

Theory of operation.
- An agent whose robot has had no pose for `timeouts.pose_s` stops it (agent/estimator.py):
  a robot must not drive on dead reckoning for long. A reference that does not know that
  runs on through a mocap blackout while every robot stands still, and the formation error
  grows by the reference's speed times the rest of the blackout (bench/results/faults.md).
- So the leader also reads the pose frames (`poses/*`) and runs its trajectory at a pace p in [0, 1]
  (trajectory seconds per second). While some robot's newest pose is older than
  `after_s`, p falls to 0 over `ramp_s`; when every robot is seen again it rises back to 1
  over `resume_s`. With after_s + ramp_s <= timeouts.pose_s the reference is at rest by the
  time the robots stop, and the swarm waits where it is instead of falling behind. The
  way back is gentler (`leader.hold_resume_s`): the robots start from rest, and the graph
  passes the reference on hop by hop, so a short ramp leaves the uninformed ones behind.
- The published derivatives are those of the slowed trajectory: with tau the trajectory
  time, d xi/dt = p xi'(tau) and d2 xi/dt2 = p^2 xi''(tau) + (dp/dt) xi'(tau), so the agents'
  feed-forward follows the slow-down exactly.
- A robot whose poses have been missing for longer than `give_up_s` no longer holds the
  swarm (it left the arena or its rigid body is gone): the others go on without it. A robot
  never seen holds nothing.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from swarm.config import LeaderSection, SwarmConfig

# The swarm file's models hold the defaults; this class only reads them.
_SHIPPED = LeaderSection()


@dataclass(frozen=True)
class PaceRule:
    """The swarm file's `leader.hold_*` (defaults and `from_config`)."""

    after_s: float = _SHIPPED.hold_after_s
    ramp_s: float = _SHIPPED.hold_ramp_s
    give_up_s: float = _SHIPPED.hold_give_up_s
    resume_s: float = _SHIPPED.hold_resume_s

    @classmethod
    def from_config(cls, config: SwarmConfig) -> PaceRule:
        lead = config.leader
        return cls(lead.hold_after_s, lead.hold_ramp_s, lead.hold_give_up_s, lead.hold_resume_s)


def blind_robots(ages: Mapping[str, float], rule: PaceRule) -> list[str]:
    """The robots whose poses are late enough to hold the swarm (ages of their newest)."""
    return sorted(r for r, age in ages.items() if rule.after_s < age <= rule.give_up_s)


class Pace:
    """Trajectory time advanced at a pace that ramps between 0 and 1."""

    def __init__(self, rule: PaceRule) -> None:
        self.rule = rule
        self.tau = 0.0  # trajectory time
        self.pace = 1.0
        self.pace_rate = 0.0  # d pace / dt over the last step
        self.held_s = 0.0  # wall time lost to holding, in total

    def advance(self, dt: float, hold: bool) -> float:
        """Move on by dt seconds of wall time; the new trajectory time."""
        if dt <= 0.0:
            return self.tau
        target = 0.0 if hold else 1.0
        new = min(
            max(target, self.pace - dt / self.rule.ramp_s), self.pace + dt / self.rule.resume_s
        )
        self.pace_rate = (new - self.pace) / dt
        self.tau += 0.5 * (self.pace + new) * dt
        self.held_s += dt - 0.5 * (self.pace + new) * dt
        self.pace = new
        return self.tau

    def scale(
        self, rate: tuple[float, ...], accel: tuple[float, ...]
    ) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float]]:
        """The reference's derivatives in wall time, at the current pace."""
        p, dp = self.pace, self.pace_rate
        r = tuple(p * v for v in rate)
        a = tuple(p * p * av + dp * v for av, v in zip(accel, rate, strict=True))
        return (r[0], r[1], r[2], r[3]), (a[0], a[1], a[2], a[3])
