"""The driver seam: what an agent needs from any robot, and the watchdog every back end gets.

A back end is registered under the entry-point group `swarm.drivers` as a factory
`create(robot: str, options: Mapping[str, Any], bus: Bus | None) -> Driver`, so a lab's own
package can add a robot type without touching this one.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Protocol, runtime_checkable

from swarm.bus import Bus
from swarm.config import TimeoutsSection


class DriverError(RuntimeError):
    """A back end cannot reach or command its robot; the message says what to check."""


@dataclass(frozen=True)
class Telemetry:
    """What a back end reports about its robot; fields it cannot measure stay None."""

    stamp: float = field(default_factory=time.time)
    connected: bool = True
    battery_v: float | None = None
    wheel_velocity_mps: tuple[float, float] | None = None
    wheel_position_rad: tuple[float, float] | None = None
    odometry: tuple[float, float, float] | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)


@runtime_checkable
class Driver(Protocol):
    """A robot's velocity interface. `send` never blocks: back ends queue or publish."""

    name: str

    async def start(self) -> None:
        """Connect and check the robot; raise DriverError with a fix when it cannot."""

    def send(self, v: float, w: float) -> None:
        """Command body velocities (m/s, rad/s), already within the robot's limits."""

    async def stop(self) -> None:
        """Command zero, make sure it is delivered, and release the robot."""

    def telemetry(self) -> Telemetry:
        """The latest telemetry; cheap, callable every tick."""


DriverFactory = Callable[[str, Mapping[str, Any], Bus | None], Driver]

CONTEXT_PREFIX = "_"
"""Option keys the agent adds for context (`_swarm`: the swarm name), not from the user."""


WATCHDOG_OPTION = "_watchdog_s"
"""The context key carrying the swarm file's `timeouts.watchdog_s` to a back end."""


def watchdog_s(options: Mapping[str, Any]) -> float:
    """The command deadline a back end's own thread enforces (the swarm file's, by default)."""
    from swarm.config import TimeoutsSection

    value = options.get(WATCHDOG_OPTION, TimeoutsSection().watchdog_s)
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise DriverError(f"{WATCHDOG_OPTION} must be a positive number of seconds, got {value!r}")
    return float(value)


class CommandDeadline:
    """The newest command's age, read by a back end's worker thread.

    The asyncio Watchdog below cannot run while the event loop is blocked; a worker thread
    that keeps resending the last command would then drive on. Each worker asks this instead
    and commands zero once no fresh command came within `timeout_s`, whatever the loop does.
    """

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.trips = 0
        self._at = time.monotonic()
        self._expired = False

    def noted(self) -> None:
        """A fresh command arrived (called from `send`)."""
        self._at = time.monotonic()
        self._expired = False

    def remaining_s(self) -> float:
        """How long until the newest command expires (0 once it has)."""
        return max(0.0, self.timeout_s - (time.monotonic() - self._at))

    def expired(self) -> bool:
        late = time.monotonic() - self._at >= self.timeout_s
        if late and not self._expired:
            self._expired = True
            self.trips += 1
        return late


def user_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """The options a user wrote, without the agent's context keys (for strict validation)."""
    return {k: v for k, v in options.items() if not k.startswith(CONTEXT_PREFIX)}


def load_driver(kind: str) -> DriverFactory:
    """The factory registered for a back-end name in the `swarm.drivers` entry-point group."""
    found = {ep.name: ep for ep in entry_points(group="swarm.drivers")}
    if kind not in found:
        known = ", ".join(sorted(found)) or "none installed"
        raise DriverError(f"unknown driver {kind!r}; installed back ends: {known}")
    factory: DriverFactory = found[kind].load()
    return factory


class Watchdog:
    """Wraps any driver: when no command arrives for `timeout_s`, it commands zero.

    The stock OpenCR firmware times out only its heartbeat, and ROS 2 robots never time out
    a velocity, so the host side must make a silent agent stop its robot. The watchdog runs
    as its own task so that a stalled control loop still trips it.
    """

    def __init__(self, inner: Driver, timeout_s: float = TimeoutsSection().watchdog_s) -> None:
        self.inner = inner
        self.name = inner.name
        self.timeout_s = timeout_s
        self.trips = 0
        self._last_command = time.monotonic()
        self._tripped = False
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        await self.inner.start()
        self._last_command = time.monotonic()
        self._task = asyncio.get_running_loop().create_task(self._watch())

    def send(self, v: float, w: float) -> None:
        self._last_command = time.monotonic()
        self._tripped = False
        self.inner.send(v, w)

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        await self.inner.stop()

    def telemetry(self) -> Telemetry:
        return self.inner.telemetry()

    @property
    def tripped(self) -> bool:
        return self._tripped

    async def _watch(self) -> None:
        period = self.timeout_s / 3.0
        while True:
            await asyncio.sleep(period)
            quiet = time.monotonic() - self._last_command
            if quiet >= self.timeout_s and not self._tripped:
                self._tripped = True
                self.trips += 1
                self.inner.send(0.0, 0.0)
            elif self._tripped:
                # Keep asserting zero: some links (DDS, the OpenCR) need a steady stream.
                self.inner.send(0.0, 0.0)
