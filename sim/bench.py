"""`swarm bench formations`: the report's seven formations, its scheme against ours.

Each formation runs twice in the simulated swarm (real agent processes over Zenoh):
- `report`: step-wise leader updates, the move-to-pose controller with the report's gains
  (k_rho 0.8, k_alpha 5, k_beta -2.5; tolerances 0.1 m and 5 deg), 10 Hz control;
- `ours`: continuous reference, feasibility retiming, the feed-forward tracker, 50 Hz.
Both see the same starts, graph, noise seed and duration. The result is one Markdown table
next to the report's own figures, and one comparison figure per formation.
"""

from __future__ import annotations

import asyncio
import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from sim.orchestrator import SimOptions, run_sim
from swarm.config import default_config
from swarm.progress import Progress

FORMATIONS = (
    "f1-circle",
    "f2-line",
    "f3-line-shift",
    "f4-rotating-circle",
    "f5-rotating-line",
    "f6-spiral",
    "f7-flower",
)

# A longer wait between the world's 100 Hz ground-truth samples means it lost real time.
WORLD_STALL_S = 0.1

# What the report measured on its four TurtleBot3s (chapter 4.3), quoted for comparison.
REPORT_FIGURES = {
    "f1-circle": "all within the 0.1 m tolerance after 16 s",
    "f2-line": "similar to formation 1 (straight paths to the goals)",
    "f3-line-shift": "similar to formation 1; a mocap dropout at 5-8 s",
    "f4-rotating-circle": "errors converge to about 0.4 m; spikes at every 3 s update",
    "f5-rotating-line": "up to 2.5 m (outer robot); robots cannot keep the line",
    "f6-spiral": "errors grow until the second-last checkpoint",
    "f7-flower": "robots cannot turn the cusps; errors grow",
}


@dataclass(frozen=True)
class Variant:
    name: str
    control: dict[str, Any]
    leader_args: tuple[str, ...]


VARIANTS = (
    Variant(
        "report",
        # The report's eq. 3.35 as written: the leader's term weighs as much as a neighbour's.
        {"rate_hz": 10.0, "tracker": "move_to_pose", "leader_weight": 1.0, "self_weight": 1.0},
        ("--mode", "step"),
    ),
    Variant("ours", {"rate_hz": 50.0, "tracker": "trajectory"}, ("--mode", "continuous")),
)


def _row(formation: str, variant: str, m: dict[str, Any]) -> str:
    s = m["summary"]

    def f(x: Any, digits: int = 3) -> str:
        # + 0.0 turns a -0.0 (a settle time a hair before the window) into 0.0.
        return "-" if x is None else f"{round(x, digits) + 0.0:.{digits}f}"

    return (
        f"| {formation} | {variant} | {f(s['rms_error_m'])} | {f(s['steady_max_error_m'])} | "
        f"{f(s['final_error_max_m'])} | {f(s['settle_time_s'], 1)} | {m['duration_s']:.0f} | "
        f"{f(s['min_separation_m'])} | {f(s['max_speed_mps'])} |"
    )


def _read_trace(path: Path) -> tuple[list[str], np.ndarray, dict[str, np.ndarray]]:
    with path.open() as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    robots = sorted({h.rsplit("_", 1)[0] for h in header[1:] if h.endswith("_error")})
    cols = {h: data[:, i] for i, h in enumerate(header)}
    return robots, data[:, 0], cols


