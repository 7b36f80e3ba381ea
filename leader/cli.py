"""`swarm leader` and `swarm formations`: the leader's commands."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from leader.catalog import FormationError, builtin_names, resolve, shipped_files
from leader.reference import Plan
from swarm.bus._plaintext import require_secure
from swarm.config import ConfigError, SwarmConfig, default_config, load_config
from swarm.process import BUS_HELP, DEFAULT_BUS, parse_bus, run_until_signal


class ModeChoice(StrEnum):
    continuous = "continuous"
    step = "step"


MODE_HELP = (
    "Reference mode: continuous (smooth, retimed to the robots' limits) or step (the "
    "report's scheme: fixed increments every period). Default: the formation's own."
)


def describe(plan: Plan) -> dict[str, object]:
    """The plan as JSON, for `swarm sim`, which must not import the leader."""
    return {
        "formation": plan.name,
        "offsets": {k: list(v) for k, v in plan.offsets.items()},
        "graph": plan.graph,
        "starts": {k: list(v) for k, v in plan.starts.items()} if plan.starts else None,
        "duration_s": plan.duration_s,
        "notes": list(plan.notes),
        "mode": plan.mode,
        "steady_after_s": plan.steady_after_s,
        "retimed_from_s": plan.retimed_from_s,
        "segments": [
            {"kind": s.kind, "start_s": s.start_s, "end_s": s.end_s} for s in plan.segments
        ],
        "description": plan.description,
        "gather": None if plan.gather is None else dataclasses.asdict(plan.gather),
        "min_separation_m": plan.min_separation_m if math.isfinite(plan.min_separation_m) else None,
        "safe_spacing_m": plan.safe_spacing_m,
    }


def _load(config: Path, formation: str, mode: ModeChoice | None = None) -> tuple[SwarmConfig, Plan]:
    try:
        cfg = load_config(config)
        plan = resolve(
            formation, cfg.robot_names, mode.value if mode else None, cfg.arena, cfg.safety
        )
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
    mode: Annotated[ModeChoice | None, typer.Option(help=MODE_HELP)] = None,
    insecure: Annotated[
        bool, typer.Option(help="Accept a plain-text bus off loopback (no TLS).")
    ] = False,
) -> None:
    """Publish the virtual leader's formation state xi_d and the formation template."""
    cfg, plan = _load(config, formation, mode)
    if describe_only:
        typer.echo(json.dumps(describe(plan)))
        return
    from leader.avoid import AvoidRule
    from leader.pace import PaceRule
    from leader.runtime import LeaderRuntime
    from swarm.bus import open_bus
    from swarm.protocol import Keys

    try:
        profile = parse_bus(bus)
        require_secure(profile, insecure)
    except ValueError as exc:
        typer.echo(f"leader: {exc}", err=True)
        raise typer.Exit(2) from None
    hz = rate if rate is not None else cfg.leader.rate_hz
    if hz < 20:
        typer.echo("--rate must be at least 20 Hz", err=True)
        raise typer.Exit(2)
    for note in plan.notes:
        typer.echo(note, err=True)

    async def main(stop: asyncio.Event) -> None:
        b = await open_bus(profile)
        try:
            lead = cfg.leader
            pace = PaceRule.from_config(cfg) if lead.hold_for_poses else None
            avoid = AvoidRule.from_config(cfg) if lead.avoid_dead_robots else None
            runtime = LeaderRuntime(
                b,
                Keys(cfg.name),
                plan,
                cfg.robot_names,
                hz,
                wait_for_robots=wait_for_robots,
                pace=pace,
                avoid=avoid,
                pose_fresh_s=cfg.timeouts.pose_s,
            )
            await runtime.run(stop)
        finally:
            await b.close()

    run_until_signal(main)


def _summary(name: str, origin: str, plan: Plan) -> dict[str, object]:
    return {
        "name": name,
        "origin": origin,
        "mode": plan.mode,
        "duration_s": plan.duration_s,
        "retimed_from_s": plan.retimed_from_s,
        "description": plan.description,
        "notes": list(plan.notes),
    }


def formations(
    files: Annotated[
        list[Path] | None, typer.Argument(help="Formation files of your own to list too.")
    ] = None,
    robots: Annotated[int, typer.Option(min=1, help="How many robots to plan for.")] = 4,
    config: Annotated[
        Path | None, typer.Option(help="Plan for this swarm file's robots instead.")
    ] = None,
    mode: Annotated[ModeChoice | None, typer.Option(help=MODE_HELP)] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """List the built-in and shipped formations with their (retimed) durations and notes."""
    try:
        cfg = load_config(config) if config else None
        names = cfg.robot_names if cfg else [r["name"] for r in default_config(robots)["robots"]]
    except ConfigError as exc:
        typer.echo(str(exc), err=True)
        raise typer.Exit(2) from None
    entries: list[tuple[str, str]] = [(n, "built-in") for n in builtin_names()]
    entries += [(n, "shipped") for n in shipped_files()]
    entries += [(str(f), "file") for f in files or []]
    rows: list[dict[str, object]] = []
    failed = False
    for spec, origin in entries:
        try:
            plan = resolve(
                spec,
                names,
                mode.value if mode else None,
                cfg.arena if cfg else None,
                cfg.safety if cfg else None,
            )
        except FormationError as exc:
            failed = True
            rows.append({"name": spec, "origin": origin, "error": str(exc)})
            continue
        rows.append(_summary(spec, origin, plan))
    if as_json:
        typer.echo(json.dumps(rows, indent=1))
    else:
        for row in rows:
            if "error" in row:
                typer.echo(f"{row['name']}  ({row['origin']})  ERROR: {row['error']}")
                continue
            d = row["duration_s"]
            length = "endless" if d is None else f"{d:.1f} s"
            if row["retimed_from_s"] is not None:
                length += f" (retimed from {row['retimed_from_s']:.1f} s)"
            typer.echo(f"{row['name']}  [{row['origin']}, {row['mode']}]  {length}")
            if row["description"]:
                typer.echo(f"    {row['description']}")
            for note in row["notes"]:  # type: ignore[attr-defined]
                typer.echo(f"    - {note}")
    if failed:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("leader")(leader)
    app.command("formations")(formations)
