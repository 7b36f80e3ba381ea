"""How far the in-process engine scales: 100 robots at 50 Hz, 1000 at 10 Hz, and where the time
goes.

Run: `python bench/bench_scale.py [--quick] [--budget-s S] [--profile-s S]`. Writes
bench/results/scale.md (run folders under runs/bench-scale/).

Each case is `swarm sim --engine inproc` on a grid formation written here (0.6 m apart, a
lattice graph, the centre robot of each 3 x 3 block informed, starting in its slots) that
holds 5 s, then translates and turns, then holds to the end of its 60 simulated seconds. A
case gets a wall budget: past it the run is interrupted (SIGINT: the run folder is still
written, marked `interrupted`), so the table says how many simulated seconds it reached and
at what speed instead of running for hours. A profiled case (cProfile, a few simulated
seconds) says which functions the time goes to.

The figures are of the machine the script ran on (2 cores shared with other work: wall times
move with the load; the simulated results do not, the clock being simulated).
"""

from __future__ import annotations

import argparse
import json
import math
import pstats
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from swarm.config import default_config

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results"
RUNS = ROOT / "runs" / "bench-scale"
SPACING_M = 0.6
SIM_S = 60.0
PROFILE_ONLY_ROBOTS = 1000


@dataclass(frozen=True)
class Case:
    name: str
    cols: int
    rows: int
    rate_hz: float
    move_s: float  # the translation and turn, after a 5 s hold
    dx_m: float
    turn_deg: float
    goal_wall_s: float  # the acceptance goal for 60 simulated seconds
    pose_rate_hz: float = 120.0  # the world's mocap rate (each robot's own pose)
    others_hz: float = 0.0  # safety.others_pose_rate_hz: the frames an agent takes (0: all)

    @property
    def robots(self) -> int:
        return self.cols * self.rows


CASES = (
    Case("grid-16", 4, 4, 50.0, 25.0, 2.0, 20.0, 60.0),
    Case("grid-100", 10, 10, 50.0, 25.0, 2.0, 20.0, 60.0, others_hz=30.0),
    # A corner robot of a 40 x 25 grid is 13.9 m from the centre: 5 deg move it 1.2 m.
    # At 10 Hz control a 120 Hz mocap is wasted: 30 Hz, the others' poses at 10 Hz.
    Case("grid-1000", 40, 25, 10.0, 40.0, 1.0, 5.0, 600.0, pose_rate_hz=30.0, others_hz=10.0),
)


def grid_formation(case: Case) -> dict[str, Any]:
    """The case's formation file: a grid that holds, translates and turns, and holds."""
    points, edges = [], []
    cx, cy = (case.cols - 1) / 2.0, (case.rows - 1) / 2.0
    for i in range(case.rows):
        for j in range(case.cols):
            points.append([round((j - cx) * SPACING_M, 4), round((i - cy) * SPACING_M, 4)])
            k = i * case.cols + j + 1
            if j + 1 < case.cols:
                edges.append([k, k + 1])
            if i + 1 < case.rows:
                edges.append([k, k + case.cols])
    # The centre robot of each 3 x 3 block hears the leader: none is more than two hops
    # from one (along a row of the lattice the estimate lags by hops behind a moving leader).
    informed = [
        i * case.cols + j + 1
        for i in range(case.rows)
        for j in range(case.cols)
        if i % 3 == min(1, case.rows - 1) % 3 and j % 3 == min(1, case.cols - 1) % 3
    ]
    return {
        "name": case.name,
        "description": f"{case.cols} x {case.rows} grid, {SPACING_M} m apart: translates and turns",
        "mode": "continuous",
        "template": {"shape": "offsets", "points": points},
        "start": {"x": 0.0, "y": 0.0, "theta_deg": 0.0},
        "segment": [
            {"type": "hold", "duration_s": 5.0},
            {
                "type": "move",
                "duration_s": case.move_s,
                "x": case.dx_m,
                "theta_deg": case.turn_deg,
            },
            {"type": "hold", "duration_s": SIM_S - 5.0 - case.move_s},
        ],
        "graph": {"edges": edges, "informed": informed},
        "starts": {"kind": "initial"},
    }


def write_case(case: Case, out: Path) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    formation = out / f"{case.name}.toml"
    formation.write_text(tomli_w.dumps(grid_formation(case)))
    cfg = default_config(case.robots)
    cfg["control"] = {"rate_hz": case.rate_hz}
    cfg["world"] = {"pose_rate_hz": case.pose_rate_hz}
    cfg["safety"] = {"others_pose_rate_hz": case.others_hz}
    # The envelope refuses offsets past 10 m: a large grid's corners are further out.
    corner = SPACING_M * math.hypot(case.cols - 1, case.rows - 1) / 2.0
    cfg["envelope"] = {"max_offset_m": max(10.0, math.ceil(corner + 1.0))}
    config = out / "swarm.toml"
    config.write_text(tomli_w.dumps(cfg))
    return formation, config


