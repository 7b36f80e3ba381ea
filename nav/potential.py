"""The potential field planner (report 3.3.3.3, eqs. 3.25-3.27), and its stuck report.

U(p) = U_att + U_rep with U_att = k_att |p - goal| (eq. 3.26: the distance to the goal) and,
for each obstacle and each wall within the influence radius R of the robot's surface,
U_rep = (eta / 2) (1/d - 1/R)^2 (eq. 3.25), d the distance from the robot's surface to it.
The path follows -grad U in fixed steps.

Its known failure is a local minimum, where the repulsion cancels the attraction (a U-shaped
trap, two obstacles side by side across the line to the goal). The planner detects it and
says so instead of wandering: the force vanishes (a true minimum), or the path stops making
progress towards the goal for `patience_steps` steps (it oscillates around a minimum that the
fixed step keeps overshooting), or a step would touch an obstacle. The result then names the
place, the distance still to go and the obstacle that holds the robot back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from nav.map import ObstacleMap
from swarm.geometry import FloatArray


@dataclass(frozen=True)
class PotentialParams:
    attraction: float = 1.0  # k_att, per metre
    repulsion: float = 0.02  # eta, in m (force units times m^2)
    influence_m: float = 0.4  # R, from the robot's surface
    step_m: float = 0.02
    goal_tolerance_m: float = 0.01
    max_steps: int = 5000
    patience_steps: int = 150
    min_force: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("attraction", "repulsion", "influence_m", "step_m", "goal_tolerance_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"potential field: {name} must be > 0")
        if self.max_steps < 1 or self.patience_steps < 1:
            raise ValueError("potential field: max_steps and patience_steps must be >= 1")


@dataclass(frozen=True)
class PotentialResult:
    status: Literal["arrived", "stuck"]
    reason: str
    path: FloatArray  # (n, 2), start first
    stuck_at: tuple[float, float] | None = None
    distance_to_goal_m: float = 0.0
    blocking: list[str] = field(default_factory=list)

    @property
    def arrived(self) -> bool:
        return self.status == "arrived"


def obstacle_names(obstacles: ObstacleMap) -> list[str]:
    """Row names of `ObstacleMap.repulsors`: circle 0.., polygon 0.., then the four walls."""
    return (
        [f"circle {k} at ({c[0]:.2f}, {c[1]:.2f})" for k, c in enumerate(obstacles.circles)]
        + [f"polygon {k}" for k in range(len(obstacles.polygons))]
        + ["wall x_min", "wall x_max", "wall y_min", "wall y_max"]
    )


def force(
    obstacles: ObstacleMap,
    point: FloatArray,
    goal: FloatArray,
    robot_radius_m: float,
    params: PotentialParams,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """-grad U at `point`: total, attractive part, and each obstacle's repulsion (rows)."""
    to_goal = goal - point
    dist = float(np.hypot(*to_goal))
    attract = params.attraction * to_goal / dist if dist > 1e-12 else np.zeros(2)
    d, away = obstacles.repulsors(point)
    surface = np.maximum(d - robot_radius_m, 1e-6)
    near = surface < params.influence_m
    magnitude = np.where(
        near,
        params.repulsion * (1.0 / surface - 1.0 / params.influence_m) / surface**2,
        0.0,
    )
    repel = magnitude[:, None] * away
    return attract + repel.sum(axis=0), attract, repel


def plan(
    obstacles: ObstacleMap,
    start: tuple[float, float],
    goal: tuple[float, float],
    robot_radius_m: float,
    params: PotentialParams = PotentialParams(),
) -> PotentialResult:
    p = np.array(start, dtype=np.float64)
    g = np.array(goal, dtype=np.float64)
    names = obstacle_names(obstacles)
    path = [p.copy()]
    best = float(np.hypot(*(g - p)))
    best_at = 0
    for k in range(params.max_steps):
        to_go = float(np.hypot(*(g - p)))
        if to_go <= params.goal_tolerance_m:
            return PotentialResult("arrived", f"reached the goal in {k} steps", np.array(path))
        total, _, repel = force(obstacles, p, g, robot_radius_m, params)
        strength = float(np.hypot(*total))
        if strength < params.min_force * params.attraction:
            return _stuck(
                path, g, repel, names, "the repulsion cancels the attraction (a local minimum)"
            )
        step = min(params.step_m, to_go)
        nxt = p + step * total / strength
        if float(obstacles.clearance(nxt)[0]) < robot_radius_m:
            return _stuck(path, g, repel, names, "the next step would touch an obstacle")
        p = nxt
        path.append(p.copy())
        to_go = float(np.hypot(*(g - p)))
        if to_go < best - 0.5 * params.step_m:
            best, best_at = to_go, k
        elif k - best_at >= params.patience_steps:
            return _stuck(
                path,
                g,
                repel,
                names,
                f"no progress towards the goal for {params.patience_steps} steps "
                "(oscillating around a local minimum)",
            )
    return _stuck(
        path, g, np.zeros((len(names), 2)), names, f"gave up after {params.max_steps} steps"
    )


def _stuck(
    path: list[FloatArray], goal: FloatArray, repel: FloatArray, names: list[str], why: str
) -> PotentialResult:
    trail = np.array(path)
    # Where it is held: the centre of the last steps, which an oscillation circles around.
    tail = trail[-min(len(trail), 40) :]
    at = tail.mean(axis=0)
    strength = np.hypot(repel[:, 0], repel[:, 1])
    blocking = [names[i] for i in np.argsort(-strength) if strength[i] > 0][:3]
    held = f"; held back by {', '.join(blocking)}" if blocking else ""
    to_go = float(np.hypot(*(goal - at)))
    return PotentialResult(
        "stuck",
        f"stuck at ({at[0]:.3f}, {at[1]:.3f}), {to_go:.3f} m from the goal: {why}{held}",
        trail,
        (float(at[0]), float(at[1])),
        to_go,
        blocking,
    )


def path_length(result: PotentialResult) -> float:
    return (
        float(np.sum(np.linalg.norm(np.diff(result.path, axis=0), axis=1)))
        if len(result.path) > 1
        else 0.0
    )


def min_clearance(obstacles: ObstacleMap, result: PotentialResult) -> float:
    return obstacles.polyline_clearance(result.path) if len(result.path) else math.nan
