"""Fixtures for multi-host tests in network namespaces (root and iproute2 needed).

Every test here skips, with the reason, when the host cannot give us namespaces: not
root, no `ip`, or `ip netns add` / veth / bridge creation refused (a container without
CAP_SYS_ADMIN). Set SWARM_NETNS_REQUIRED=1 (CI) to turn those skips into failures, so a
runner that silently lost the capability cannot pass by skipping.

These fixtures apply to tests/netns only; the unit and integration suites never see them.
"""

from __future__ import annotations

import itertools
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from netns_topology import NAME_PREFIX, NetnsUnavailable, Testbed, plan, probe, sweep_stale, testbed

ROBOTS = ("tb3_1", "tb3_2", "tb3_3")  # the names in default_config(3), as the tests use
_counter = itertools.count()


def _unavailable(reason: str) -> None:
    if os.environ.get("SWARM_NETNS_REQUIRED") == "1":
        pytest.fail(f"SWARM_NETNS_REQUIRED=1 but {reason}", pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def netns_ready() -> None:
    """Skip unless this host lets us create namespaces, veths and bridges."""
    if os.geteuid() != 0:
        _unavailable("network-namespace tests need root (CI runs them as root)")
    if shutil.which("ip") is None:
        _unavailable("network-namespace tests need iproute2 (`ip` not found)")
    refused = None
    try:
        probe(f"{NAME_PREFIX}{os.getpid()}")
    except (NetnsUnavailable, OSError) as exc:
        refused = exc
    if refused is not None:
        _unavailable(f"cannot create network namespaces here: {refused}")
    sweep_stale()


@pytest.fixture
def bed(netns_ready: None, tmp_path: Path) -> Iterator[Testbed]:
    """A hub namespace and one namespace per robot, deleted (with their processes) after."""
    tag = f"{NAME_PREFIX}{os.getpid()}-{next(_counter)}"
    with testbed(plan(tag, ROBOTS), tmp_path) as b:
        yield b
