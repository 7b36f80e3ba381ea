"""Back end `zenoh-ros2`: drive a ROS 2 robot whose middleware speaks Zenoh, with no DDS here.

Two robots are served (setting `flavour`):

- ``bridge``: the robot runs zenoh-bridge-ros2dds next to its DDS bringup; ROS topic
  ``/<namespace>/cmd_vel`` is Zenoh key ``<namespace>/cmd_vel``, payload plain CDR;
- ``rmw``: the robot runs ROS 2 (Jazzy or later) on rmw_zenoh; the key carries the domain,
  the DDS type name and its RIHS01 hash, and every sample needs rmw_zenoh's attachment
  (sequence number, timestamp, 16-byte publisher id), without which it is dropped.

Either way the payload is the Twist or TwistStamped CDR of `tb3_driver.cdr` (setting
`stamped`), and it goes out through the swarm bus (`Bus.put`), so this module never imports
zenoh. As with DDS, the robot keeps its last command forever, so a task publishes the
latest command at a fixed rate (`rate_hz`) and `stop` sends zero twice, one period apart.
Odometry comes back on ``<namespace>/odom`` (bridge) or its rmw_zenoh key (any type hash).

Options: flavour ("bridge"), namespace (""), topic ("cmd_vel"), odom_topic ("odom"),
domain (30, rmw only), stamped (false), frame_id (""), rate_hz (20), type_hash (the
RIHS01 hash of the command type, to override the built-in one after a ROS upgrade).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import threading
import time
import uuid
from collections.abc import Callable, Mapping
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from swarm.bus import Bus, Subscription
from swarm.config import TimeoutsSection
from swarm.geometry import yaw_from_quaternion
from tb3_driver import cdr, rmw_zenoh
from tb3_driver.base import CommandDeadline, DriverError, Telemetry, user_options, watchdog_s
from tb3_driver.opencr import clamp_command

log = logging.getLogger(__name__)

ODOMETRY_FRESH_S = 1.0
"""Odometry younger than this counts as a sign that the robot is there."""


class ZenohRos2Options(BaseModel):
    """The `zenoh-ros2` back end's settings, checked before anything is published."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    flavour: Literal["bridge", "rmw"] = "bridge"
    namespace: str = ""
    topic: str = "cmd_vel"
    odom_topic: str = "odom"
    domain: int = 30
    stamped: bool = False
    frame_id: str = ""
    rate_hz: Annotated[float, Field(gt=0, le=200)] = 20.0
    type_hash: str | None = None

    @field_validator("domain")
    @classmethod
    def _domain(cls, value: int) -> int:
        return rmw_zenoh.check_domain(value)

    @field_validator("topic", "odom_topic")
    @classmethod
    def _topic(cls, value: str) -> str:
        rmw_zenoh.ros_name("", value)
        return value

    @field_validator("namespace")
    @classmethod
    def _namespace(cls, value: str) -> str:
        rmw_zenoh.ros_name(value, "cmd_vel")
        return value

    @field_validator("type_hash")
    @classmethod
    def _hash(cls, value: str | None) -> str | None:
        return None if value is None else rmw_zenoh.check_type_hash(value)

    @property
    def type_name(self) -> str:
        return rmw_zenoh.TWIST_STAMPED if self.stamped else rmw_zenoh.TWIST

    @property
    def cmd_key(self) -> str:
        if self.flavour == "bridge":
            return rmw_zenoh.bridge_key(self.namespace, self.topic)
        type_hash = self.type_hash or rmw_zenoh.TYPE_HASHES[self.type_name]
        return rmw_zenoh.rmw_key(self.domain, self.namespace, self.topic, self.type_name, type_hash)

    @property
    def odom_keyexpr(self) -> str:
        if self.flavour == "bridge":
            return rmw_zenoh.bridge_key(self.namespace, self.odom_topic)
        return rmw_zenoh.rmw_key_any_hash(
            self.domain, self.namespace, self.odom_topic, rmw_zenoh.ODOMETRY
        )

    @property
    def subscriber_tokens(self) -> str | None:
        """Where the robot's rmw_zenoh announces its cmd_vel subscription (rmw only)."""
        if self.flavour != "rmw":
            return None
        return rmw_zenoh.subscriber_tokens(self.domain, self.namespace, self.topic, self.type_name)


