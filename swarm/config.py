"""The swarm file (TOML): robots, communication graph, gains, rates, limits and timeouts.

`load_config(path)` returns a validated, immutable `SwarmConfig` or raises `ConfigError`
whose message names every offending field and the reason, for example
`graph.informed: robot 'tb3_9' is not in [[robots]]`. See docs/config.md for the format.
"""

from __future__ import annotations

import math
import tomllib
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from swarm import graph
from swarm.geometry import BURGER, DiffDriveLimits, FloatArray
from swarm.protocol import NAME_PATTERN


class ConfigError(ValueError):
    """An invalid swarm file; one line per problem, each naming the field."""


class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


Name = Annotated[str, Field(pattern=NAME_PATTERN)]
Positive = Annotated[float, Field(gt=0)]


class Robot(_Section):
    name: Name
    rigid_body_id: Annotated[int, Field(ge=0)] | None = None
    driver: Annotated[str, Field(min_length=1)] = "sim"
    driver_options: dict[str, Any] = Field(default_factory=dict)


class RandomGraph(_Section):
    """The report's generator: each possible edge with probability p, seeded."""

    p: Annotated[float, Field(ge=0, le=1)]
    seed: int


class GraphSection(_Section):
    edges: list[tuple[Name, Name]] | None = None
    random: RandomGraph | None = None
    informed: Annotated[list[Name], Field(min_length=1)]

    @model_validator(mode="after")
    def _one_source(self) -> GraphSection:
        if (self.edges is None) == (self.random is None):
            raise ValueError("give exactly one of 'edges' or 'random'")
        return self


class MoveToPoseGains(_Section):
    """Report eq. 3.9 with its stability conditions 3.10-3.12, and the report's tolerances."""

    k_rho: float = 0.8
    k_alpha: float = 5.0
    k_beta: float = -2.5
    position_tolerance_m: Positive = 0.1
    heading_tolerance_rad: Positive = math.radians(5.0)

    @model_validator(mode="after")
    def _stable(self) -> MoveToPoseGains:
        problems = []
        if not self.k_rho > 0:
            problems.append("k_rho must be > 0 (report eq. 3.10)")
        if not self.k_beta < 0:
            problems.append("k_beta must be < 0 (report eq. 3.11)")
        if not self.k_alpha - self.k_rho > 0:
            problems.append("k_alpha - k_rho must be > 0 (report eq. 3.12)")
        if problems:
            raise ValueError("; ".join(problems))
        return self


class TrajectoryGains(_Section):
    """Feed-forward tracker: position gain (1/s), heading gain (1/s), hold band (m)."""

    k_position: Positive = 2.0
    k_heading: Positive = 6.0
    hold_enter_m: Positive = 0.001
    hold_exit_m: Positive = 0.010

    @model_validator(mode="after")
    def _band(self) -> TrajectoryGains:
        if self.hold_exit_m <= self.hold_enter_m:
            raise ValueError("hold_exit_m must exceed hold_enter_m (hysteresis)")
        return self


class ControlSection(_Section):
    rate_hz: Annotated[float, Field(ge=10, le=200)] = 50.0
    tracker: Literal["trajectory", "move_to_pose"] = "trajectory"
    kappa: Positive = 1.5
    # Weights in the consensus average of the formation state: the leader's term for an
    # informed agent (the report's eq. 3.35 has 1), and the agent's own previous rate.
    leader_weight: Positive = 8.0
    self_weight: Positive = 0.5
    move_to_pose: MoveToPoseGains = MoveToPoseGains()
    trajectory: TrajectoryGains = TrajectoryGains()

    @model_validator(mode="after")
    def _discrete_stable(self) -> ControlSection:
        # Explicit Euler on the consensus ODE needs kappa * dt well under 1.
        if self.kappa / self.rate_hz > 0.2:
            raise ValueError(
                f"kappa * dt = {self.kappa / self.rate_hz:.2f} must be <= 0.2 for a stable "
                "discrete consensus: lower kappa or raise rate_hz"
            )
        return self


