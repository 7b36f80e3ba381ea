"""Formation accuracy through the NatNet path against direct poses (target: within 10 %).

Runs `swarm sim` on 127.0.0.1 for several seeds, each twice with the same starts and noise:
once with the world's poses straight on Zenoh, once through NatNet 3.0 over UDP and
`swarm mocap`. One run's steady max of a static formation is where each robot's hold
happened to stop under 2 mm pose noise, which scatters by a millimetre or more between two
runs of the same path and seed; the claim is made on the mean over seeds. Writes
bench/results/natnet_accuracy.md. Takes about 7 minutes with the defaults.

    python bench/bench_natnet_accuracy.py [--seeds 4] [--formation circle] [--duration 40]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import platform
import statistics
import sys
from pathlib import Path
from typing import Any

from sim.orchestrator import SimOptions, run_sim

ROOT = Path(__file__).resolve().parent
RUNS = ROOT / "results" / "natnet-accuracy-runs"
RESULT = ROOT / "results" / "natnet_accuracy.md"
TARGET_RATIO = 1.1


def sim(name: str, **kw: Any) -> dict[str, Any]:
    metrics: dict[str, Any] = asyncio.run(run_sim(SimOptions(out=RUNS / name, live=False, **kw)))
    return metrics


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--formation", default="circle")
    ap.add_argument("--duration", type=float, default=40.0)
    args = ap.parse_args()
    load = os.getloadavg()[0]
    rows = []
    figures: dict[str, list[float]] = {"direct": [], "natnet": []}
    for seed in range(1, args.seeds + 1):
        row = [str(seed)]
        for mocap in ("direct", "natnet"):
            m = sim(
                f"{args.formation}-{mocap}-{seed}",
                formation=args.formation,
                duration_s=args.duration,
                seed=seed,
                mocap=mocap,
            )
            steady = m["summary"]["steady_max_error_m"]
            figures[mocap].append(steady)
            row.append(f"{steady * 1000:.1f}")
            print(f"seed {seed}, {mocap}: steady max {steady * 1000:.1f} mm", flush=True)
        rows.append(f"| {' | '.join(row)} |")
    mean = {k: statistics.fmean(v) for k, v in figures.items()}
    ratio = mean["natnet"] / mean["direct"]
    ok = ratio <= TARGET_RATIO
    lines = [
        "# Formation accuracy: NatNet path against direct poses",
        "",
        f"`python bench/bench_natnet_accuracy.py --seeds {args.seeds} --formation "
        f"{args.formation} --duration {args.duration:g}`: four robots, each seed run once with "
        "the world's poses straight on Zenoh and once as NatNet 3.0 frames over UDP through "
        "`swarm mocap` (same starts and noise). Steady max error (mm), all on 127.0.0.1. "
        f"Python {platform.python_version()}, {os.cpu_count()} cores, load average "
        f"{load:.2f} before the run.",
        "",
        "| seed | direct | natnet |",
        "| ---: | ---: | ---: |",
        *rows,
        f"| mean | {mean['direct'] * 1000:.2f} | {mean['natnet'] * 1000:.2f} |",
        "",
        f"NatNet over direct, mean over seeds: {ratio:.2f} (target <= {TARGET_RATIO}): "
        f"{'met' if ok else 'NOT met'}.",
        "",
    ]
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text("\n".join(lines))
    print(f"wrote {RESULT}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
