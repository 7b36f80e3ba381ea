"""`swarm plot`: paths.png and errors.png (sim's own figure code) and a per-robot timeline.

From a recording (`run.mcap`), or from a run folder: its run.mcap if it has one, else its
trace.csv (then without the timeline, which needs the agents' modes).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from observe.recording import RecordingError
from observe.runs import RunData, all_alive_at, load_run, run_trace
from sim.metrics import Trace, summarize
from sim.rundir import COLUMNS_PER_ROBOT, write_figures, write_trace

MODE_COLOURS = {
    "informed": "#1e88e5",
    "consensus": "#43a047",
    "alone": "#fb8c00",
    "stopped": "#e53935",
}
OTHER_MODE_COLOURS = ("#8e24aa", "#00acc1", "#c0ca33", "#6d4c41", "#90a4ae")


def mode_colour(mode: str) -> str:
    if mode in MODE_COLOURS:
        return MODE_COLOURS[mode]
    return OTHER_MODE_COLOURS[sum(mode.encode()) % len(OTHER_MODE_COLOURS)]


@dataclass(frozen=True)
class PlotResult:
    files: list[Path]
    per_robot: dict[str, dict[str, Any]]
    source: Path


def read_trace_csv(path: Path) -> Trace:
    """A run folder's trace.csv back into a Trace (the columns sim.rundir writes)."""
    with path.open() as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    robots = [h.removesuffix("_x") for h in header[1:] if h.endswith("_x") and "_target" not in h]
    data = np.array([[float(v) for v in row] for row in body], dtype=np.float64).reshape(
        len(body), len(header)
    )
    per = len(COLUMNS_PER_ROBOT)
    n = len(robots)
    cols = data[:, 1:].reshape(len(body), n, per)
    return Trace(
        robots=robots,
        t=data[:, 0],
        poses=cols[:, :, 0:3],
        targets=cols[:, :, 3:5],
        errors=cols[:, :, 5],
        commands=cols[:, :, 6:8],
        applied=cols[:, :, 8:10],
    )


def mode_spans(samples: list[tuple[float, str]]) -> list[tuple[float, float, str]]:
    """(start, end, mode) runs of one mode, from per-message (stamp, mode) samples."""
    spans: list[tuple[float, float, str]] = []
    for k, (stamp, mode) in enumerate(samples):
        end = samples[k + 1][0] if k + 1 < len(samples) else stamp
        if spans and spans[-1][2] == mode:
            spans[-1] = (spans[-1][0], end, mode)
        else:
            spans.append((stamp, end, mode))
    return spans


def write_timeline(path: Path, run: RunData, t0: float) -> Path | None:
    """Each robot's mode over time (coloured bars), when it was not alive, and stop reasons."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.patches import Patch
    except ImportError:
        return None
    robots = run.robots
    fig, ax = plt.subplots(figsize=(10, 1.2 + 0.6 * max(len(robots), 1)))
    t_last = max(
        [s[-1][0] for s in run.modes.values() if s]
        + [s[-1][0] for s in run.statuses.values() if s]
        + [t0]
    )
    seen: set[str] = set()
    for row, robot in enumerate(robots):
        for start, end, mode in mode_spans(run.modes.get(robot, [])):
            colour = mode_colour(mode)
            ax.broken_barh([(start - t0, max(end - start, 1e-3))], (row - 0.35, 0.7), color=colour)
            seen.add(mode)
        down = None
        for at, alive in run.alive.get(robot, []):
            if not alive and down is None:
                down = at
            elif alive and down is not None:
                ax.broken_barh([(down - t0, at - down)], (row - 0.45, 0.9), color="k", alpha=0.25)
                down = None
        if down is not None:
            ax.broken_barh([(down - t0, t_last - down)], (row - 0.45, 0.9), color="k", alpha=0.25)
        last_reason = ""
        shown = 0
        for stamp, fields in run.statuses.get(robot, []):
            reason = str(fields.get("stop_reason", ""))
            if reason and reason != last_reason:
                ax.plot([stamp - t0], [row], "v", color="k", ms=4)
                ax.annotate(
                    reason[:40],
                    (stamp - t0, row + 0.12 + 0.18 * (shown % 2)),
                    fontsize=6,
                    va="bottom",
                )
                shown += 1
            last_reason = reason
    ax.set_yticks(range(len(robots)), robots)
    ax.set_ylim(-0.7, len(robots) - 0.3 + 0.5)
    ax.set_xlabel("t [s]")
    ax.set_title("mode per robot (agent state); grey: not alive; ▼ stop reason", fontsize=9)
    handles = [Patch(color=mode_colour(m), label=m) for m in sorted(seen)]
    handles.append(Patch(color="k", alpha=0.25, label="not alive"))
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot(source: Path, out: Path | None = None) -> PlotResult:
    """Figures for a recording or run folder into `out` (default: beside the source)."""
    if source.is_dir():
        mcap_path = source / "run.mcap"
        out = out or source
        if not mcap_path.exists():
            trace_path = source / "trace.csv"
            if not trace_path.exists():
                raise RecordingError(f"{source}: neither run.mcap nor trace.csv")
            trace = read_trace_csv(trace_path)
            out.mkdir(parents=True, exist_ok=True)
            title = _folder_title(source)
            files = write_figures(out, trace, title)
            return PlotResult(files, _errors(trace), trace_path)
        source = mcap_path
    out = out or source.parent
    out.mkdir(parents=True, exist_ok=True)
    run = load_run(source)
    trace = run_trace(run)
    title = run.formation_name or "run"
    files = write_figures(out, trace, title)
    start = trace_origin(run)
    timeline = write_timeline(out / "timeline.png", run, start)
    if timeline is not None:
        files.append(timeline)
    write_trace(out / "plot-trace.csv", trace)
    files.append(out / "plot-trace.csv")
    per_robot = _errors(trace)
    (out / "plot-errors.json").write_text(json.dumps(per_robot, indent=2) + "\n")
    files.append(out / "plot-errors.json")
    return PlotResult(files, per_robot, source)


def trace_origin(run: RunData) -> float:
    """The time t = 0 of run_trace's trace (when all were alive, else the first sample)."""
    begin = all_alive_at(run, [*run.robots, "leader"])
    if begin is not None:
        return begin
    samples = run.truth or run.frames
    return samples[0][0] if samples else 0.0


def _folder_title(folder: Path) -> str:
    try:
        return str(json.loads((folder / "metrics.json").read_text())["formation"])
    except (OSError, ValueError, KeyError):
        return folder.name


def _errors(trace: Trace) -> dict[str, dict[str, Any]]:
    duration = float(trace.t[-1]) if len(trace.t) else 0.0
    summary = summarize(trace, "", duration, 0.0, duration / 2, {})
    per_robot: dict[str, dict[str, Any]] = summary["per_robot"]
    return per_robot
