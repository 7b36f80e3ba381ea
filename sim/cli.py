"""`swarm sim` (a whole simulated swarm) and `swarm world` (the simulated world alone).

`swarm record` lives in observe.cli (MCAP, or a run folder through sim.record).
"""

from __future__ import annotations

import asyncio
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import typer

from swarm.bus._plaintext import require_secure
from swarm.config import ConfigError, load_config
from swarm.process import BUS_HELP, DEFAULT_BUS, parse_bus, run_until_signal


def world(
    config: Annotated[Path, typer.Option(help="The swarm file.")],
    starts: Annotated[Path, typer.Option(help="JSON file: robot name -> [x, y, yaw].")],
    bus: Annotated[str, typer.Option(help=BUS_HELP)] = DEFAULT_BUS,
    seed: Annotated[int, typer.Option(help="Seed of the pose noise.")] = 0,
    mocap: Annotated[str, typer.Option(help="Pose output: direct (bus) or natnet (UDP).")] = (
        "direct"
    ),
    frame_loss: Annotated[float, typer.Option(help="Fraction of mocap frames lost.")] = 0.0,
    blackout: Annotated[
        str | None, typer.Option(help="Periodic mocap blackouts PERIOD:LENGTH (s), e.g. 10:1.")
    ] = None,
    extra_noise: Annotated[float, typer.Option(help="Extra pose noise std (m).")] = 0.0,
    latency: Annotated[float, typer.Option(help="Extra pose latency (s).")] = 0.0,
    natnet_version: Annotated[str, typer.Option(help="--mocap natnet: bitstream X.Y.")] = "3.0",
    natnet_data_port: Annotated[
        int, typer.Option(help="--mocap natnet: UDP port on 127.0.0.1 the frames go to.")
    ] = 1511,
    natnet_command_port: Annotated[
        int, typer.Option(help="--mocap natnet: the emulated server's command port.")
    ] = 1510,
    check: Annotated[bool, typer.Option(help="Validate the options and exit.")] = False,
    insecure: Annotated[
        bool, typer.Option(help="Accept a plain-text bus off loopback (no TLS).")
    ] = False,
) -> None:
    """Integrate every robot of the swarm file and publish poses and ground truth."""
    from sim.faults import PoseFaultSpec
    from sim.world import PoseOutput, World
    from swarm.bus import Bus, open_bus
    from swarm.protocol import Keys

    try:
        cfg = load_config(config)
        start_poses = {
            k: (float(v[0]), float(v[1]), float(v[2]))
            for k, v in json.loads(starts.read_text()).items()
        }
        missing = [r for r in cfg.robot_names if r not in start_poses]
        if missing:
            raise ConfigError(f"{starts}: no start pose for {missing}")
        profile = parse_bus(bus)
        # The world publishes every robot's pose: on a plain-text bus off this machine
        # anyone could publish them too.
        require_secure(profile, insecure)
        period, length = PoseFaultSpec.parse_blackout(blackout) if blackout else (0.0, 0.0)
        faults = PoseFaultSpec(frame_loss, period, length, extra_noise, latency)
    except (ConfigError, ValueError, OSError, LookupError, TypeError) as exc:
        typer.echo(f"world: {exc}", err=True)
        raise typer.Exit(2) from None
    output_factory: Callable[[Bus, Keys], PoseOutput] | None = None
    if mocap == "natnet":
        from sim.natnet_mocap import natnet_output_factory

        try:
            output_factory = natnet_output_factory(
                cfg, natnet_version, natnet_data_port, natnet_command_port
            )
        except ValueError as exc:
            typer.echo(f"world: {exc}", err=True)
            raise typer.Exit(2) from None
    elif mocap != "direct":
        typer.echo(f"world: --mocap must be direct or natnet, not {mocap!r}", err=True)
        raise typer.Exit(2)
    if check:
        typer.echo(f"world: {len(cfg.robot_names)} robots, starts, faults and bus are valid")
        return

    async def main(stop: asyncio.Event) -> None:
        b = await open_bus(profile)
        try:
            world = World(b, cfg, start_poses, seed, output_factory, faults=faults)
            await world.run(stop)
        finally:
            await b.close()

    run_until_signal(main)


