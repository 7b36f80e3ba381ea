"""The `zenoh-ros2` back end over real Zenoh: a router on 127.0.0.1 and a stand-in robot.

The stand-in robot is a second bus session that listens where zenoh-bridge-ros2dds or
rmw_zenoh would, publishes odometry where they would, and (rmw) announces its cmd_vel
subscription with a liveliness token as rmw_zenoh does. Scouting is off; nothing leaves
loopback.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import threading
import time
from collections.abc import AsyncIterator, Callable, Coroutine, Iterator
from typing import Any

import pytest

from swarm.bus import Bus, BusProfile, open_bus, run_router
from tb3_driver import Watchdog, cdr
from tb3_driver.zenoh_ros2 import create

pytestmark = pytest.mark.integration

TWIST_HASH = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
STAMPED_HASH = "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.fixture(scope="module")
def router() -> Iterator[int]:
    port = free_port()
    stop = threading.Event()
    profile = BusProfile.router((f"tcp/127.0.0.1:{port}",))
    thread = threading.Thread(target=run_router, args=(profile, stop), daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    yield port
    stop.set()
    thread.join(timeout=10)


async def until(condition: Callable[[], bool], what: str, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        await asyncio.sleep(0.01)


def run(body: Callable[[], Coroutine[Any, Any, None]]) -> None:
    asyncio.run(body())


def odometry(x: float, y: float, yaw: float) -> bytes:
    return cdr.encode_odometry(
        cdr.Odometry(
            cdr.Header(cdr.Time(1, 0), "odom"),
            "base_footprint",
            cdr.Vector3(x, y, 0.0),
            cdr.Quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)),
        )
    )


@contextlib.asynccontextmanager
async def two_sessions(port: int) -> AsyncIterator[tuple[Bus, Bus]]:
    """The robot's session and ours, both clients of the test router, closed whatever happens."""
    robot = await open_bus(BusProfile.local(port))
    try:
        ours = await open_bus(BusProfile.local(port))
        try:
            yield robot, ours
        finally:
            await ours.close()
    finally:
        await robot.close()


async def publish_odometry(bus: Bus, key: str, payload: bytes) -> None:
    """What the robot does all the time: odometry at 20 Hz."""
    while True:
        bus.put(key, payload)
        await asyncio.sleep(0.05)


def test_bridge_flavour_end_to_end(router: int) -> None:
    async def body() -> None:
        async with two_sessions(router) as (robot, ours):
            await scenario(robot, ours)

    async def scenario(robot: Bus, ours: Bus) -> None:
        received: list[tuple[str, bytes]] = []
        robot.subscribe("tb3_1/cmd_vel", lambda key, payload: received.append((key, payload)))
        driver = Watchdog(create("tb3_1", {"namespace": "tb3_1"}, ours), timeout_s=5.0)
        await driver.start()
        try:
            moving = cdr.Twist.planar(0.1, 0.5)

            def commands() -> list[cdr.Twist]:
                return [cdr.decode_twist(p) for k, p in received if k == "tb3_1/cmd_vel"]

            driver.send(0.1, 0.5)
            await until(lambda: commands().count(moving) >= 5, "a stream of commands")
            assert all(len(p) == 52 for _, p in received)

            odom = asyncio.create_task(
                publish_odometry(robot, "tb3_1/odom", odometry(2.0, 1.0, -0.4))
            )
            await until(lambda: driver.telemetry().odometry is not None, "odometry")
            odom.cancel()
            assert driver.telemetry().odometry == pytest.approx((2.0, 1.0, -0.4))
            assert driver.telemetry().connected
        finally:
            await driver.stop()
        await until(lambda: commands()[-1] == cdr.Twist(), "the final zero")

    run(body)


@pytest.mark.parametrize(
    ("stamped", "type_name", "type_hash"),
    [
        (False, "geometry_msgs::msg::dds_::Twist_", TWIST_HASH),
        (True, "geometry_msgs::msg::dds_::TwistStamped_", STAMPED_HASH),
    ],
    ids=["Twist", "TwistStamped"],
)
def test_rmw_flavour_end_to_end(router: int, stamped: bool, type_name: str, type_hash: str) -> None:
    key = f"30/tb3_1/cmd_vel/{type_name}/{type_hash}"

    async def body() -> None:
        async with two_sessions(router) as (robot, ours):
            await scenario(robot, ours)

    async def scenario(robot: Bus, ours: Bus) -> None:
        received: list[tuple[str, bytes]] = []
        # rmw_zenoh listens on the exact key; listen to any type and hash to see mistakes.
        robot.subscribe("30/tb3_1/cmd_vel/**", lambda k, p: received.append((k, p)))
        token = robot.declare_token(
            "@ros2_lv/30/aac3178e146ba6f1fc6e6a4085e77f21/0/11/MS/%/%tb3_1/turtlebot3_node/"
            f"%tb3_1%cmd_vel/{type_name}/{type_hash}/::,10:,:,:,,"
        )
        options = {"flavour": "rmw", "namespace": "tb3_1", "stamped": stamped}
        driver = create("tb3_1", options, ours)
        await driver.start()
        try:
            await until(lambda: driver.telemetry().extra["robot_subscribers"] == 1, "the token")
            assert driver.telemetry().connected
            driver.send(-0.1, 0.25)
            decode = cdr.decode_twist_stamped if stamped else cdr.decode_twist

            def commands() -> list[Any]:
                out = []
                for k, p in received:
                    assert k == key
                    msg = decode(p)
                    out.append(msg.twist if isinstance(msg, cdr.TwistStamped) else msg)
                return out

            await until(lambda: cdr.Twist.planar(-0.1, 0.25) in commands(), "the command")
            if stamped:
                stamp = cdr.decode_twist_stamped(received[-1][1]).header.stamp.to_ns()
                assert abs(stamp - time.time_ns()) < 30 * 10**9

            odom_key = f"30/tb3_1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_{'0a' * 32}"
            odom = asyncio.create_task(publish_odometry(robot, odom_key, odometry(-1.0, 0.5, 2.0)))
            await until(lambda: driver.telemetry().odometry is not None, "odometry")
            odom.cancel()
            assert driver.telemetry().odometry == pytest.approx((-1.0, 0.5, 2.0))
            token.close()
            await until(lambda: driver.telemetry().extra["robot_subscribers"] == 0, "token gone")
        finally:
            await driver.stop()
        await until(lambda: commands()[-1] == cdr.Twist(), "the final zero")

    run(body)
