"""The formation scenarios of `swarm bench navigation`: a formation through a doorway, in the sim.

A scenario `bench/scenarios/nav-*.toml` with a `formation` key names a formation file and a
swarm file (its `[arena]` is the map) beside it. It runs in the simulated swarm like `swarm
sim` (real leader and agent processes; the leader plans the frame's path and shrinks the
formation through the passage, leader/navigate.py), and its run folder is read back: the
collisions with robots and with the walls, the least clearance to the walls, and the
tracking error split by the formation's scale, which is read from the targets (their mean
distance from their centroid against the start's): at full size (outside the passages, the
issue's <= 3 cm) and while shrunk. The largest gap between trace rows is reported too: on a
loaded machine the world stalls, and an error during a stall says more about the machine
than about the formation.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from nav.scenario import field_errors
from sim.orchestrator import SimOptions

# What the issue asks of a formation through a doorway, outside the passage.
MAX_FULL_SIZE_ERROR_M = 0.03
# Relative scale above which the formation counts as full size.
FULL_SIZE = 0.999


class FormationRun(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    name: str
    description: str
    formation: str  # formation file, relative to the scenario's folder
    config: str  # swarm file (with the [arena]), likewise
    seed: int = 1
    duration_s: float | None = None


def is_formation_run(data: dict[str, Any]) -> bool:
    return "formation" in data


def parse_formation_run(data: dict[str, Any], source: str) -> FormationRun:
    try:
        return FormationRun.model_validate(data)
    except ValidationError as exc:
        raise field_errors(source, exc) from None


@dataclass(frozen=True)
class FormationOutcome:
    run: FormationRun
    robots: int
    smallest_scale: float  # relative to the start's
    collisions: int
    obstacle_collisions: int
    min_obstacle_clearance_m: float
    min_separation_m: float
    full_size_error_m: float  # the largest over robots, at full size after the steady start
    shrunk_error_m: float
    largest_gap_s: float
    figure: str


def scale_and_error(trace: Path, steady_after_s: float) -> dict[str, float]:
    """From a run's trace.csv: the smallest relative scale, the largest tracking error at
    full size and while shrunk (after `steady_after_s`), and the largest gap between rows."""
    with trace.open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{trace}: no rows")
    names = [c.removesuffix("_target_x") for c in rows[0] if c.endswith("_target_x")]
    t = np.array([float(r["t"]) for r in rows])
    targets = np.array(
        [[(float(r[f"{n}_target_x"]), float(r[f"{n}_target_y"])) for n in names] for r in rows]
    )
    error = np.array([[float(r[f"{n}_error"]) for n in names] for r in rows]).max(axis=1)
    spread = np.linalg.norm(targets - targets.mean(axis=1, keepdims=True), axis=2).mean(axis=1)
    scale = spread / spread[0] if spread[0] > 1e-9 else np.ones_like(spread)
    steady = t >= steady_after_s
    full = steady & (scale > FULL_SIZE)
    shrunk = steady & ~full

    def largest(mask: np.ndarray[Any, Any]) -> float:
        return float(error[mask].max()) if mask.any() else math.nan

    return {
        "robots": float(len(names)),
        "smallest_scale": float(scale.min()),
        "full_size_error_m": largest(full),
        "shrunk_error_m": largest(shrunk),
        "largest_gap_s": float(np.diff(t).max()) if len(t) > 1 else 0.0,
    }


def run_formation(run: FormationRun, folder: Path, out: Path, figures: Path) -> FormationOutcome:
    """Run the scenario in the sim (run folder under OUT/navigation-runs/) and read it back."""
    formation, config = folder / run.formation, folder / run.config
    for what, path in (("formation", formation), ("config", config)):
        if not path.is_file():
            raise ValueError(f"{run.name}: {what}: no file {path}")
    run_dir = out / "navigation-runs" / run.name
    run_dir.mkdir(parents=True, exist_ok=True)
    opts = SimOptions(
        formation=str(formation),
        config=config,
        duration_s=run.duration_s,
        seed=run.seed,
        out=run_dir,
        live=False,
        engine="inproc",
    )
    # The in-process engine: the same agents, leader and world on a simulated clock, so the
    # figures do not depend on how busy the machine is (a starved world stalls a process
    # run for seconds and its robots lose their slots for it).
    from sim.inproc import run_inproc

    metrics = run_inproc(opts)
    return outcome_of(run, run_dir, metrics, figures)


def outcome_of(
    run: FormationRun, run_dir: Path, metrics: dict[str, Any], figures: Path
) -> FormationOutcome:
    summary = metrics["summary"]
    split = scale_and_error(run_dir / "trace.csv", float(metrics.get("steady_after_s") or 0.0))
    figure = ""
    paths_png = run_dir / "paths.png"
    if paths_png.is_file():
        figures.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(paths_png, figures / f"{run.name}.png")
        figure = f"{figures.name}/{run.name}.png"
    return FormationOutcome(
        run,
        int(split["robots"]),
        split["smallest_scale"],
        int(summary.get("collisions", 0)),
        int(summary.get("obstacle_collisions", 0)),
        _number(summary.get("min_obstacle_clearance_m")),
        _number(summary.get("min_separation_m")),
        split["full_size_error_m"],
        split["shrunk_error_m"],
        split["largest_gap_s"],
        figure,
    )


def _number(value: object) -> float:
    """A metrics.json number (null when there was nothing to measure) as a float."""
    return float(value) if isinstance(value, int | float) else math.nan


def load_run_folder(run: FormationRun, out: Path, figures: Path) -> FormationOutcome:
    """An earlier run of the scenario, read back without running it again."""
    run_dir = out / "navigation-runs" / run.name
    metrics = json.loads((run_dir / "metrics.json").read_text())
    return outcome_of(run, run_dir, metrics, figures)


def formation_verdicts(outcomes: list[FormationOutcome]) -> list[str]:
    out = []
    for o in outcomes:
        name = o.run.name
        if o.collisions or o.obstacle_collisions:
            out.append(
                f"{name}: {o.collisions} robot and {o.obstacle_collisions} obstacle collisions"
            )
        if not o.full_size_error_m <= MAX_FULL_SIZE_ERROR_M:
            out.append(
                f"{name}: error at full size {o.full_size_error_m:.3f} m "
                f"(> {MAX_FULL_SIZE_ERROR_M}; largest world stall {o.largest_gap_s:.2f} s)"
            )
        if not o.smallest_scale < FULL_SIZE:
            out.append(f"{name}: the formation never shrank")
    return out


def formation_table(outcomes: list[FormationOutcome]) -> list[str]:
    if not outcomes:
        return []

    def f(x: float, digits: int = 3) -> str:
        return "n/a" if not math.isfinite(x) else f"{x:.{digits}f}"

    lines = [
        "## Formations through a doorway",
        "",
        "Each runs in the simulated swarm's in-process engine (`swarm sim --engine inproc`:",
        "the same world, leader and agents on a simulated clock, so no figure depends on the",
        "machine's load); the leader plans the frame's path through the swarm file's map",
        "and shrinks the formation through the passage (leader/navigate.py). `scale` is the",
        "smallest, read from the targets' spread against the start's; the errors are the",
        "largest of any robot after the steady start, at full size (outside the passage; the",
        f"issue asks <= {MAX_FULL_SIZE_ERROR_M} m) and while shrunk; `stall` is the largest gap",
        "between trace rows (the world starved of CPU).",
        "",
        "| scenario | robots | scale | collisions | obstacle coll. | min obstacle clear. m | "
        "min sep. m | err full size m | err shrunk m | stall s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for o in outcomes:
        lines.append(
            f"| {o.run.name} | {o.robots} | {f(o.smallest_scale)} | {o.collisions} | "
            f"{o.obstacle_collisions} | {f(o.min_obstacle_clearance_m)} | "
            f"{f(o.min_separation_m)} | {f(o.full_size_error_m, 4)} | "
            f"{f(o.shrunk_error_m, 4)} | {f(o.largest_gap_s, 2)} |"
        )
    lines.append("")
    for o in outcomes:
        lines += [f"### {o.run.name}", "", o.run.description, ""]
        if o.figure:
            lines += [f"![{o.run.name}]({o.figure})", ""]
    return lines


def read_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path.name}: {exc}") from None
