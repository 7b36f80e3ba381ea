"""`swarm record`, `swarm replay`, `swarm plot` and `swarm view`."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path
from typing import Annotated

import typer

from swarm.config import ConfigError, load_config
from swarm.process import BUS_HELP, DEFAULT_BUS, parse_bus, run_until_signal


def record(
    config: Annotated[Path, typer.Option(help="The swarm file of the running swarm.")],
    out: Annotated[
        Path, typer.Option(help="FILE.mcap: an MCAP recording; else a run folder (sim's format).")
    ] = Path("runs/recorded"),
    duration: Annotated[
        float | None,
        typer.Option(help="Seconds to record (MCAP: until stopped if not given)."),
    ] = None,
    bus: Annotated[str, typer.Option(help=BUS_HELP)] = DEFAULT_BUS,
    steady_after: Annotated[
        float | None, typer.Option(help="Run folder: start of the steady window (default: half).")
    ] = None,
    check: Annotated[bool, typer.Option(help="Validate the options and exit.")] = False,
) -> None:
    """Record a running swarm: every message into an MCAP file, or a sim-style run folder."""
    try:
        cfg = load_config(config)
        profile = parse_bus(bus)
    except (ConfigError, ValueError) as exc:
        typer.echo(f"record: {exc}", err=True)
        raise typer.Exit(2) from None
    if duration is not None and duration <= 0:
        typer.echo("record: --duration must be > 0", err=True)
        raise typer.Exit(2)
    if out.suffix != ".mcap":
        _record_run_folder(cfg, profile, duration, out, steady_after, check)
        return
    if check:
        length = "until stopped" if duration is None else f"{duration:g} s"
        typer.echo(f"record: {len(cfg.robot_names)} robots, {length} into {out}")
        return
    from observe.record import record_mcap

    config_text = config.read_text()
    # Zenoh's receive thread needs the GIL for every sample: hand it over sooner than the
    # default 5 ms while the loop is busy writing, or a 120 Hz mocap backs up and drops.
    sys.setswitchinterval(0.0005)

    async def main(stop: asyncio.Event) -> None:
        def ready() -> None:
            print(f"recording {cfg.name} into {out}", flush=True)

        counts = await record_mcap(cfg, profile, out, stop, duration, config_text, ready)
        typer.echo(f"{out}: {sum(counts.values())} messages on {len(counts)} channels")

    run_until_signal(main)


def _record_run_folder(
    cfg: object,
    profile: object,
    duration: float | None,
    out: Path,
    steady_after: float | None,
    check: bool,
) -> None:
    from sim.errors import SimError
    from sim.record import record as run_record
    from sim.report import format_summary
    from swarm.bus import BusProfile
    from swarm.config import SwarmConfig

    assert isinstance(cfg, SwarmConfig) and isinstance(profile, BusProfile)
    if duration is None:
        typer.echo(
            "record: a run folder needs --duration (only an .mcap can be open-ended)", err=True
        )
        raise typer.Exit(2)
    if check:
        typer.echo(f"record: {len(cfg.robot_names)} robots, {duration:g} s into {out}")
        return

    async def main(stop: asyncio.Event) -> None:
        try:
            metrics = await run_record(cfg, profile, duration, out, stop, steady_after)
        except SimError as exc:
            typer.echo(f"record: {exc}", err=True)
            raise typer.Exit(1) from None
        typer.echo(format_summary(metrics, out))

    run_until_signal(main)


def replay(
    recording: Annotated[Path, typer.Argument(help="The run.mcap to replay.")],
    bus: Annotated[str, typer.Option(help=BUS_HELP)] = DEFAULT_BUS,
    speed: Annotated[float, typer.Option(help="Pace: 1 as recorded, 5 five times faster.")] = 1.0,
    from_s: Annotated[
        float | None, typer.Option("--from", help="Start this many seconds into the recording.")
    ] = None,
    to_s: Annotated[
        float | None, typer.Option("--to", help="End this many seconds into the recording.")
    ] = None,
    progress: Annotated[bool, typer.Option(help="Progress line (only on a terminal).")] = True,
) -> None:
    """Republish a recording's raw channels on a bus at the recorded pace (or faster)."""
    from observe.recording import RecordingError, time_range
    from observe.replay import replay as run_replay

    try:
        profile = parse_bus(bus)
        if speed <= 0:
            raise ValueError("--speed must be > 0")
        if from_s is not None and to_s is not None and to_s <= from_s:
            raise ValueError("--to must be after --from")
        time_range(recording)
    except (ValueError, OSError) as exc:
        typer.echo(f"replay: {exc}", err=True)
        raise typer.Exit(2) from None

    async def main(stop: asyncio.Event) -> None:
        try:
            stats = await run_replay(recording, profile, stop, speed, from_s, to_s, progress)
        except RecordingError as exc:
            typer.echo(f"replay: {exc}", err=True)
            raise typer.Exit(1) from None
        typer.echo(
            f"replayed {stats.samples} samples on {len(stats.per_key)} keys and "
            f"{stats.liveliness} liveliness changes over {stats.span_s:.1f} s of recording"
        )

    run_until_signal(main)


def plot(
    source: Annotated[Path, typer.Argument(help="A run.mcap, or a run folder.")],
    out: Annotated[
        Path | None, typer.Option(help="Where the figures go (default: beside).")
    ] = None,
) -> None:
    """paths.png, errors.png and timeline.png (modes, stop reasons) from any run."""
    from observe.plots import plot as make_plots
    from observe.recording import RecordingError

    try:
        result = make_plots(source, out)
    except (RecordingError, OSError) as exc:
        typer.echo(f"plot: {exc}", err=True)
        raise typer.Exit(1) from None
    for name, p in result.per_robot.items():
        typer.echo(
            f"{name}: rms {p['rms_error_m']} max {p['max_error_m']} final {p['final_error_m']} m"
        )
    typer.echo("wrote " + ", ".join(str(f) for f in result.files))


def view(
    config: Annotated[
        Path | None, typer.Option(help="The swarm file (arena, graph, swarm name).")
    ] = None,
    bus: Annotated[str, typer.Option(help=BUS_HELP)] = DEFAULT_BUS,
    host: Annotated[str, typer.Option(help="Address the page is served on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port of the page (0: any free port).")] = 8080,
    foxglove_port: Annotated[
        int | None,
        typer.Option(help="Also serve the Foxglove WebSocket protocol here (0: any free port)."),
    ] = None,
    swarm: Annotated[
        str | None, typer.Option(help="Swarm name without --config (default: default).")
    ] = None,
) -> None:
    """Serve the live view of a swarm in the browser; it only reads the bus."""
    from observe.view_server import ViewOptions, serve

    try:
        cfg = load_config(config) if config is not None else None
        profile = parse_bus(bus)
    except (ConfigError, ValueError) as exc:
        typer.echo(f"view: {exc}", err=True)
        raise typer.Exit(2) from None
    opts = ViewOptions(cfg, profile, host, port, foxglove_port, swarm)

    async def main(stop: asyncio.Event) -> None:
        await serve(opts, stop, announce=lambda line: print(line, flush=True, file=sys.stdout))

    run_until_signal(main)


def register(app: typer.Typer) -> None:
    # Listed once per command name in the entry points: mount each command only once.
    have = {c.name for c in app.registered_commands}
    for name, fn in (("record", record), ("replay", replay), ("plot", plot), ("view", view)):
        if name not in have:
            app.command(name)(fn)
