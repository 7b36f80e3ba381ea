"""Writes the run folder: metrics.json, trace.csv and the figures (paths.png, errors.png).

trace.csv columns (one row per ground-truth sample, 100 Hz): `t` seconds since the run
started, then for each robot R: `R_x`, `R_y`, `R_yaw` (true pose, m and rad), `R_target_x`,
`R_target_y` (target from the leader's true xi_d), `R_error` (J_i, m), `R_v`, `R_w` (last
command sent by the agent), `R_applied_v`, `R_applied_w` (what the world's wheels did).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any, Literal

from sim.metrics import SETTLE_TOLERANCE_M, Trace, obstacle_contacts
from swarm.config import ArenaSection
from swarm.geometry import BURGER

LEGEND_MAX_ROBOTS = 16  # figures of larger swarms name no robot
COLUMNS_PER_ROBOT = (
    "x",
    "y",
    "yaw",
    "target_x",
    "target_y",
    "error",
    "v",
    "w",
    "applied_v",
    "applied_w",
)


def write_trace(path: Path, trace: Trace) -> None:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["t"] + [f"{r}_{c}" for r in trace.robots for c in COLUMNS_PER_ROBOT])
        for k in range(len(trace.t)):
            row: list[float] = [round(float(trace.t[k]), 4)]
            for i in range(len(trace.robots)):
                row += [float(v) for v in trace.poses[k, i]]
                row += [float(v) for v in trace.targets[k, i]]
                row.append(float(trace.errors[k, i]))
                row += [float(v) for v in trace.commands[k, i]]
                row += [float(v) for v in trace.applied[k, i]]
            writer.writerow([f"{v:.5g}" if isinstance(v, float) else v for v in row])


def write_metrics(path: Path, metrics: dict[str, Any]) -> None:
    path.write_text(json.dumps(metrics, indent=2) + "\n")


def draw_arena(ax: Any, arena: ArenaSection) -> None:
    """The arena's bounds (dotted) and its obstacles (grey), on a matplotlib axis."""
    from matplotlib.patches import Circle, Polygon, Rectangle

    ax.add_patch(
        Rectangle(
            (arena.x_min, arena.y_min),
            arena.x_max - arena.x_min,
            arena.y_max - arena.y_min,
            fill=False,
            ls=":",
            lw=1,
            ec="0.3",
        )
    )
    for c in arena.circles:
        ax.add_patch(Circle(c.center, c.radius_m, fc="0.75", ec="0.4", lw=0.8))
    for p in arena.polygons:
        ax.add_patch(Polygon(p.points, closed=True, fc="0.75", ec="0.4", lw=0.8))


def write_figures(
    out: Path,
    trace: Trace,
    title: str,
    arena: ArenaSection | None = None,
    robot_radius_m: float = BURGER.robot_radius_m,
) -> list[Path]:
    """paths.png and errors.png, like the report's figures; skipped without matplotlib.

    With an arena, paths.png also shows its bounds, its obstacles and a red cross where a
    robot began touching one (sim.metrics.obstacle_contacts).
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    # A legend of a large swarm's names says nothing, and its "best" placement tests every
    # vertex of every line: 100 robots' figures took 3.7 CPU s with one, 0.9 without.
    named = len(trace.robots) <= LEGEND_MAX_ROBOTS
    legend_at: Literal["best", "upper right"] = "best" if named else "upper right"
    fig, ax = plt.subplots(figsize=(6.5, 6))
    if arena is not None:
        draw_arena(ax, arena)
        hits = obstacle_contacts(trace, arena, robot_radius_m).episodes
        if hits:
            xs, ys = [h[2] for h in hits], [h[3] for h in hits]
            ax.plot(xs, ys, "x", color="red", ms=10, mew=2, label=f"obstacle contact ({len(hits)})")
    for i, name in enumerate(trace.robots):
        c = colours[i % len(colours)]
        ax.plot(trace.targets[:, i, 0], trace.targets[:, i, 1], "--", color=c, lw=1, alpha=0.7)
        label = name if named else None
        ax.plot(trace.poses[:, i, 0], trace.poses[:, i, 1], "-", color=c, lw=1.6, label=label)
        if len(trace.t):
            ax.plot(*trace.poses[0, i, :2], "o", color=c, mfc="none")
            ax.plot(*trace.poses[-1, i, :2], "s", color=c)
            ax.plot(*trace.targets[-1, i], "x", color="k", ms=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{title}: paths (solid), targets (dashed); o start, ■ end, × final target")
    ax.title.set_fontsize(9)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[1]:
        ax.legend(fontsize=8, loc=legend_at)
    paths = out / "paths.png"
    fig.tight_layout()
    fig.savefig(paths, dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    for i, name in enumerate(trace.robots):
        ax.plot(trace.t, trace.errors[:, i], lw=1.2, label=name if named else None)
    ax.axhline(SETTLE_TOLERANCE_M, color="k", ls=":", lw=1, label="settle band 0.05 m")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("J_i(t) = |r_i^d - r_i| [m]")
    ax.set_title(f"{title}: position error per robot (report eq. 4.1)")
    ax.set_yscale("symlog", linthresh=0.01)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc=legend_at)
    errors = out / "errors.png"
    fig.tight_layout()
    fig.savefig(errors, dpi=120)
    plt.close(fig)
    return [paths, errors]


def write_run_folder(
    out: Path,
    metrics: dict[str, Any],
    trace: Trace,
    title: str,
    figures: bool = True,
    arena: ArenaSection | None = None,
    robot_radius_m: float = BURGER.robot_radius_m,
) -> None:
    """metrics.json, trace.csv and (unless `figures` is off) the figures into `out`."""
    write_metrics(out / "metrics.json", metrics)
    write_trace(out / "trace.csv", trace)
    if figures:
        write_figures(out, trace, title, arena=arena, robot_radius_m=robot_radius_m)
