"""How far the in-process engine scales: 100 robots at 50 Hz, 1000 at 10 Hz, and where the
time goes.

Run: `python bench/bench_scale.py [--quick] [--budget-s S] [--profile-s S]`. Writes
bench/results/scale.md (run folders under runs/bench-scale/).

Each case is `swarm sim --engine inproc` on a grid formation written here (0.6 m apart,
a lattice graph, one informed robot in ten, starting in its slots) that holds 5 s, then
translates and turns, then holds to the end of its 60 simulated seconds. A case gets a wall
budget: past it the run is interrupted (SIGINT: the run folder is still written, marked
`interrupted`), so the table says how many simulated seconds it reached and at what speed
instead of running for hours. A profiled case (cProfile, a few simulated seconds) says which
functions the time goes to.

The figures are of the machine the script ran on (2 cores shared with other work: wall
times move with the load; the simulated results do not, the clock being simulated).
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
    informed = list(range(1, case.robots + 1, 10))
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
    argv += ["-m", "swarm", "sim", "--engine", "inproc", "--no-live"]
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


def result_row(case: Case, m: dict[str, Any]) -> str:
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
        f"| {m['trace_coverage']} |"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="16 and 100 robots, short budgets.")
    ap.add_argument("--budget-s", type=float, default=600.0, help="Wall budget per case.")
    ap.add_argument("--profile-s", type=float, default=2.0, help="Simulated s profiled.")
    ap.add_argument("--only", help="Comma-separated case names.")
    ap.add_argument("--out", type=Path, default=RESULTS / "scale.md")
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
        if case.robots >= PROFILE_ONLY_ROBOTS:
            # Far from its goal: one run, profiled, tells both its speed (cProfile makes it
            # slower, so the figure is pessimistic) and where the time goes.
            m = run_case(case, SIM_S, args.budget_s, profile=prof)
            rows.append(result_row(case, m) + " profiled")
            profiles.append((case, profile_table(prof)))
        else:
            m = run_case(case, SIM_S, args.budget_s)
            rows.append(result_row(case, m))
            if case.robots >= 100 and not args.quick:
                run_case(case, args.profile_s, args.budget_s, profile=prof)
                profiles.append((case, profile_table(prof)))
        print(rows[-1], flush=True)
    write_report(args.out, rows, profiles)
    print(f"bench_scale: wrote {args.out}")
    return 0


def write_report(out: Path, rows: list[str], profiles: list[tuple[Case, list[str]]]) -> None:
    lines = [
        "# Scale: the in-process engine (`swarm sim --engine inproc`)",
        "",
        "Written by `python bench/bench_scale.py`. Grids 0.6 m apart on a lattice graph, one "
        "informed robot in ten, starting in their slots: 5 s hold, then a translation and a "
        "turn, then a hold, 60 simulated seconds in all. A case past its wall budget is "
        "interrupted; `projected` is the wall time 60 simulated seconds would take at the "
        "speed reached. `CPU/robot` is CPU milliseconds per simulated second per robot "
        "(world, leader and recorder included). Errors are steady max after 10 s. The "
        "machine was shared: `CPU s` (this process's user + system time) is the fairer "
        "measure of the engine's speed, wall time the one the goals are set in.",
        "",
        "| case | robots | Hz | mocap Hz | others' poses Hz | sim s reached | wall s | CPU s "
        "| sim s per wall s | projected wall s for 60 sim s | projected CPU s for 60 sim s "
        "| CPU/robot ms per sim s | peak RSS MiB | steady max m | collisions "
        "| min separation m | trace coverage |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- "
        "| --- | --- | --- |",
        *rows,
        "",
    ]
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
    out.write_text("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
