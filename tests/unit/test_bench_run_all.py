"""`make bench` (bench/run_all.py) runs every benchmark in bench/ and writes where it says."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

BENCH = Path(__file__).resolve().parents[2] / "bench"


def run_all() -> ModuleType:
    spec = importlib.util.spec_from_file_location("run_all", BENCH / "run_all.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_every_bench_script_is_run() -> None:
    scripts = {p.stem.removeprefix("bench_") for p in BENCH.glob("bench_*.py")}
    listed = {b.name for b in run_all().BENCHES}
    assert scripts <= listed, f"not run by make bench: {sorted(scripts - listed)}"


def test_each_bench_names_a_results_file_that_exists() -> None:
    for b in run_all().BENCHES:
        first = b.results.split(",")[0].strip()
        assert (BENCH / "results" / first).is_file(), (b.name, first)
