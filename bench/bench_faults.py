"""Faults and safety in the simulated swarm (issue: faults and safety), figures for the record.

Runs, with real agent processes over Zenoh on 127.0.0.1:
1. f1, f4, f7 clean, then with 20 % random mocap frame loss plus a 1 s blackout every 10 s,
   once with the default pose gap limit (0.5 s: robots stop in every blackout, by design)
   and once with a gap limit of 1.2 s (robots predict through the blackout);
2. f4 with its only informed agent killed 30 s in (failover);
3. f4 with the leader killed 30 s in (hold and stop);
4. eight robots crossing to the antipodes of a 1 m circle (collision avoidance).
Writes bench/results/faults.md. Takes about 20 minutes.

    python bench/bench_faults.py [--only loss,kill,leader,crossing] [--quick]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from pathlib import Path
from typing import Any

import tomli_w

from sim.faults import PoseFaultSpec
from sim.orchestrator import SimOptions, run_sim
from swarm.config import default_config

ROOT = Path(__file__).resolve().parent
RUNS = ROOT / "results" / "faults-runs"


def sim(name: str, **kw: Any) -> dict[str, Any]:
    out = RUNS / name
    metrics: dict[str, Any] = asyncio.run(run_sim(SimOptions(out=out, live=False, **kw)))
    print(f"{name}: {json.dumps(metrics['summary'])}", flush=True)
    return metrics


def config(path: Path, robots: int = 4, **sections: dict[str, Any]) -> Path:
    data = default_config(robots)
    data.update(sections)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(tomli_w.dumps(data))
    return path


def loss_section(formations: list[str], duration: float | None) -> list[str]:
    faults = PoseFaultSpec(loss=0.2, blackout_period_s=10.0, blackout_s=1.0)
    long_gap = config(RUNS / "gap-1.2.toml", timeouts={"pose_s": 1.2})
    lines = [
        "## Mocap frame loss and blackouts",
        "",
        "20 % of frames lost at random plus a 1 s blackout every 10 s (all robots). `ratio` is",
        "steady max error against the clean run's (target <= 1.5); `path dev.` is the largest",
        "distance from a robot to its own target path during a blackout in the steady window",
        "(target <= 5 cm); `J during blackouts` the largest error to the moving target then.",
        "",
        "| formation | run | steady max [m] | ratio | J during blackouts [m] | path dev. [m] | "
        "frames dropped |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for f in formations:
        clean = sim(f"{f}-clean", formation=f, duration_s=duration, seed=5)
        base = clean["summary"]["steady_max_error_m"]
        runs = [
            ("clean", clean),
            (
                "faults, gap limit 0.5 s",
                sim(f"{f}-loss", formation=f, duration_s=duration, seed=5, pose_faults=faults),
            ),
            (
                "faults, gap limit 1.2 s",
                sim(
                    f"{f}-loss-gap12",
                    formation=f,
                    config=long_gap,
                    duration_s=duration,
                    seed=5,
                    pose_faults=faults,
                ),
            ),
        ]
        for label, m in runs:
            s, fr = m["summary"], m["faults"]
            ratio = s["steady_max_error_m"] / base if base else float("nan")
            lines.append(
                f"| {f} | {label} | {s['steady_max_error_m']:.4f} | {ratio:.2f} | "
                f"{_fmt(fr.get('blackout_max_error_m'))} | "
                f"{_fmt(fr.get('blackout_max_path_deviation_m'))} | {fr['frames_dropped']} |"
            )
    return [*lines, ""]


def kill_section(duration: float | None) -> list[str]:
    m = sim(
        "f4-kill-informed", formation="f4", duration_s=duration, seed=5, kills=[("tb3_1", 30.0)]
    )
    f = m["faults"]
    return [
        "## Killing the only informed agent (f4, tb3_1 SIGKILLed at 30 s)",
        "",
        f"- survivors {f.get('survivors')}: back under 0.05 m {f.get('recovery_time_s')} s "
        "after the kill (target <= 5 s); largest survivor error from 5 s after the kill on: "
        f"{f.get('survivors_max_error_5s_after_m')} m.",
        "",
    ]


def leader_section(duration: float | None) -> list[str]:
    m = sim(
        "f4-kill-leader",
        formation="f4",
        duration_s=duration or 50.0,
        seed=5,
        kills=[("leader", 30.0)],
    )
    import csv

    import numpy as np

    with (RUNS / "f4-kill-leader" / "trace.csv").open() as fh:
        rows = list(csv.reader(fh))
    data = np.array(rows[1:], dtype=float)
    col = {h: i for i, h in enumerate(rows[0])}
    t = data[:, 0]
    robots = [f"tb3_{i}" for i in range(1, 5)]
    speed = np.abs(data[:, [col[f"{r}_applied_v"] for r in robots]]).max(axis=1)
    t_kill = m["faults"]["events"][0]["t"]
    moving = t[(t > t_kill) & (speed > 1e-3)]
    stopped = float(moving.max() - t_kill) if len(moving) else 0.0
    final = np.array([[data[-1, col[f"{r}_x"]], data[-1, col[f"{r}_y"]]] for r in robots])
    dists = sorted(
        float(np.linalg.norm(final[i] - final[j])) for i in range(4) for j in range(i + 1, 4)
    )
    return [
        "## Killing the leader (f4, SIGKILL at 30 s)",
        "",
        f"- every robot at rest {stopped:.2f} s after the kill (0.5 s extrapolation, then the",
        "  reference slows to rest over 2 s);",
        "- pairwise distances at the end: "
        + ", ".join(f"{d:.3f}" for d in dists)
        + " m (template: four of 0.707 and two of 1.000).",
        "",
    ]


def crossing_section(duration: float | None) -> list[str]:
    m = sim(
        "crossing8",
        robots=8,
        formation=str(ROOT / "scenarios" / "crossing8.toml"),
        duration_s=duration or 60.0,
        seed=5,
    )
    s = m["summary"]
    finals = [p["final_error_m"] for p in m["per_robot"].values()]
    return [
        "## Eight robots crossing to the antipodes of a 1 m circle",
        "",
        f"- min separation {s['min_separation_m']} m (target >= 0.2), collisions "
        f"{s['collisions']}, all settled by {s['settle_time_s']} s, final errors at most "
        f"{max(finals):.4f} m.",
        "",
    ]


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.4f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", default="loss,kill,leader,crossing")
    ap.add_argument("--quick", action="store_true", help="f4 only and shorter runs")
    args = ap.parse_args()
    parts = args.only.split(",")
    duration = 40.0 if args.quick else None
    formations = ["f4"] if args.quick else ["f1", "f4", "f7"]
    lines = [
        "# Faults and safety",
        "",
        "Made by `python bench/bench_faults.py`: real agent processes over Zenoh on 127.0.0.1,",
        "the world injecting the faults (sim/faults.py) and the orchestrator killing processes.",
        "Errors are J_i(t) from ground truth against the leader's true reference.",
        "",
    ]
    if "loss" in parts:
        lines += loss_section(formations, duration)
    if "kill" in parts:
        lines += kill_section(duration)
    if "leader" in parts:
        lines += leader_section(duration)
    if "crossing" in parts:
        lines += crossing_section(duration)
    out = ROOT / "results" / "faults.md"
    out.write_text("\n".join(lines) + "\n")
    print(out.read_text())


if __name__ == "__main__":
    sys.exit(main())
