"""The `swarm` command: the kernel's own commands, plus every component's, found by entry point.

A component registers `register(app: typer.Typer) -> None` under the `swarm.cli` group and
adds its commands there; the root imports no component by name.
"""

from __future__ import annotations

import json
import logging
import signal
import threading
from importlib.metadata import entry_points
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


def _mount_components() -> None:
    for ep in sorted(entry_points(group="swarm.cli"), key=lambda e: e.name):
        try:
            register = ep.load()
        except Exception as exc:  # one broken plugin must not take the whole CLI down
            logging.getLogger(__name__).warning("cannot load commands %r: %s", ep.name, exc)
            continue
        register(app)


def main() -> None:
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(message)s")
    _mount_components()
    app()


if __name__ == "__main__":
    main()