def run_case(
    case: Case, sim_s: float, budget_s: float, profile: Path | None = None
) -> dict[str, Any]:
    """One `swarm sim --engine inproc` run, interrupted after `budget_s` of wall time."""
    out = RUNS / (case.name + ("-profile" if profile else ""))
    formation, config = write_case(case, out)
    argv = [sys.executable]
    if profile is not None:
        argv += ["-m", "cProfile", "-o", str(profile)]
    argv += ["-m", "swarm", "sim", "--engine", "inproc", "--no-live", "--no-mcap"]
    argv += ["--config", str(config), "--formation", str(formation), "--out", str(out)]
    argv += ["--duration", str(sim_s), "--steady-after", "10", "--allow-close-targets"]
    started = time.perf_counter()
    log = (out / "bench.log").open("w")
    proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    try:
        proc.wait(timeout=budget_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)  # the run stops and writes what it saw
        proc.wait(timeout=max(600.0, budget_s))
    log.close()
    wall = time.perf_counter() - started
    metrics_path = out / "metrics.json"
    if not metrics_path.exists() or metrics_path.stat().st_mtime < time.time() - wall:
        tail = (out / "bench.log").read_text()[-2000:]
        raise SystemExit(f"{case.name}: no metrics.json (exit {proc.returncode}):\n{tail}")
    metrics: dict[str, Any] = json.loads(metrics_path.read_text())
    metrics["bench_wall_s"] = round(wall, 1)
    metrics["bench_exit"] = proc.returncode
    return metrics


def profile_table(path: Path, top: int = 14) -> list[str]:
    """The functions with the most time of their own, as markdown rows."""
    stats = pstats.Stats(str(path))
    total = sum(v[2] for v in stats.stats.values())  # type: ignore[attr-defined]
    rows = []
    entries = sorted(
        stats.stats.items(),  # type: ignore[attr-defined]
        key=lambda kv: kv[1][2],
        reverse=True,
    )
    for (file, line, func), (_, ncalls, tottime, cumtime, _) in entries[:top]:
        where = file.replace(str(ROOT) + "/", "")
        if "site-packages/" in where:
            where = where.split("site-packages/")[1]
        rows.append(
            f"| `{where}:{line}` `{func}` | {ncalls} | {tottime:.1f} | {tottime / total:.0%} "
            f"| {cumtime:.1f} |"
        )
    return rows


def result_row(case: Case, m: dict[str, Any], note: str = "") -> str:
    s = m["summary"]
    reached = float(m.get("sim_time_s", 0.0))
    wall = float(m["wall_s"])
    speed = reached / wall if wall > 0 else 0.0
    projected = SIM_S / speed if speed > 0 else math.inf
    ok = "yes" if projected <= case.goal_wall_s else "no"
    cpu = m["processes"]["sim"]["cpu_s"]
    per_robot_ms = 1e3 * cpu / max(reached, 1e-9) / case.robots
    cpu_projected = SIM_S * cpu / reached if reached > 0 else math.inf
    return (
        f"| {case.name} | {case.robots} | {case.rate_hz:g} | {case.pose_rate_hz:g} "
        f"| {case.others_hz or case.pose_rate_hz:g} | {reached:.1f} | {wall:.0f} "
        f"| {cpu:.0f} | {speed:.3f} | {projected:.0f} (goal {case.goal_wall_s:.0f}: {ok}) "
        f"| {cpu_projected:.0f} "
        f"| {per_robot_ms:.0f} | {m['processes']['sim']['rss_mb']:.0f} "
        f"| {s['steady_max_error_m']} | {s['collisions']} | {s['min_separation_m']} "
        f"| {m['trace_coverage']} | {note} |"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="16 and 100 robots, short budgets.")
    ap.add_argument("--budget-s", type=float, default=600.0, help="Wall budget per case.")
    ap.add_argument("--profile-s", type=float, default=2.0, help="Simulated s profiled.")
    ap.add_argument("--only", help="Comma-separated case names.")
    ap.add_argument("--out", type=Path, default=RESULTS / "scale.md")
    ap.add_argument(
        "--reuse", action="store_true", help="Rebuild the report from the last runs; run nothing."
    )
    args = ap.parse_args(argv)
    cases = [c for c in CASES if args.only is None or c.name in args.only.split(",")]
    if args.quick:
        cases = [c for c in cases if c.robots <= 100]
        args.budget_s = min(args.budget_s, 60.0)
    RUNS.mkdir(parents=True, exist_ok=True)
    rows, profiles = [], []
    for case in cases:
        print(f"bench_scale: {case.name} ({case.robots} robots at {case.rate_hz:g} Hz)", flush=True)
        prof = RUNS / f"{case.name}.prof"
        profiled = case.robots >= PROFILE_ONLY_ROBOTS
        if args.reuse:
            folder = RUNS / (case.name + ("-profile" if profiled else ""))
            m = json.loads((folder / "metrics.json").read_text())
        elif profiled:
            # Far from its goal: one run, profiled, tells both its speed (cProfile makes it
            # slower, so the figure is pessimistic) and where the time goes.
            m = run_case(case, SIM_S, args.budget_s, profile=prof)
        else:
            m = run_case(case, SIM_S, args.budget_s)
            if case.robots >= 100 and not args.quick:
                run_case(case, args.profile_s, args.budget_s, profile=prof)
        rows.append(result_row(case, m, "profiled (slower)" if profiled else ""))
        if prof.exists() and case.robots >= 100 and not args.quick:
            profiles.append((case, profile_table(prof)))
        print(rows[-1], flush=True)
    write_report(args.out, rows, profiles)
    print(f"bench_scale: wrote {args.out}")
    return 0


