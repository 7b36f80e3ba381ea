"""The doctor's decisions: facts about a machine in, `Check` records out; no I/O here.

Each function takes what it judges (a version string and a specifier, the error of a TCP
connect, delays measured on status messages, whether a back end loaded) and returns what
was found and, for anything not OK, how to fix it. `doctor.machine` gathers the facts.
"""

from __future__ import annotations

import socket
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from packaging.requirements import InvalidRequirement
from packaging.requirements import Requirement as PackagingRequirement
from packaging.specifiers import InvalidSpecifier, SpecifierSet
from packaging.utils import canonicalize_name
from packaging.version import InvalidVersion

from swarm.checks import Check

DISTRIBUTION = "swarm-formation"
CLOCK_WARN_S = 0.05


@dataclass(frozen=True)
class Requirement:
    """One dependency of the distribution: `extra` is None for a core dependency."""

    name: str
    specifier: str
    extra: str | None


@dataclass(frozen=True)
class Endpoint:
    protocol: str
    host: str
    port: int


def parse_requirements(lines: Iterable[str], extras: Iterable[str] = ()) -> list[Requirement]:
    """Requirement strings from package metadata (`name<2,>=1.10; extra == "serial"`).

    `extras` are the distribution's own (its `Provides-Extra`): a requirement belongs to the
    first whose marker it meets. One whose marker holds without any extra is a core
    requirement on this machine; one that holds for none (another platform's) is left out,
    as is the distribution itself (`all` names the other extras).
    """
    candidates = list(extras)
    out = []
    for line in lines:
        try:
            req = PackagingRequirement(line)
        except InvalidRequirement:
            continue  # metadata pip installed from; nothing to check against
        if canonicalize_name(req.name) == canonicalize_name(DISTRIBUTION):
            continue
        extra = None
        if req.marker is not None and not req.marker.evaluate({"extra": ""}):
            extra = next((e for e in candidates if req.marker.evaluate({"extra": e})), None)
            if extra is None:
                continue
        out.append(Requirement(req.name, str(req.specifier), extra))
    return out


def satisfies(version: str, specifier: str) -> bool:
    """Whether a version meets a specifier; a version or specifier that does not parse does not."""
    try:
        return SpecifierSet(specifier).contains(version, prereleases=True)
    except (InvalidSpecifier, InvalidVersion):
        return False


def check_python(version: tuple[int, int, int], requires: str | None) -> Check:
    found = ".".join(str(v) for v in version)
    if not requires:
        return Check("python", "OK", found)
    if satisfies(found, requires):
        return Check("python", "OK", f"{found} (requires {requires})")
    return Check(
        "python",
        "FAIL",
        f"{found}, but the project requires {requires}",
        "install a newer Python (Raspberry Pi OS bookworm and Ubuntu 24.04 ship 3.11+) and "
        "recreate the venv with it",
    )


def checked_extras(drivers: Iterable[str]) -> frozenset[str | None]:
    """Which requirements matter on a robot: the core, and the extras named like a back end.

    Dev tools and figures are not checked; an extra named like a driver (`serial`, `dds`)
    holds that back end's dependencies.
    """
    return frozenset({None, *drivers})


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
    if req.specifier and not satisfies(installed, req.specifier):
        return Check(
            req.name,
            "FAIL",
            f"{installed} installed{spec}",
            f"in the venv: pip install '{req.name}{req.specifier}'",
        )
    return Check(req.name, "OK", f"{installed}{spec}")


def check_swarm_file(path: Path | None, summary: str | None, error: str | None) -> Check:
    """`summary` of the loaded file, or the loader's `error` (which names the fields)."""
    if path is None:
        return Check("swarm file", "SKIP", "no --config given")
    if error is not None:
        return Check(
            "swarm file",
            "FAIL",
            f"invalid swarm file:\n{error}",
            f"correct the fields named above (docs/config.md); "
            f"`swarm check-config {path}` checks it again",
        )
    return Check("swarm file", "OK", f"{path}: {summary}")


def check_robot(robot: str | None, driver: str | None, error: str | None) -> Check:
    """The robot named by --robot: its `driver` when the file has it, else the `error`."""
    if robot is None:
        return Check("robot", "SKIP", "no --robot given: robot checks skipped")
    if error is not None:
        return Check("robot", "FAIL", error, "use one of those names, or add a [[robots]] entry")
    return Check("robot", "OK", f"{robot}: driver {driver!r}")


def check_driver(driver: str, value: str | None, known: Sequence[str], error: str | None) -> Check:
    """The back end `driver`: `value` is its entry point (None: none), `error` its load error."""
    if value is None:
        return Check(
            "driver",
            "FAIL",
            f"no back end named {driver!r}; installed: {sorted(known)}",
            "set the robot's driver to one of those in the swarm file",
        )
    if error is not None:
        return Check(
            "driver",
            "FAIL",
            f"back end {driver!r} ({value}) does not load: {error}",
            f"in the venv: pip install '{DISTRIBUTION}[{driver}]'",
        )
    return Check("driver", "OK", f"back end {driver!r} ({value}) loads")


