"""The recording acceptance at full size: a 60 s, 8-robot sim at 120 Hz mocap.

Runs `swarm sim`, then checks its run.mcap as tests/integration/test_observe_mcap.py does
(no numbered message missing, `swarm plot` errors equal to the sim's within 1 mm) and writes
bench/results/recording.md. Usage: .venv/bin/python bench/bench_recording.py [--robots N]
[--duration S]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "integration"))

from test_observe_mcap import matched_errors, numbered_gaps  # noqa: E402

from observe.plots import read_trace_csv  # noqa: E402
from observe.recording import iter_raw  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--robots", type=int, default=8)
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "bench-recording")
    parser.add_argument("--results", type=Path, default=ROOT / "bench" / "results")
    parser.add_argument("--reuse", action="store_true", help="Analyse an earlier run only.")
    args = parser.parse_args()
    swarm = [sys.executable, "-m", "swarm"]
    started = time.monotonic()
    if not args.reuse:
        subprocess.run(
            [
                *swarm,
                "sim",
                "--robots",
                str(args.robots),
                "--duration",
                str(args.duration),
                "--out",
                str(args.out),
                "--no-live",
            ],
            check=True,
        )
    sim_s = time.monotonic() - started
    recording = args.out / "run.mcap"
    samples = sum(1 for e in iter_raw(recording) if e.payload is not None)
    gaps = numbered_gaps(recording)
    lost = sum(published - received for received, published in gaps.values())
    subprocess.run([*swarm, "plot", str(recording), "--out", str(args.out / "plot")], check=True)
    rows, worst = matched_errors(args.out / "trace.csv", args.out / "plot" / "plot-trace.csv")
    sim_rows = len(read_trace_csv(args.out / "trace.csv").t)
    load = os.getloadavg()
    lines = [
        "# Recording a simulated run (bench/bench_recording.py)",
        "",
        f"- {args.robots} robots, {args.duration:g} s, mocap 120 Hz; sim wall time "
        + ("(reused run)" if args.reuse else f"{sim_s:.0f} s"),
        f"- load average at the end: {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} "
        f"on {os.cpu_count()} cores",
        f"- raw samples recorded: {samples}; file {recording.stat().st_size / 1e6:.1f} MB",
        f"- numbered messages missing: {lost} on {len(gaps)} keys"
        + (
            "" if not gaps else f" (worst: {max(gaps.items(), key=lambda kv: kv[1][1] - kv[1][0])})"
        ),
        f"- `swarm plot` against the sim's trace: {rows} of {sim_rows} rows at the same stamp, "
        f"largest error difference {worst * 1e3:.3f} mm",
        "",
    ]
    args.results.mkdir(parents=True, exist_ok=True)
    report = args.results / "recording.md"
    with report.open("a") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
