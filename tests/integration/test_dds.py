"""The `dds` back end against a real Cyclone DDS subscriber on loopback.

The stand-in robot runs in a subprocess and declares its own types with ROS 2's DDS names
(not ours), the QoS of turtlebot3_node's cmd_vel subscriber, and publishes odometry, so a
pass means a ROS 2 robot on rmw_cyclonedds would see the same. Cyclone is pinned to
127.0.0.1 with multicast off; the domain id is drawn from the process id so that parallel
runs on one machine do not hear each other.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Coroutine, Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("cyclonedds")

from tb3_driver import DriverError
from tb3_driver.dds import create, parse_options

pytestmark = pytest.mark.integration

LOOPBACK_ONLY = (
    "<CycloneDDS><Domain><General><Interfaces>"
    '<NetworkInterface address="127.0.0.1"/></Interfaces>'
    "<AllowMulticast>false</AllowMulticast></General>"
    "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
    '<Peers><Peer address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>'
)
DOMAIN = 100 + os.getpid() % 100
ODOM = (1.5, -0.5, 0.3)

ROBOT = r'''
"""A stand-in TurtleBot3: ROS 2's cmd_vel subscriber and odometry publisher, in Cyclone."""
import json, math, sys, time
from dataclasses import dataclass
from typing import Annotated, Sequence
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int32, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32

@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str

@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64

@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3

@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header
    twist: Twist

@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64

@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64

@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion

@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: array[float64, 36]

@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: array[float64, 36]

@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance

domain, namespace, stamped = int(sys.argv[1]), sys.argv[2], sys.argv[3] == "1"
x, y, yaw = (float(v) for v in sys.argv[4:7])
prefix = "rt/" + (namespace + "/" if namespace else "")
dp = DomainParticipant(domain)
kind = TwistStamped if stamped else Twist
reader = DataReader(dp, Topic(dp, prefix + "cmd_vel", kind), qos=Qos(
    Policy.Reliability.Reliable(duration(milliseconds=100)),
    Policy.Durability.Volatile, Policy.History.KeepLast(10)))
writer = DataWriter(dp, Topic(dp, prefix + "odom", Odometry), qos=Qos(
    Policy.Reliability.Reliable(duration(milliseconds=100)),
    Policy.Durability.Volatile, Policy.History.KeepLast(10)))
odom = Odometry(
    Header(Time(0, 0), "odom"), "base_footprint",
    PoseWithCovariance(
        Pose(Point(x, y, 0.0), Quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))),
        [0.0] * 36),
    TwistWithCovariance(Twist(Vector3(0.1, 0, 0), Vector3(0, 0, 0.2)), [0.0] * 36))
print(json.dumps({"ready": True}), flush=True)
end = time.monotonic() + 120
while time.monotonic() < end:
    for s in reader.take(N=100):
        if isinstance(s, kind):
            t = s.twist if stamped else s
            out = {"lx": t.linear.x, "ly": t.linear.y, "lz": t.linear.z,
                   "ax": t.angular.x, "ay": t.angular.y, "az": t.angular.z}
            if stamped:
                out.update(sec=s.header.stamp.sec, nanosec=s.header.stamp.nanosec,
                           frame_id=s.header.frame_id)
            print(json.dumps(out), flush=True)
    writer.write(odom)
    time.sleep(0.02)
