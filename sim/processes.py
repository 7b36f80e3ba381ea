"""The run's child processes: each started in its own group, logged to its own file, told
to stop (SIGTERM) and, if it does not within the timeout, killed.

Children get PR_SET_PDEATHSIG, so even a killed orchestrator leaves no process behind.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from sim.errors import SimError

# The niceness of every process a sim starts: each is on the control path (the router
# carries every message, the leader every reference), so none may wait behind other work.
CONTROL_NICE = -10


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _die_with_parent() -> None:
    # Linux prctl(PR_SET_PDEATHSIG, SIGTERM): the child is told to stop if we vanish.
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    os.setpgrp()  # our own group, so a terminal's Ctrl-C reaches only the orchestrator


def swarm_cmd(*args: str) -> list[str]:
    """`swarm ARGS...` with this interpreter, so children run the same installation."""
    return [sys.executable, "-m", "swarm", *args]


class Child:
    """One child process; its output goes to `<log_dir>/<name>.log`."""

    def __init__(
        self, name: str, argv: list[str], log_dir: Path, nice: int = 0, pipe: bool = False
    ) -> None:
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        self._log = self.log_path.open("w")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}

        def setup() -> None:
            _die_with_parent()
            if nice:
                # Control loops first, as a robot's service unit would run them (Nice=-10);
                # only root may raise priority, and without it the run goes on as it is.
                with contextlib.suppress(OSError):
                    os.nice(nice)

        self.proc = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE if pipe else self._log,
            stderr=self._log if pipe else subprocess.STDOUT,
            preexec_fn=setup,
            env=env,
        )

    async def first_line(self, timeout: float) -> str:
        """The child's first line of output (it announces something), the rest to its log."""
        assert self.proc.stdout is not None
        try:
            raw = await asyncio.wait_for(asyncio.to_thread(self.proc.stdout.readline), timeout)
        except TimeoutError:
            raise SimError(f"{self.name} printed nothing in {timeout:.0f} s") from None
        line = raw.decode().strip()
        if not line:
            raise SimError(f"{self.name} exited before announcing itself:\n{self.tail()}")
        out, log = self.proc.stdout, self._log

        def pump() -> None:
            for chunk in iter(out.readline, b""):
                with contextlib.suppress(ValueError):
                    log.write(chunk.decode(errors="replace"))

        threading.Thread(target=pump, daemon=True).start()
        return line

    def alive(self) -> bool:
        return self.proc.poll() is None

    def tail(self, lines: int = 8) -> str:
        self._log.flush()
        text = self.log_path.read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])

    def terminate(self) -> None:
        if self.alive():
            self.proc.send_signal(signal.SIGTERM)

    async def wait(self, timeout: float) -> int | None:
        deadline = time.monotonic() + timeout
        while self.alive() and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        if self.alive():
            self.proc.kill()
            self.proc.wait()
        self._log.close()
        return self.proc.returncode


def port_open(port: int) -> bool:
    """Something accepts TCP connections on 127.0.0.1:port."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def process_usage(pid: int) -> dict[str, float] | None:
    """A process's CPU seconds (user + system) and peak RSS (VmHWM, MiB), from /proc.

    None once the process is gone (or where /proc does not exist).
    """
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    # The command name (field 2) is in parentheses and may hold spaces: split after it.
    fields = stat[stat.rindex(")") + 2 :].split()
    ticks = os.sysconf("SC_CLK_TCK")
    cpu_s = (int(fields[11]) + int(fields[12])) / ticks  # utime, stime: fields 14 and 15
    rss_kb = 0
    for line in status.splitlines():
        if line.startswith("VmHWM:"):
            rss_kb = int(line.split()[1])
    return {"cpu_s": round(cpu_s, 2), "rss_mb": round(rss_kb / 1024.0, 1)}