def sim(
    robots: Annotated[int, typer.Option(help="Number of robots (without --config).")] = 4,
    formation: Annotated[str, typer.Option(help="Formation name or formation file.")] = "circle",
    config: Annotated[Path | None, typer.Option(help="A swarm file instead of N defaults.")] = None,
    duration: Annotated[float | None, typer.Option(help="Run length in seconds.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the random starts and noise.")] = 1,
    rate: Annotated[float | None, typer.Option(help="Agents' control rate in Hz.")] = None,
    out: Annotated[Path, typer.Option(help="Run folder to write.")] = Path("runs/latest"),
    steady_after: Annotated[
        float | None, typer.Option(help="Start of the steady window (default: half the run).")
    ] = None,
    driver: Annotated[str | None, typer.Option(help="Driver back end for every robot.")] = None,
    mocap: Annotated[
        str, typer.Option(help="Poses: direct, or natnet through the bridge.")
    ] = "direct",
    natnet_version: Annotated[
        str, typer.Option(help="--mocap natnet: the bitstream version the world streams.")
    ] = "3.0",
    live: Annotated[bool, typer.Option(help="Print a live status line.")] = True,
    mcap: Annotated[
        bool, typer.Option(help="Record every message of the run into run.mcap.")
    ] = True,
    allow_close_targets: Annotated[
        bool,
        typer.Option(help="Run a plan whose targets come closer than two robots may stand."),
    ] = False,
    frame_loss: Annotated[float, typer.Option(help="Fraction of mocap frames lost.")] = 0.0,
    blackout: Annotated[
        str | None, typer.Option(help="Mocap blackouts PERIOD:LENGTH in seconds, e.g. 10:1.")
    ] = None,
    extra_noise: Annotated[float, typer.Option(help="Extra pose noise std (m).")] = 0.0,
    latency: Annotated[float, typer.Option(help="Extra pose latency (s).")] = 0.0,
    kill: Annotated[
        list[str] | None, typer.Option(help="NAME@T: SIGKILL a robot's agent or the leader.")
    ] = None,
    partition: Annotated[
        list[str] | None, typer.Option(help="NAME@T1:T2: cut a robot off the bus.")
    ] = None,
    freeze: Annotated[
        list[str] | None,
        typer.Option(
            help="NAME@T:SECONDS: block a robot's agent event loop for SECONDS, T seconds "
            "after that agent started (its driver threads keep running)."
        ),
    ] = None,
    engine: Annotated[
        str,
        typer.Option(
            help="process: every component its own process, over Zenoh, in real time; "
            "inproc: all in this process on the in-memory bus and a simulated clock, as fast "
            "as the CPU allows (same seed, same metrics)."
        ),
    ] = "process",
) -> None:
    """Run a simulated swarm over Zenoh on 127.0.0.1 and write the run folder."""
    from sim.faults import Freeze, PoseFaultSpec
    from sim.options import SimOptions, parse_kill, parse_partition
    from sim.orchestrator import SimError, run_sim
    from sim.report import coverage_problem, format_summary, lateness_warning

    if engine not in ("process", "inproc"):
        typer.echo(f"sim: --engine must be process or inproc, not {engine!r}", err=True)
        raise typer.Exit(2)

    try:
        period, length = PoseFaultSpec.parse_blackout(blackout) if blackout else (0.0, 0.0)
        pose_faults = PoseFaultSpec(frame_loss, period, length, extra_noise, latency)
        kills = [parse_kill(k) for k in kill or []]
        partitions = [parse_partition(p) for p in partition or []]
        freezes = [Freeze.parse(f) for f in freeze or []]
    except ValueError as exc:
        typer.echo(f"sim: {exc}", err=True)
        raise typer.Exit(2) from None
    opts = SimOptions(
        robots=robots,
        formation=formation,
        config=config,
        duration_s=duration,
        seed=seed,
        rate_hz=rate,
        out=out,
        steady_after_s=steady_after,
        driver=driver,
        mocap=mocap,
        natnet_version=natnet_version,
        live=live,
        mcap=mcap,
        pose_faults=pose_faults,
        kills=kills,
        partitions=partitions,
        freezes=freezes,
        allow_close_targets=allow_close_targets,
        engine=engine,
    )

    def report(metrics: dict[str, object]) -> None:
        problem = coverage_problem(metrics)
        if problem is not None:
            # The metrics would describe a run the trace did not see.
            typer.echo(f"sim: {problem} (run folder {out})", err=True)
            raise typer.Exit(1)
        typer.echo(format_summary(metrics, out))
        late = lateness_warning(metrics)
        if late is not None:
            typer.echo(f"sim: warning: {late}", err=True)

    if engine == "inproc":
        from sim.inproc import run_inproc

        try:
            report(run_inproc(opts))
        except SimError as exc:
            typer.echo(f"sim: {exc}", err=True)
            raise typer.Exit(1) from None
        return

    async def main(stop: asyncio.Event) -> None:
        try:
            metrics = await run_sim(opts, stop)
        except SimError as exc:
            typer.echo(f"sim: {exc}", err=True)
            raise typer.Exit(1) from None
        report(metrics)

    run_until_signal(main)


