"""`swarm leader` and `swarm formations`: the leader's commands."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Annotated

import typer

from leader.catalog import FormationError, resolve
from leader.reference import Plan
from swarm.config import ConfigError, SwarmConfig, load_config
from swarm.process import BUS_HELP, DEFAULT_BUS, parse_bus, run_until_signal


def describe(plan: Plan) -> dict[str, object]:
    """The plan as JSON, for `swarm sim`, which must not import the leader."""
    return {
        "formation": plan.name,
        "offsets": {k: list(v) for k, v in plan.offsets.items()},
        "graph": plan.graph,
        "starts": {k: list(v) for k, v in plan.starts.items()} if plan.starts else None,
        "duration_s": plan.duration_s,
        "notes": list(plan.notes),
    }


def _load(config: Path, formation: str) -> tuple[SwarmConfig, Plan]:
    try:
        cfg = load_config(config)
        plan = resolve(formation, cfg.robot_names)
    except (ConfigError, FormationError) as exc:
        typer.echo(str(exc), err=True)
        raise typer.Exit(2) from None
    return cfg, plan


def leader(
    config: Annotated[Path, typer.Option(help="The swarm file.")],
    formation: Annotated[str, typer.Option(help="A formation name or a formation file.")],
    bus: Annotated[str, typer.Option(help=BUS_HELP)] = DEFAULT_BUS,
    rate: Annotated[float | None, typer.Option(help="Publish rate in Hz (>= 20).")] = None,
    wait_for_robots: Annotated[
        bool, typer.Option(help="Start the trajectory clock once every robot is alive.")
    ] = True,
    describe_only: Annotated[
        bool, typer.Option("--describe", help="Print the formation plan as JSON and exit.")
    ] = False,
) -> None:
    """Publish the virtual leader's formation state xi_d and the formation template."""
    cfg, plan = _load(config, formation)
    if describe_only:
        typer.echo(json.dumps(describe(plan)))
        return
    from leader.runtime import LeaderRuntime
    from swarm.bus import open_bus
    from swarm.protocol import Keys

    hz = rate if rate is not None else cfg.leader.rate_hz
    if hz < 20:
        typer.echo("--rate must be at least 20 Hz", err=True)
        raise typer.Exit(2)
    for note in plan.notes:
        typer.echo(note, err=True)

    async def main(stop: asyncio.Event) -> None:
        b = await open_bus(parse_bus(bus))
        try:
            runtime = LeaderRuntime(
                b, Keys(cfg.name), plan, cfg.robot_names, hz, wait_for_robots=wait_for_robots
            )
            await runtime.run(stop)
        finally:
            await b.close()

    run_until_signal(main)


def register(app: typer.Typer) -> None:
    app.command("leader")(leader)
