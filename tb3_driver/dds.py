"""Back end `dds`: drive a TurtleBot3 that runs the stock ROS 2 bringup, over Cyclone DDS.

The robot's turtlebot3_node subscribes `/cmd_vel` (DDS topic ``rt/cmd_vel``, or
``rt/<namespace>/cmd_vel``) as Twist on Humble or TwistStamped on Jazzy and later (setting
`stamped`), RELIABLE, VOLATILE, KeepLast(10), and it never times a command out. So this
back end publishes the latest command at a fixed rate (`rate_hz`) from a thread of its own,
which keeps every DDS call off the asyncio loop (`send` only stores the command), and on
`stop` or interpreter exit writes an explicit zero and waits for the robot to acknowledge
it. It also reads ``rt/<namespace>/odom`` into the telemetry.

The network side is Cyclone's own configuration: set CYCLONEDDS_URI to pin the interface
(docs/robots.md); the domain id is the robot's ROS_DOMAIN_ID (`domain`, 30 as in the
ROBOTIS manual). A type or name mismatch fails silently in DDS, so the telemetry reports
how many subscribers matched: zero means the robot is not listening to what we send.

Options (`driver_options` in the swarm file): namespace (""), topic ("cmd_vel"),
odom_topic ("odom"), domain (30), stamped (false), frame_id (""), rate_hz (20),
wait_for_robot_s (0: start without waiting for the robot's subscriber), ack_timeout_s (0.5).
"""

from __future__ import annotations

import asyncio
import atexit
import concurrent.futures
import logging
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from swarm.bus import Bus
from swarm.geometry import yaw_from_quaternion
from tb3_driver.base import CommandDeadline, DriverError, Telemetry, user_options, watchdog_s
from tb3_driver.opencr import clamp_command
from tb3_driver.rmw_zenoh import RosNameError, check_domain, dds_topic

log = logging.getLogger(__name__)


