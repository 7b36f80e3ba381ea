"""Each back end's own checks of a machine before a run (entry-point group `swarm.doctor`).

The functions that decide a status are pure: they take facts (an `os.stat` mode and owner,
the answer of `os.access`, an environment variable, the options) and return `Check`
records, so tests drive them with made-up facts. The providers at the bottom gather the
facts on this machine and are what the entry points name:

- `serial_checks`: the port (`driver_options.port`, default /dev/ttyACM0) exists and is a
  character device, the account may read and write it, and the OpenCR answers with a model
  and firmware version this driver supports. For root the kernel would allow any mode, so
  root (or another account named by `user`) is judged on the permission bits and
  ownership, which is what the non-root service account will meet;
- `dds_checks`: the options, and CYCLONEDDS_URI, which decides the interface DDS uses;
- `zenoh_ros2_checks`: the options, and the key the commands will be put on.

None of them drives a robot or joins a network. A provider imports its back end only
inside the function, so a back end whose own dependency is missing still gets its port
checked.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm.checks import Check, CheckContext
from tb3_driver.base import user_options
from tb3_driver.opencr import DEFAULT_PORT


@dataclass(frozen=True)
class Account:
    """Whose access to a device is judged."""

    name: str
    uid: int
    gids: frozenset[int]
    current: bool  # this process's own user: the kernel's answer (os.access) is the truth


# --- pure decisions ------------------------------------------------------------------------


def serial_port(options: Mapping[str, Any]) -> str:
    return str(user_options(options).get("port", DEFAULT_PORT))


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


def check_firmware(
    port: str,
    probe: Callable[[Mapping[str, Any]], Any] | None,
    why_not: str,
    options: Mapping[str, Any],
) -> Check:
    """`probe` reads the device (an object or mapping with `firmware_version`, `model`)."""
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


def check_cyclonedds_uri(value: str | None, file_exists: bool | None) -> Check:
    """`file_exists` says whether a `file://` value names a file, None for inline XML."""
    name = "CYCLONEDDS_URI"
    see = "docs/robots.md, 'The network: CYCLONEDDS_URI'"
    if not value:
        return Check(
            name,
            "WARN",
            "not set: Cyclone DDS picks one interface by itself and discovers by multicast",
            f"name the interface that reaches the robot, here and on the robot ({see})",
        )
    if file_exists is False:
        return Check(name, "FAIL", f"{value} names a file that does not exist", f"write it ({see})")
    if file_exists:
        return Check(name, "OK", f"set: {value}")
    if "NetworkInterface" not in value:
        return Check(
            name,
            "WARN",
            "set, but names no NetworkInterface: Cyclone DDS picks one by itself",
            f'add <Interfaces><NetworkInterface name="IFACE"/></Interfaces> ({see})',
        )
    return Check(name, "OK", "set (inline XML with a NetworkInterface)")


def check_options(name: str, parse: Callable[[], str]) -> Check:
    """`parse` validates the options and returns what they mean, or raises with why not."""
    try:
        meaning = parse()
    except Exception as exc:  # the back end's own message names the field and the reason
        return Check(name, "FAIL", str(exc), "correct driver_options in the swarm file")
    return Check(name, "OK", meaning)


# --- the providers: facts from this machine ----------------------------------------------


def account(user: str | None) -> Account:
    """This process's own account, or the named one; KeyError when there is none."""
    import grp
    import pwd

    if user is None:
        uid = os.geteuid()
        try:
            name = pwd.getpwuid(uid).pw_name
        except KeyError:
            name = str(uid)
        return Account(name, uid, frozenset({os.getegid(), *os.getgroups()}), current=True)
    entry = pwd.getpwnam(user)
    groups = {g.gr_gid for g in grp.getgrall() if user in g.gr_mem} | {entry.pw_gid}
    return Account(user, entry.pw_uid, frozenset(groups), current=False)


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


def firmware_check(port: str, options: Mapping[str, Any]) -> Check:
    try:
        from tb3_driver.serial import probe
    except Exception as exc:  # the SDK not installed, mostly
        return check_firmware(port, None, f"the serial back end does not load: {exc}", options)
    return check_firmware(port, probe, "", options)


def serial_checks(ctx: CheckContext) -> list[Check]:
    port = serial_port(ctx.options)
    try:
        who = account(ctx.user)
    except KeyError:
        found = [
            Check(
                "serial permission",
                "FAIL",
                f"no account named {ctx.user!r} on this machine",
                "pass the service's user (deploy/systemd: swarm) to --user",
            )
        ]
    else:
        found = port_checks(port, who)
    if all(c.status == "OK" for c in found):
        return [*found, firmware_check(port, ctx.options)]
    return [*found, Check("firmware", "SKIP", "not read: the port is not usable")]


def dds_checks(ctx: CheckContext) -> list[Check]:
    def parse() -> str:
        from tb3_driver.dds import parse_options

        opts = parse_options(ctx.options)
        kind = "TwistStamped" if opts.stamped else "Twist"
        return f"commands on {opts.cmd_topic} ({kind}) in DDS domain {opts.domain}"

    uri = os.environ.get("CYCLONEDDS_URI")
    exists = None
    if uri and uri.startswith("file://"):
        exists = Path(uri.removeprefix("file://")).is_file()
    return [check_options("dds options", parse), check_cyclonedds_uri(uri, exists)]


def zenoh_ros2_checks(ctx: CheckContext) -> list[Check]:
    def parse() -> str:
        from tb3_driver.zenoh_ros2 import parse_options

        opts = parse_options(ctx.options)
        return f"{opts.flavour}: commands ({opts.type_name}) on key {opts.cmd_key}"

    return [check_options("zenoh-ros2 options", parse)]
