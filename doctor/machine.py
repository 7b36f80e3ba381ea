"""The doctor's shell: gather the facts of this machine, in order, and judge them.

What is checked, in this order:
- Python and every package the distribution requires, against its own metadata; optional
  packages only when the robot's back end needs them (`doctor.checks.checked_extras`);
- the swarm file (`swarm.config.load_config`), the robot in it, and its driver back end
  (loaded through the `swarm.drivers` entry point, never imported by name);
- the back end's own checks, from the `swarm.doctor` entry point named like the driver
  (a serial port and its permissions, a DDS interface...); a back end without one has none;
- each connect endpoint of `--bus`: a TCP connect with a short timeout, to that address
  only. A Zenoh config file with TLS (`doctor.tls`): the files it names exist and are
  readable, the client certificate matches its key, is signed by the CA, is in its dates
  and names the robot, and the router answers a TLS handshake with a certificate the CA
  signed for the name dialled. A config file without TLS is skipped with the reason;
- the clock offset to the other members, only with `--clock-window S`: the doctor listens
  to their status messages for S seconds and compares each message's stamp (the sender's
  wall clock) with this machine's clock on receipt. The smallest difference per member
  bounds the offset from above by the one-way latency. Control is safe without it
  (agents age their inputs on their own monotonic clock and trust a stamp for at most
  `estimator.max_latency_s` of transit), but exact only with it; logs and run metrics
  need it.

Later checks are skipped when an earlier one they depend on failed.
"""

from __future__ import annotations

import asyncio
import socket
import sys
import time
from dataclasses import dataclass, replace
from importlib import metadata
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from doctor.checks import (
    DISTRIBUTION,
    Endpoint,
    Requirement,
    check_clock,
    check_driver,
    check_endpoint,
    check_package,
    check_provider_failed,
    check_python,
    check_robot,
    check_swarm_file,
    checked_extras,
    parse_endpoint,
    parse_requirements,
)
from doctor.tls import tls_checks, uses_tls
from swarm.checks import Check, CheckContext

# The core dependencies, for a source tree run without the distribution installed.
FALLBACK_CORE = ("eclipse-zenoh", "numpy", "pydantic", "msgpack", "typer", "packaging")
DRIVERS_GROUP = "swarm.drivers"
CHECKS_GROUP = "swarm.doctor"


@dataclass(frozen=True)
class DoctorOptions:
    config: Path | None = None
    robot: str | None = None
    bus: str | None = None
    user: str | None = None
    timeout_s: float = 1.0
    clock_window_s: float = 0.0