class DdsOptions(BaseModel):
    """The `dds` back end's settings, checked before anything touches the network."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    namespace: str = ""
    topic: str = "cmd_vel"
    odom_topic: str = "odom"
    domain: int = 30
    stamped: bool = False
    frame_id: str = ""
    rate_hz: Annotated[float, Field(gt=0, le=200)] = 20.0
    wait_for_robot_s: Annotated[float, Field(ge=0)] = 0.0
    ack_timeout_s: Annotated[float, Field(ge=0, le=10)] = 0.5

    @field_validator("domain")
    @classmethod
    def _domain(cls, value: int) -> int:
        return check_domain(value)

    @field_validator("topic", "odom_topic")
    @classmethod
    def _topic(cls, value: str) -> str:
        dds_topic("", value)
        return value

    @field_validator("namespace")
    @classmethod
    def _namespace(cls, value: str) -> str:
        dds_topic(value, "cmd_vel")
        return value

    @property
    def cmd_topic(self) -> str:
        return dds_topic(self.namespace, self.topic)

    @property
    def odom_dds_topic(self) -> str:
        return dds_topic(self.namespace, self.odom_topic)


def parse_options(options: Mapping[str, Any]) -> DdsOptions:
    """Options from a swarm file or the CLI; None values (unset CLI flags) are dropped."""
    given = {k: v for k, v in user_options(options).items() if v is not None}
    try:
        return DdsOptions(**given)
    except (ValidationError, RosNameError) as exc:
        raise DriverError(f"dds driver options: {exc}") from exc


@dataclass(frozen=True)
class _Snapshot:
    """What the DDS thread reports to the loop; replaced whole, never mutated."""

    matched: int = 0
    published: int = 0
    errors: int = 0
    odometry: tuple[float, float, float] | None = None
    odometry_twist: tuple[float, float] | None = None
    odometry_at: float | None = None
    failure: str | None = None


class _DdsLink:
    """Every DDS entity of one driver; created, used and deleted on the DDS thread only."""

    def __init__(self, opts: DdsOptions) -> None:
        # Imported here so that the rest of tb3_driver loads without cyclonedds installed.
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.qos import Policy, Qos
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic
        from cyclonedds.util import duration

        from tb3_driver import ros2_types

        self._types = ros2_types
        self._duration = duration
        self._opts = opts
        self.participant = DomainParticipant(opts.domain)
        kind = ros2_types.TwistStamped if opts.stamped else ros2_types.Twist
        self.cmd_topic = Topic(self.participant, opts.cmd_topic, kind)
        self.writer = DataWriter(
            self.participant,
            self.cmd_topic,
            qos=Qos(
                # What turtlebot3_node's subscriber asks for; a BEST_EFFORT writer never matches.
                Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
                Policy.Durability.Volatile,
                Policy.History.KeepLast(10),
                # Plain CDR only: ROS 2 readers do not accept XCDR2.
                Policy.DataRepresentation(use_cdrv0_representation=True),
            ),
        )
        self.odom_topic = Topic(self.participant, opts.odom_dds_topic, ros2_types.Odometry)
        self.reader = DataReader(
            self.participant,
            self.odom_topic,
            # Best effort matches the robot's odometry writer whichever reliability it uses.
            qos=Qos(
                Policy.Reliability.BestEffort,
                Policy.Durability.Volatile,
                Policy.History.KeepLast(5),
            ),
        )

    def write(self, v: float, w: float) -> None:
        t = self._types
        twist = t.Twist(t.Vector3(x=v), t.Vector3(z=w))
        if self._opts.stamped:
            sec, nanosec = divmod(time.time_ns(), 1_000_000_000)
            header = t.Header(t.Time(sec, nanosec), self._opts.frame_id)
            self.writer.write(t.TwistStamped(header, twist))
        else:
            self.writer.write(twist)

    def matched(self) -> int:
        return len(self.writer.get_matched_subscriptions())

    def latest_odometry(self) -> Any | None:
        samples = self.reader.take(N=16)
        valid = [s for s in samples if isinstance(s, self._types.Odometry)]
        return valid[-1] if valid else None

    def flush(self, timeout_s: float) -> bool:
        """Wait until every matched reader has acknowledged what was written."""
        return bool(self.writer.wait_for_acks(self._duration(seconds=timeout_s)))

    def close(self) -> None:
        # cyclonedds-python deletes an entity when its Python object is finalised, and has
        # no other public call for it. Dropping the children first and finalising the
        # participant explicitly makes the robot see us leave now, not at interpreter exit.
        participant = self.participant
        del self.reader, self.odom_topic, self.writer, self.cmd_topic, self.participant
        participant.__del__()


class DdsDriver:
    """A ROS 2 robot's /cmd_vel over Cyclone DDS, published at a fixed rate."""

    def __init__(self, robot: str, opts: DdsOptions, deadline_s: float) -> None:
        self.name = robot
        self.options = opts
        self.deadline = CommandDeadline(deadline_s)
        self.clamped = 0
        self._lock = threading.Lock()
        self._command = (0.0, 0.0)
        self._rejected = 0
        self._snapshot = _Snapshot()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ready: concurrent.futures.Future[None] = concurrent.futures.Future()
        self._done: concurrent.futures.Future[None] = concurrent.futures.Future()

    async def start(self) -> None:
        if self._thread is not None:
            raise DriverError(f"{self.name}: dds driver already started")
        self._stop.clear()
        self._ready = concurrent.futures.Future()
        self._done = concurrent.futures.Future()
        self._thread = threading.Thread(target=self._serve, name=f"dds-{self.name}", daemon=True)
        self._thread.start()
        try:
            await asyncio.wrap_future(self._ready)
        except DriverError:
            self._thread = None
            raise
        atexit.register(self._stop_at_exit)
        if self.options.wait_for_robot_s > 0:
            await self._wait_for_robot(self.options.wait_for_robot_s)

    def send(self, v: float, w: float) -> None:
        if not (math.isfinite(v) and math.isfinite(w)):
            log.warning("%s: non-finite command (%r, %r) replaced by zero", self.name, v, w)
            v, w = 0.0, 0.0
            with self._lock:
                self._rejected += 1
        cv, cw = clamp_command(v, w)
        with self._lock:
            self.clamped += (cv, cw) != (v, w)
            self._command = (float(cv), float(cw))
        self.deadline.noted()

    async def stop(self) -> None:
        if self._thread is None:
            return
        with self._lock:
            self._command = (0.0, 0.0)
        self._stop.set()
        await asyncio.wrap_future(self._done)
        atexit.unregister(self._stop_at_exit)
        self._thread = None

    def telemetry(self) -> Telemetry:
        with self._lock:
            snap, rejected, command = self._snapshot, self._rejected, self._command
        now = time.monotonic()
        extra: dict[str, Any] = {
            "namespace": self.options.namespace,
            "domain": self.options.domain,
            "stamped": self.options.stamped,
            "topic": self.options.cmd_topic,
            "matched_subscribers": snap.matched,
            "published": snap.published,
            "errors": snap.errors,
            "rejected_commands": rejected,
            "command": command,
        }
        if snap.odometry_at is not None:
            extra["odometry_age_s"] = now - snap.odometry_at
            extra["odometry_twist"] = snap.odometry_twist
        if snap.failure is not None:
            extra["error"] = snap.failure
        return Telemetry(
            connected=snap.matched > 0 and snap.failure is None,
            odometry=snap.odometry,
            extra=extra,
        )

    # --- the DDS thread ----------------------------------------------------------------

    def _serve(self) -> None:
        try:
            link = _DdsLink(self.options)
        except Exception as exc:
            self._ready.set_exception(
                DriverError(
                    f"{self.name}: cannot join DDS domain {self.options.domain}: {exc}. "
                    "Check CYCLONEDDS_URI (an interface that exists, valid XML) and that "
                    "the cyclonedds package is installed (pip install swarm-formation[dds])."
                )
            )
            self._done.set_result(None)
            return
        self._ready.set_result(None)
        try:
            self._publish_loop(link)
        except Exception as exc:
            log.exception("%s: DDS publisher failed", self.name)
            self._update(failure=f"publisher failed: {exc}")
        finally:
            self._send_final_zero(link)
            link.close()
            self._done.set_result(None)

    def _publish_loop(self, link: _DdsLink) -> None:
        period = 1.0 / self.options.rate_hz
        deadline = time.monotonic()
        tick = 0
        while not self._stop.is_set():
            with self._lock:
                v, w = self._command
            if self.deadline.expired():
                # No fresh command (the agent's loop may be blocked): this thread stops
                # the robot itself rather than republish the last command.
                v, w = 0.0, 0.0
            try:
                link.write(v, w)
                self._update(published=self._snapshot.published + 1)
            except Exception as exc:
                self._update(errors=self._snapshot.errors + 1)
                if self._snapshot.errors == 1 or self._snapshot.errors % 100 == 0:
                    log.warning(
                        "%s: DDS write failed (%d so far): %s",
                        self.name,
                        self._snapshot.errors,
                        exc,
                    )
            self._read_odometry(link)
            if tick % 5 == 0:  # matching changes slowly; no need to ask the C library each tick
                self._update(matched=link.matched())
            tick += 1
            deadline += period
            now = time.monotonic()
            if deadline < now:  # fell behind (a stalled machine): restart the schedule
                deadline = now
            self._stop.wait(deadline - now)

    def _read_odometry(self, link: _DdsLink) -> None:
        try:
            odom = link.latest_odometry()
        except Exception as exc:  # a sample cyclonedds cannot deserialise
            self._update(errors=self._snapshot.errors + 1)
            log.debug("%s: bad odometry sample: %s", self.name, exc)
            return
        if odom is None:
            return
        p, q = odom.pose.pose.position, odom.pose.pose.orientation
        values = (p.x, p.y, q.x, q.y, q.z, q.w)
        if not all(math.isfinite(x) for x in values):
            self._update(errors=self._snapshot.errors + 1)
            return
        twist = odom.twist.twist
        self._update(
            odometry=(p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)),
            odometry_twist=(twist.linear.x, twist.angular.z),
            odometry_at=time.monotonic(),
        )

    def _send_final_zero(self, link: _DdsLink) -> None:
        try:
            link.write(0.0, 0.0)
            if link.matched() and not link.flush(self.options.ack_timeout_s):
                log.warning("%s: the robot did not acknowledge the final zero", self.name)
        except Exception:
            log.exception("%s: could not send the final zero", self.name)

    def _update(self, **changes: Any) -> None:
        with self._lock:
            self._snapshot = replace(self._snapshot, **changes)

    # --- helpers on the loop -------------------------------------------------------------

    async def _wait_for_robot(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while self._snapshot.matched == 0:
            if time.monotonic() > deadline:
                await self.stop()
                kind = "TwistStamped" if self.options.stamped else "Twist"
                raise DriverError(
                    f"{self.name}: no subscriber to {self.options.cmd_topic} ({kind}) in DDS "
                    f"domain {self.options.domain} after {timeout_s:.1f} s. Check the robot's "
                    "ROS_DOMAIN_ID and namespace, that CYCLONEDDS_URI names the interface on "
                    "the robot's network, and the message type (Humble: Twist, Jazzy and "
                    "later: TwistStamped, setting `stamped`)."
                )
            await asyncio.sleep(0.05)

    def _stop_at_exit(self) -> None:
        """A best-effort zero when the interpreter exits without `stop` (not on SIGKILL)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.options.ack_timeout_s + 1.0)


def create(robot: str, options: Mapping[str, Any], bus: Bus | None) -> DdsDriver:
    """The `swarm.drivers` entry point; the bus is not used (DDS is its own network)."""
    del bus
    return DdsDriver(robot, parse_options(options), watchdog_s(options))
