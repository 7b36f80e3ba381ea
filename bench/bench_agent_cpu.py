"""What one agent costs: CPU per agent against swarm size and graph degree, in both engines.

Run: `python bench/bench_agent_cpu.py [--sim-s 30]`. Writes the "What one agent costs"
section of bench/results/scale.md (between its markers; `bench_scale.py` keeps it) and
bench/results/agent_cpu.png. Run folders go under runs/bench-agent-cpu/.

Every case is a ring sized so neighbours on it stand at least 0.4 m apart (radius 0.5 m or
more), the report's rates (control 50 Hz, mocap 120 Hz), a ring-lattice graph (each agent
linked to its k nearest on each side: degree 2k), random starts with slot assignment:

* size: 4, 8, 16 and 32 robots at degree 2;
* degree: 16 robots at degree 2, 4, 8 and 14.

Process engine (`swarm sim`, one process per agent): once the world has run `WARM_S`, every
`swarm agent` child's user + system time is read from /proc/PID/stat twice, `WINDOW_S`
apart; the difference is that agent's CPU over the window, start-up excluded, and VmRSS its
resident set then. The sim's own loop figures (deadline misses) say whether the agents kept
their rate on this machine. In-process engine (`--engine inproc`): one process runs the
world, the leader and every agent on a simulated clock, so its CPU per simulated second,
divided by the robots, is the cost per robot with the world and the leader included.

The figures are of the machine the script ran on; its load is printed with them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from sim.report import MAX_LATE_TICKS  # more late ticks than this: a saturated machine

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULT = HERE / "results" / "scale.md"
FIGURE = HERE / "results" / "agent_cpu.png"
RUNS = ROOT / "runs" / "bench-agent-cpu"
BEGIN, END = "<!-- agent-cost: begin -->", "<!-- agent-cost: end -->"
WARM_S = 12.0  # after the world's first pose: start-up and most of the gathering are over
WINDOW_S = 12.0
DATA = RUNS / "results.json"
TICKS = os.sysconf("SC_CLK_TCK")
SWARM = [sys.executable, "-m", "swarm"]


@dataclass(frozen=True)
class Case:
    robots: int
    k: int  # ring-lattice neighbours on each side: degree 2k

    @property
    def name(self) -> str:
        return f"ring{self.robots}-d{2 * self.k}"

    @property
    def radius_m(self) -> float:
        return max(0.5, 0.4 * self.robots / (2 * math.pi))


SIZES = tuple(Case(n, 1) for n in (4, 8, 16, 32))
DEGREES = tuple(Case(16, k) for k in (1, 2, 4, 7))


def formation(case: Case, sim_s: float) -> dict[str, Any]:
    return {
        "name": case.name,
        "description": f"ring of {case.robots}, degree {2 * case.k}",
        "template": {"shape": "circle", "radius": round(case.radius_m, 3)},
        "segment": [{"type": "hold", "duration_s": sim_s}],
        "graph": {"kind": "ring_lattice", "k": case.k, "informed": [1]},
    }


def cpu_ticks(pid: int) -> int | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return int(fields[11]) + int(fields[12])  # utime, stime (fields 14 and 15)


def rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def agents_of(pid: int) -> dict[str, int]:
    """`swarm agent` processes below pid, by robot name."""
    out: dict[str, int] = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
            ppid = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        words = [a.decode(errors="replace") for a in argv]
        if "agent" in words and "--robot" in words and _descends(ppid, pid):
            out[words[words.index("--robot") + 1]] = int(proc.name)
    return out


def _descends(ppid: int, ancestor: int) -> bool:
    for _ in range(8):
        if ppid == ancestor:
            return True
        if ppid <= 1:
            return False
        try:
            ppid = int(Path(f"/proc/{ppid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            return False
    return False


def write_inputs(case: Case, engine: str, sim_s: float) -> tuple[Path, Path]:
    out = RUNS / f"{case.name}-{engine}"
    out.mkdir(parents=True, exist_ok=True)
    path = out / "formation.toml"
    path.write_text(tomli_w.dumps(formation(case, sim_s)))
    return out, path


def run_process(case: Case, sim_s: float) -> dict[str, Any]:
    out, path = write_inputs(case, "process", sim_s)
    argv = [*SWARM, "sim", "--robots", str(case.robots), "--formation", str(path)]
    argv += ["--duration", str(sim_s), "--no-mcap", "--no-live", "--out", str(out)]
    log = (out / "bench.log").open("w")
    proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    # The agents start before the world; the window opens once all of them are running.
    deadline = time.monotonic() + 120.0
    agents: dict[str, int] = {}
    while time.monotonic() < deadline and proc.poll() is None:
        agents = agents_of(proc.pid)
        if len(agents) == case.robots:
            break
        time.sleep(0.5)
    if len(agents) != case.robots:
        proc.kill()
        raise SystemExit(f"{case.name}: only {len(agents)} of {case.robots} agents started")
    time.sleep(WARM_S)
    first = {r: cpu_ticks(p) for r, p in agents.items()}
    t0 = time.monotonic()
    time.sleep(WINDOW_S)
    last = {r: cpu_ticks(p) for r, p in agents.items()}
    window = time.monotonic() - t0
    rss = {r: rss_mib(p) for r, p in agents.items()}
    proc.wait(timeout=sim_s + 300.0)
    log.close()
    per_agent = {
        r: 1e3 * (last[r] - first[r]) / TICKS / window  # type: ignore[operator]
        for r in agents
        if first[r] is not None and last[r] is not None
    }
    m = json.loads((out / "metrics.json").read_text())
    return {
        "cpu_ms_per_s": per_agent,
        "rss_mib": {r: v for r, v in rss.items() if v is not None},
        "loop": m["loop"],
        "summary": m["summary"],
    }


def run_inproc(case: Case, sim_s: float) -> dict[str, Any]:
    out, path = write_inputs(case, "inproc", sim_s)
    argv = [*SWARM, "sim", "--engine", "inproc", "--robots", str(case.robots)]
    argv += ["--formation", str(path), "--duration", str(sim_s), "--no-mcap", "--no-live"]
    argv += ["--out", str(out)]
    subprocess.run(argv, cwd=ROOT, check=True, capture_output=True, timeout=3600)
    m = json.loads((out / "metrics.json").read_text())
    cpu = m["processes"]["sim"]["cpu_s"]
    return {
        "cpu_ms_per_sim_s_per_robot": 1e3 * cpu / m["sim_time_s"] / case.robots,
        "rss_mib": m["processes"]["sim"]["rss_mb"],
        "wall_s": m["wall_s"],
        "summary": m["summary"],
    }


def mean(xs: list[float]) -> float:
    return sum(xs) / len(xs) if xs else math.nan


def rows(cases: tuple[Case, ...], proc: dict[str, Any], inproc: dict[str, Any]) -> list[str]:
    out = [
        "| robots | degree | process: CPU per agent ms/s (mean, max) | share of a core "
        "| agent RSS MiB | deadline misses | kept its rate | in-process: CPU per robot ms "
        "per sim s | in-process wall s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for c in cases:
        p, q = proc[c.name], inproc[c.name]
        cpu = list(p["cpu_ms_per_s"].values())
        loop = p["loop"]
        out.append(
            f"| {c.robots} | {2 * c.k} | {mean(cpu):.0f}, {max(cpu):.0f} "
            f"| {mean(cpu) / 10:.0f} % | {mean(list(p['rss_mib'].values())):.0f} "
            f"| {loop['deadline_misses']} of {loop['ticks']} "
            f"| {_kept(loop)} "
            f"| {q['cpu_ms_per_sim_s_per_robot']:.0f} | {q['wall_s']:.0f} |"
        )
    return out


def _kept(loop: dict[str, Any]) -> str:
    """Whether the agents kept their rate: only then is their CPU what they need."""
    share = loop["deadline_misses"] / max(1, loop["ticks"])
    return "yes" if share <= MAX_LATE_TICKS else f"no ({share:.0%} late): CPU is what it got"


def plot(proc: dict[str, Any], inproc: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, cases, xs, label in (
        (axes[0], SIZES, [c.robots for c in SIZES], "robots (degree 2)"),
        (axes[1], DEGREES, [2 * c.k for c in DEGREES], "degree (16 robots)"),
    ):
        ys = [mean(list(proc[c.name]["cpu_ms_per_s"].values())) for c in cases]
        ax.plot(xs, ys, "o-", label="process: one agent")
        late = [i for i, c in enumerate(cases) if _kept(proc[c.name]["loop"]) != "yes"]
        ax.plot(
            [xs[i] for i in late],
            [ys[i] for i in late],
            "o",
            mfc="white",
            color="C0",
            label="(saturated machine: what it got)",
        )
        ax.plot(
            xs,
            [inproc[c.name]["cpu_ms_per_sim_s_per_robot"] for c in cases],
            "s--",
            label="in-process: per robot (world, leader included)",
        )
        ax.axhline(50.0, color="grey", lw=0.8, ls=":")
        ax.set_xlabel(label)
        ax.set_xticks(xs)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("CPU ms per second (50 = 5 % of a core)")
    axes[0].legend(fontsize=8)
    fig.suptitle("What one agent costs at 50 Hz control, 120 Hz mocap")
    fig.tight_layout()
    fig.savefig(FIGURE, dpi=110)


def write_section(lines: list[str]) -> None:
    text = RESULT.read_text() if RESULT.exists() else ""
    section = "\n".join([BEGIN, *lines, END])
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + section + rest.split(END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    RESULT.write_text(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim-s", type=float, default=40.0)
    ap.add_argument(
        "--render", action="store_true", help=f"only rewrite the section from {DATA.name}"
    )
    args = ap.parse_args()
    if args.render:
        data = json.loads(DATA.read_text())
    else:
        RUNS.mkdir(parents=True, exist_ok=True)
        data = {"load_before": os.getloadavg()[0], "process": {}, "inproc": {}}
        for case in dict.fromkeys(SIZES + DEGREES):
            print(f"{case.name}: process engine", flush=True)
            data["process"][case.name] = run_process(case, args.sim_s)
            print(f"{case.name}: in-process engine", flush=True)
            data["inproc"][case.name] = run_inproc(case, args.sim_s)
        data["load_after"] = os.getloadavg()[0]
        DATA.write_text(json.dumps(data, indent=1))
    proc, inproc = data["process"], data["inproc"]
    plot(proc, inproc)
    lines = [
        "## What one agent costs (`python bench/bench_agent_cpu.py`)",
        "",
        "Rings from random starts at 50 Hz control and 120 Hz mocap, a ring-lattice graph. "
        "Process engine: each agent's own CPU (user + system, from /proc) over a "
        f"{WINDOW_S:.0f} s window {WARM_S:.0f} s after all agents started, and its resident "
        "set; in-process engine: the one process's CPU per simulated second, per robot, "
        "the world and the leader included. The goal is 50 ms/s (5 % of one core) per "
        f"agent in a 16-robot swarm. Machine: {os.cpu_count()} cores, load average "
        f"{data['load_before']:.1f} before and {data['load_after']:.1f} after. Where the "
        "agents did not keep their rate (more than 1 % of ticks late) the machine was "
        "saturated and an agent's CPU is the share it got, not what it needs: the "
        "in-process figure (simulated time, so every tick runs) is then the one to read.",
        "",
        "Against swarm size:",
        "",
        *rows(SIZES, proc, inproc),
        "",
        "Against degree:",
        "",
        *rows(DEGREES, proc, inproc),
        "",
        f"![CPU per agent]({FIGURE.name})",
    ]
    write_section(lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
