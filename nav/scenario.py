"""A navigation scenario (bench/scenarios/nav-*.toml, parsed by the caller): map, start, goal.

Pure: takes the TOML's dict, returns a validated model or raises `ValueError` naming the field.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from nav.map import ObstacleMap
from swarm.config import ArenaSection
from swarm.geometry import BURGER


class NavScenario(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    name: str
    description: str
    planner: Literal["astar", "potential", "quintic"]
    start: tuple[float, float, float]  # x, y (m), heading (deg)
    goal: tuple[float, float, float]
    arena: ArenaSection
    # Other robots standing still, planned around as round obstacles of the robot's radius.
    robots: list[tuple[float, float]] = Field(default_factory=list)
    margin_m: Annotated[float, Field(ge=0)] = 0.05
    resolution_m: Annotated[float, Field(gt=0)] = 0.05
    expect: Literal["arrive", "stuck"] = "arrive"
    # Another scenario whose path this one's figure shows (the same experiment, changed).
    compare: str = ""

    @property
    def inflation_m(self) -> float:
        return BURGER.robot_radius_m + self.margin_m

    @property
    def start_xy(self) -> tuple[float, float]:
        return self.start[0], self.start[1]

    @property
    def goal_xy(self) -> tuple[float, float]:
        return self.goal[0], self.goal[1]

    @property
    def start_heading(self) -> float:
        return math.radians(self.start[2])

    @property
    def goal_heading(self) -> float:
        return math.radians(self.goal[2])

    def obstacles(self) -> ObstacleMap:
        """The static map plus the standing robots."""
        return ObstacleMap.from_arena(self.arena).with_circles(self.robots, BURGER.robot_radius_m)


def field_errors(source: str, exc: ValidationError) -> ValueError:
    """A validation failure as one line per field: where it is and why."""
    lines = [
        f"{source}: {'.'.join(str(p) for p in e['loc']) or '(top level)'}: {e['msg']}"
        for e in exc.errors()
    ]
    return ValueError("\n".join(lines))


def parse_scenario(data: dict[str, Any], source: str = "scenario") -> NavScenario:
    try:
        return NavScenario.model_validate(data)
    except ValidationError as exc:
        raise field_errors(source, exc) from None