def parse_options(options: Mapping[str, Any]) -> ZenohRos2Options:
    """Options from a swarm file or the CLI; None values (unset CLI flags) are dropped."""
    given = {k: v for k, v in user_options(options).items() if v is not None}
    try:
        return ZenohRos2Options(**given)
    except (ValidationError, rmw_zenoh.RosNameError) as exc:
        raise DriverError(f"zenoh-ros2 driver options: {exc}") from exc


def encode_command(opts: ZenohRos2Options, v: float, w: float, stamp_ns: int) -> bytes:
    """The CDR payload for one velocity command, as the robot's subscriber expects it."""
    twist = cdr.Twist.planar(v, w)
    if not opts.stamped:
        return cdr.encode_twist(twist)
    header = cdr.Header(cdr.Time.from_ns(stamp_ns), opts.frame_id)
    return cdr.encode_twist_stamped(cdr.TwistStamped(header, twist))


class ZenohRos2Driver:
    """A ROS 2 robot's /cmd_vel as Zenoh samples, published at a fixed rate."""

    def __init__(
        self,
        robot: str,
        opts: ZenohRos2Options,
        bus: Bus,
        gid: bytes | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
        deadline_s: float | None = None,
    ) -> None:
        self.name = robot
        self.deadline = CommandDeadline(
            TimeoutsSection().watchdog_s if deadline_s is None else deadline_s
        )
        self.clamped = 0
        self._loop_published_at = time.monotonic()
        self._guard_stop = threading.Event()
        self._guard: threading.Thread | None = None
        self.options = opts
        self.key = opts.cmd_key
        # rmw_zenoh gives each publisher a random id, and so do we.
        self.gid = gid if gid is not None else uuid.uuid4().bytes
        self._bus = bus
        self._clock_ns = clock_ns
        self._command = (0.0, 0.0)
        self._sequence = 1  # rmw_zenoh numbers a publisher's samples from 1
        self._published = 0
        self._errors = 0
        self._decode_errors = 0
        self._rejected = 0
        self._odometry: tuple[float, float, float] | None = None
        self._odometry_twist: tuple[float, float] | None = None
        self._odometry_at: float | None = None
        self._robot_subscribers: set[str] = set()
        self._subs: list[Subscription] = []
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        if self._task is not None:
            raise DriverError(f"{self.name}: zenoh-ros2 driver already started")
        self._subs.append(self._bus.subscribe(self.options.odom_keyexpr, self._on_odometry))
        tokens = self.options.subscriber_tokens
        if tokens is not None:
            self._subs.append(self._bus.watch_liveliness(tokens, self._on_token))
        self._task = asyncio.get_running_loop().create_task(self._publish_loop())
        self._guard_stop.clear()
        self._guard = threading.Thread(target=self._guard_loop, name=f"ros2-deadline-{self.name}")
        self._guard.daemon = True
        self._guard.start()

    def send(self, v: float, w: float) -> None:
        if not (math.isfinite(v) and math.isfinite(w)):
            log.warning("%s: non-finite command (%r, %r) replaced by zero", self.name, v, w)
            self._rejected += 1
            v, w = 0.0, 0.0
        cv, cw = clamp_command(v, w)
        self.clamped += (cv, cw) != (v, w)
        self._command = (float(cv), float(cw))
        self.deadline.noted()

    async def stop(self) -> None:
        if self._task is None:
            return
        self._guard_stop.set()
        if self._guard is not None:
            await asyncio.to_thread(self._guard.join, 1.0)
            self._guard = None
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task
        self._task = None
        self._command = (0.0, 0.0)
        # Zenoh has no acknowledgement to wait for; a second zero one period later covers
        # a sample dropped under congestion.
        self._publish(0.0, 0.0)
        await asyncio.sleep(1.0 / self.options.rate_hz)
        self._publish(0.0, 0.0)
        for sub in self._subs:
            sub.close()
        self._subs.clear()

    def telemetry(self) -> Telemetry:
        now = time.monotonic()
        fresh = self._odometry_at is not None and now - self._odometry_at < ODOMETRY_FRESH_S
        extra: dict[str, Any] = {
            "flavour": self.options.flavour,
            "namespace": self.options.namespace,
            "stamped": self.options.stamped,
            "key": self.key,
            "published": self._published,
            "errors": self._errors,
            "decode_errors": self._decode_errors,
            "rejected_commands": self._rejected,
            "command": self._command,
        }
        if self.options.flavour == "rmw":
            extra["domain"] = self.options.domain
            extra["robot_subscribers"] = len(self._robot_subscribers)
        if self._odometry_at is not None:
            extra["odometry_age_s"] = now - self._odometry_at
            extra["odometry_twist"] = self._odometry_twist
        return Telemetry(
            connected=fresh or bool(self._robot_subscribers),
            odometry=self._odometry,
            extra=extra,
        )

    async def _publish_loop(self) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / self.options.rate_hz
        deadline = loop.time()
        while True:
            self._loop_published_at = time.monotonic()
            self._publish(*((0.0, 0.0) if self.deadline.expired() else self._command))
            deadline += period
            now = loop.time()
            if deadline < now:  # the loop stalled: restart the schedule, do not burst
                deadline = now
            await asyncio.sleep(deadline - now)

    def _guard_loop(self) -> None:
        """Zero from a thread while the loop's publisher is stalled and commands are stale.

        ROS 2 robots keep their last velocity: a blocked event loop would leave the robot
        driving. The loop's publisher applies the same deadline whenever it runs, so this
        thread only publishes while the loop itself is stuck.
        """
        period = 1.0 / self.options.rate_hz
        while not self._guard_stop.wait(period):
            stalled = time.monotonic() - self._loop_published_at > self.deadline.timeout_s
            if stalled and self.deadline.expired():
                self._publish(0.0, 0.0)

    def _publish(self, v: float, w: float) -> None:
        try:
            stamp_ns = self._clock_ns()
            payload = encode_command(self.options, v, w, stamp_ns)
            attachment = None
            if self.options.flavour == "rmw":
                attachment = rmw_zenoh.Attachment(self._sequence, stamp_ns, self.gid).encode()
            self._bus.put(self.key, payload, attachment=attachment)
        except Exception as exc:
            self._errors += 1
            if self._errors == 1 or self._errors % 100 == 0:
                log.warning(
                    "%s: publishing on %s failed (%d so far): %s",
                    self.name,
                    self.key,
                    self._errors,
                    exc,
                )
            return
        self._sequence += 1
        self._published += 1

    def _on_odometry(self, key: str, payload: bytes) -> None:
        try:
            odom = cdr.decode_odometry(payload)
        except cdr.CdrError as exc:
            self._decode_errors += 1
            log.debug("%s: bad odometry on %s: %s", self.name, key, exc)
            return
        q = odom.orientation
        self._odometry = (odom.position.x, odom.position.y, yaw_from_quaternion(q.x, q.y, q.z, q.w))
        self._odometry_twist = (odom.twist.linear.x, odom.twist.angular.z)
        self._odometry_at = time.monotonic()

    def _on_token(self, key: str, alive: bool) -> None:
        if alive:
            self._robot_subscribers.add(key)
        else:
            self._robot_subscribers.discard(key)


def create(robot: str, options: Mapping[str, Any], bus: Bus | None) -> ZenohRos2Driver:
    """The `swarm.drivers` entry point; needs the swarm bus, over which it publishes."""
    if bus is None:
        raise DriverError(
            f"{robot}: the zenoh-ros2 driver publishes through the swarm bus and got none "
            "(swarm drive: give --bus, e.g. --bus client:tcp/ROBOT_IP:7447)"
        )
    return ZenohRos2Driver(robot, parse_options(options), bus, deadline_s=watchdog_s(options))
