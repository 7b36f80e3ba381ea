"""Runs every benchmark, one subprocess each, and says where each one wrote its results.

Run: `make bench` (or `python bench/run_all.py [--only NAME,...] [--quick] [--list]`).
The benches are bench/bench_*.py, `swarm bench formations` and `swarm bench navigation`;
each writes its own bench/results/*.md (see each file's docstring). A full run takes well
over an hour on two cores, mostly the formations and the faults. `--quick` passes each
bench's own shortening options (fewer seeds, shorter runs; two formations, written under
runs/bench-quick); its figures are for a smoke check and the other benches still overwrite
bench/results/*.md, so discard those with `git checkout bench/results` rather than
committing them.

A bench that fails does not stop the others; the exit status is 1 if any failed.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"


@dataclass(frozen=True)
class Bench:
    name: str
    argv: tuple[str, ...]
    quick_args: tuple[str, ...]
    results: str  # what it writes, relative to bench/results
    full_args: tuple[str, ...] = ()


def _script(name: str) -> tuple[str, ...]:
    return (sys.executable, str(HERE / f"bench_{name}.py"))


# Fastest first, so a `--quick` smoke run reports the cheap figures before the long ones.
BENCHES = (
    Bench("natnet_decode", _script("natnet_decode"), (), "natnet_decode.md"),
    Bench("safety", _script("safety"), (), "safety.md"),
    Bench("mocap_latency", _script("mocap_latency"), ("--seconds", "5"), "mocap_latency.md"),
    Bench("natnet_accuracy", _script("natnet_accuracy"), ("--seeds", "1"), "natnet_accuracy.md"),
    Bench("agent_rss", _script("agent_rss"), ("--duration", "10", "--repeat", "2"), "agent_rss.md"),
    Bench(
        "formations",
        (sys.executable, "-m", "swarm", "bench", "formations"),
        # A subset would shrink the committed table, so the quick one goes to runs/.
        ("--only", "f1-circle,f6-spiral", "--out", "runs/bench-quick"),
        "formations.md, formations/ (--quick: runs/bench-quick/)",
        ("--out", str(RESULTS)),
    ),
    Bench(
        "navigation",
        (sys.executable, "-m", "swarm", "bench", "navigation"),
        ("--repeats", "3", "--no-formations"),
        "navigation.md, navigation/",
    ),
    Bench("recording", _script("recording"), ("--duration", "20"), "recording.md"),
    Bench("view", _script("view"), ("--robots", "8", "--seconds", "5"), "view.md"),
    Bench("faults", _script("faults"), ("--quick",), "faults.md"),
    Bench("scale", _script("scale"), ("--quick",), "scale.md"),
    Bench("agent_cpu", _script("agent_cpu"), ("--sim-s", "30"), "scale.md"),
)


def _selected(only: str | None) -> list[Bench]:
    if only is None:
        return list(BENCHES)
    wanted = [n.strip() for n in only.split(",") if n.strip()]
    known = {b.name: b for b in BENCHES}
    unknown = [n for n in wanted if n not in known]
    if unknown:
        raise SystemExit(
            f"run_all: unknown bench {', '.join(unknown)}; choose from {', '.join(known)}"
        )
    return [known[n] for n in wanted]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="Comma-separated bench names (see --list).")
    ap.add_argument("--quick", action="store_true", help="Each bench's shortened form.")
    ap.add_argument("--list", action="store_true", help="Print the bench names and exit.")
    args = ap.parse_args(argv)
    if args.list:
        for b in BENCHES:
            print(f"{b.name:16} -> bench/results/{b.results}")
        return 0

    outcomes: list[tuple[Bench, int, float]] = []
    for b in _selected(args.only):
        cmd = [*b.argv, *(b.quick_args if args.quick else b.full_args)]
        print(f"== {b.name}: {' '.join(cmd)}", flush=True)
        started = time.monotonic()
        code = subprocess.run(cmd, check=False).returncode
        outcomes.append((b, code, time.monotonic() - started))

    print("\n== summary")
    for b, code, seconds in outcomes:
        verdict = "ok" if code == 0 else f"FAILED (exit {code})"
        print(f"{b.name:16} {verdict:18} {seconds:7.0f} s  -> bench/results/{b.results}")
    return 0 if all(code == 0 for _, code, _ in outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