def _installed(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def package_checks(driver: str | None) -> list[Check]:
    try:
        meta = metadata.metadata(DISTRIBUTION)
        extras = meta.get_all("Provides-Extra") or []
        reqs = parse_requirements(metadata.requires(DISTRIBUTION) or [], extras)
        requires_python = meta["Requires-Python"]
    except metadata.PackageNotFoundError:
        reqs = [Requirement(n, "", None) for n in FALLBACK_CORE]
        requires_python = None
    out = [check_python(sys.version_info[:3], requires_python)]
    wanted = checked_extras(ep.name for ep in entry_points(group=DRIVERS_GROUP))
    for req in reqs:
        if req.extra not in wanted:
            continue
        needed_by = driver if req.extra is not None and req.extra == driver else None
        out.append(check_package(req, _installed(req.name), needed_by))
    return out


def driver_check(driver: str) -> Check:
    found = {ep.name: ep for ep in entry_points(group=DRIVERS_GROUP)}
    ep = found.get(driver)
    if ep is None:
        return check_driver(driver, None, list(found), None)
    try:
        ep.load()
    except Exception as exc:  # an ImportError of the back end's own dependency, mostly
        return check_driver(driver, ep.value, list(found), str(exc))
    return check_driver(driver, ep.value, list(found), None)


def back_end_checks(ctx: CheckContext) -> list[Check]:
    """What the back end contributes for its robot; nothing when it contributes nothing."""
    out: list[Check] = []
    for ep in entry_points(group=CHECKS_GROUP):
        if ep.name != ctx.driver:
            continue
        try:
            out += ep.load()(ctx)
        except Exception as exc:  # one broken contribution must not hide the other checks
            out.append(check_provider_failed(ctx.driver, ep.value, f"{type(exc).__name__}: {exc}"))
    return out


def tcp_probe(ep: Endpoint, timeout_s: float) -> OSError | None:
    try:
        with socket.create_connection((ep.host, ep.port), timeout=timeout_s):
            return None
    except OSError as exc:
        return exc


async def _listen_status(profile: Any, swarm: str, window_s: float) -> dict[str, list[float]]:
    from swarm.bus import open_bus
    from swarm.protocol import Keys, ProtocolError, Status, decode

    delays: dict[str, list[float]] = {}

    def on_status(key: str, payload: bytes) -> None:
        now = time.time()
        try:
            msg = decode(payload, Status)
        except ProtocolError:
            return
        delays.setdefault(msg.source, []).append(now - msg.stamp)

    bus = await open_bus(profile)
    try:
        bus.subscribe(Keys(swarm).status("*"), on_status)
        await asyncio.sleep(window_s)  # a measurement window, not a wait for a condition
    finally:
        await bus.close()
    return delays


def clock_checks(bus_spec: str, swarm: str, window_s: float, exclude: str | None) -> list[Check]:
    if window_s <= 0:
        return check_clock({}, 0)
    from swarm.bus import BusProfile

    # Fail fast instead of waiting forever when the file says "retry until connected".
    base = BusProfile.parse(bus_spec)
    profile = replace(
        base,
        extra={**base.extra, "connect/timeout_ms": "3000", "connect/exit_on_failure": "true"},
    )
    try:
        delays = asyncio.run(_listen_status(profile, swarm, window_s))
    except Exception as exc:  # zenoh's own error type is not importable outside swarm.bus
        return [Check("clock offset", "SKIP", f"not measured: no Zenoh session ({exc})", "")]
    delays.pop(exclude or "", None)
    return check_clock(delays, window_s)


def endpoint_checks(
    bus: str, timeout_s: float, robot: str | None = None
) -> tuple[list[Check], bool]:
    """The checks of --bus, and whether the bus may be joined (for the clock)."""
    from swarm.bus import BusProfile

    name = "zenoh endpoint"
    try:
        profile = BusProfile.parse(bus)
    except ValueError as exc:
        return [Check(name, "FAIL", str(exc), "fix --bus")], False
    checks = []
    if profile.config_file is not None and uses_tls(profile.config_file):
        checks = tls_checks(profile.config_file, robot, timeout_s)
        return checks, all(c.status != "FAIL" for c in checks)
    if profile.config_file is not None:
        checks.append(
            Check(
                name,
                "SKIP",
                f"endpoints inside {profile.config_file} are not read by the doctor",
                "also run the doctor with --bus client:tcp/HOST:PORT for the router",
            )
        )
    elif not profile.connect:
        checks.append(Check(name, "SKIP", f"{bus} connects nowhere (scouting)"))
    for text in profile.connect:
        ep = parse_endpoint(text)
        if ep is None or ep.protocol not in ("tcp", "tls", "ws"):
            checks.append(Check(name, "SKIP", f"{text}: not testable with a TCP connect"))
            continue
        checks.append(check_endpoint(text, tcp_probe(ep, timeout_s), timeout_s))
    return checks, all(c.status != "FAIL" for c in checks)


def run_checks(opts: DoctorOptions) -> list[Check]:
    from swarm.config import ConfigError, Robot, SwarmConfig, load_config

    cfg: SwarmConfig | None = None
    me: Robot | None = None
    found: list[Check] = []
    if opts.config is None:
        found.append(check_swarm_file(None, None, None))
        if opts.robot is not None:
            found.append(
                Check("robot", "FAIL", f"--robot {opts.robot} needs --config", "add --config F")
            )
    else:
        try:
            cfg = load_config(opts.config)
        except ConfigError as exc:
            found.append(check_swarm_file(opts.config, None, str(exc)))
        else:
            summary = f"swarm {cfg.name!r}, robots {cfg.robot_names}"
            found.append(check_swarm_file(opts.config, summary, None))
    if cfg is not None:
        if opts.robot is None:
            found.append(check_robot(None, None, None))
        else:
            try:
                me = cfg.robot(opts.robot)
            except ConfigError as exc:
                found.append(check_robot(opts.robot, None, str(exc)))
            else:
                found.append(check_robot(me.name, me.driver, None))
    checks = package_checks(me.driver if me else None) + found
    if me is not None:
        checks.append(driver_check(me.driver))
        ctx = CheckContext(me.name, me.driver, me.driver_options, opts.user)
        checks += back_end_checks(ctx)
    joinable = False
    if opts.bus is None:
        checks.append(Check("zenoh endpoint", "SKIP", "no --bus given (pass the agent's --bus)"))
    else:
        found_bus, joinable = endpoint_checks(opts.bus, opts.timeout_s, opts.robot)
        checks += found_bus
    if opts.bus is not None and joinable and opts.clock_window_s > 0:
        swarm = cfg.name if cfg is not None else "default"
        checks += clock_checks(opts.bus, swarm, opts.clock_window_s, opts.robot)
    else:
        checks += check_clock({}, 0)
    return checks
