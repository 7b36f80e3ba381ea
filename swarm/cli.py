"""The `swarm` command: the kernel's own commands, plus the components', found by entry point.

A component lists `register(app: typer.Typer) -> None` in the `swarm.cli` entry-point group
once per command it adds, under that command's name. The root loads only the entry points
named like the command being run, so a process imports the one component it runs; for
`swarm`, `swarm --help` or a command nobody registered it loads them all, so the listing is
complete. A component that fails to load is an error that names it, never a missing
command. The root imports no component by name.
"""

from __future__ import annotations

import json
import logging
import signal
import sys
import threading
from collections.abc import Iterable, Sequence
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import Annotated

import typer

from swarm.config import ConfigError, load_config

app = typer.Typer(
    help="Distributed formation control for swarms of differential-drive robots over Zenoh.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


@app.command("check-config")
def check_config(
    file: Annotated[Path, typer.Argument(help="The swarm file (TOML) to validate.")],
) -> None:
    """Validate a swarm file: print a summary, or every problem with its field, and exit 1."""
    try:
        cfg = load_config(file)
    except ConfigError as exc:
        typer.echo(str(exc), err=True)
        raise typer.Exit(1) from None
    summary = {
        "swarm": cfg.name,
        "robots": cfg.robot_names,
        "edges": cfg.edges_by_name(),
        "informed": list(cfg.graph.informed),
        "control_rate_hz": cfg.control.rate_hz,
        "tracker": cfg.control.tracker,
    }
    typer.echo(json.dumps(summary, indent=2))


@app.command("router")
def router(
    listen: Annotated[
        list[str] | None, typer.Option(help="Endpoint to listen on (repeatable).")
    ] = None,
    connect: Annotated[
        list[str] | None, typer.Option(help="Another router to link to (repeatable).")
    ] = None,
    config: Annotated[
        Path | None, typer.Option(help="A Zenoh JSON5 config file (deploy/zenoh/*.json5).")
    ] = None,
    check: Annotated[bool, typer.Option(help="Validate the options and exit.")] = False,
) -> None:
    """Run a Zenoh router until SIGINT or SIGTERM (default: tcp/127.0.0.1:7447)."""
    from swarm.bus import BusProfile, run_router

    if config is not None:
        if not config.exists():
            typer.echo(f"router: config file {config} does not exist", err=True)
            raise typer.Exit(2)
        profile = BusProfile(mode="router", config_file=config)
    else:
        profile = BusProfile.router(tuple(listen or ["tcp/127.0.0.1:7447"]), tuple(connect or []))
    if check:
        typer.echo(json.dumps(dict(profile.json5_items())))
        return
    import zenoh

    # Refused TLS handshakes and access-control denials are logged below warn by Zenoh:
    # raise those modules so the router's log shows them (RUST_LOG, if set, wins).
    zenoh.init_log_from_env_or(
        "warn,zenoh::net::routing::interceptor::access_control=trace,"
        "zenoh_transport=debug,zenoh_link_tls=debug"
    )
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    run_router(profile, stop)


# The commands defined above, before any component mounts its own.
KERNEL_COMMANDS = frozenset(c.name for c in app.registered_commands if c.name)
GROUP = "swarm.cli"


class ComponentLoadError(Exception):
    """A component's commands could not be loaded or registered; the message names it."""


def command_of(argv: Sequence[str]) -> str | None:
    """The command named on the line: its first word that is not an option."""
    return next((arg for arg in argv if not arg.startswith("-")), None)


def select_components(found: Iterable[EntryPoint], command: str | None) -> list[EntryPoint]:
    """The entry points to load for `command`, each `register` once (by its value)."""
    if command in KERNEL_COMMANDS:
        return []
    candidates = sorted(found, key=lambda ep: (ep.name, ep.value))
    named = [ep for ep in candidates if ep.name == command]
    chosen: dict[str, EntryPoint] = {}
    for ep in named or candidates:
        chosen.setdefault(ep.value, ep)
    return list(chosen.values())


def mount_components(target: typer.Typer, chosen: Iterable[EntryPoint]) -> None:
    for ep in chosen:
        try:
            ep.load()(target)
        except Exception as exc:
            raise ComponentLoadError(
                f"cannot load the commands of {ep.name!r} ({ep.value}): {type(exc).__name__}: {exc}"
            ) from exc


def main(argv: Sequence[str] | None = None) -> None:
    args = list(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(message)s")
    try:
        mount_components(app, select_components(entry_points(group=GROUP), command_of(args)))
    except ComponentLoadError as exc:
        typer.echo(f"swarm: {exc}", err=True)
        sys.exit(1)
    app(args=args)


if __name__ == "__main__":
    main()