class LimitsSection(_Section):
    wheel_radius_m: Positive = BURGER.wheel_radius_m
    wheel_separation_m: Positive = BURGER.wheel_separation_m
    robot_radius_m: Positive = BURGER.robot_radius_m
    max_wheel_speed_mps: Positive = BURGER.max_wheel_speed_mps
    max_linear_mps: Positive = BURGER.max_linear_mps
    max_angular_radps: Positive = BURGER.max_angular_radps
    max_linear_accel_mps2: Positive = 1.0
    max_angular_accel_radps2: Positive = 8.0

    def diff_drive(self) -> DiffDriveLimits:
        return DiffDriveLimits(
            wheel_radius_m=self.wheel_radius_m,
            wheel_separation_m=self.wheel_separation_m,
            robot_radius_m=self.robot_radius_m,
            max_wheel_speed_mps=self.max_wheel_speed_mps,
            max_linear_mps=self.max_linear_mps,
            max_angular_radps=self.max_angular_radps,
        )


class TimeoutsSection(_Section):
    pose_s: Positive = 0.5
    neighbour_s: Positive = 0.5
    leader_extrapolate_s: Positive = 0.5
    watchdog_s: Positive = 0.3


NonNegative = Annotated[float, Field(ge=0)]


class EstimatorSection(_Section):
    """The pose filter of each robot; its gap limit is `timeouts.pose_s`."""

    tracking_age_s: Positive = 0.1
    history_s: NonNegative = 0.25
    max_latency_s: NonNegative = 0.1
    measurement_std_m: Positive = 0.002
    measurement_std_rad: Positive = 0.005
    speed_noise_mps: NonNegative = 0.01
    speed_noise_ratio: NonNegative = 0.2
    turn_noise_radps: NonNegative = 0.05
    turn_noise_ratio: NonNegative = 0.2
    max_speed_mps: Positive = 0.3
    max_turn_radps: Positive = 4.0
    jump_margin_m: NonNegative = 0.03
    jump_margin_rad: NonNegative = 0.3
    gate_chi2: Positive = 16.27  # 99.9 % quantile of chi-square, 3 degrees of freedom
    reset_after_rejections: Annotated[int, Field(ge=1)] = 10
    max_noise_scale: Annotated[float, Field(ge=1)] = 10.0
    noise_adapt_rate: Annotated[float, Field(ge=0, lt=1)] = 0.01


class SafetySection(_Section):
    """Collision avoidance with control barrier functions between robots."""

    enabled: bool = True
    look_ahead_m: Positive = 0.03
    min_distance_m: Positive = 0.22
    gamma: Positive = 2.0
    sensing_range_m: Positive = 1.0
    deadlock_ratio: Annotated[float, Field(gt=0, lt=1)] = 0.5
    escape_angle_deg: Annotated[float, Field(gt=0, lt=180)] = 80.0
    obstacle_memory_s: Positive = 5.0
    # Kept between a robot's body and the arena's walls and obstacles, beyond its radius
    # (less than the planners' margin, so the filter does not fight a planned path).
    obstacle_clearance_m: NonNegative = 0.01
    velocity_window_s: Positive = 0.3
    # If > 0, pose frames (every robot) reach an agent at most this often (Zenoh ingress
    # downsampling; its own pose always at the full mocap rate). Off by default: on an
    # overloaded host it removes collisions but a crossing's knot takes longer to untie
    # (figures in docs/faults.md).
    others_pose_rate_hz: NonNegative = 0.0

    @model_validator(mode="after")
    def _range(self) -> SafetySection:
        if self.sensing_range_m <= self.min_distance_m + 2 * self.look_ahead_m:
            raise ValueError("sensing_range_m must exceed min_distance_m + 2 * look_ahead_m")
        return self


class LeaderSection(_Section):
    rate_hz: Annotated[float, Field(ge=20, le=200)] = 20.0
    # The trajectory waits while a robot has no fresh pose, so that no robot is left behind.
    hold_for_poses: bool = True
    hold_after_s: NonNegative = 0.1
    hold_ramp_s: Positive = 0.4
    hold_give_up_s: Positive = 5.0
    hold_resume_s: Positive = 1.0
    # Re-plan the scale around robots whose agent died in place; it needs
    # the poses that hold_for_poses reads, and is off when that is.
    avoid_dead_robots: bool = True


class WorldSection(_Section):
    rate_hz: Annotated[float, Field(ge=100, le=1000)] = 200.0
    pose_rate_hz: Annotated[float, Field(ge=10, le=500)] = 120.0
    pose_noise_m: Annotated[float, Field(ge=0)] = 0.002
    pose_noise_rad: Annotated[float, Field(ge=0)] = 0.005
    command_timeout_s: Positive = 0.5
    # Each frame goes out once, on poses/world, which carries every robot's pose: agents
    # read theirs from it. A second copy per robot on pose/<robot> doubled the world's,
    # the router's and the recorder's messages for nothing an agent used (the frame comes
    # first), and on 2 cores that cost 16 robots their ground truth (docs/scaling.md).
    per_robot_poses: bool = False


