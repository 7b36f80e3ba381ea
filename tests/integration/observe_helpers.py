"""Helpers for the observe tests: finding a sim's processes, a bus listener in a thread."""

from __future__ import annotations

import asyncio
import subprocess
import threading
from collections.abc import Callable
from pathlib import Path

from swarm.bus import BusProfile, open_bus


def find_processes(*needles: str) -> list[int]:
    """PIDs whose command line contains every needle (this test's run folder is unique)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in argv]
        line = " ".join(words)
        if all(n in words or n in line for n in needles):
            pids.append(int(entry.name))
    return pids


def sim_bus_port(run_folder: Path) -> int | None:
    """The port of a running `swarm sim`'s router, from its recorder's command line."""
    for pid in find_processes(str(run_folder / "run.mcap"), "record"):
        argv = (Path("/proc") / str(pid) / "cmdline").read_bytes().decode().split("\0")
        if "--bus" in argv:
            spec = argv[argv.index("--bus") + 1]
            return int(spec.removeprefix("local:"))
    return None


def first_line(proc: subprocess.Popen[str], prefix: str) -> str:
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith(prefix):
            return line.strip()
    raise AssertionError(f"process exited before printing {prefix!r}")


class BusListener:
    """Subscribes to one key expression on a Zenoh bus from a thread of its own."""

    def __init__(self, port: int, keyexpr: str, handler: Callable[[str, bytes], None]) -> None:
        self._stop: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(
            target=lambda: asyncio.run(self._main(port, keyexpr, handler)), daemon=True
        )
        self._thread.start()
        assert self._ready.wait(30), "bus listener did not start"

    async def _main(self, port: int, keyexpr: str, handler: Callable[[str, bytes], None]) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        bus = await open_bus(BusProfile.local(port))
        bus.subscribe(keyexpr, handler)
        self._ready.set()
        try:
            await self._stop.wait()
        finally:
            await bus.close()

    def close(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(15)


def process_running(pid: int) -> bool:
    """Whether a process exists and is not a zombie (dead, not yet reaped)."""
    try:
        stat = (Path("/proc") / str(pid) / "stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"
