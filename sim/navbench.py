"""`swarm bench navigation`: the planners on the navigation scenarios (bench/scenarios/nav-*.toml).

For each scenario: the planned path's length against the visibility-graph shortest
(nav.visibility, an independent reference), its minimum clearance, the planning time, and a
closed-loop drive of the retimed trajectory by the agent's own tracker (agent.tracking, the
one pure agent module the sim may import) on an exact unicycle with the Burger's wheel limits,
with the arena solid as in the sim world (sim.obstacles): time to goal, tracking error, final
error and obstacle contacts. The potential field's figures shade its potential and mark
where it reported being stuck. Writes OUT/navigation.md and a figure per scenario in
OUT/navigation/ (figures need matplotlib, the `figures` extra). Target (issue 13): A* on a
10 m x 10 m map at 5 cm in <= 50 ms, grid included.

About 600 lines, on purpose in one file: it is one benchmark, read top to bottom as one
(each planner's run draws its own figure and feeds the one report), and only its
command in sim/cli.py imports it.
"""

from __future__ import annotations

import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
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
from sim.navformations import (
    MAX_FULL_SIZE_ERROR_M,
    FormationOutcome,
    FormationRun,
    formation_table,
    formation_verdicts,
    is_formation_run,
    load_run_folder,
    parse_formation_run,
    read_toml,
    run_formation,
)
from sim.obstacles import Bumpers
from swarm.config import TrajectoryGains
from swarm.geometry import BURGER, FloatArray, unicycle_step
from swarm.progress import Progress

TARGET_MS = 50.0
RESULT_NAME = "navigation.md"
FIGURE_DIR = "navigation"
CONTROL_DT = 0.02
PLANT_SUBSTEPS = 4
REPEATS = 15
LIMITS = MotionLimits()


@dataclass(frozen=True)
class Results:
    planners: list[Outcome]
    formations: list[FormationOutcome]

    def verdicts(self) -> list[str]:
        return verdicts(self.planners) + formation_verdicts(self.formations)


@dataclass
class Outcome:
    scenario: NavScenario
    status: str
    reason: str
    length_m: float = math.nan
    shortest_m: float = math.nan
    min_clearance_m: float = math.nan
    plan_ms: tuple[float, float] = (math.nan, math.nan)  # median, min; A*: grid included
    grid_ms: float = math.nan
    search_ms: float = math.nan
    expanded: int = 0
    drive: dict[str, float] = field(default_factory=dict)
    figure: str = ""


@dataclass(frozen=True)
class Bench:
    """Where the scenarios are read and the report and its figures are written; whether the
    formation scenarios run in the sim (`formations`) or are read from earlier runs (`reuse`)."""

    scenarios: Path
    out: Path
    repeats: int = REPEATS
    formations: bool = True
    reuse: bool = False

    @property
    def figures(self) -> Path:
        return self.out / FIGURE_DIR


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


def load(path: Path) -> NavScenario | FormationRun:
    """A planner scenario, or (with a `formation` key) a formation run in the sim."""
    data = read_toml(path)
    if is_formation_run(data):
        return parse_formation_run(data, path.name)
    return parse_scenario(data, path.name)


def have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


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


def save(fig: Any, bench: Bench, name: str) -> str:
    import matplotlib.pyplot as plt

    bench.figures.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(bench.figures / f"{name}.png", dpi=110)
    plt.close(fig)
    return f"{FIGURE_DIR}/{name}.png"


def run_astar(s: NavScenario, bench: Bench) -> Outcome:
    m = s.obstacles()
    grid_ms, _ = timed(lambda: build_grid(m, s.resolution_m, s.inflation_m), bench.repeats)
    grid = build_grid(m, s.resolution_m, s.inflation_m)
    result = astar.plan(m, s.start_xy, s.goal_xy, s.inflation_m, grid=grid)
    if not result.ok or result.path is None:
        return Outcome(s, "failed", result.reason)
    # From the map alone, grid included: what the agent does for each plan.
    plan_ms = timed(
        lambda: astar.plan(m, s.start_xy, s.goal_xy, s.inflation_m, s.resolution_m),
        bench.repeats,
    )
    search_ms = math.nan
    if len(result.grid_path) > 2:
        cells = (grid.cell_of(*result.grid_path[1]), grid.cell_of(*result.grid_path[-2]))
        search_ms, _ = timed(lambda: astar.search(grid, *cells), bench.repeats)
    ref = shortest_path(m, s.start_xy, s.goal_xy, s.inflation_m)
    traj = retime(result.path, LIMITS, s.start_heading, s.goal_heading)
    stats, trail = drive(traj, m, s)
    figure = ""
    if have_matplotlib():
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
        gp = result.grid_path
        ax.plot(gp[:, 0], gp[:, 1], ":", color="0.5", lw=1, label="A* grid path")
        path = result.path
        ax.plot(path.x, path.y, "-", color="tab:blue", lw=2, label="shortened + filleted")
        draw_reference(ax, ref.points)
        draw_trail(ax, trail)
        ax.legend(fontsize=7, loc="lower right")
        figure = save(fig, bench, s.name)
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
        figure,
    )