Point = tuple[float, float]


class CircleObstacle(_Section):
    center: Point
    radius_m: Positive


class PolygonObstacle(_Section):
    """A simple polygon, vertices in order (either winding), not closed by repeating the first."""

    points: Annotated[list[Point], Field(min_length=3)]

    @model_validator(mode="after")
    def _has_area(self) -> PolygonObstacle:
        xs = [p[0] for p in self.points]
        ys = [p[1] for p in self.points]
        n = len(self.points)
        twice_area = sum(xs[i] * ys[(i + 1) % n] - xs[(i + 1) % n] * ys[i] for i in range(n))
        if abs(twice_area) < 1e-12:
            raise ValueError("polygon has no area (collinear or repeated points)")
        return self


class ArenaSection(_Section):
    """The floor the robots may use, in metres in the mocap frame, and its static obstacles.

    The agent's envelope enforces the bounds as a geofence; the simulated world and the
    planners treat the walls and obstacles as solid.
    """

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    circles: list[CircleObstacle] = Field(default_factory=list)
    polygons: list[PolygonObstacle] = Field(default_factory=list)

    @model_validator(mode="after")
    def _ordered(self) -> ArenaSection:
        if self.x_max <= self.x_min or self.y_max <= self.y_min:
            raise ValueError("bounds need x_min < x_max and y_min < y_max")
        return self

    def contains(self, x: float, y: float, margin_m: float = 0.0) -> bool:
        """Whether (x, y) lies inside the bounds shrunk by `margin_m` on every side."""
        return (
            self.x_min + margin_m <= x <= self.x_max - margin_m
            and self.y_min + margin_m <= y <= self.y_max - margin_m
        )


class EnvelopeSection(_Section):
    """The agent's plausibility checks on its inputs and its geofence (agent/envelope.py).

    Speeds and accelerations of a formation state are bounded by `rate_margin` times the
    robot's `[limits]`: a reference faster than that is one no robot could follow.
    """

    # Without an [arena], positions must lie within this square around the origin.
    no_arena_bound_m: Positive = 50.0
    # How far outside the arena a formation centre or a measured pose may claim to be.
    arena_margin_m: NonNegative = 0.5
    scale_min: Positive = 0.05
    scale_max: Positive = 10.0
    max_offset_m: Positive = 10.0
    rate_margin: Annotated[float, Field(ge=1)] = 2.0
    max_scale_rate_per_s: Positive = 2.0
    max_scale_accel_per_s2: Positive = 20.0
    # A neighbour's estimate is saturated to within these of the agent's own before it is
    # averaged in (bounded influence), its rate likewise.
    disagreement_m: Positive = 0.5
    disagreement_rad: Positive = 0.5
    disagreement_scale: Positive = 0.3
    rate_disagreement_mps: Positive = 0.1
    rate_disagreement_radps: Positive = 0.5
    rate_disagreement_scale: Positive = 0.2
    # Replay refusal (swarm/freshness.py): a source's start time may be this far ahead of
    # ours (clock skew), and none numbers its messages faster than max_message_rate_hz.
    clock_skew_s: Positive = 60.0
    max_message_rate_hz: Positive = 500.0
    # Inputs refused for this long (the leader's, the formation's, the own pose) stop the robot.
    implausible_stop_s: Positive = 1.0
    # After the pose filter re-initialised onto a pose farther than pose_reset_hold_m from
    # its estimate, the robot stands still until the new track has been accepted without a
    # break for this long. A shorter re-lock (a robot pushed or held) does not stop it.
    pose_reset_hold_s: Positive = 1.0
    pose_reset_hold_m: Positive = 0.25

    @model_validator(mode="after")
    def _scale_range(self) -> EnvelopeSection:
        if self.scale_max <= self.scale_min:
            raise ValueError("scale_max must exceed scale_min")
        return self