def comparison_figure(formation: str, runs: dict[str, Path], out: Path) -> Path | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, axes = plt.subplots(2, len(runs), figsize=(6 * len(runs), 9), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (variant, run) in enumerate(runs.items()):
        robots, t, c = _read_trace(run / "trace.csv")
        ax = axes[0][k]
        for i, r in enumerate(robots):
            col = colours[i % len(colours)]
            ax.plot(c[f"{r}_target_x"], c[f"{r}_target_y"], "--", color=col, lw=1, alpha=0.6)
            ax.plot(c[f"{r}_x"], c[f"{r}_y"], "-", color=col, lw=1.4, label=r)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_title(f"{formation} [{variant}]: paths (solid), targets (dashed)", fontsize=9)
        ax.legend(fontsize=7)
        ax = axes[1][k]
        for i, r in enumerate(robots):
            ax.plot(t, c[f"{r}_error"], lw=1, color=colours[i % len(colours)], label=r)
        ax.set_yscale("symlog", linthresh=0.01)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("J_i(t) [m]")
        ax.grid(alpha=0.3)
        ax.set_title(f"{formation} [{variant}]: position error (eq. 4.1)", fontsize=9)
    fig.tight_layout()
    path = out / f"{formation}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def run_bench(
    out: Path,
    formations: Sequence[str] = FORMATIONS,
    seed: int = 3,
    duration_s: float | None = None,
    reuse: bool = False,
) -> Path:
    """Run every formation in both variants (or, with `reuse`, read earlier runs' metrics)."""
    out.mkdir(parents=True, exist_ok=True)
    runs_dir = out / "formations-runs"
    figures = out / "formations"
    figures.mkdir(exist_ok=True)
    lines = [
        "# The report's seven formations: its scheme against ours",
        "",
        "Made by `swarm bench formations` (sim/bench.py): every formation runs in the simulated",
        "swarm (router, world, leader and one agent process per robot over Zenoh on 127.0.0.1),",
        "once as the report ran it (`report`: step-wise leader updates, move-to-pose with",
        "k_rho 0.8, k_alpha 5, k_beta -2.5 and the 0.1 m / 5 deg tolerances, 10 Hz) and once",
        "ours (continuous reference retimed to the Burger's limits, feed-forward tracker,",
        "50 Hz). Same starts, graph, pose noise (2 mm) and seed for both. Errors are J_i(t)",
        "(eq. 4.1) from ground truth against the leader's true reference; `steady max` is the",
        "largest error over the second half of the run; `final` the worst robot at the end.",
        "",
        "| formation | config | rms [m] | steady max [m] | final [m] | settle [s] | "
        "duration [s] | min sep [m] | max speed [m/s] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    notes: dict[str, list[str]] = {}
    stalls: list[str] = []
    progress = Progress("bench formations", len(formations) * len(VARIANTS), unit="runs")
    for f_index, formation in enumerate(formations):
        runs: dict[str, Path] = {}
        for v_index, variant in enumerate(VARIANTS):
            progress.update(f_index * len(VARIANTS) + v_index)
            run = runs_dir / f"{formation}-{variant.name}"
            run.mkdir(parents=True, exist_ok=True)
            cfg = default_config(4)
            cfg["control"] = dict(variant.control)
            cfg_path = run.parent / f"{formation}-{variant.name}.toml"
            cfg_path.write_text(tomli_w.dumps(cfg))
            done = run / "metrics.json"
            if reuse and done.exists():
                metrics = json.loads(done.read_text())
                runs[variant.name] = run
                lines.append(_row(formation, variant.name, metrics))
                if variant.name == "ours":
                    notes[formation] = list(metrics.get("notes", []))
                continue
            metrics = asyncio.run(
                run_sim(
                    SimOptions(
                        formation=formation,
                        config=cfg_path,
                        duration_s=duration_s,
                        seed=seed,
                        out=run,
                        leader_args=list(variant.leader_args),
                        live=False,
                        figures=False,
                    )
                )
            )
            runs[variant.name] = run
            lines.append(_row(formation, variant.name, metrics))
            gap = metrics["summary"].get("world_max_gap_s")
            if gap is not None and gap > WORLD_STALL_S:
                stalls.append(f"- {formation} {variant.name}: no ground truth for {gap:.2f} s")
            if variant.name == "ours":  # the retiming notes of the continuous reference
                notes[formation] = list(metrics.get("notes", []))
        comparison_figure(formation, runs, figures)
    progress.close()
    if stalls:
        lines += ["", "## Runs where the simulated world fell behind real time", ""]
        lines += [
            "The machine was too busy: the world stalled (longest wait between ground-truth",
            "samples below), the agents may have stopped for want of poses while the reference",
            "ran on, and the row measures the machine rather than the controller. Run again",
            "on an idle machine.",
            "",
            *stalls,
        ]
    lines += ["", "## The report's own figures (chapter 4.3, four real TurtleBot3s)", ""]
    lines += [f"- {f}: {REPORT_FIGURES.get(f, '-')}" for f in formations]
    lines += ["", "## What the leader did to keep every robot within its limits", ""]
    for f in formations:
        for n in notes.get(f) or ["no retiming needed"]:
            lines.append(f"- {f}: {n.removeprefix(f + ': ')}")
    lines += ["", "## Figures", ""]
    lines += [
        f"- `formations/{f}.png`: paths and errors, report (left) and ours (right)"
        for f in formations
    ]
    report = out / "formations.md"
    report.write_text("\n".join(lines) + "\n")
    return report
