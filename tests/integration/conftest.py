"""Fixtures for tests that run real processes on loopback."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator

import pytest


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def wait_until(cond: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.02)


def port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture
def router_port() -> Iterator[int]:
    """A Zenoh router on 127.0.0.1 (scouting off), as `swarm sim` starts one."""
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm", "router", "--listen", f"tcp/127.0.0.1:{port}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        # A router that fails exits, and that ends the wait at once; the deadline only
        # guards against a hang, so it allows for a heavily loaded machine, where importing
        # zenoh and the kernel can take tens of seconds.
        wait_until(lambda: port_open(port) or proc.poll() is not None, 120, "the router to listen")
        assert proc.poll() is None, f"the router exited with {proc.returncode} before listening"
        yield port
    finally:
        proc.terminate()
        proc.wait(10)
