"""`swarm doctor`: check one machine before a run, and say how to fix what is wrong.

Theory of operation
-------------------
Each check ends as a `Check` record: a name, a status (OK, WARN, FAIL or SKIP), what was
found, and for anything not OK how to fix it. The functions that decide a status are pure:
they take facts (a version string, an `os.stat` result's mode and owner, the error of a
TCP connect, delays measured on status messages) and return records, so tests drive them
with made-up facts. The thin shell at the bottom gathers the facts on this machine, in
order, and later checks are skipped when an earlier one they depend on failed (no port
check without a robot, no firmware probe on a port that is not there).

What is checked:
- Python and every package the distribution requires, against its own metadata; optional
  packages are required only when the robot's driver needs them (an extra named like the
  driver: `serial`, `dds`);
- the swarm file (`swarm.config.load_config`), the robot in it, and its driver back end
  (loaded through the `swarm.drivers` entry point, never imported by name);
- for the serial driver, the port (`driver_options.port`, default /dev/ttyACM0): that it
  exists and that this user may read and write it. For root the kernel would allow any
  mode, so root (or `--user` for another account) is judged on the permission bits and
  ownership, which is what the non-root service account will meet;
- each connect endpoint of `--bus`: a TCP connect with a short timeout, to that address
  only. Endpoints inside a Zenoh config file are not read here (only `swarm.bus` parses
  Zenoh configs), so that case is skipped with the reason;
- the clock offset to the other members, only with `--clock-window S`: the doctor listens
  to their status messages for S seconds and compares each message's stamp (the sender's
  wall clock) with this machine's clock on receipt. The smallest difference per member
  bounds the offset from above by the one-way latency. Control does not depend on it
  (agents age their inputs on their own monotonic clock), logs and run metrics do;
- the robot's firmware, when its driver module offers `probe(options)` returning an object
  or mapping with `firmware_version` (and optionally `model`); otherwise skipped, saying so.

The exit code is 1 when any check failed.
"""

from __future__ import annotations

import asyncio
import importlib
import os
import re
import socket
import stat
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from importlib import metadata
from pathlib import Path
from typing import Annotated, Any, Literal

import typer

DISTRIBUTION = "swarm-formation"
DEFAULT_SERIAL_PORT = "/dev/ttyACM0"
# The brief's core list, used when the distribution's own metadata is not installed.
FALLBACK_CORE = ("eclipse-zenoh", "numpy", "pydantic", "msgpack", "typer")
CLOCK_WARN_S = 0.05

Verdict = Literal["OK", "WARN", "FAIL", "SKIP"]


@dataclass(frozen=True)
class Check:
    name: str
    status: Verdict
    detail: str
    fix: str = ""


@dataclass(frozen=True)
class Requirement:
    """One dependency of the distribution: `extra` is None for a core dependency."""

    name: str
    specifier: str
    extra: str | None


@dataclass(frozen=True)
class Account:
    """Whose access to the serial port is judged."""

    name: str
    uid: int
    gids: frozenset[int]
    current: bool  # this process's own user: the kernel's answer (os.access) is the truth


@dataclass(frozen=True)
class Endpoint:
    protocol: str
    host: str
    port: int


# --- pure decisions ------------------------------------------------------------------------


def parse_requirements(lines: Iterable[str]) -> list[Requirement]:
    """Requirement strings from package metadata (`name<2,>=1.10; extra == "serial"`).

    Parsed by hand because only names, specifiers and the extra are needed, and
    `packaging` is not a dependency of the project.
    """
    out = []
    for line in lines:
        spec_part, _, marker = line.partition(";")
        found = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(\[[^\]]*\])?\s*(.*)", spec_part)
        if found is None:
            continue
        name, specifier = found.group(1), found.group(3).strip()
        extra = None
        if marker.strip():
            extra_match = re.search(r"extra\s*==\s*['\"]([^'\"]+)['\"]", marker)
            if extra_match is None:
                continue  # a platform marker: not a requirement of this project's extras
            extra = extra_match.group(1)
        if name == DISTRIBUTION:
            continue
        out.append(Requirement(name, specifier, extra))
    return out


