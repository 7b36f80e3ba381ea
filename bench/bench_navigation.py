"""Navigation among obstacles: the planners on the bench scenarios (bench/scenarios/nav-*.toml).

Run: `python bench/bench_navigation.py`; writes bench/results/navigation.md and a figure per
scenario in bench/results/navigation/. For each scenario: the planned path's length against
the visibility-graph shortest (nav.visibility, an independent reference), its minimum
clearance, the planning time, and a closed-loop drive of the retimed trajectory by the agent's
own tracker (agent.tracking) on an exact unicycle with the Burger's wheel limits, with the
arena solid as in the sim world (sim.obstacles): time to goal, tracking error, final error
and obstacle contacts. Target (issue 13): A* on a 10 m x 10 m map at 5 cm in <= 50 ms.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.tracking import TrackerState, TrackGains, limit, track
from nav import astar, potential
from nav.map import ObstacleMap, build_grid
from nav.paths import PathSamples, smooth
from nav.quintic import MotionLimits, Trajectory, retime
from nav.scenario import NavScenario, parse_scenario
from nav.visibility import shortest_path
from sim.obstacles import Bumpers
from swarm.config import TrajectoryGains
from swarm.geometry import BURGER, FloatArray, unicycle_step

HERE = Path(__file__).resolve().parent
SCENARIOS = HERE / "scenarios"
RESULT = HERE / "results" / "navigation.md"
FIGURES = HERE / "results" / "navigation"
TARGET_MS = 50.0
CONTROL_DT = 0.02
PLANT_SUBSTEPS = 4
REPEATS = 15
LIMITS = MotionLimits()


@dataclass
class Outcome:
    scenario: NavScenario
    status: str
    reason: str
    length_m: float = math.nan
    shortest_m: float = math.nan
    min_clearance_m: float = math.nan
    plan_ms: tuple[float, float] = (math.nan, math.nan)  # median, min
    grid_ms: float = math.nan
    search_ms: float = math.nan
    expanded: int = 0
    drive: dict[str, float] = field(default_factory=dict)
    figure: str = ""


def timed(fn: Callable[[], object], repeats: int = REPEATS) -> tuple[float, float]:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t0) * 1e3)
    # The minimum is the run least disturbed by the other processes on a shared machine.
    return float(np.median(samples)), float(np.min(samples))


def drive(
    traj: Trajectory, obstacles: ObstacleMap, scenario: NavScenario
) -> tuple[dict[str, float], FloatArray]:
    """The agent's tracker following `traj` on a unicycle in a solid arena, noiseless."""
    gains = TrajectoryGains()
    g = TrackGains(gains.k_position, gains.k_heading, gains.hold_enter_m, gains.hold_exit_m)
    bumpers = Bumpers(scenario.arena, BURGER.robot_radius_m)
    bumpers.map = obstacles  # the standing robots are solid too
    heading = traj.heading
    vd = np.column_stack([traj.v * np.cos(heading), traj.v * np.sin(heading)])
    ad = np.column_stack([np.gradient(vd[:, 0], traj.t), np.gradient(vd[:, 1], traj.t)])
    pose = np.array([*scenario.start_xy, scenario.start_heading])
    state = TrackerState()
    previous = (0.0, 0.0)
    trail = [pose.copy()]
    errors = []
    settle = traj.duration_s + 10.0
    t = 0.0
    arrived_at = math.nan
    goal = np.array(scenario.goal_xy)
    while t <= settle:
        k = min(int(np.searchsorted(traj.t, t)), len(traj.t) - 1)
        p_d = np.array([traj.x[k], traj.y[k]])
        errors.append(float(np.hypot(*(p_d - pose[:2]))))
        v, w, state = track(pose, p_d, vd[k], ad[k], g, state)
        v, w = limit(v, w, previous, CONTROL_DT, BURGER, 1.0, 8.0)
        previous = (v, w)
        h = CONTROL_DT / PLANT_SUBSTEPS
        for _ in range(PLANT_SUBSTEPS):
            before = pose.copy()
            x, y, theta = (float(c) for c in pose)
            pose = np.array(unicycle_step(x, y, theta, v, w, h), dtype=np.float64)
            pose = bumpers.guard(before[None, :], pose[None, :])[0]
        trail.append(pose.copy())
        t += CONTROL_DT
        if math.isnan(arrived_at) and t >= traj.duration_s and np.hypot(*(goal - pose[:2])) < 0.02:
            arrived_at = t
    xy = np.array(trail)[:, :2]
    body = obstacles.clearance(xy) - BURGER.robot_radius_m
    return {
        "planned_s": traj.duration_s,
        "arrived_s": arrived_at,
        "final_error_m": float(np.hypot(*(goal - pose[:2]))),
        "max_tracking_error_m": float(max(errors)),
        "contacts": float(bumpers.contacts),
        "min_body_clearance_m": float(body.min()),
    }, xy


