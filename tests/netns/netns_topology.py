"""Network namespaces for multi-host tests: a hub with a bridge, and one namespace per robot.

Theory of operation
-------------------
`plan(tag, robots)` is pure: it names every namespace, interface and address of the test
network and returns the `ip` commands that build it, as a frozen `Topology`. `Testbed`
is the thin I/O shell that runs those commands, starts processes inside the namespaces
(`ip netns exec NS ...`), cuts and restores links, and always tears everything down.

    hub netns ("<tag>-hub")                    robot netns ("<tag>-<robot>")
    +-------------------------------+          +-------------------------+
    | br0 10.77.0.1/24              |          |                         |
    |  |-- port1 <==== veth ====>   |----------| eth0 10.77.0.11/24       |
    |  |-- port2 <==== veth ====>   |----------| eth0 10.77.0.12/24 (...) |
    |  '-- port3 <==== veth ====>   |----------| eth0 10.77.0.13/24       |
    +-------------------------------+          +-------------------------+

Every interface is created inside a namespace of ours (`ip -n NS link add ... peer ...
netns OTHER`), so nothing ever appears in the host's own namespace, and no namespace has
a default route or forwarding: 10.77.0.0/24 exists only on this bridge. Deleting the
namespaces removes every veth and the bridge with them.

Namespace names start with `swnt<pid>-`, so concurrent runs never collide and a later
run can recognise (and delete) what a killed run left behind.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path

SUBNET_PREFIX = "10.77.0."
PREFIX_LEN = 24
HUB_ADDRESS = SUBNET_PREFIX + "1"
FIRST_ROBOT_HOST = 11
BRIDGE = "br0"
ROBOT_IFACE = "eth0"
NAME_PREFIX = "swnt"
_OURS = re.compile(rf"^{NAME_PREFIX}(\d+)-")


@dataclass(frozen=True)
class Host:
    """One simulated machine: a namespace with one interface on the test subnet."""

    name: str  # logical: "hub" or a robot's name
    netns: str
    iface: str  # the interface inside `netns` that carries the subnet
    address: str
    hub_port: str | None  # the robot's bridge port in the hub namespace


@dataclass(frozen=True)
class Topology:
    hub: Host
    robots: tuple[Host, ...]
    setup: tuple[tuple[str, ...], ...]

    @property
    def hosts(self) -> tuple[Host, ...]:
        return (self.hub, *self.robots)

    def robot(self, name: str) -> Host:
        for h in self.robots:
            if h.name == name:
                return h
        raise KeyError(name)


def plan(tag: str, robots: Sequence[str]) -> Topology:
    """The namespaces, addresses and `ip` commands of a hub and `robots` (pure)."""
    if len(robots) > 200:
        raise ValueError("at most 200 robots fit in the /24 test subnet")
    hub = Host("hub", f"{tag}-hub", BRIDGE, HUB_ADDRESS, None)
    cmds: list[tuple[str, ...]] = [
        ("ip", "netns", "add", hub.netns),
        ("ip", "-n", hub.netns, "link", "set", "lo", "up"),
        # STP off: a port forwards as soon as its link is up, so a restored link carries
        # traffic at once; snooping off: scouting multicast is flooded to every port.
        ("ip", "-n", hub.netns, "link", "add", BRIDGE, "type", "bridge",
         "stp_state", "0", "mcast_snooping", "0"),
        ("ip", "-n", hub.netns, "addr", "add", f"{HUB_ADDRESS}/{PREFIX_LEN}", "dev", BRIDGE),
        ("ip", "-n", hub.netns, "link", "set", BRIDGE, "up"),
    ]  # fmt: skip
    hosts = []
    for i, name in enumerate(robots, start=1):
        address = f"{SUBNET_PREFIX}{FIRST_ROBOT_HOST + i - 1}"
        h = Host(name, f"{tag}-r{i}", ROBOT_IFACE, address, f"port{i}")
        assert h.hub_port is not None
        hosts.append(h)
        cmds += [
            ("ip", "netns", "add", h.netns),
            ("ip", "-n", h.netns, "link", "set", "lo", "up"),
            ("ip", "-n", hub.netns, "link", "add", h.hub_port, "type", "veth",
             "peer", "name", ROBOT_IFACE, "netns", h.netns),
            ("ip", "-n", hub.netns, "link", "set", h.hub_port, "master", BRIDGE),
            ("ip", "-n", hub.netns, "link", "set", h.hub_port, "up"),
            ("ip", "-n", h.netns, "addr", "add", f"{h.address}/{PREFIX_LEN}", "dev", ROBOT_IFACE),
            ("ip", "-n", h.netns, "link", "set", ROBOT_IFACE, "up"),
        ]  # fmt: skip
    return Topology(hub, tuple(hosts), tuple(cmds))


def stale_namespaces(existing: Sequence[str], alive_pids: set[int]) -> list[str]:
    """Our namespaces whose creating test process is gone (pure)."""
    out = []
    for name in existing:
        m = _OURS.match(name)
        if m and int(m.group(1)) not in alive_pids:
            out.append(name)
    return out


# ---- the I/O shell ----


class NetnsUnavailable(RuntimeError):
    """The host cannot give us namespaces (not root, no iproute2, no CAP_SYS_ADMIN...)."""


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if check and proc.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {proc.stderr.strip()}")
    return proc


def list_namespaces() -> list[str]:
    out = ip("netns", "list", check=False).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def namespace_pids(netns: str) -> list[int]:
    out = ip("netns", "pids", netns, check=False).stdout
    return [int(p) for p in out.split() if p.isdigit()]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def delete_namespace(netns: str) -> None:
    """Kill what still runs inside (only processes in our namespace), then delete it."""
    for pid in namespace_pids(netns):
        with suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    ip("netns", "del", netns, check=False)


def sweep_stale() -> None:
    """Delete namespaces a killed earlier run of this suite left behind."""
    existing = list_namespaces()
    pids = {int(m.group(1)) for n in existing if (m := _OURS.match(n))}
    for name in stale_namespaces(existing, {p for p in pids if _pid_alive(p)}):
        delete_namespace(name)


def probe(tag: str) -> None:
    """Build and delete a one-veth network, or raise NetnsUnavailable saying why."""
    a, b = f"{tag}-probe-a", f"{tag}-probe-b"
    try:
        for cmd in (
            ("netns", "add", a),
            ("netns", "add", b),
            ("-n", a, "link", "add", "br0", "type", "bridge"),
            ("-n", a, "link", "add", "v0", "type", "veth", "peer", "name", "v1", "netns", b),
        ):
            proc = ip(*cmd, check=False)
            if proc.returncode != 0:
                raise NetnsUnavailable(f"`ip {' '.join(cmd)}` failed: {proc.stderr.strip()}")
    finally:
        for ns in (a, b):
            ip("netns", "del", ns, check=False)


class Testbed:
    """A built topology and the processes started inside it; `close()` undoes everything."""

    __test__ = False  # not a pytest test class, whatever its name

    def __init__(self, topology: Topology, logs: Path) -> None:
        self.topology = topology
        self.logs = logs
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._created: list[str] = []

    def build(self) -> None:
        for cmd in self.topology.setup:
            if cmd[:3] == ("ip", "netns", "add"):
                self._created.append(cmd[3])
            ip(*cmd[1:])

    def spawn(
        self, label: str, host: Host, argv: Sequence[str], *, stdout_pipe: bool = False
    ) -> subprocess.Popen[bytes]:
        """Run argv inside host's namespace; stdout to a pipe, or to `<label>.log`."""
        log = (self.logs / f"{label}.log").open("wb")
        proc = subprocess.Popen(
            ["ip", "netns", "exec", host.netns, *argv],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE if stdout_pipe else log,
            stderr=log,
        )
        log.close()  # the child holds its own descriptor
        self.procs[label] = proc
        return proc

    def set_link(self, host: Host, up: bool) -> None:
        """Bring the robot's own end of its veth down or up (inside its namespace)."""
        ip("-n", host.netns, "link", "set", host.iface, "up" if up else "down")

    def dead(self, allowed: Sequence[str] = ()) -> list[str]:
        return [k for k, p in self.procs.items() if p.poll() is not None and k not in allowed]

    def stop(self, label: str, timeout: float = 5.0) -> None:
        p = self.procs[label]
        if p.poll() is None:
            p.terminate()  # `ip netns exec` execs the command: the signal reaches it
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout)

    def close(self) -> None:
        # Agents first (they stop their robots), then the rest; never raise from here.
        for label in sorted(self.procs, key=lambda k: k in ("router", "observer")):
            with suppress(Exception):
                self.stop(label)
        for netns in reversed(self._created):
            delete_namespace(netns)
        self._created.clear()


@contextmanager
def testbed(topology: Topology, logs: Path) -> Iterator[Testbed]:
    bed = Testbed(topology, logs)
    try:
        bed.build()
        yield bed
    finally:
        bed.close()