FINDINGS = [
    "## What was O(swarm^2), and what is still",
    "",
    "Found with cProfile on this engine (figures of profiled runs on the shared 2-core "
    "machine; each fix is in the commit that names it):",
    "",
    "- **The in-memory bus matched every key against every subscription** on every put "
    "(`swarm.bus._memory`, `key_matches`): 30 % of a 16-robot run (22 of 73 s). Each key's "
    "subscriptions are now looked up once and kept until the subscriptions change.",
    "- **Every agent recomputed who is informed on every liveliness change and status "
    "period** (`agent.membership.informed_set`, itself O(N^2) in Python): at start-up every "
    "agent hears every robot arrive, N^2 calls of O(N^2). 31 % of a 100-robot run (117 of "
    "379 s over 2 simulated s). It is now decided once per change of the set of robots "
    "gone, and the function builds its masked graph with numpy.",
    "- **Every agent took every robot's pose from every frame** (`agent.inputs.on_frame`, "
    "`_take_pose`: a pydantic object, the envelope check and the velocity tracker per "
    "robot): 15 % of the same run. An agent now takes only the robots within its safety "
    "filter's sensing range plus 0.5 m (all while it follows a goal), and forgets those that "
    "leave it.",
    "- **Still O(N) per agent per frame, O(N^2) per frame for the swarm: decoding the "
    "frame.** Every agent validates the whole `poses` message (N names against the name "
    "pattern, 3 N numbers). It cost 28 us of CPU at 16 robots, 140 us at 100 and 1.4 ms at "
    "1000 while a Python validator checked every number; pydantic's own strict float check "
    "(swarm/protocol.py `Finite`) brought that to 12 us, 57 us and 0.6 ms (timeit, quiet "
    "machine). A 1000-robot swarm whose agents take 10 frames a second still spends 6 CPU "
    "seconds per simulated second on that alone. Thinning the frames "
    "(`safety.others_pose_rate_hz`, which the in-memory bus now honours as Zenoh does) "
    "divides it; only frames cut by area "
    "(a key per tile of the arena, each agent subscribed to the tiles within its sensing "
    "range) would make it O(robots nearby): a protocol change, left to the issue's item 2.",
    "- **A 1000-robot start-up was quadratic twice more**: the bus rebuilt every key's "
    "route whenever anyone subscribed (222 of 741 s of the first profiled 1000-robot run, "
    "which reached 1.1 simulated s), and each of the N^2 liveliness arrivals built the "
    "config's list of N robot names (71 s). The bus now indexes subscriptions by key "
    "expression, the agent keeps the names; the second run reached 2.5 simulated s in the "
    "same budget. The metrics' minimum separation goes robot by robot in numpy (same "
    "figures).",
    "- Also O(N) per frame, once: the world draws each robot's noise apart (until "
    "2026-12-24 it also put N per-robot `pose/<robot>` messages beside the frame); the "
    "recorder decodes the 100 Hz "
    "ground truth (2 N vectors). Once per run: the plan check's minimum separation of the "
    "targets (`leader.shapes.closest_approach`, a k-d tree per sample above 64 robots: about "
    "1 CPU s a pass over 100 robots' 6000 samples, two passes for grid-100), and the "
    "figures, whose legend named every robot and placed itself by testing every vertex of "
    "every line (100 robots: 3.7 CPU s with it, 0.9 without); robots are now named only up "
    "to 16.",
    "- **What does not grow with the swarm: an agent's own work.** In a profiled "
    "100-robot run before the change below, the agents' ticks (estimate, consensus, "
    "tracking, the safety filter over the robots in range, publishing) were 43 % of the "
    "time, about 0.9 ms a tick; 100 robots "
    "at 50 Hz are 5000 ticks a simulated second. Most of a tick was numpy called on two- to "
    "four-element arrays, where the call costs more than the arithmetic. The safety "
    "filter's projection, barriers and velocity tracker, the consensus step and the "
    "envelope's bounded influence now run on plain floats, with the same operations in the "
    "same order (numpy's matrix products use fused multiply-adds and its hypot is the C "
    "library's, so about 3 % of filter results differ in their last bit): a filter call "
    "with 1 to 8 robots in range went from about 200 us to 25-45 us (timeit, the two "
    "versions interleaved), and a 16-robot ring's metrics.json (20 simulated s, values "
    "rounded to 4 digits) is the same apart from its cost fields. Measured side by side at the "
    "same load (2026-12-22): the 16-robot ring's process took 22.9 CPU s instead of 34.2 "
    "(-33 %, MCAP recording included), grid-100 54 ms per robot per simulated second "
    "instead of 65 (-17 %).",
    "- **Where grid-100 goes now** (py-spy, steady state, no MCAP): the agents' ticks 48 %, "
    "the frames 14 %, their own poses 9 %, their neighbours' states 9 %, the world 8 %. "
    "5.4 CPU s per simulated second is still about five times the 60 s goal: it needs the "
    "ticks several times cheaper again (the tracker, the formation targets and the deadlock "
    "steering still run on numpy, and every message is a pydantic model), or the robots "
    "spread over processes; the "
    "1000-robot goal the same and the frames cut by area.",
    "",
]