class SwarmConfig(_Section):
    name: Name = "default"
    robots: Annotated[list[Robot], Field(min_length=1)]
    graph: GraphSection
    control: ControlSection = ControlSection()
    limits: LimitsSection = LimitsSection()
    timeouts: TimeoutsSection = TimeoutsSection()
    estimator: EstimatorSection = EstimatorSection()
    safety: SafetySection = SafetySection()
    leader: LeaderSection = LeaderSection()
    world: WorldSection = WorldSection()
    # No arena: no bounds and no static obstacles.
    arena: ArenaSection | None = None
    envelope: EnvelopeSection = EnvelopeSection()

    @model_validator(mode="after")
    def _consistent(self) -> SwarmConfig:
        names = [r.name for r in self.robots]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"robots: duplicate names {dupes}")
        known = set(names)
        for who in self.graph.informed:
            if who not in known:
                raise ValueError(f"graph.informed: robot {who!r} is not in [[robots]]")
        for a, b in self.graph.edges or []:
            for who in (a, b):
                if who not in known:
                    raise ValueError(f"graph.edges: robot {who!r} is not in [[robots]]")
            if a == b:
                raise ValueError(f"graph.edges: self-loop on {a!r}")
        if self.estimator.tracking_age_s > self.timeouts.pose_s:
            raise ValueError("estimator.tracking_age_s must not exceed timeouts.pose_s")
        lead = self.leader
        if lead.hold_for_poses and lead.hold_after_s + lead.hold_ramp_s > self.timeouts.pose_s:
            raise ValueError(
                "leader.hold_after_s + leader.hold_ramp_s must not exceed timeouts.pose_s "
                "(the reference must be at rest when a blind robot stops)"
            )
        cut_off = [names[i] for i in self.unreachable_indices()]
        if cut_off:
            raise ValueError(
                f"graph: {cut_off} have no path to an informed robot {list(self.graph.informed)}"
            )
        return self

    @property
    def robot_names(self) -> list[str]:
        return [r.name for r in self.robots]

    def robot(self, name: str) -> Robot:
        for r in self.robots:
            if r.name == name:
                return r
        raise ConfigError(f"robot {name!r} is not in the swarm file; known: {self.robot_names}")

    def edge_indices(self) -> list[tuple[int, int]]:
        if self.graph.random is not None:
            return graph.erdos_renyi(len(self.robots), self.graph.random.p, self.graph.random.seed)
        index = {n: i for i, n in enumerate(self.robot_names)}
        return [(index[a], index[b]) for a, b in self.graph.edges or []]

    @cached_property
    def adjacency(self) -> FloatArray:
        return graph.adjacency(len(self.robots), self.edge_indices())

    def unreachable_indices(self) -> list[int]:
        index = {n: i for i, n in enumerate(self.robot_names)}
        a = graph.adjacency(len(self.robots), self.edge_indices())
        ok = graph.reachable(a, [index[n] for n in self.graph.informed])
        return [i for i in range(len(self.robots)) if i not in ok]

    def neighbours_of(self, name: str) -> list[str]:
        names = self.robot_names
        return [names[j] for j in graph.neighbours(self.adjacency, names.index(name))]

    @property
    def world_puts_per_robot_poses(self) -> bool:
        """Whether the simulated world also puts each robot's pose on `pose/<robot>`.

        Asked for, or needed: agents whose frames are thinned (`safety.others_pose_rate_hz`)
        take their own pose at the full rate from that key.
        """
        return self.world.per_robot_poses or self.safety.others_pose_rate_hz > 0

    def is_informed(self, name: str) -> bool:
        return name in self.graph.informed

    def edges_by_name(self) -> list[tuple[str, str]]:
        names = self.robot_names
        return [(names[i], names[j]) for i, j in self.edge_indices()]


def parse_config(data: dict[str, Any], source: str = "swarm file") -> SwarmConfig:
    try:
        return SwarmConfig.model_validate(data)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            where = ".".join(str(p) for p in err["loc"]) or "(top level)"
            lines.append(f"{source}: {where}: {err['msg'].removeprefix('Value error, ')}")
        raise ConfigError("\n".join(lines)) from None


def load_config(path: str | Path) -> SwarmConfig:
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text file (TOML is UTF-8 text)") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    return parse_config(data, str(p))


def default_config(robots: int, swarm: str = "default", driver: str = "sim") -> dict[str, Any]:
    """A swarm-file dict for N simulated robots on a ring graph, the first robot informed."""
    names = [f"tb3_{i + 1}" for i in range(robots)]
    edges = [[names[i], names[(i + 1) % robots]] for i in range(robots)] if robots > 1 else []
    if robots == 2:
        edges = edges[:1]
    return {
        "name": swarm,
        "robots": [
            {"name": n, "rigid_body_id": i + 1, "driver": driver} for i, n in enumerate(names)
        ],
        "graph": {"edges": edges, "informed": [names[0]]},
    }