def satisfies(version: str, specifier: str) -> bool | None:
    """Whether a version meets a specifier; None when `packaging` is not there to judge."""
    try:
        from packaging.specifiers import SpecifierSet
    except ImportError:
        return None
    return SpecifierSet(specifier).contains(version, prereleases=True)


def check_python(version: tuple[int, int, int], requires: str | None) -> Check:
    found = ".".join(str(v) for v in version)
    if not requires:
        return Check("python", "OK", found)
    ok = satisfies(found, requires)
    if ok is None:
        return Check("python", "OK", f"{found} (requires {requires}; not compared)")
    if ok:
        return Check("python", "OK", f"{found} (requires {requires})")
    return Check(
        "python",
        "FAIL",
        f"{found}, but the project requires {requires}",
        "install a newer Python (Raspberry Pi OS bookworm and Ubuntu 24.04 ship 3.11+) and "
        "recreate the venv with it",
    )


def check_package(req: Requirement, installed: str | None, needed_by: str | None) -> Check:
    """`needed_by` names the driver that makes an optional package required here."""
    spec = f" (requires {req.specifier})" if req.specifier else ""
    install = f"pip install '{DISTRIBUTION}[{req.extra}]'" if req.extra else "pip install -e ."
    if installed is None:
        if req.extra is not None and needed_by is None:
            return Check(
                req.name, "SKIP", f"not installed; optional, only for the '{req.extra}' extra"
            )
        why = f" (driver '{needed_by}' needs it)" if needed_by else ""
        return Check(req.name, "FAIL", f"not installed{why}", f"in the venv: {install}")
    ok = satisfies(installed, req.specifier) if req.specifier else True
    if ok is None:
        return Check(req.name, "OK", f"{installed}{spec}; not compared (no 'packaging')")
    if not ok:
        return Check(
            req.name,
            "FAIL",
            f"{installed} installed{spec}",
            f"in the venv: pip install '{req.name}{req.specifier}'",
        )
    return Check(req.name, "OK", f"{installed}{spec}")


def serial_port(driver: str, options: Mapping[str, Any]) -> str | None:
    """The port a serial-driven robot uses, or None when its driver is not serial."""
    if driver != "serial":
        return None
    return str(options.get("port", DEFAULT_SERIAL_PORT))


def check_port_exists(port: str, st_mode: int | None, error: str | None) -> Check:
    name = "serial port"
    if st_mode is None:
        return Check(
            name,
            "FAIL",
            f"{port} does not exist ({error or 'not found'})",
            "connect the OpenCR by USB and power the robot; `ls -l /dev/ttyACM* /dev/opencr` "
            "lists what is there; install deploy/udev/99-opencr.rules for a stable "
            "/dev/opencr and set driver_options.port to it",
        )
    if not stat.S_ISCHR(st_mode):
        return Check(
            name,
            "WARN",
            f"{port} exists but is not a character device",
            "driver_options.port should name the OpenCR's tty (/dev/ttyACM0 or /dev/opencr)",
        )
    return Check(name, "OK", f"{port} is a character device")


def bits_allow_rw(st_mode: int, st_uid: int, st_gid: int, uid: int, gids: frozenset[int]) -> bool:
    """POSIX permission classes without root's override: exactly one class applies."""
    if uid == st_uid:
        need = stat.S_IRUSR | stat.S_IWUSR
    elif st_gid in gids:
        need = stat.S_IRGRP | stat.S_IWGRP
    else:
        need = stat.S_IROTH | stat.S_IWOTH
    return st_mode & need == need


