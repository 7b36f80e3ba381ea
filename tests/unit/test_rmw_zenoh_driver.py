"""The zenoh-ros2 back end on the in-memory bus: keys, payloads, attachments, rate, zero."""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable, Coroutine
from typing import Any

import pytest

from swarm.bus import MemoryBus, MemoryHub
from tb3_driver import DriverError, Watchdog, cdr
from tb3_driver import rmw_zenoh as rz
from tb3_driver.zenoh_ros2 import ZenohRos2Driver, create, parse_options

RATE = 50.0  # fast ticks keep the tests short; the rate itself is not asserted
FAKE_NS = 1_700_000_000_250_000_000


class RecordingBus(MemoryBus):
    """A MemoryBus that also keeps every put with its attachment, in order."""

    def __init__(self, hub: MemoryHub | None = None) -> None:
        super().__init__(hub)
        self.puts: list[tuple[str, bytes, bytes | None]] = []

    def put(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        self.puts.append((key, payload, attachment))
        super().put(key, payload, attachment)


async def until(condition: Callable[[], bool], what: str, timeout: float = 3.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.005)


def run(body: Callable[[], Coroutine[Any, Any, None]]) -> None:
    asyncio.run(body())


def odometry_bytes(x: float, y: float, yaw: float, v: float = 0.0, w: float = 0.0) -> bytes:
    msg = cdr.Odometry(
        cdr.Header(cdr.Time(1, 0), "odom"),
        "base_footprint",
        cdr.Vector3(x, y, 0.0),
        cdr.Quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)),
        cdr.Twist.planar(v, w),
    )
    return cdr.encode_odometry(msg)


def make(options: dict[str, Any], bus: RecordingBus) -> ZenohRos2Driver:
    return ZenohRos2Driver(
        "tb3_1",
        parse_options({"rate_hz": RATE, **options}),
        bus,
        gid=bytes(range(16)),
        clock_ns=lambda: FAKE_NS,
    )


def test_bridge_publishes_plain_twist_on_namespace_key_without_attachment() -> None:
    async def body() -> None:
        bus = RecordingBus()
        driver = make({"namespace": "tb3_1"}, bus)
        await driver.start()
        driver.send(0.1, 0.5)
        await until(
            lambda: any(p[1] == cdr.encode_twist(cdr.Twist.planar(0.1, 0.5)) for p in bus.puts),
            "the command",
        )
        await driver.stop()
        assert {key for key, _, _ in bus.puts} == {"tb3_1/cmd_vel"}
        assert all(att is None for _, _, att in bus.puts)
        assert bus.hub.attachments == {}
        assert len(bus.puts[0][1]) == 52

    run(body)


def test_rate_keeps_repeating_the_last_command_without_new_sends() -> None:
    async def body() -> None:
        bus = RecordingBus()
        driver = make({}, bus)
        await driver.start()
        driver.send(0.1, -1.0)
        wanted = cdr.encode_twist(cdr.Twist.planar(0.1, -1.0))
        await until(lambda: sum(p[1] == wanted for p in bus.puts) >= 5, "five repeats")
        await driver.stop()

    run(body)


def test_commands_are_clamped_and_expire_into_zero() -> None:
    async def body() -> None:
        bus = RecordingBus()
        driver = ZenohRos2Driver(
            "tb3_1", parse_options({"rate_hz": RATE}), bus, clock_ns=lambda: FAKE_NS, deadline_s=0.2
        )
        await driver.start()
        driver.send(5.0, 0.0)  # beyond the Burger's limits
        assert driver.clamped == 1 and driver.telemetry().extra["command"][0] <= 0.22
        zero = cdr.encode_twist(cdr.Twist.planar(0.0, 0.0))
        # No fresh command: the publisher stops the robot by itself.
        await until(lambda: bool(bus.puts) and bus.puts[-1][1] == zero, "a zero")
        assert driver.deadline.trips == 1
        await driver.stop()

    run(body)


def test_stop_sends_zero_twice_then_nothing() -> None:
    async def body() -> None:
        bus = RecordingBus()
        driver = make({}, bus)
        await driver.start()
        driver.send(0.2, 0.3)
        await until(lambda: len(bus.puts) >= 2, "some commands")
        await driver.stop()
        zero = cdr.encode_twist(cdr.Twist.planar(0.0, 0.0))
        assert [p[1] for p in bus.puts[-2:]] == [zero, zero]
        count = len(bus.puts)
        await asyncio.sleep(3 / RATE)  # the publishing task is gone: nothing more goes out
        assert len(bus.puts) == count
        await driver.stop()  # idempotent
        assert len(bus.puts) == count

    run(body)


def test_rmw_flavour_key_payload_and_attachment() -> None:
    async def body() -> None:
        bus = RecordingBus()
        driver = make(
            {"flavour": "rmw", "namespace": "tb3_1", "stamped": True, "frame_id": "base_link"},
            bus,
        )
        await driver.start()
        driver.send(0.1, 0.5)
        await until(lambda: len(bus.puts) >= 4, "four samples")
        await driver.stop()
        key = (
            "30/tb3_1/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/"
            "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
        )
        assert {k for k, _, _ in bus.puts} == {key}
        sequence = []
        for _, payload, att in bus.puts:
            assert att is not None and len(att) == 33
            decoded = rz.Attachment.decode(att)
            assert decoded.source_gid == bytes(range(16))
            assert decoded.source_timestamp_ns == FAKE_NS
            sequence.append(decoded.sequence_number)
            msg = cdr.decode_twist_stamped(payload)
            assert msg.header == cdr.Header(cdr.Time.from_ns(FAKE_NS), "base_link")
        assert sequence == list(range(1, len(bus.puts) + 1))
        commands = [cdr.decode_twist_stamped(p).twist for _, p, _ in bus.puts]
        assert cdr.Twist.planar(0.1, 0.5) in commands
        assert commands[-1] == cdr.Twist()
        assert bus.hub.attachments[key] == bus.puts[-1][2]

    run(body)