bench_app = typer.Typer(help="Benchmarks that run the simulated swarm.", no_args_is_help=True)


@bench_app.command("formations")
def bench_formations(
    out: Annotated[Path, typer.Option(help="Where formations.md and figures go.")] = Path(
        "bench/results"
    ),
    only: Annotated[
        str | None, typer.Option(help="Comma-separated formation names (default: all seven).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of starts and noise.")] = 3,
    duration: Annotated[float | None, typer.Option(help="Override every run's length (s).")] = None,
    reuse: Annotated[
        bool, typer.Option(help="Rebuild the report from earlier runs' metrics; run nothing new.")
    ] = False,
) -> None:
    """The report's seven formations, its scheme against ours, side by side."""
    from sim.bench import FORMATIONS, run_bench

    names = [n.strip() for n in only.split(",")] if only else list(FORMATIONS)
    report = run_bench(out, names, seed, duration, reuse)
    typer.echo(report.read_text())


@bench_app.command("navigation")
def bench_navigation(
    out: Annotated[Path, typer.Option(help="Where navigation.md and its figures go.")] = Path(
        "bench/results"
    ),
    scenarios: Annotated[
        Path, typer.Option(help="The folder of the scenarios (nav-*.toml).")
    ] = Path("bench/scenarios"),
    only: Annotated[
        str | None, typer.Option(help="Comma-separated scenario names (default: all nav-*).")
    ] = None,
    repeats: Annotated[
        int, typer.Option(min=1, help="Timed runs of each planner (median and min reported).")
    ] = 15,
    formations: Annotated[
        bool, typer.Option(help="Run the formation scenarios in the sim (minutes each).")
    ] = True,
    reuse: Annotated[
        bool, typer.Option(help="Read the formation scenarios' earlier runs; run no sim.")
    ] = False,
) -> None:
    """The planners on the navigation scenarios: path length against the shortest, clearance,
    planning time, and the agent's tracker driving the result; and the formations through a
    doorway in the sim. Exit 1 if a scenario misses the issue's acceptance (the planning
    time aside: it depends on the machine's load)."""
    from sim.errors import SimError
    from sim.navbench import TARGET_MS, Bench, run_bench

    names = [n.strip() for n in only.split(",") if n.strip()] if only else None
    try:
        result, results = run_bench(Bench(scenarios, out, repeats, formations, reuse), names)
    except (ValueError, OSError, SimError) as exc:
        typer.echo(f"bench navigation: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(result.read_text())
    for o in results.planners:
        if o.scenario.planner == "astar" and math.isfinite(o.plan_ms[0]):
            typer.echo(
                f"{o.scenario.name}: A* {o.plan_ms[0]:.1f} ms median, {o.plan_ms[1]:.1f} ms min "
                f"(target {TARGET_MS:.0f} ms on the 10 m map)"
            )
    if results.verdicts():
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("world")(world)
    app.command("sim")(sim)
    app.add_typer(bench_app, name="bench")
