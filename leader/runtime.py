"""The leader process: publishes a `Plan`'s reference and template on the bus.

The trajectory clock starts when every robot of the swarm is alive (liveliness), so a
moving formation does not run away while agents are still booting; until then xi_d(0) is
published, which lets agents converge on the start of the trajectory.
"""

from __future__ import annotations

import asyncio
import time

from leader.reference import Plan
from swarm.bus import Bus
from swarm.geometry import wrap_angle
from swarm.protocol import Formation, Keys, LeaderState, Status, encode
from swarm.ticker import Ticker

FORMATION_PERIOD_S = 0.5
STATUS_PERIOD_S = 1.0


class LeaderRuntime:
    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        plan: Plan,
        robots: list[str],
        rate_hz: float = 20.0,
        wait_for_robots: bool = True,
        name: str = "leader",
    ) -> None:
        self.bus = bus
        self.keys = keys
        self.plan = plan
        self.robots = robots
        self.name = name
        self.ticker = Ticker(rate_hz)
        self.alive: set[str] = set()
        self.wait_for_robots = wait_for_robots
        self.t0: float | None = None
        self.seq = 0
        self._next_formation = 0.0
        self._next_status = 0.0
        self._formation = Formation(formation=plan.name, version=1, offsets=dict(plan.offsets))

    def _on_alive(self, key: str, alive: bool) -> None:
        who = self.keys.last_chunk(key)
        if alive:
            self.alive.add(who)
        else:
            self.alive.discard(who)

    @property
    def started(self) -> bool:
        return self.t0 is not None

    def tick(self, now: float) -> None:
        if self.t0 is None and (not self.wait_for_robots or set(self.robots) <= self.alive):
            self.t0 = now
        t = 0.0 if self.t0 is None else now - self.t0
        sample = self.plan.reference.sample(t)
        rate, accel = sample.xi_rate, sample.xi_accel
        if self.t0 is None:
            rate = accel = (0.0, 0.0, 0.0, 0.0)
        self.seq += 1
        msg = LeaderState(
            seq=self.seq,
            stamp=time.time(),
            formation=self.plan.name,
            xi=(sample.xi[0], sample.xi[1], wrap_angle(sample.xi[2]), sample.xi[3]),
            xi_rate=rate,
            xi_accel=accel,
        )
        self.bus.put(self.keys.leader_state, encode(msg))
        if now >= self._next_formation:
            self._next_formation = now + FORMATION_PERIOD_S
            self.bus.put(self.keys.leader_formation, encode(self._formation))
        if now >= self._next_status:
            self._next_status = now + STATUS_PERIOD_S
            fields: dict[str, float | int | bool | str] = {
                "formation": self.plan.name,
                "started": self.started,
                "trajectory_time_s": t,
                "robots_alive": len(self.alive),
                **self.ticker.stats.as_fields(),
            }
            status = Status(source=self.name, role="leader", stamp=time.time(), fields=fields)
            self.bus.put(self.keys.status(self.name), encode(status))

    async def run(self, stop: asyncio.Event) -> None:
        token = self.bus.declare_token(self.keys.alive(self.name))
        watch = self.bus.watch_liveliness(self.keys.alive("*"), self._on_alive)
        try:
            await self.ticker.run(self.tick, stop)
        finally:
            watch.close()
            token.close()