def write_report(out: Path, rows: list[str], profiles: list[tuple[Case, list[str]]]) -> None:
    lines = [
        "# Scale: the in-process engine (`swarm sim --engine inproc`)",
        "",
        "Written by `python bench/bench_scale.py`. Grids 0.6 m apart on a lattice graph, one "
        "informed robot in each 3 x 3 block, starting in their slots: 5 s hold, then a "
        "translation and a turn, then a hold, 60 simulated seconds in all. A case past its "
        "wall budget is interrupted; `projected` is the wall time 60 simulated seconds would "
        "take at the speed reached. `CPU/robot` is CPU milliseconds per simulated second per "
        "robot (world, leader and recorder included). Errors are steady max after 10 s. The "
        "machine was shared: `CPU s` (this process's user + system time) is the fairer "
        "measure of the engine's speed, wall time the one the goals are set in.",
        "",
        "| case | robots | Hz | mocap Hz | others' poses Hz | sim s reached | wall s | CPU s "
        "| sim s per wall s | projected wall s for 60 sim s | projected CPU s for 60 sim s "
        "| CPU/robot ms per sim s | peak RSS MiB | steady max m | collisions "
        "| min separation m | trace coverage | note |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- "
        "| --- | --- | --- | --- |",
        *rows,
        "",
        "Results against the goals: the simulated outcomes meet them (steady max a few "
        "millimetres, no collision, the trace complete), the speed does not: 100 robots at "
        "50 Hz run about 12 times slower than the 60 s goal, 1000 robots at 10 Hz (a "
        "profiled run, which is slower still) about 25 times slower than the 10 minutes. "
        "The CPU time of one case moves by tens of percent between runs on this shared "
        "machine (grid-16: 87 and 149 CPU s for the same 60 simulated seconds an hour "
        "apart); compare figures of one run of the script.",
        "",
    ]
    lines += FINDINGS
    for case, table in profiles:
        lines += [
            f"## Where the time goes: {case.name} ({case.robots} robots at {case.rate_hz:g} Hz)",
            "",
            "cProfile of a short run (own time per function, whole process, start-up included):",
            "",
            "| function | calls | own s | share | cumulative s |",
            "| --- | --- | --- | --- | --- |",
            *table,
            "",
        ]
    # bench_agent_cpu.py writes its own section of the same file: it is kept.
    from bench_agent_cpu import BEGIN, END

    old = out.read_text() if out.exists() else ""
    if BEGIN in old and END in old:
        lines += ["", BEGIN + old.split(BEGIN, 1)[1].split(END, 1)[0] + END]
    out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())
