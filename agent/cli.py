"""`swarm agent`: run one robot's controller; `swarm goto`: send one robot to a pose."""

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
                asyncio.get_running_loop().call_later(at, _block_loop, robot, seconds)
            await AgentRuntime(b, cfg, robot, drv).run(stop)
        finally:
            await b.close()

    run_until_signal(main)


def _block_loop(robot: str, seconds: float) -> None:
    """Hang the event loop (time.sleep, not asyncio.sleep): only the driver's own threads
    keep running, as when the loop hangs for real. The log line gives the wall clock of the
    start, so a test can measure from it how soon the wheels stopped."""
    typer.echo(
        f"agent {robot}: fault injection: event loop blocked for {seconds:g} s "
        f"from unix time {time.time():.6f}",
        err=True,
    )
    time.sleep(seconds)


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


GOTO_HELP = """Send one robot of a running swarm to X Y [THETA] (metres, radians, mocap frame).

The robot's agent plans around the arena's obstacles and every other robot, re-plans when
its path is blocked, and holds the goal once there; `--cancel` (or a new formation)
returns it to its formation slot. Exits 0 on arrival, 1 when the agent reports why it
cannot (no path, stuck, blocked), 3 when the robot is not alive, 4 on timeout (the goal is
then cancelled).
"""


def goto(
    ctx: typer.Context,
    config: Annotated[Path, typer.Option(help="The swarm file.")],
    robot: Annotated[str, typer.Option(help="The robot to send.")],
    to: Annotated[
        tuple[float, float] | None,
        typer.Option(help="X Y, optionally followed by THETA (the heading at the goal)."),
    ] = None,
    planner: Annotated[
        str, typer.Option(help="astar (default), potential (field) or quintic (straight line).")
    ] = "astar",
    cancel: Annotated[
        bool, typer.Option(help="Drop the robot's goal: it returns to its formation slot.")
    ] = False,
    timeout: Annotated[float, typer.Option(help="Give up (and cancel) after this (s).")] = 120.0,
    bus: Annotated[str, typer.Option(help=BUS_HELP)] = DEFAULT_BUS,
    insecure: Annotated[
        bool, typer.Option(help="Accept a plain-text bus off loopback (no TLS).")
    ] = False,
) -> None:
    from agent.goto import NOT_ALIVE, TIMED_OUT, Verdict, make_goal, send_goal

    try:
        cfg = load_config(config)
        cfg.robot(robot)
        if (to is None) == (not cancel) or (cancel and ctx.args):
            raise ValueError("give either --to X Y [THETA] or --cancel")
        if planner not in ("astar", "potential", "quintic"):
            raise ValueError(f"--planner {planner!r}: expected astar, potential or quintic")
        if len(ctx.args) > 1:
            raise ValueError(f"--to takes X Y [THETA], got extra {ctx.args[1:]}")
        try:
            theta = float(ctx.args[0]) if ctx.args else None
        except ValueError:
            raise ValueError(f"--to X Y THETA: THETA {ctx.args[0]!r} is not a number") from None
        point = (to[0], to[1], theta) if to is not None else None
        if point is not None and not all(math.isfinite(v) for v in point if v is not None):
            raise ValueError("--to: coordinates must be finite")
        if not timeout > 0:
            raise ValueError("--timeout must be > 0")
        goal = make_goal(robot, point, planner, cancel)
        profile = parse_bus(bus)
        require_secure(profile, insecure)
    except (ConfigError, ValueError) as exc:
        typer.echo(f"goto: {exc}", err=True)
        raise typer.Exit(2) from None

    from swarm.bus import open_bus

    async def main(stop: asyncio.Event) -> Verdict:
        b = await open_bus(profile)
        keys = Keys(cfg.name)
        try:
            run = asyncio.ensure_future(send_goal(b, keys, goal, timeout))
            interrupted = asyncio.ensure_future(stop.wait())
            await asyncio.wait([run, interrupted], return_when=asyncio.FIRST_COMPLETED)
            if run.done():
                verdict = run.result()
            else:
                run.cancel()
                verdict = Verdict(TIMED_OUT, "interrupted")
            interrupted.cancel()
            if verdict.code == TIMED_OUT and not cancel:
                # Nobody watches the robot any more: it must not carry on alone.
                stop_goal = make_goal(robot, None, planner, True, goal.epoch)
                stop_goal = stop_goal.model_copy(update={"seq": 2})
                await send_goal(b, keys, stop_goal, 3.0, echo=False)
            return verdict
        finally:
            await b.close()

    result: list[Verdict] = []

    async def collect(stop: asyncio.Event) -> None:
        result.append(await main(stop))

    run_until_signal(collect)
    verdict = result[0] if result else Verdict(NOT_ALIVE, "no result")
    typer.echo(f"goto {robot}: {verdict.message}", err=verdict.code != 0)
    raise typer.Exit(verdict.code)


def register(app: typer.Typer) -> None:
    app.command("agent")(agent)
    app.command(
        "goto",
        help=GOTO_HELP,
        context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
    )(goto)
