"""`make bench` (bench/run_all.py) runs every benchmark in bench/ and writes where it says."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

from repo_scripts import load_script

BENCH = Path(__file__).resolve().parents[2] / "bench"


def run_all() -> ModuleType:
    return load_script(BENCH / "run_all.py", "run_all")


def test_every_bench_script_is_run() -> None:
    scripts = {p.stem.removeprefix("bench_") for p in BENCH.glob("bench_*.py")}
    listed = {b.name for b in run_all().BENCHES}
    assert scripts <= listed, f"not run by make bench: {sorted(scripts - listed)}"


def test_each_bench_names_a_results_file_that_exists() -> None:
    for b in run_all().BENCHES:
        first = b.results.split(",")[0].strip()
        assert (BENCH / "results" / first).is_file(), (b.name, first)
