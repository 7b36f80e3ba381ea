"""`swarm agent`: run one robot's controller."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import time
from pathlib import Path
from typing import Annotated

import typer

from swarm.bus._plaintext import require_secure
from swarm.config import ConfigError, load_config, parse_config
from swarm.process import BUS_HELP, DEFAULT_BUS, parse_bus, run_until_signal
from swarm.protocol import Keys


def agent(
    config: Annotated[Path, typer.Option(help="The swarm file.")],
    robot: Annotated[str, typer.Option(help="This robot's name in the swarm file.")],
    bus: Annotated[str, typer.Option(help=BUS_HELP)] = DEFAULT_BUS,
    rate: Annotated[
        float | None, typer.Option(help="Control rate in Hz (10-200); default from the file.")
    ] = None,
    driver: Annotated[
        str | None, typer.Option(help="Override the robot's driver back end.")
    ] = None,
    check: Annotated[bool, typer.Option(help="Validate everything and exit.")] = False,
    insecure: Annotated[
        bool, typer.Option(help="Accept a plain-text bus off loopback (no TLS).")
    ] = False,
    fault_injection: Annotated[
        bool, typer.Option(hidden=True, help="Obey the sim's partition faults (tests only).")
    ] = False,
    freeze: Annotated[
        str | None,
        typer.Option(
            hidden=True,
            help="T:SECONDS: block this agent's event loop at T s after start (tests only).",
        ),
    ] = None,
) -> None:
    """Run the formation controller of one robot until SIGINT/SIGTERM; the robot stops on exit."""
    from tb3_driver.base import WATCHDOG_OPTION, DriverError, Watchdog, load_driver

    try:
        cfg = load_config(config)
        if rate is not None:
            data = cfg.model_dump()
            data["control"]["rate_hz"] = rate
            cfg = parse_config(data, str(config))
        me = cfg.robot(robot)
        factory = load_driver(driver or me.driver)
        profile = parse_bus(bus)
        require_secure(profile, insecure)
        hz = cfg.safety.others_pose_rate_hz
        if hz > 0:
            # The others come from the pose frames; the agent's own pose also has its own key,
            # which stays at the full rate.
            frames = ((Keys(cfg.name).poses("*"), hz),)
            profile = dataclasses.replace(profile, downsample=profile.downsample + frames)
        frozen = parse_freeze(freeze) if freeze is not None else None
    except (ConfigError, DriverError, ValueError) as exc:
        typer.echo(f"agent: {exc}", err=True)
        raise typer.Exit(2) from None
    if check:
        typer.echo(f"agent {robot}: config, driver {driver or me.driver!r} and bus are valid")
        return

    from agent.runtime import AgentRuntime
    from swarm.bus import Bus, FaultyBus, open_bus

    async def main(stop: asyncio.Event) -> None:
        b: Bus = await open_bus(profile)
        if fault_injection:
            b = FaultyBus(b, Keys(cfg.name).fault(robot))
        try:
            options = {
                "_swarm": cfg.name,
                WATCHDOG_OPTION: cfg.timeouts.watchdog_s,
                **me.driver_options,
            }
            drv = Watchdog(factory(robot, options, b), cfg.timeouts.watchdog_s)
            if frozen is not None:
                at, seconds = frozen
                # Blocks the loop itself (time.sleep, not asyncio.sleep): only the driver's
                # own threads keep running, as when the loop hangs for real.
                asyncio.get_running_loop().call_later(at, time.sleep, seconds)
            await AgentRuntime(b, cfg, robot, drv).run(stop)
        finally:
            await b.close()

    run_until_signal(main)


def parse_freeze(text: str) -> tuple[float, float]:
    """`T:SECONDS` (the agent side of `swarm sim --freeze NAME@T:SECONDS`)."""
    at, sep, seconds = text.partition(":")
    try:
        t, s = float(at), float(seconds)
    except ValueError:
        t = s = -1.0
    if not sep or not (t >= 0 and s > 0) or not (math.isfinite(t) and math.isfinite(s)):
        raise ValueError(f"--freeze {text!r}: expected T:SECONDS, T >= 0 and SECONDS > 0")
    return t, s


def register(app: typer.Typer) -> None:
    app.command("agent")(agent)