def test_rmw_twist_hash_and_domain_and_override() -> None:
    opts = parse_options({"flavour": "rmw", "domain": 7})
    assert opts.cmd_key == (
        "7/cmd_vel/geometry_msgs::msg::dds_::Twist_/"
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    )
    other = "RIHS01_" + "ab" * 32
    assert parse_options({"flavour": "rmw", "type_hash": other}).cmd_key.endswith("/" + other)
    # The bridge knows nothing of domains or hashes.
    assert parse_options({"domain": 7, "stamped": True}).cmd_key == "cmd_vel"


@pytest.mark.parametrize(
    ("flavour", "odom_key"),
    [
        ("bridge", "tb3_1/odom"),
        ("rmw", "30/tb3_1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_" + "3f" * 32),
    ],
)
def test_odometry_reaches_telemetry_and_bad_samples_are_counted(
    flavour: str, odom_key: str
) -> None:
    async def body() -> None:
        hub = MemoryHub()
        bus, robot = RecordingBus(hub), MemoryBus(hub)
        driver = make({"flavour": flavour, "namespace": "tb3_1"}, bus)
        await driver.start()
        assert driver.telemetry().odometry is None
        assert not driver.telemetry().connected
        robot.put(odom_key, b"\x00\x01\x00\x00garbage")
        robot.put(odom_key, odometry_bytes(1.5, -0.5, 0.3, v=0.1, w=0.2))
        await until(lambda: driver.telemetry().odometry is not None, "odometry")
        telemetry = driver.telemetry()
        assert telemetry.odometry == pytest.approx((1.5, -0.5, 0.3))
        assert telemetry.extra["odometry_twist"] == pytest.approx((0.1, 0.2))
        assert telemetry.extra["decode_errors"] == 1
        assert telemetry.connected
        await driver.stop()

    run(body)


def test_rmw_sees_the_robots_subscription_token() -> None:
    async def body() -> None:
        hub = MemoryHub()
        bus, robot = RecordingBus(hub), MemoryBus(hub)
        driver = make({"flavour": "rmw", "namespace": "tb3_1"}, bus)
        await driver.start()
        token = robot.declare_token(
            "@ros2_lv/30/aac3178e146ba6f1fc6e6a4085e77f21/0/11/MS/%/%tb3_1/turtlebot3_node/"
            "%tb3_1%cmd_vel/geometry_msgs::msg::dds_::Twist_/"
            "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a/::,10:,:,:,,"
        )
        await until(lambda: driver.telemetry().extra["robot_subscribers"] == 1, "the token")
        assert driver.telemetry().connected
        token.close()
        await until(lambda: driver.telemetry().extra["robot_subscribers"] == 0, "token gone")
        assert not driver.telemetry().connected
        await driver.stop()

    run(body)


def test_watchdog_zeroes_a_silent_agent() -> None:
    async def body() -> None:
        bus = RecordingBus()
        driver = Watchdog(make({}, bus), timeout_s=0.1)
        await driver.start()
        driver.send(0.2, 0.0)
        moving = cdr.encode_twist(cdr.Twist.planar(0.2, 0.0))
        zero = cdr.encode_twist(cdr.Twist())
        await until(lambda: any(p[1] == moving for p in bus.puts), "a moving command")
        await until(lambda: bus.puts[-1][1] == zero, "zero after the agent went quiet")
        assert driver.trips == 1
        await driver.stop()

    run(body)


def test_non_finite_command_becomes_zero() -> None:
    async def body() -> None:
        bus = RecordingBus()
        driver = make({}, bus)
        await driver.start()
        driver.send(0.2, 0.0)
        driver.send(math.nan, 0.1)
        assert driver.telemetry().extra["command"] == (0.0, 0.0)
        assert driver.telemetry().extra["rejected_commands"] == 1
        await until(lambda: len(bus.puts) >= 1, "a sample")
        assert all(cdr.decode_twist(p[1]) == cdr.Twist() for p in bus.puts)
        await driver.stop()

    run(body)


def test_a_failing_bus_is_counted_not_raised() -> None:
    class BrokenBus(RecordingBus):
        def put(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
            raise RuntimeError("session closed")

    async def body() -> None:
        driver = make({}, BrokenBus())
        await driver.start()
        await until(lambda: driver.telemetry().extra["errors"] >= 3, "errors counted")
        await driver.stop()
        assert driver.telemetry().extra["published"] == 0

    run(body)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"namespace": "tb3 1"}, "namespace"),
        ({"namespce": "tb3_1"}, "namespce"),  # a typo must not send to the wrong robot
        ({"flavour": "dds"}, "flavour"),
        ({"type_hash": "RIHS01_00"}, "type hash"),
        ({"domain": 300}, "domain"),
        ({"rate_hz": 0}, "rate_hz"),
    ],
)
def test_bad_options_are_driver_errors(options: dict[str, Any], message: str) -> None:
    with pytest.raises(DriverError, match=message):
        create("tb3_1", options, MemoryBus())


def test_unset_cli_flags_are_ignored_and_a_bus_is_required() -> None:
    driver = create("tb3_1", {"namespace": None, "domain": None, "stamped": True}, MemoryBus())
    assert driver.key == "cmd_vel"
    assert driver.options.stamped
    with pytest.raises(DriverError, match="bus"):
        create("tb3_1", {}, None)
