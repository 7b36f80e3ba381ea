"""`swarm doctor`: the command; the checks are in `doctor.machine` and `doctor.checks`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from doctor.checks import exit_code, format_report
from doctor.machine import DoctorOptions, run_checks


def doctor(
    config: Annotated[Path | None, typer.Option(help="The swarm file to check.")] = None,
    robot: Annotated[str | None, typer.Option(help="This machine's robot in it.")] = None,
    bus: Annotated[
        str | None,
        typer.Option(help="The --bus the agent uses: local:PORT, client:EP, peer:IF, or .json5."),
    ] = None,
    user: Annotated[
        str | None,
        typer.Option(help="Judge device access (the serial port) for this account."),
    ] = None,
    timeout: Annotated[float, typer.Option(min=0.05, help="TCP connect timeout, s.")] = 1.0,
    clock_window: Annotated[
        float,
        typer.Option(min=0.0, help="Listen this long to measure clock offsets (0: do not)."),
    ] = 0.0,
) -> None:
    """Check this machine before a run: versions, swarm file, robot back end, router, clock."""
    checks = run_checks(DoctorOptions(config, robot, bus, user, timeout, clock_window))
    typer.echo(format_report(checks))
    code = exit_code(checks)
    if code:
        raise typer.Exit(code)


def register(app: typer.Typer) -> None:
    app.command("doctor")(doctor)
