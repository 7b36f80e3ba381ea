"""Robot plants: unicycles whose wheels saturate like the Burger's motors. Pure numpy.

The wheels are clipped independently, as real motors saturate: unlike the agent's own
curvature-keeping limiter, this one bends the path, so an agent that over-asks is punished
the way a real robot would punish it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from swarm.geometry import DiffDriveLimits, FloatArray, unicycle_step


class Plants:
    def __init__(
        self,
        names: Sequence[str],
        starts: Mapping[str, tuple[float, float, float]],
        limits: DiffDriveLimits,
    ) -> None:
        self.names = list(names)
        self.limits = limits
        self.poses = np.array([starts[n] for n in self.names], dtype=np.float64)
        self.commands = np.zeros((len(self.names), 2))
        self.applied = np.zeros((len(self.names), 2))
        self.index = {n: i for i, n in enumerate(self.names)}

    def command(self, name: str, v: float, w: float) -> None:
        self.commands[self.index[name]] = (v, w)

    def applied_velocity(self, v: float, w: float) -> tuple[float, float]:
        lim = self.limits
        v = max(-lim.max_linear_mps, min(lim.max_linear_mps, v))
        w = max(-lim.max_angular_radps, min(lim.max_angular_radps, w))
        left, right = lim.wheel_speeds(v, w)
        cap = lim.max_wheel_speed_mps
        left, right = max(-cap, min(cap, left)), max(-cap, min(cap, right))
        return lim.body_velocity(left, right)

    def step(self, dt: float) -> None:
        for i in range(len(self.names)):
            v, w = self.applied_velocity(*self.commands[i])
            self.applied[i] = (v, w)
            x, y, theta = self.poses[i]
            self.poses[i] = unicycle_step(float(x), float(y), float(theta), v, w, dt)


START_HALF_WIDTH_M = 1.2
# Random placement one by one jams when discs cover about 55 % of the square; at 35 % every
# robot still finds a place within a few tries.
START_COVERAGE = 0.35


def random_starts(
    names: Sequence[str],
    seed: int,
    half_width_m: float | None = None,
    min_separation_m: float = 0.4,
) -> dict[str, tuple[float, float, float]]:
    """Uniform random poses in a square, pairwise at least `min_separation_m` apart.

    The square is 2.4 m wide, or wider when that many robots would crowd it (32 robots at
    0.4 m need about 3.4 m).
    """
    if half_width_m is None:
        discs = len(names) * math.pi * (min_separation_m / 2.0) ** 2
        half_width_m = max(START_HALF_WIDTH_M, math.sqrt(discs / START_COVERAGE) / 2.0)
    rng = np.random.default_rng(seed)
    placed: list[FloatArray] = []
    out: dict[str, tuple[float, float, float]] = {}
    for name in names:
        for _ in range(10_000):
            p = rng.uniform(-half_width_m, half_width_m, size=2)
            if all(np.hypot(*(p - q)) >= min_separation_m for q in placed):
                break
        else:
            raise ValueError(f"cannot place {len(names)} robots {min_separation_m} m apart")
        placed.append(p)
        out[name] = (float(p[0]), float(p[1]), float(rng.uniform(-np.pi, np.pi)))
    return out