def check_provider_failed(driver: str, value: str, error: str) -> Check:
    """A back end's own checks that could not run: named, so the broken one can be found."""
    return Check(
        f"{driver} checks",
        "FAIL",
        f"the checks of back end {driver!r} ({value}) failed to run: {error}",
        "reinstall the package that provides the back end; report it if it persists",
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


# ---- a TLS bus given as a Zenoh config file ----

TLS_FILES = {
    "root_ca_certificate": "CA certificate",
    "connect_certificate": "client certificate",
    "connect_private_key": "client key",
}
CERT_WARN_DAYS = 30
REGENERATE = (
    "make the certificates again with deploy/zenoh/secure_init.py (or gen_certs.sh) and copy "
    "this member's ca.pem, NAME.pem and NAME.key to the paths the config names"
)


@dataclass(frozen=True)
class CertFacts:
    """What was read from the client certificate; None where it could not be judged."""

    common_name: str | None
    not_before: datetime
    not_after: datetime
    signed_by_ca: bool | None
    matches_key: bool | None


def check_tls_section(file: Path, tls: Mapping[str, object] | None, error: str | None) -> Check:
    """Whether the config file sets up a mutual-TLS client at all."""
    name = "tls config"
    if error is not None:
        return Check(name, "FAIL", f"{file}: {error}", "fix the file (it must be JSON5)")
    missing = [k for k in TLS_FILES if not (tls or {}).get(k)]
    if missing:
        return Check(
            name,
            "FAIL",
            f"{file} sets no transport/link/tls/{', '.join(missing)}",
            "use the client config deploy/zenoh/secure_init.py wrote for this member",
        )
    if not (tls or {}).get("enable_mtls"):
        return Check(
            name,
            "FAIL",
            f"{file}: enable_mtls is off, so the client presents no certificate",
            "set transport/link/tls/enable_mtls to true",
        )
    return Check(name, "OK", f"{file}: mutual TLS with {len(TLS_FILES)} files named")


def check_tls_file(role: str, path: str, error: str | None) -> Check:
    """One file the config names: `error` from reading it, None when it was read."""
    if error is None:
        return Check(role, "OK", f"{path} is readable")
    return Check(role, "FAIL", f"{path}: {error}", REGENERATE)


def check_certificate(facts: CertFacts, now: datetime, robot: str | None) -> list[Check]:
    """The client certificate: its key, its issuer, its dates and its name."""
    out = []
    if facts.matches_key is False:
        out.append(
            Check(
                "cert and key",
                "FAIL",
                "the client key is not the certificate's key: the router will refuse it",
                REGENERATE,
            )
        )
    elif facts.matches_key:
        out.append(Check("cert and key", "OK", "the client key belongs to the certificate"))
    if facts.signed_by_ca is False:
        out.append(
            Check(
                "cert issuer",
                "FAIL",
                "the client certificate is not signed by the configured CA: the router refuses it",
                REGENERATE,
            )
        )
    elif facts.signed_by_ca:
        out.append(Check("cert issuer", "OK", "the client certificate is signed by the CA"))
    until = facts.not_after.strftime("%Y-%m-%d %H:%M UTC")
    if now < facts.not_before:
        out.append(
            Check(
                "cert validity",
                "FAIL",
                f"not valid before {facts.not_before:%Y-%m-%d %H:%M} UTC",
                "check this machine's clock (timedatectl), or make the certificate again",
            )
        )
    elif now > facts.not_after:
        out.append(Check("cert validity", "FAIL", f"expired on {until}", REGENERATE))
    elif (facts.not_after - now).days < CERT_WARN_DAYS:
        days = (facts.not_after - now).days
        out.append(Check("cert validity", "WARN", f"expires in {days} days ({until})", REGENERATE))
    else:
        out.append(Check("cert validity", "OK", f"valid until {until}"))
    if robot is not None:
        if facts.common_name == robot:
            out.append(Check("cert name", "OK", f"common name {robot!r}: its access rules apply"))
        else:
            out.append(
                Check(
                    "cert name",
                    "FAIL",
                    f"common name {facts.common_name!r}, not {robot!r}: the router gives "
                    "this machine that member's access rules, not the robot's",
                    "use this robot's own certificate and client config",
                )
            )
    return out


def check_tls_handshake(endpoint: str, error: str | None, refused: str | None) -> Check:
    """A TLS handshake with the router: `error` when it failed (the router's certificate
    included), `refused` when the router rejected our certificate after it."""
    name = "tls handshake"
    if error is not None:
        return Check(
            name,
            "FAIL",
            f"{endpoint}: {error}",
            "if the router's certificate does not verify, this is not the swarm's router (or "
            "its certificate does not name the address dialled): check the address, and that "
            "ca.pem is the swarm's",
        )
    if refused is not None:
        return Check(name, "FAIL", f"{endpoint}: the router refused our certificate ({refused})")
    return Check(name, "OK", f"{endpoint}: the router's certificate verifies against the CA")