def check_port_access(
    port: str,
    st_mode: int,
    st_uid: int,
    st_gid: int,
    who: Account,
    kernel_allows: bool | None,
    owner_names: tuple[str, str],
) -> Check:
    """`kernel_allows` is os.access's answer for this process, None when not applicable."""
    by_bits = bits_allow_rw(st_mode, st_uid, st_gid, who.uid, who.gids)
    allowed = kernel_allows if kernel_allows is not None else by_bits
    mode = f"mode {stat.S_IMODE(st_mode):04o} owner {owner_names[0]}:{owner_names[1]}"
    name = "serial permission"
    if allowed:
        return Check(name, "OK", f"{who.name} may read and write {port} ({mode})")
    how = "" if kernel_allows is not None else " by its permission bits (root would bypass them)"
    group = owner_names[1]
    fix = (
        f"give the port to the dialout group: install deploy/udev/99-opencr.rules "
        f"(GROUP dialout, MODE 0660) and `sudo usermod -aG dialout {who.name}`, then log in "
        "again (or restart the service)"
    )
    if group == "dialout" and stat.S_IMODE(st_mode) & 0o060 == 0o060:
        fix = f"`sudo usermod -aG dialout {who.name}`, then log in again (or restart the service)"
    return Check(
        name, "FAIL", f"no read/write permission on {port} for {who.name}{how}: {mode}", fix
    )


def parse_endpoint(text: str) -> Endpoint | None:
    """`tcp/host:port` (also tls, ws; `[v6]:port`; `#...`/`?...` metadata ignored)."""
    proto, sep, rest = text.partition("/")
    if not sep:
        return None
    rest = rest.split("#", 1)[0].split("?", 1)[0]
    host, colon, port = rest.rpartition(":")
    if not colon or not port.isdigit():
        return None
    host = host.removeprefix("[").removesuffix("]")
    if not host:
        return None
    return Endpoint(proto, host, int(port))


def check_endpoint(text: str, error: OSError | None, timeout_s: float) -> Check:
    name = "zenoh endpoint"
    if error is None:
        return Check(name, "OK", f"{text} accepts TCP connections")
    start_router = (
        "start the router on that machine (`swarm router --config deploy/zenoh/"
        "lab-router.json5`, or `sudo systemctl start swarm-router`) and check the address "
        "and port in --bus"
    )
    if isinstance(error, socket.gaierror):
        return Check(
            name,
            "FAIL",
            f"{text}: the host name does not resolve ({error})",
            "use the router's IP address, or make its name resolve (avahi for .local names, "
            "or /etc/hosts)",
        )
    if isinstance(error, ConnectionRefusedError):
        return Check(name, "FAIL", f"{text}: connection refused, nothing listening", start_router)
    if isinstance(error, TimeoutError | socket.timeout):
        return Check(
            name,
            "FAIL",
            f"{text}: no answer within {timeout_s:g} s",
            "the machine is down or a firewall drops the port: `ping` it, and open the port "
            "(e.g. `sudo ufw allow 7447/tcp` on the router)",
        )
    return Check(name, "FAIL", f"{text}: {error}", start_router)


def check_clock(delays: Mapping[str, Sequence[float]], window_s: float) -> list[Check]:
    """`delays[member]` holds receive time minus the message's stamp, in seconds."""
    name = "clock offset"
    if window_s <= 0:
        return [
            Check(
                name,
                "SKIP",
                "not measured (pass --clock-window 3 to listen to the other members' status)",
            )
        ]
    if not delays:
        return [
            Check(
                name,
                "SKIP",
                f"not measured: no other member's status heard in {window_s:g} s",
                "start the other members first, or lengthen --clock-window",
            )
        ]
    out = []
    for member in sorted(delays):
        d = min(delays[member])
        detail = (
            f"{member}: this clock minus {member}'s is {d * 1e3:+.1f} ms at most "
            f"(latency included; {len(delays[member])} messages)"
        )
        if abs(d) > CLOCK_WARN_S:
            out.append(
                Check(
                    name,
                    "WARN",
                    detail,
                    "control is unaffected, but logs and metrics from different machines "
                    "will not line up: run chrony or systemd-timesyncd against one time "
                    "source on every machine",
                )
            )
        else:
            out.append(Check(name, "OK", detail))
    return out