def load(name: str) -> NavScenario:
    path = SCENARIOS / f"{name}.toml"
    return parse_scenario(tomllib.loads(path.read_text()), path.name)


def figure_axes(scenario: NavScenario, title: str) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.rundir import draw_arena

    fig, ax = plt.subplots(figsize=(6.5, 6.2))
    draw_arena(ax, scenario.arena)
    from matplotlib.patches import Circle

    for k, (x, y) in enumerate(scenario.robots):
        ax.add_patch(Circle((x, y), BURGER.robot_radius_m, fc="tab:orange", ec="k", alpha=0.6))
        ax.annotate(f"robot {k + 2}", (x, y + 0.13), ha="center", fontsize=7)
    ax.plot(*scenario.start_xy, "o", color="k", mfc="none", ms=8, label="start")
    ax.plot(*scenario.goal_xy, "*", color="k", ms=11, label="goal")
    ax.set_aspect("equal")
    ax.set_xlim(scenario.arena.x_min - 0.1, scenario.arena.x_max + 0.1)
    ax.set_ylim(scenario.arena.y_min - 0.1, scenario.arena.y_max + 0.1)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.25)
    return fig, ax


def save(fig: Any, name: str) -> str:
    import matplotlib.pyplot as plt

    FIGURES.mkdir(parents=True, exist_ok=True)
    out = FIGURES / f"{name}.png"
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return f"navigation/{name}.png"


def run_astar(s: NavScenario) -> Outcome:
    m = s.obstacles()
    grid_ms, _ = timed(lambda: build_grid(m, s.resolution_m, s.inflation_m), 5)
    grid = build_grid(m, s.resolution_m, s.inflation_m)
    result = astar.plan(m, s.start_xy, s.goal_xy, s.inflation_m, grid=grid)
    if not result.ok or result.path is None:
        return Outcome(s, "failed", result.reason)
    plan_ms = timed(lambda: astar.plan(m, s.start_xy, s.goal_xy, s.inflation_m, grid=grid))
    cells = (grid.cell_of(*result.grid_path[1]), grid.cell_of(*result.grid_path[-2]))
    search_ms, _ = timed(lambda: astar.search(grid, *cells))
    ref = shortest_path(m, s.start_xy, s.goal_xy, s.inflation_m)
    traj = retime(result.path, LIMITS, s.start_heading, s.goal_heading)
    stats, trail = drive(traj, m, s)
    fig, ax = figure_axes(
        s, f"{s.name}: A* (inflation {s.inflation_m:.3f} m, grid {s.resolution_m} m)"
    )
    blocked = np.ma.masked_where(~grid.blocked, grid.blocked.astype(float))
    ax.imshow(
        blocked,
        origin="lower",
        extent=(
            grid.origin[0] - grid.resolution / 2,
            grid.origin[0] + (grid.shape[1] - 0.5) * grid.resolution,
            grid.origin[1] - grid.resolution / 2,
            grid.origin[1] + (grid.shape[0] - 0.5) * grid.resolution,
        ),
        cmap="Greys",
        alpha=0.25,
        vmin=0,
        vmax=1.5,
    )
    ax.plot(
        result.grid_path[:, 0], result.grid_path[:, 1], ":", color="0.5", lw=1, label="A* grid path"
    )
    ax.plot(result.path.x, result.path.y, "-", color="tab:blue", lw=2, label="shortened + filleted")
    ax.plot(
        ref.points[:, 0],
        ref.points[:, 1],
        "--",
        color="tab:green",
        lw=1.2,
        label="visibility-graph shortest",
    )
    ax.plot(
        trail[:, 0], trail[:, 1], "-", color="tab:red", lw=0.8, label="robot (tracker, simulated)"
    )
    ax.legend(fontsize=7, loc="lower right")
    return Outcome(
        s,
        "planned",
        result.reason,
        result.path.length_m,
        ref.length_m,
        float(m.clearance(result.path.points).min()),
        plan_ms,
        grid_ms,
        search_ms,
        result.expanded,
        stats,
        save(fig, s.name),
    )


def potential_image(
    ax: Any, m: ObstacleMap, s: NavScenario, params: potential.PotentialParams
) -> None:
    """The field's potential U on a grid (report fig. 3.19's colouring), clipped for contrast."""
    xs = np.linspace(s.arena.x_min, s.arena.x_max, 161)
    ys = np.linspace(s.arena.y_min, s.arena.y_max, 161)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    goal = np.array(s.goal_xy)
    u_att = params.attraction * np.hypot(*(pts - goal).T)
    surface = np.maximum(m.clearance(pts) - BURGER.robot_radius_m, 1e-3)
    u_rep = np.where(
        surface < params.influence_m,
        0.5 * params.repulsion * (1 / surface - 1 / params.influence_m) ** 2,
        0.0,
    )
    u = np.minimum(u_att + u_rep, float(np.percentile(u_att, 95)) * 1.5)
    ax.contourf(gx, gy, u.reshape(gx.shape), levels=30, cmap="Blues_r", alpha=0.55)


