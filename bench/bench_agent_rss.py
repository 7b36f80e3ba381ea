"""Memory of one agent process: resident set while a simulated swarm runs, and at start-up.

Run: `python bench/bench_agent_rss.py [--robots 4] [--duration 20]`; prints the figures and
writes bench/results/agent_rss.md.

Two numbers, both from the kernel's accounting, not from Python:

* running: `swarm sim --robots N` is started and, once its agents have run for half the
  duration, every `swarm agent` child's VmRSS and VmHWM (peak) are read from
  /proc/PID/status. That is what a robot's agent holds while it drives.
* start-up: `swarm agent --check` (the swarm file, the driver and the bus validated, then
  exit) run alone; its peak resident set is the child's ru_maxrss. That is the cost of
  what the command line imports before any control runs.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RESULT = Path(__file__).resolve().parent / "results" / "agent_rss.md"
SWARM = [sys.executable, "-m", "swarm"]


def status_kib(pid: int, field: str) -> int | None:
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1])
    return None


def is_agent(pid: int) -> bool:
    """Whether the process runs `python -m swarm agent`."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return False
    return b"-m" in argv and b"swarm" in argv and b"agent" in argv


def children_of(parent: int) -> set[int]:
    out = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and status_kib(int(entry.name), "PPid") == parent:
            out.add(int(entry.name))
    return out


def running(robots: int, duration: float, out: Path) -> list[tuple[int, int]]:
    """(VmRSS, VmHWM) in KiB of each agent, halfway through a `swarm sim` run."""
    argv = [*SWARM, "sim", "--robots", str(robots), "--duration", str(duration)]
    sim = subprocess.Popen(
        [*argv, "--out", str(out), "--no-live"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        agents: list[int] = []
        while len(agents) < robots:
            if sim.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"swarm sim ended or stalled before its {robots} agents ran")
            agents = [p for p in children_of(sim.pid) if is_agent(p)]
            time.sleep(0.2)
        # Half the run: past start-up and the gathering, while every agent drives.
        time.sleep(duration / 2)
        sample = [(status_kib(p, "VmRSS"), status_kib(p, "VmHWM")) for p in agents]
        sim.wait(timeout=duration + 120)
    finally:
        if sim.poll() is None:
            sim.terminate()
            sim.wait(30)
    return [(rss, hwm) for rss, hwm in sample if rss is not None and hwm is not None]


def startup(workdir: Path) -> int:
    """Peak RSS in KiB of `swarm agent --check` for a default swarm file."""
    cfg = workdir / "swarm.toml"
    cfg.write_text(
        'name = "rss"\n[[robots]]\nname = "tb3_1"\n[[robots]]\nname = "tb3_2"\n'
        '[graph]\nedges = [["tb3_1", "tb3_2"]]\ninformed = ["tb3_1"]\n'
    )
    # A fresh interpreter measures one child: ru_maxrss of RUSAGE_CHILDREN is the largest
    # of the children waited for, and this one has no other.
    code = (
        "import resource, subprocess, sys\n"
        "subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL)\n"
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n"
    )
    argv = [*SWARM, "agent", "--config", str(cfg), "--robot", "tb3_1", "--check"]
    done = subprocess.run(
        [sys.executable, "-c", code, *argv], check=True, capture_output=True, text=True
    )
    return int(done.stdout.split()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=4)
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeat", type=int, default=5, help="start-up measurements")
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        starts = [startup(Path(tmp)) for _ in range(args.repeat)]
        agents = running(args.robots, args.duration, Path(tmp) / "run")
    rss = [r / 1024 for r, _ in agents]
    hwm = [h / 1024 for _, h in agents]
    lines = [
        "# Agent memory",
        "",
        f"Measured by `python bench/bench_agent_rss.py` on {platform.machine()}, "
        f"Python {platform.python_version()}, {os.cpu_count()} cores.",
        "",
        f"- start-up (`swarm agent --check`, peak RSS, median of {len(starts)}): "
        f"{statistics.median(starts) / 1024:.1f} MiB",
        f"- running (`swarm sim --robots {args.robots}`, each agent at half the "
        f"{args.duration:g} s run): VmRSS {min(rss):.1f}-{max(rss):.1f} MiB, "
        f"VmHWM {min(hwm):.1f}-{max(hwm):.1f} MiB",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_write:
        RESULT.write_text(text)


if __name__ == "__main__":
    main()