def check_firmware(
    port: str,
    probe: Callable[[Mapping[str, Any]], Any] | None,
    why_not: str,
    options: Mapping[str, Any],
) -> Check:
    name = "firmware"
    if probe is None:
        return Check(
            name,
            "SKIP",
            f"not read: {why_not}",
            f"`swarm drive --driver serial --port {port} --duration 0` prints the model and "
            "firmware version, or refuses an unsupported one and names it",
        )
    try:
        info = probe(options)
    except Exception as exc:  # whatever the back end raises, the message is the diagnosis
        return Check(name, "FAIL", f"{port}: {exc}", "see docs/deploy.md (OpenCR firmware)")
    if isinstance(info, Mapping):
        version, model = info.get("firmware_version"), info.get("model")
    else:
        version, model = getattr(info, "firmware_version", None), getattr(info, "model", None)
    what = f"model {model}, " if model else ""
    return Check(name, "OK", f"{port}: {what}firmware version {version}")


def format_report(checks: Sequence[Check]) -> str:
    width = max((len(c.name) for c in checks), default=0)
    lines = []
    for c in checks:
        first, *more = c.detail.splitlines() or [""]
        lines.append(f"{c.status:<5} {c.name:<{width}}  {first}")
        lines += [f"{'':<5} {'':<{width}}  {line}" for line in more]
        if c.fix and c.status != "OK":
            lines.append(f"{'':<5} {'':<{width}}  fix: {c.fix}")
    failed = sum(c.status == "FAIL" for c in checks)
    lines.append(f"{failed} check(s) failed" if failed else "all checks passed")
    return "\n".join(lines)


def exit_code(checks: Sequence[Check]) -> int:
    return 1 if any(c.status == "FAIL" for c in checks) else 0


# --- the shell: facts from this machine ---------------------------------------------------