def run_potential(s: NavScenario, compare: FloatArray | None = None) -> tuple[Outcome, FloatArray]:
    m = s.obstacles()
    params = potential.PotentialParams()
    r = potential.plan(m, s.start_xy, s.goal_xy, BURGER.robot_radius_m, params)
    plan_ms = timed(
        lambda: potential.plan(m, s.start_xy, s.goal_xy, BURGER.robot_radius_m, params), 5
    )
    ref = shortest_path(m, s.start_xy, s.goal_xy, BURGER.robot_radius_m)
    fig, ax = figure_axes(s, f"{s.name}: potential field ({r.status})")
    potential_image(ax, m, s, params)
    if compare is not None:
        ax.plot(compare[:, 0], compare[:, 1], ":", color="0.3", lw=1.2, label="case one's path")
    ax.plot(r.path[:, 0], r.path[:, 1], "-", color="tab:blue", lw=2, label="potential field path")
    ax.plot(
        ref.points[:, 0],
        ref.points[:, 1],
        "--",
        color="tab:green",
        lw=1.2,
        label="visibility-graph shortest",
    )
    stats: dict[str, float] = {}
    if r.arrived:
        path = smooth(r.path, m, BURGER.robot_radius_m, max_radius_m=0.2)
        traj = retime(path, LIMITS, s.start_heading, s.goal_heading)
        stats, trail = drive(traj, m, s)
        ax.plot(
            trail[:, 0],
            trail[:, 1],
            "-",
            color="tab:red",
            lw=0.8,
            label="robot (tracker, simulated)",
        )
    else:
        assert r.stuck_at is not None
        ax.plot(*r.stuck_at, "X", color="red", ms=12, label="stuck (reported)")
        ax.annotate(
            "\n".join(_wrap(r.reason, 60)),
            (0.02, 0.02),
            xycoords="axes fraction",
            fontsize=7,
            color="darkred",
        )
    ax.legend(fontsize=7, loc="upper left")
    out = Outcome(
        s,
        r.status,
        r.reason,
        potential.path_length(r),
        ref.length_m,
        potential.min_clearance(m, r) - BURGER.robot_radius_m,
        plan_ms,
        drive=stats,
        figure=save(fig, s.name),
    )
    return out, r.path


def _wrap(text: str, width: int) -> list[str]:
    lines, line = [], ""
    for word in text.split():
        if len(line) + len(word) + 1 > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    return [*lines, line]


def run_quintic(s: NavScenario) -> Outcome:
    import matplotlib.pyplot as plt

    m = s.obstacles()
    pts = np.array([s.start_xy, s.goal_xy])
    path: PathSamples = smooth(pts, m, BURGER.robot_radius_m)
    plan_ms = timed(
        lambda: retime(
            smooth(pts, m, BURGER.robot_radius_m), LIMITS, s.start_heading, s.goal_heading
        )
    )
    traj = retime(path, LIMITS, s.start_heading, s.goal_heading)
    stats, trail = drive(traj, m, s)
    fig, axes = plt.subplots(2, 2, figsize=(9, 6.5))
    a = axes[0, 0]
    a.plot(traj.x, traj.y, "-", color="tab:blue", lw=2, label="planned")
    a.plot(trail[:, 0], trail[:, 1], "-", color="tab:red", lw=0.8, label="robot (simulated)")
    a.plot(*s.start_xy, "o", color="k", mfc="none")
    a.plot(*s.goal_xy, "*", color="k", ms=10)
    a.set_aspect("equal")
    a.set_title("path", fontsize=9)
    a.legend(fontsize=7)
    axes[0, 1].plot(traj.t, traj.x, label="x")
    axes[0, 1].plot(traj.t, traj.y, label="y")
    axes[0, 1].set_title("position [m]", fontsize=9)
    axes[0, 1].legend(fontsize=7)
    axes[1, 0].plot(traj.t, traj.v, label="v [m/s]")
    axes[1, 0].plot(
        traj.t,
        np.abs(traj.v) + np.abs(traj.w) * BURGER.wheel_separation_m / 2,
        ":",
        label="outer rim speed [m/s]",
    )
    axes[1, 0].axhline(
        BURGER.max_wheel_speed_mps * LIMITS.margin,
        color="k",
        lw=0.8,
        ls="--",
        label="0.8 x wheel limit",
    )
    axes[1, 0].set_title("speeds", fontsize=9)
    axes[1, 0].legend(fontsize=7)
    axes[1, 1].plot(traj.t, np.degrees(np.unwrap(traj.heading)), label="heading [deg]")
    axes[1, 1].set_title("turning angle (eq. 3.19, and the turns in place)", fontsize=9)
    for a in axes.ravel():
        a.grid(alpha=0.3)
    for a in axes[1]:
        a.set_xlabel("t [s]")
    fig.suptitle(f"{s.name}: quintic point to point", fontsize=10)
    return Outcome(
        s,
        "planned",
        "straight line, quintic in arc length, quintic turns",
        path.length_m,
        math.dist(s.start_xy, s.goal_xy),
        float(m.clearance(path.points).min()) - BURGER.robot_radius_m,
        plan_ms,
        drive=stats,
        figure=save(fig, s.name),
    )


