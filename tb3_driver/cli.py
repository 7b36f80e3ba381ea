"""`swarm drive`: bring one robot up through any back end before a swarm run.

It loads the back end by name (`tb3_driver.base.load_driver`), wraps it in the `Watchdog`,
sends one velocity at a fixed rate for a fixed time, then zero, and prints telemetry lines
while it does. Back-end options given on the command line (`--port`, `--namespace`,
`--domain`, `--stamped/--no-stamped`) are passed through as the driver's options; the
ones not given are left out, so each back end applies its own defaults.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal
from dataclasses import dataclass, field
from typing import Annotated, Any

import typer

from swarm.config import TimeoutsSection
from tb3_driver.base import Driver, DriverError, Telemetry, Watchdog, load_driver

SETTLE_S = 0.3  # keep commanding zero this long at the end, so the last lines show the stop


@dataclass(frozen=True)
class DrivePlan:
    driver: str
    robot: str
    v: float
    w: float
    duration_s: float
    rate_hz: float
    options: dict[str, Any] = field(default_factory=dict)
    bus: str | None = None
    watchdog_s: float = TimeoutsSection().watchdog_s
    print_every_s: float = 0.5


def driver_options(
    port: str | None,
    namespace: str | None,
    domain: int | None,
    stamped: bool | None,
    flavour: str | None = None,
    extra: list[str] | None = None,
) -> dict[str, Any]:
    """The options dict for the back end: only what was given.

    `extra` holds `KEY=VALUE` strings for any other back-end option; values are read as
    JSON when they parse (numbers, true/false), else kept as strings.
    """
    given: dict[str, Any] = {
        "port": port,
        "namespace": namespace,
        "domain": domain,
        "stamped": stamped,
        "flavour": flavour,
    }
    for item in extra or []:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--option {item!r}: expected KEY=VALUE")
        try:
            given[key] = json.loads(raw)
        except json.JSONDecodeError:
            given[key] = raw
    return {key: value for key, value in given.items() if value is not None}


def format_telemetry(elapsed: float, command: tuple[float, float], t: Telemetry) -> str:
    parts = [f"t={elapsed:6.2f}s", f"cmd=({command[0]:+.3f},{command[1]:+.3f})"]
    parts.append(f"connected={'yes' if t.connected else 'no'}")
    if t.battery_v is not None:
        parts.append(f"battery={t.battery_v:.2f}V")
    if t.wheel_velocity_mps is not None:
        left, right = t.wheel_velocity_mps
        parts.append(f"wheels=({left:+.3f},{right:+.3f})m/s")
    if t.odometry is not None:
        x, y, yaw = t.odometry
        parts.append(f"odom=({x:+.3f},{y:+.3f},{yaw:+.3f})")
    if t.extra.get("torque") is False:
        parts.append("torque=off")
    for key in ("retries", "error"):
        if key in t.extra:
            parts.append(f"{key}={t.extra[key]}")
    return " ".join(parts)


def describe_start(kind: str, t: Telemetry) -> str:
    """The first line: which back end is up, and what it says about the robot."""
    keys = ("port", "model", "firmware", "namespace", "domain", "stamped", "key")
    known = [f"{k}={t.extra[k]}" for k in keys if k in t.extra]
    return f"drive: {kind} back end up" + (f" ({', '.join(known)})" if known else "")


async def run_drive(plan: DrivePlan, echo: Any = typer.echo) -> int:
    """Drive as planned; 0 when done, 1 when the back end reported a failure, 2 on start."""
    loop = asyncio.get_running_loop()
    interrupted = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, interrupted.set)
    bus = None
    try:
        if plan.bus is not None:
            from swarm.bus import BusProfile, open_bus

            bus = await open_bus(BusProfile.parse(plan.bus))
        factory = load_driver(plan.driver)
        inner: Driver = factory(plan.robot, plan.options, bus)
        driver = Watchdog(inner, plan.watchdog_s)
        try:
            await driver.start()
        except DriverError as exc:
            echo(f"drive: {plan.driver} back end did not start: {exc}", err=True)
            with contextlib.suppress(Exception):
                await driver.stop()
            return 2
        echo(describe_start(plan.driver, driver.telemetry()))
        try:
            failed = await _loop(plan, driver, interrupted, echo)
        finally:
            driver.send(0.0, 0.0)
            await driver.stop()
        final = driver.telemetry()
        if failed or "error" in final.extra:
            echo(f"drive: failed: {final.extra.get('error', 'back end lost the robot')}", err=True)
            return 1
        return 0
    except DriverError as exc:
        echo(f"drive: {exc}", err=True)
        return 2
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)
        if bus is not None:
            await bus.close()


async def _loop(plan: DrivePlan, driver: Watchdog, interrupted: asyncio.Event, echo: Any) -> bool:
    loop = asyncio.get_running_loop()
    period = 1.0 / plan.rate_hz
    start = loop.time()
    next_tick = start
    next_print = start
    end_drive = start + plan.duration_s
    end_all = end_drive + SETTLE_S
    while True:
        now = loop.time()
        if now >= end_all:
            break
        command = (plan.v, plan.w) if now < end_drive and not interrupted.is_set() else (0.0, 0.0)
        if interrupted.is_set() and now < end_drive:
            end_all = now + SETTLE_S
            end_drive = now
        driver.send(*command)
        t = driver.telemetry()
        if now >= next_print:
            echo(format_telemetry(now - start, command, t))
            next_print += plan.print_every_s
        if "error" in t.extra:
            echo(format_telemetry(now - start, command, t))
            return True
        next_tick += period
        await asyncio.sleep(max(0.0, next_tick - loop.time()))
    echo(format_telemetry(loop.time() - start, (0.0, 0.0), driver.telemetry()))
    return False


def drive(
    driver: Annotated[
        str, typer.Option(help="Back end: serial, dds, zenoh-ros2 or sim.")
    ] = "serial",
    v: Annotated[float, typer.Option("--v", help="Linear velocity, m/s.")] = 0.0,
    w: Annotated[float, typer.Option("--w", help="Angular velocity, rad/s.")] = 0.0,
    duration: Annotated[float, typer.Option(min=0.0, help="Seconds to drive.")] = 2.0,
    rate: Annotated[float, typer.Option(min=1.0, max=200.0, help="Command rate, Hz.")] = 20.0,
    port: Annotated[str | None, typer.Option(help="serial: the OpenCR's port.")] = None,
    namespace: Annotated[str | None, typer.Option(help="dds/zenoh-ros2: ROS namespace.")] = None,
    domain: Annotated[int | None, typer.Option(help="dds/zenoh-ros2: ROS_DOMAIN_ID.")] = None,
    stamped: Annotated[
        bool | None,
        typer.Option("--stamped/--no-stamped", help="dds/zenoh-ros2: TwistStamped (Jazzy+)."),
    ] = None,
    flavour: Annotated[
        str | None, typer.Option(help="zenoh-ros2: bridge (zenoh-bridge-ros2dds) or rmw.")
    ] = None,
    option: Annotated[
        list[str] | None, typer.Option(help="Any other back-end option as KEY=VALUE.")
    ] = None,
    robot: Annotated[str, typer.Option(help="Robot name.")] = "tb3",
    bus: Annotated[
        str | None, typer.Option(help="Bus for back ends that need one (local:PORT, ...).")
    ] = None,
    watchdog: Annotated[
        float, typer.Option(min=0.05, help="Stop after this long without a command, s.")
    ] = TimeoutsSection().watchdog_s,
) -> None:
    """Send one velocity for a while through a driver back end, then zero; print telemetry."""
    try:
        options = driver_options(port, namespace, domain, stamped, flavour, option)
    except ValueError as exc:
        typer.echo(f"drive: {exc}", err=True)
        raise typer.Exit(2) from None
    plan = DrivePlan(
        driver=driver,
        robot=robot,
        v=v,
        w=w,
        duration_s=duration,
        rate_hz=rate,
        options=options,
        bus=bus,
        watchdog_s=watchdog,
    )
    code = asyncio.run(run_drive(plan))
    if code:
        raise typer.Exit(code)


def register(app: typer.Typer) -> None:
    app.command("drive")(drive)
