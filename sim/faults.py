"""Fault injection for the simulated motion capture: frame loss, blackouts, noise, latency.

Pure: the world asks `PoseFaults` about each frame with its own clock. Random loss is
Bernoulli per frame (every robot of the frame is lost, as when the mocap link drops a packet);
blackouts are periodic bursts (the first one starts one period in) in which every frame is
lost, as when the cameras lose the robots or the Wi-Fi stalls.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

Poses = Mapping[str, tuple[float, float, float]]


@dataclass(frozen=True)
class PoseFaultSpec:
    loss: float = 0.0
    blackout_period_s: float = 0.0
    blackout_s: float = 0.0
    extra_noise_m: float = 0.0
    latency_s: float = 0.0

    @classmethod
    def parse_blackout(cls, spec: str) -> tuple[float, float]:
        """`PERIOD:LENGTH` in seconds, e.g. `10:1`."""
        try:
            period, length = (float(x) for x in spec.split(":"))
        except ValueError:
            raise ValueError(f"blackout {spec!r}: expected PERIOD:LENGTH in seconds") from None
        if not (period > 0 and 0 < length < period):
            raise ValueError(f"blackout {spec!r}: need 0 < LENGTH < PERIOD")
        return period, length

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss < 1.0:
            raise ValueError("frame loss must be in [0, 1)")
        if self.extra_noise_m < 0 or self.latency_s < 0:
            raise ValueError("noise and latency must be >= 0")

    @property
    def active(self) -> bool:
        return bool(self.loss or self.blackout_s or self.extra_noise_m or self.latency_s)


class PoseFaults:
    def __init__(self, spec: PoseFaultSpec, seed: int = 0) -> None:
        self.spec = spec
        self.rng = np.random.default_rng(seed + 7919)
        self.dropped = 0
        self._delayed: deque[tuple[float, int, float, dict[str, tuple[float, float, float]]]]
        self._delayed = deque()

    def in_blackout(self, t: float) -> bool:
        s = self.spec
        if s.blackout_s <= 0 or t < s.blackout_period_s:
            return False
        return (t % s.blackout_period_s) < s.blackout_s

    def blackouts(self, until_s: float) -> list[tuple[float, float]]:
        """Blackout windows [start, end) on the fault clock up to `until_s`."""
        s = self.spec
        if s.blackout_s <= 0:
            return []
        out = []
        k = 1
        while k * s.blackout_period_s < until_s:
            start = k * s.blackout_period_s
            out.append((start, start + s.blackout_s))
            k += 1
        return out

    def apply(
        self, t: float, frame: int, stamp: float, poses: Poses
    ) -> list[tuple[int, float, dict[str, tuple[float, float, float]]]]:
        """The frames to publish now: faults applied, delayed ones released when due."""
        s = self.spec
        lost = self.in_blackout(t) or (s.loss > 0 and self.rng.random() < s.loss)
        if lost:
            self.dropped += 1
        else:
            noisy = dict(poses)
            if s.extra_noise_m > 0:
                noisy = {
                    k: (
                        x + self.rng.normal(0, s.extra_noise_m),
                        y + self.rng.normal(0, s.extra_noise_m),
                        yaw,
                    )
                    for k, (x, y, yaw) in poses.items()
                }
            self._delayed.append((t + s.latency_s, frame, stamp, noisy))
        out = []
        while self._delayed and self._delayed[0][0] <= t:
            _, f, st, p = self._delayed.popleft()
            out.append((f, st, p))
        return out


@dataclass(frozen=True)
class Freeze:
    """`swarm sim --freeze NAME@T:SECONDS`: block that agent's event loop at T for SECONDS.

    The agent process does it itself (its hidden `--freeze T:SECONDS`): the loop sleeps in
    `time.sleep`, so only its threads (the driver's worker) keep running.
    """

    robot: str
    at_s: float
    seconds: float

    @classmethod
    def parse(cls, spec: str) -> Freeze:
        name, sep, when = spec.partition("@")
        at, colon, length = when.partition(":")
        try:
            t, s = float(at), float(length)
        except ValueError:
            t = s = -1.0
        if not (sep and colon and name) or not (0 <= t < 1e6 and 0 < s < 1e6):
            raise ValueError(f"--freeze {spec!r}: expected NAME@T:SECONDS, T >= 0, SECONDS > 0")
        return cls(name, t, s)

    def agent_args(self) -> list[str]:
        return ["--freeze", f"{self.at_s}:{self.seconds}"]


def freeze_args(freezes: list[Freeze], robot: str) -> list[str]:
    """The agent options that make `robot` freeze as asked (the last spec for it wins)."""
    mine = [f for f in freezes if f.robot == robot]
    return mine[-1].agent_args() if mine else []
