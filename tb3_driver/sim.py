"""The `sim` back end: velocity commands to the simulated world over the bus.

The world applies a command for at most its own command timeout (like the OpenCR firmware's
heartbeat rule), so a dead agent stops its simulated robot even without this watchdog.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from swarm.bus import Bus
from swarm.protocol import Command, Keys, encode
from swarm.ticker import wall_time
from tb3_driver.base import DriverError, Telemetry


class SimDriver:
    def __init__(self, robot: str, bus: Bus, swarm: str = "default") -> None:
        self.name = robot
        self._bus = bus
        self._key = Keys(swarm).cmd(robot)
        self._seq = 0
        self._last = (0.0, 0.0)

    async def start(self) -> None:
        return None

    def send(self, v: float, w: float) -> None:
        self._seq += 1
        self._last = (v, w)
        msg = Command(robot=self.name, seq=self._seq, stamp=wall_time(), v=v, w=w)
        self._bus.put(self._key, encode(msg))

    async def stop(self) -> None:
        self.send(0.0, 0.0)

    def telemetry(self) -> Telemetry:
        return Telemetry(extra={"commanded_v": self._last[0], "commanded_w": self._last[1]})


def create(robot: str, options: Mapping[str, Any], bus: Bus | None) -> SimDriver:
    if bus is None:
        raise DriverError("the sim driver needs the swarm bus to reach the simulated world")
    return SimDriver(robot, bus, str(options.get("_swarm", "default")))