def _installed(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def package_checks(driver: str | None) -> list[Check]:
    try:
        meta = metadata.metadata(DISTRIBUTION)
        reqs = parse_requirements(metadata.requires(DISTRIBUTION) or [])
        requires_python = meta["Requires-Python"]
    except metadata.PackageNotFoundError:
        reqs = [Requirement(n, "", None) for n in FALLBACK_CORE]
        requires_python = None
    out = [check_python(sys.version_info[:3], requires_python)]
    # Only the runtime extras matter on a robot; dev tools and figures are not checked.
    for req in reqs:
        if req.extra not in (None, "serial", "dds"):
            continue
        needed_by = driver if req.extra is not None and req.extra == driver else None
        out.append(check_package(req, _installed(req.name), needed_by))
    return out


def _account(user: str | None) -> Account:
    import grp
    import pwd

    if user is None:
        uid = os.geteuid()
        name = pwd.getpwuid(uid).pw_name if _has_pwuid(uid) else str(uid)
        return Account(name, uid, frozenset({os.getegid(), *os.getgroups()}), current=True)
    entry = pwd.getpwnam(user)
    groups = {g.gr_gid for g in grp.getgrall() if user in g.gr_mem} | {entry.pw_gid}
    return Account(user, entry.pw_uid, frozenset(groups), current=False)


def _has_pwuid(uid: int) -> bool:
    import pwd

    try:
        pwd.getpwuid(uid)
    except KeyError:
        return False
    return True


def _owner_names(st: os.stat_result) -> tuple[str, str]:
    import grp
    import pwd

    try:
        owner = pwd.getpwuid(st.st_uid).pw_name
    except KeyError:
        owner = str(st.st_uid)
    try:
        group = grp.getgrgid(st.st_gid).gr_name
    except KeyError:
        group = str(st.st_gid)
    return owner, group


def port_checks(port: str, who: Account) -> list[Check]:
    try:
        st = os.stat(port)
    except OSError as exc:
        return [check_port_exists(port, None, exc.strerror)]
    out = [check_port_exists(port, st.st_mode, None)]
    kernel = os.access(port, os.R_OK | os.W_OK) if who.current and who.uid != 0 else None
    out.append(
        check_port_access(port, st.st_mode, st.st_uid, st.st_gid, who, kernel, _owner_names(st))
    )
    return out


def tcp_probe(ep: Endpoint, timeout_s: float) -> OSError | None:
    try:
        with socket.create_connection((ep.host, ep.port), timeout=timeout_s):
            return None
    except OSError as exc:
        return exc


def _driver_entry(driver: str) -> Any:
    from importlib.metadata import entry_points

    found = [ep for ep in entry_points(group="swarm.drivers") if ep.name == driver]
    return found[0] if found else None


def driver_check(driver: str) -> Check:
    from importlib.metadata import entry_points

    ep = _driver_entry(driver)
    if ep is None:
        known = sorted(e.name for e in entry_points(group="swarm.drivers"))
        return Check(
            "driver",
            "FAIL",
            f"no back end named {driver!r}; installed: {known}",
            "set the robot's driver to one of those in the swarm file",
        )
    try:
        ep.load()
    except Exception as exc:  # an ImportError of the back end's own dependency, mostly
        return Check(
            "driver",
            "FAIL",
            f"back end {driver!r} ({ep.value}) does not load: {exc}",
            f"in the venv: pip install '{DISTRIBUTION}[{driver}]'",
        )
    return Check("driver", "OK", f"back end {driver!r} ({ep.value}) loads")


def firmware_check(driver: str, port: str, options: Mapping[str, Any]) -> Check:
    ep = _driver_entry(driver)
    probe = None
    why = f"the {driver!r} back end offers no probe()"
    if ep is not None:
        try:
            # The module named by the entry point, never a package by name: see swarm/cli.py.
            found = getattr(importlib.import_module(ep.module), "probe", None)
        except Exception as exc:
            why = f"the {driver!r} back end does not load: {exc}"
        else:
            if callable(found):
                probe = found
            else:
                why = f"{ep.module} has no probe() yet"
    return check_firmware(port, probe, why, options)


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


@dataclass(frozen=True)
class DoctorOptions:
    config: Path | None = None
    robot: str | None = None
    bus: str | None = None
    user: str | None = None
    timeout_s: float = 1.0
    clock_window_s: float = 0.0


def run_checks(opts: DoctorOptions) -> list[Check]:
    from swarm.bus import BusProfile
    from swarm.config import ConfigError, load_config

    checks: list[Check] = []
    cfg = None
    me = None
    later: list[Check] = []
    if opts.config is None:
        later.append(Check("swarm file", "SKIP", "no --config given"))
        if opts.robot is not None:
            later.append(
                Check("robot", "FAIL", f"--robot {opts.robot} needs --config", "add --config F")
            )
    else:
        try:
            cfg = load_config(opts.config)
        except ConfigError as exc:
            later.append(
                Check(
                    "swarm file",
                    "FAIL",
                    f"invalid swarm file:\n{exc}",
                    f"correct the fields named above (docs/config.md); "
                    f"`swarm check-config {opts.config}` checks it again",
                )
            )
        else:
            later.append(
                Check(
                    "swarm file",
                    "OK",
                    f"{opts.config}: swarm {cfg.name!r}, robots {cfg.robot_names}",
                )
            )
    if cfg is not None:
        if opts.robot is None:
            later.append(Check("robot", "SKIP", "no --robot given: robot checks skipped"))
        else:
            try:
                me = cfg.robot(opts.robot)
            except ConfigError as exc:
                later.append(
                    Check(
                        "robot",
                        "FAIL",
                        str(exc),
                        "use one of those names, or add a [[robots]] entry",
                    )
                )
            else:
                later.append(Check("robot", "OK", f"{me.name}: driver {me.driver!r}"))
    checks += package_checks(me.driver if me else None)
    checks += later
    if me is not None:
        drv = driver_check(me.driver)
        checks.append(drv)
        port = serial_port(me.driver, me.driver_options)
        if port is not None:
            try:
                who = _account(opts.user)
            except KeyError:
                found = [
                    Check(
                        "serial permission",
                        "FAIL",
                        f"no account named {opts.user!r} on this machine",
                        "pass the service's user (deploy/systemd: swarm) to --user",
                    )
                ]
            else:
                found = port_checks(port, who)
            checks += found
            if all(c.status == "OK" for c in found) and drv.status == "OK":
                checks.append(firmware_check(me.driver, port, me.driver_options))
            else:
                checks.append(Check("firmware", "SKIP", "not read: the port is not usable"))
    endpoints_ok = False
    if opts.bus is None:
        checks.append(Check("zenoh endpoint", "SKIP", "no --bus given (pass the agent's --bus)"))
    else:
        try:
            profile = BusProfile.parse(opts.bus)
        except ValueError as exc:
            checks.append(Check("zenoh endpoint", "FAIL", str(exc), "fix --bus"))
        else:
            if profile.config_file is not None:
                checks.append(
                    Check(
                        "zenoh endpoint",
                        "SKIP",
                        f"endpoints inside {profile.config_file} are not read by the doctor",
                        "also run the doctor with --bus client:tcp/HOST:PORT for the router",
                    )
                )
                endpoints_ok = True
            elif not profile.connect:
                checks.append(
                    Check("zenoh endpoint", "SKIP", f"{opts.bus} connects nowhere (scouting)")
                )
                endpoints_ok = True
            for text in profile.connect:
                ep = parse_endpoint(text)
                if ep is None or ep.protocol not in ("tcp", "tls", "ws"):
                    checks.append(
                        Check("zenoh endpoint", "SKIP", f"{text}: not testable with a TCP connect")
                    )
                    continue
                checks.append(check_endpoint(text, tcp_probe(ep, opts.timeout_s), opts.timeout_s))
            endpoints_ok = endpoints_ok or all(
                c.status != "FAIL" for c in checks if c.name == "zenoh endpoint"
            )
    if opts.bus is not None and endpoints_ok and opts.clock_window_s > 0:
        swarm = cfg.name if cfg is not None else "default"
        checks += clock_checks(opts.bus, swarm, opts.clock_window_s, opts.robot)
    else:
        checks += check_clock({}, 0)
    return checks


def doctor(
    config: Annotated[Path | None, typer.Option(help="The swarm file to check.")] = None,
    robot: Annotated[str | None, typer.Option(help="This machine's robot in it.")] = None,
    bus: Annotated[
        str | None,
        typer.Option(help="The --bus the agent uses: local:PORT, client:EP, peer:IF, or .json5."),
    ] = None,
    user: Annotated[
        str | None,
        typer.Option(help="Judge the serial port for this account (the service's user)."),
    ] = None,
    timeout: Annotated[float, typer.Option(min=0.05, help="TCP connect timeout, s.")] = 1.0,
    clock_window: Annotated[
        float,
        typer.Option(min=0.0, help="Listen this long to measure clock offsets (0: do not)."),
    ] = 0.0,
) -> None:
    """Check this machine before a run: versions, swarm file, serial port, router, clock."""
    checks = run_checks(DoctorOptions(config, robot, bus, user, timeout, clock_window))
    typer.echo(format_report(checks))
    code = exit_code(checks)
    if code:
        raise typer.Exit(code)


def register(app: typer.Typer) -> None:
    app.command("doctor")(doctor)