def fmt(x: float, digits: int = 3) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


COLUMNS = (
    "scenario",
    "planner",
    "result",
    "length",
    "vs shortest",
    "min clear.",
    "plan ms",
    "grid ms",
    "search ms",
    "cells",
    "planned s",
    "arrived s",
    "final err m",
    "max track err m",
    "contacts",
)


def report(outcomes: list[Outcome], load_avg: tuple[float, float, float]) -> str:
    lines = [
        "# Navigation among obstacles",
        "",
        "`python bench/bench_navigation.py` on bench/scenarios/nav-*.toml (issue 13).",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {sys.version.split()[0]}, "
        f"load average at start {load_avg[0]:.1f} (the machine is shared: times are upper bounds).",
        "",
        "Lengths in m; `vs shortest` is the planned length over the visibility-graph shortest",
        "collision-free path at the same clearance (nav/visibility.py, an independent reference);",
        "`min clear.` is the smallest exact clearance of the densely sampled (1 cm) path: from the",
        "robot's centre for A* (>= the inflation radius is required), from the robot's disc for",
        "the potential field and the quintic. `plan` is the median (min) over repeated runs of",
        "the whole planner; for A* it excludes the grid (built once per map, `grid ms`) and",
        "`search ms` is the A* search alone, median (the rest is line of sight and fillets).",
        "The drive is the agent's tracker (agent/tracking.py) following the retimed trajectory on",
        "an exact unicycle with the Burger's wheel limits and solid obstacles, noiseless, 50 Hz.",
        "",
        "| " + " | ".join(COLUMNS) + " |",
        "| " + " | ".join("---" for _ in COLUMNS) + " |",
    ]
    for o in outcomes:
        d = o.drive
        contacts = int(d["contacts"]) if "contacts" in d else ""
        lines.append(
            f"| {o.scenario.name} | {o.scenario.planner} | {o.status} | {fmt(o.length_m)} | "
            f"{fmt(o.length_m / o.shortest_m, 4)} | {fmt(o.min_clearance_m)} | "
            f"{fmt(o.plan_ms[0], 1)} ({fmt(o.plan_ms[1], 1)}) | {fmt(o.grid_ms, 1)} | "
            f"{fmt(o.search_ms, 1)} | {o.expanded or ''} | "
            f"{fmt(d.get('planned_s', math.nan), 1)} | {fmt(d.get('arrived_s', math.nan), 1)} | "
            f"{fmt(d.get('final_error_m', math.nan), 4)} | "
            f"{fmt(d.get('max_tracking_error_m', math.nan))} | {contacts} |"
        )
    lines += ["", "## Scenarios", ""]
    for o in outcomes:
        lines += [
            f"### {o.scenario.name}",
            "",
            o.scenario.description,
            "",
            f"Result: {o.reason}.",
            "",
        ]
        if o.figure:
            lines += [f"![{o.scenario.name}]({o.figure})", ""]
    return "\n".join(lines) + "\n"


def main() -> None:
    argparse.ArgumentParser(
        description="The navigation scenarios of bench/scenarios/nav-*.toml; writes "
        "bench/results/navigation.md and a figure per scenario."
    ).parse_args()
    load_avg = os.getloadavg()
    outcomes: list[Outcome] = []
    outcomes.append(run_quintic(load("nav-quintic")))
    for name in ("nav-astar", "nav-astar-10m"):
        outcomes.append(run_astar(load(name)))
    first, path_one = run_potential(load("nav-potential-case1"))
    outcomes.append(first)
    outcomes.append(run_potential(load("nav-potential-case2"), compare=path_one)[0])
    outcomes.append(run_potential(load("nav-potential-trap"))[0])
    text = report(outcomes, load_avg)
    RESULT.write_text(text)
    print(text)
    ten = next(o for o in outcomes if o.scenario.name == "nav-astar-10m")
    print(
        f"A* 10 m x 10 m at 5 cm: median {ten.plan_ms[0]:.1f} ms, min {ten.plan_ms[1]:.1f} ms "
        f"(target {TARGET_MS:.0f} ms)"
    )


if __name__ == "__main__":
    main()