'''


class Robot:
    """The stand-in robot process and the samples it has printed so far."""

    def __init__(self, script: Path, namespace: str, stamped: bool) -> None:
        args = [sys.executable, str(script), str(DOMAIN), namespace, "1" if stamped else "0"]
        args += [str(v) for v in ODOM]
        err = script.parent / f"robot-{namespace or 'root'}-{int(stamped)}-{id(self)}.err"
        self.log = err.open("w")
        self.proc = subprocess.Popen(
            args, stdout=subprocess.PIPE, stderr=self.log, text=True, env=os.environ.copy()
        )
        self.lines: queue.Queue[dict[str, Any]] = queue.Queue()
        self.samples: list[dict[str, Any]] = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(json.loads(line))

    def drain(self) -> list[dict[str, Any]]:
        while True:
            try:
                item = self.lines.get_nowait()
            except queue.Empty:
                return self.samples
            if "ready" not in item:
                self.samples.append(item)

    def wait_ready(self, timeout: float = 30.0) -> None:
        item = self.lines.get(timeout=timeout)
        assert item == {"ready": True}

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.log.close()


@pytest.fixture(autouse=True)
def loopback_only(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_ONLY)
    assert "127.0.0.1" in os.environ["CYCLONEDDS_URI"]


@pytest.fixture
def robot_script(tmp_path: Path) -> Path:
    path = tmp_path / "robot.py"
    path.write_text(ROBOT)
    return path


@pytest.fixture
def start_robot(robot_script: Path) -> Iterator[Callable[[str, bool], Robot]]:
    robots: list[Robot] = []

    def start(namespace: str, stamped: bool) -> Robot:
        robot = Robot(robot_script, namespace, stamped)
        robots.append(robot)
        robot.wait_ready()
        return robot

    yield start
    for robot in robots:
        robot.close()


async def until(condition: Callable[[], bool], what: str, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        await asyncio.sleep(0.02)


def run(body: Callable[[], Coroutine[Any, Any, None]]) -> None:
    asyncio.run(body())


def is_command(sample: dict[str, Any], v: float, w: float) -> bool:
    rest = (sample["ly"], sample["lz"], sample["ax"], sample["ay"])
    return sample["lx"] == v and sample["az"] == w and rest == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("stamped", [False, True], ids=["Twist", "TwistStamped"])
def test_robot_receives_commands_at_a_steady_rate_then_zero(
    start_robot: Callable[[str, bool], Robot], stamped: bool
) -> None:
    robot = start_robot("tb3_1", stamped)

    async def body() -> None:
        options = {
            "namespace": "tb3_1",
            "domain": DOMAIN,
            "stamped": stamped,
            "frame_id": "base_link",
        }
        driver = create("tb3_1", options, None)
        await driver.start()
        try:
            driver.send(0.1, 0.5)
            await until(lambda: any(is_command(s, 0.1, 0.5) for s in robot.drain()), "the command")
            first = next(i for i, s in enumerate(robot.samples) if is_command(s, 0.1, 0.5))
            # Sent every 0.2 s, within the command deadline (0.3 s) but four times slower
            # than the driver's 20 Hz: the stream between sends is the driver's own.
            sends = 1

            async def keep_sending() -> None:
                nonlocal sends
                while True:
                    await asyncio.sleep(0.2)
                    driver.send(0.1, 0.5)
                    sends += 1

            sender = asyncio.create_task(keep_sending())
            try:
                await until(
                    lambda: (
                        sum(is_command(s, 0.1, 0.5) for s in robot.drain()[first:]) >= 2 * sends + 4
                    ),
                    "a steady stream",
                )
            finally:
                sender.cancel()
            if stamped:
                sample = robot.samples[first]
                assert sample["frame_id"] == "base_link"
                assert abs(sample["sec"] + sample["nanosec"] * 1e-9 - time.time()) < 30.0

            await until(lambda: driver.telemetry().odometry is not None, "odometry")
            telemetry = driver.telemetry()
            assert telemetry.odometry == pytest.approx(ODOM)
            assert telemetry.extra["odometry_twist"] == pytest.approx((0.1, 0.2))
            await until(lambda: driver.telemetry().connected, "a matched subscriber")
            assert driver.telemetry().extra["matched_subscribers"] == 1
            assert driver.telemetry().extra["topic"] == "rt/tb3_1/cmd_vel"
        finally:
            await driver.stop()
        # stop() returns after the robot acknowledged the zero, so it is already there
        # or on its way out of the robot's pipe.
        await until(lambda: is_command(robot.drain()[-1], 0.0, 0.0), "the final zero", 5.0)
        assert any(is_command(s, 0.1, 0.5) for s in robot.samples)

    run(body)


def test_no_namespace_uses_rt_cmd_vel_and_restarts(
    start_robot: Callable[[str, bool], Robot],
) -> None:
    robot = start_robot("", False)

    async def body() -> None:
        driver = create("tb3_1", {"domain": DOMAIN, "wait_for_robot_s": 20.0}, None)
        await driver.start()  # returns only once the robot's subscriber has matched
        driver.send(-0.05, 1.0)
        await until(lambda: any(is_command(s, -0.05, 1.0) for s in robot.drain()), "command")
        await driver.stop()
        await until(lambda: is_command(robot.drain()[-1], 0.0, 0.0), "zero")
        await driver.start()  # a stopped driver starts again
        driver.send(0.07, 0.0)
        await until(lambda: is_command(robot.drain()[-1], 0.07, 0.0), "command after restart")
        await driver.stop()

    run(body)


def test_type_mismatch_is_reported_not_silent(start_robot: Callable[[str, bool], Robot]) -> None:
    start_robot("tb3_1", False)  # a Humble robot: Twist

    async def body() -> None:
        driver = create(
            "tb3_1",
            {"namespace": "tb3_1", "domain": DOMAIN, "stamped": True, "wait_for_robot_s": 3.0},
            None,
        )
        with pytest.raises(DriverError, match=r"rt/tb3_1/cmd_vel \(TwistStamped\).*Humble"):
            await driver.start()

    run(body)


def test_stop_without_start_and_twice_is_harmless() -> None:
    async def body() -> None:
        driver = create("tb3_1", {"domain": DOMAIN}, None)
        await driver.stop()
        await driver.start()
        driver.send(math.inf, 0.0)
        assert driver.telemetry().extra["rejected_commands"] == 1
        assert driver.telemetry().extra["command"] == (0.0, 0.0)
        await driver.stop()
        await driver.stop()

    run(body)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"namespace": "tb3-1"}, "namespace"),
        ({"namespce": "tb3_1"}, "namespce"),
        ({"domain": 233}, "domain"),
        ({"rate_hz": -1}, "rate_hz"),
        ({"stamped": "perhaps"}, "stamped"),
    ],
)
def test_bad_options_are_driver_errors(options: dict[str, Any], message: str) -> None:
    with pytest.raises(DriverError, match=message):
        create("tb3_1", options, None)


def test_options_defaults_and_unset_flags() -> None:
    opts = parse_options({"namespace": None, "domain": None, "stamped": None})
    assert (opts.domain, opts.stamped, opts.rate_hz) == (30, False, 20.0)
    assert opts.cmd_topic == "rt/cmd_vel"
    assert parse_options({"namespace": "/lab/tb3_2/"}).odom_dds_topic == "rt/lab/tb3_2/odom"