def draw_reference(ax: Any, points: FloatArray) -> None:
    ax.plot(
        points[:, 0],
        points[:, 1],
        "--",
        color="tab:green",
        lw=1.2,
        label="visibility-graph shortest",
    )


def draw_trail(ax: Any, trail: FloatArray) -> None:
    ax.plot(
        trail[:, 0], trail[:, 1], "-", color="tab:red", lw=0.8, label="robot (tracker, simulated)"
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


def run_potential(
    s: NavScenario, bench: Bench, compare: FloatArray | None = None
) -> tuple[Outcome, FloatArray]:
    m = s.obstacles()
    params = potential.PotentialParams()
    r = potential.plan(m, s.start_xy, s.goal_xy, BURGER.robot_radius_m, params)
    plan_ms = timed(
        lambda: potential.plan(m, s.start_xy, s.goal_xy, BURGER.robot_radius_m, params),
        max(1, bench.repeats // 3),
    )
    ref = shortest_path(m, s.start_xy, s.goal_xy, BURGER.robot_radius_m)
    stats: dict[str, float] = {}
    trail: FloatArray | None = None
    if r.arrived:
        path = smooth(r.path, m, BURGER.robot_radius_m, max_radius_m=0.2)
        traj = retime(path, LIMITS, s.start_heading, s.goal_heading)
        stats, trail = drive(traj, m, s)
    figure = ""
    if have_matplotlib():
        fig, ax = figure_axes(s, f"{s.name}: potential field ({r.status})")
        potential_image(ax, m, s, params)
        if compare is not None:
            ax.plot(compare[:, 0], compare[:, 1], ":", color="0.3", lw=1.2, label="compared path")
        ax.plot(r.path[:, 0], r.path[:, 1], "-", color="tab:blue", lw=2, label="potential field")
        draw_reference(ax, ref.points)
        if trail is not None:
            draw_trail(ax, trail)
        elif r.stuck_at is not None:
            ax.plot(*r.stuck_at, "X", color="red", ms=12, label="stuck (reported)")
            ax.annotate(
                "\n".join(_wrap(r.reason, 60)),
                (0.02, 0.02),
                xycoords="axes fraction",
                fontsize=7,
                color="darkred",
            )
        ax.legend(fontsize=7, loc="upper left")
        figure = save(fig, bench, s.name)
    out = Outcome(
        s,
        r.status,
        r.reason,
        potential.path_length(r),
        ref.length_m,
        potential.min_clearance(m, r) - BURGER.robot_radius_m,
        plan_ms,
        drive=stats,
        figure=figure,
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


def run_quintic(s: NavScenario, bench: Bench) -> Outcome:
    m = s.obstacles()
    pts = np.array([s.start_xy, s.goal_xy])
    path: PathSamples = smooth(pts, m, BURGER.robot_radius_m)
    plan_ms = timed(
        lambda: retime(
            smooth(pts, m, BURGER.robot_radius_m), LIMITS, s.start_heading, s.goal_heading
        ),
        bench.repeats,
    )
    traj = retime(path, LIMITS, s.start_heading, s.goal_heading)
    stats, trail = drive(traj, m, s)
    figure = quintic_figure(s, bench, traj, trail) if have_matplotlib() else ""
    return Outcome(
        s,
        "planned",
        "straight line, quintic in arc length, quintic turns",
        path.length_m,
        math.dist(s.start_xy, s.goal_xy),
        float(m.clearance(path.points).min()) - BURGER.robot_radius_m,
        plan_ms,
        drive=stats,
        figure=figure,
    )


def quintic_figure(s: NavScenario, bench: Bench, traj: Trajectory, trail: FloatArray) -> str:
    import matplotlib.pyplot as plt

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
    return save(fig, bench, s.name)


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


def report(
    outcomes: Sequence[Outcome],
    load_avg: tuple[float, float, float],
    formations: Sequence[FormationOutcome] = (),
) -> str:
    lines = [
        "# Navigation among obstacles",
        "",
        "`swarm bench navigation` on bench/scenarios/nav-*.toml (issue 13).",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {sys.version.split()[0]}, "
        f"load average at start {load_avg[0]:.1f} (the machine is shared: times are upper bounds).",
        "",
        "Lengths in m; `vs shortest` is the planned length over the visibility-graph shortest",
        "collision-free path at the same clearance (nav/visibility.py, an independent reference);",
        "`min clear.` is the smallest exact clearance of the densely sampled (1 cm) path: from the",
        "robot's centre for A* (>= the inflation radius is required), from the robot's disc for",
        "the potential field and the quintic. `plan` is the median (min) over repeated runs of",
        "the whole planner from the map; for A* that includes building the grid (`grid ms`",
        "alone), and `search ms` is the A* search alone (the rest is line of sight and fillets);",
        f"the target for the 10 m x 10 m map at 5 cm is {TARGET_MS:.0f} ms.",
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
    failed = verdicts(outcomes)
    lines += [
        "",
        "Acceptance (issue 13; A* within 5 % of the shortest with the inflation radius kept, "
        "the potential field arriving or reporting its stuck case as expected, the robot "
        "within 2 cm of the goal with no contact): " + ("all met." if not failed else "not met:"),
        *(f"- {line}" for line in failed),
    ]
    if formations:
        failed = formation_verdicts(list(formations))
        lines += [
            "",
            *formation_table(list(formations)),
            "Acceptance (issue 13; no collision with a robot or a wall, the error at full size "
            f"<= {MAX_FULL_SIZE_ERROR_M} m, the formation shrunk in the passage): "
            + ("all met." if not failed else "not met:"),
            *(f"- {line}" for line in failed),
        ]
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


def scenario_paths(folder: Path, only: Sequence[str] | None = None) -> list[Path]:
    """The scenarios `nav-*.toml` of `folder` by name, or the ones named in `only`."""
    found = {p.stem: p for p in sorted(folder.glob("nav-*.toml"), key=lambda p: p.stem)}
    if only is None:
        return list(found.values())
    unknown = [n for n in only if n not in found]
    if unknown:
        raise ValueError(
            f"no scenario {', '.join(unknown)} in {folder}; "
            f"choose from {', '.join(found) or 'none (no nav-*.toml)'}"
        )
    return [found[n] for n in only]


def run_bench(bench: Bench, only: Sequence[str] | None = None) -> tuple[Path, Results]:
    """Run the scenarios and write the report; returns its path and the results.

    A scenario that names another in `compare` is run after it (its figure shows the other
    one's path), so a potential field's two cases read as one experiment.
    """
    load_avg = os.getloadavg()
    loaded = [load(p) for p in scenario_paths(bench.scenarios, only)]
    scenarios = [sc for sc in loaded if isinstance(sc, NavScenario)]
    runs = [sc for sc in loaded if isinstance(sc, FormationRun)]
    order = sorted(scenarios, key=lambda sc: (sc.compare != "", sc.name))
    by_name = {sc.name: sc for sc in scenarios}
    for sc in scenarios:
        if sc.compare and sc.compare not in by_name:
            if only is None:
                raise ValueError(f"{sc.name}: compare: no scenario named {sc.compare!r}")
            order.remove(sc)
            order.append(sc)  # run alone, without the comparison
    outcomes: dict[str, Outcome] = {}
    paths: dict[str, FloatArray] = {}
    sims = runs if (bench.formations or only is not None) and not bench.reuse else []
    progress = Progress("bench navigation", len(order) + len(sims), unit="scenarios")
    for done, sc in enumerate(order):
        progress.update(done)
        if sc.planner == "astar":
            outcomes[sc.name] = run_astar(sc, bench)
        elif sc.planner == "quintic":
            outcomes[sc.name] = run_quintic(sc, bench)
        else:
            outcomes[sc.name], paths[sc.name] = run_potential(sc, bench, paths.get(sc.compare))
    rank = {"quintic": 0, "astar": 1, "potential": 2}
    ordered = [outcomes[sc.name] for sc in sorted(scenarios, key=lambda sc: rank[sc.planner])]
    formations: list[FormationOutcome] = []
    if bench.formations or only is not None:
        for run in runs:
            if bench.reuse:
                formations.append(load_run_folder(run, bench.out, bench.figures))
            else:
                progress.update(len(order) + len(formations))
                formations.append(run_formation(run, bench.scenarios, bench.out, bench.figures))
    progress.close()
    bench.out.mkdir(parents=True, exist_ok=True)
    result = bench.out / RESULT_NAME
    result.write_text(report(ordered, load_avg, formations))
    return result, Results(ordered, formations)


def verdicts(outcomes: Sequence[Outcome]) -> list[str]:
    """What the issue asks of the scenarios that is not met, one line each (empty: all met)."""
    out = []
    for o in outcomes:
        s = o.scenario
        if s.planner == "potential":
            expected = "arrived" if s.expect == "arrive" else "stuck"
            if o.status != expected:
                out.append(f"{s.name}: the potential field {o.status}, expected {expected}")
            if o.status != "arrived":
                continue
        elif o.status != "planned":
            out.append(f"{s.name}: {o.reason}")
            continue
        if s.planner == "astar":
            if o.length_m > 1.05 * o.shortest_m:
                out.append(f"{s.name}: {o.length_m / o.shortest_m:.3f} x the shortest (> 1.05)")
            if o.min_clearance_m < s.inflation_m - 1e-9:
                out.append(f"{s.name}: clearance {o.min_clearance_m:.3f} m < inflation")
        final = o.drive.get("final_error_m", math.nan)
        if not final <= 0.02:
            out.append(f"{s.name}: the robot ended {final:.3f} m from the goal (> 0.02)")
        if o.drive.get("contacts", 0.0) > 0:
            out.append(f"{s.name}: {int(o.drive['contacts'])} obstacle contacts")
    return out
