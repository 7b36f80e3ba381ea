"""Tracking controllers for a unicycle, as small pure functions of (pose, target, gains).

Theory of operation.
- `move_to_pose` is the report's point-stabilisation law (eq. 3.9): v = k_rho rho,
  w = k_alpha alpha + k_beta beta, kept as the baseline the benchmark compares against. Its
  stability conditions (3.10-3.12) are checked when the swarm file is loaded
  (swarm.config.MoveToPoseGains). Inside the
  report's tolerances (0.1 m, 5 deg) it stops, as the report's robots did.
- `track` is ours. The motion capture sees the robot centre and the error is measured there,
  so the centre itself is steered (a look-ahead point would lag a moving target by its
  offset). The desired centre velocity is u = v_d + k_p (p_d - p): target velocity as
  feed-forward plus a proportional correction. The robot drives along u at |u| cos(e) and
  turns with w = w_ff + k_h e, where e is the heading error to u and w_ff the rate at which
  u's direction turns (from the target's acceleration), so on a curved path the heading
  keeps up without error. It may drive backwards when u points behind it (a hysteresis
  band keeps it from dithering between the two), which halves the turning needed from
  random starts. Near a static target a hold band stops it instead of letting pose noise
  spin the wheels: inside the exit band it corrects along its heading only, creeping until
  the error along its heading is under `hold_enter_m`, and then holds until the error
  leaves the exit band. Holding on the distance alone would stop the robot wherever a noisy
  estimate first dips under the threshold, several millimetres out; creeping along the
  heading until that component is under 1 mm leaves 1-3 mm. Turning to face an error of a
  few millimetres would swing the heading through a large angle for nothing, possibly away
  from the way the formation is about to go. When such a target starts to accelerate, the
  robot turns on the spot to face the way it will go before it moves.
- `limit` applies the per-wheel saturation that keeps curvature, then acceleration limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm.config import ControlSection, SwarmConfig
from swarm.geometry import DiffDriveLimits, FloatArray, saturate_wheels, wrap_angle

FORWARD_FLIP_COS = -0.2  # flip drive direction only when u is > ~100 deg off the current one
MOVING_SPEED_MPS = 0.005  # a target slower than this is treated as static for the hold band
STARTING_ACCEL_MPS2 = 0.002  # a static target accelerating this much is about to move
# The OpenCR takes speeds in 0.01 m/s steps: a slower creep would round to a standstill short
# of the slot. At a 50 Hz loop this is 0.2 mm per tick, fine enough to stop within 1 mm.
HOLD_CREEP_MPS = 0.01

# The swarm file's models hold the gains' defaults; these classes only read them.
_SHIPPED = ControlSection()


@dataclass(frozen=True)
class TrackerState:
    direction: int = 1  # +1 forward, -1 backward
    holding: bool = False


@dataclass(frozen=True)
class TrackGains:
    """`track`'s gains: the swarm file's `control.trajectory` (defaults and `from_config`)."""

    k_position: float = _SHIPPED.trajectory.k_position
    k_heading: float = _SHIPPED.trajectory.k_heading
    hold_enter_m: float = _SHIPPED.trajectory.hold_enter_m
    hold_exit_m: float = _SHIPPED.trajectory.hold_exit_m

    @classmethod
    def from_config(cls, config: SwarmConfig) -> TrackGains:
        return cls(**config.control.trajectory.model_dump())


@dataclass(frozen=True)
class MoveToPoseGains:
    """`move_to_pose`'s gains: the swarm file's `control.move_to_pose` (the report's)."""

    k_rho: float = _SHIPPED.move_to_pose.k_rho
    k_alpha: float = _SHIPPED.move_to_pose.k_alpha
    k_beta: float = _SHIPPED.move_to_pose.k_beta
    position_tolerance_m: float = _SHIPPED.move_to_pose.position_tolerance_m
    heading_tolerance_rad: float = _SHIPPED.move_to_pose.heading_tolerance_rad

    @classmethod
    def from_config(cls, config: SwarmConfig) -> MoveToPoseGains:
        return cls(**config.control.move_to_pose.model_dump())


def move_to_pose(
    pose: FloatArray, goal: FloatArray, goal_heading: float, g: MoveToPoseGains
) -> tuple[float, float]:
    """Report eq. 3.9 toward (goal, goal_heading), stopping inside the report's tolerances."""
    dx, dy = float(goal[0] - pose[0]), float(goal[1] - pose[1])
    theta = float(pose[2])
    rho = math.hypot(dx, dy)
    if rho < g.position_tolerance_m:
        heading_error = wrap_angle(goal_heading - theta)
        if abs(heading_error) < g.heading_tolerance_rad:
            return 0.0, 0.0
        return 0.0, g.k_alpha * heading_error
    alpha = wrap_angle(math.atan2(dy, dx) - theta)
    beta = wrap_angle(goal_heading - theta - alpha)
    return g.k_rho * rho, g.k_alpha * alpha + g.k_beta * beta


def track(
    pose: FloatArray,
    p_d: FloatArray,
    v_d: FloatArray,
    a_d: FloatArray,
    g: TrackGains,
    state: TrackerState,
) -> tuple[float, float, TrackerState]:
    """Centre-tracking law with feed-forward; returns (v, w, new state)."""
    p = np.asarray(pose[:2], dtype=np.float64)
    theta = float(pose[2])
    error = np.asarray(p_d, dtype=np.float64) - p
    dist = float(np.hypot(*error))
    target_speed = float(np.hypot(*v_d))
    static = target_speed < MOVING_SPEED_MPS

    holding = state.holding
    accel = float(np.hypot(*a_d))
    if static and accel > STARTING_ACCEL_MPS2 and dist < g.hold_exit_m:
        # The target is about to move: turn on the spot to face (or back onto) the way it
        # will go, so the robot does not start a moving formation by first turning round.
        ahead = math.atan2(float(a_d[1]), float(a_d[0]))
        err_fwd = wrap_angle(ahead - theta)
        err_back = wrap_angle(ahead + math.pi - theta)
        direction = 1 if abs(err_fwd) <= abs(err_back) else -1
        turn = err_fwd if direction == 1 else err_back
        return 0.0, g.k_heading * turn, TrackerState(direction, False)
    if static and holding and dist < g.hold_exit_m:
        return 0.0, 0.0, TrackerState(state.direction, True)
    if static and dist < g.hold_exit_m:
        ahead_m = float(error[0] * math.cos(theta) + error[1] * math.sin(theta))
        if abs(ahead_m) < g.hold_enter_m:
            return 0.0, 0.0, TrackerState(state.direction, True)
        creep = math.copysign(max(g.k_position * abs(ahead_m), HOLD_CREEP_MPS), ahead_m)
        return creep, 0.0, TrackerState(state.direction, False)
    holding = False

    u = np.asarray(v_d, dtype=np.float64) + g.k_position * error
    speed = float(np.hypot(*u))
    if speed < 1e-9:
        return 0.0, 0.0, TrackerState(state.direction, holding)
    heading = np.array([math.cos(theta), math.sin(theta)])
    direction = state.direction
    if float(np.dot(u, heading * direction)) < FORWARD_FLIP_COS * speed:
        direction = -direction
    along = u * direction
    heading_error = wrap_angle(math.atan2(along[1], along[0]) - theta)

    # Turn rate of u's direction, from the target's acceleration (the part of u that moves
    # smoothly); omitted when the target is static, where u's direction is set by the error.
    w_ff = 0.0
    if not static:
        vd = np.asarray(v_d, dtype=np.float64)
        ad = np.asarray(a_d, dtype=np.float64)
        w_ff = float(vd[0] * ad[1] - vd[1] * ad[0]) / max(speed, target_speed) ** 2
    v = direction * speed * max(0.0, math.cos(heading_error))
    w = w_ff + g.k_heading * heading_error
    return v, w, TrackerState(direction, holding)


def limit(
    v: float,
    w: float,
    previous: tuple[float, float],
    dt: float,
    limits: DiffDriveLimits,
    max_linear_accel: float,
    max_angular_accel: float,
) -> tuple[float, float]:
    """Wheel saturation (curvature kept), then acceleration limits, then saturation again.

    A non-finite request is a stop, not a step towards it: clamping NaN would hand back the
    previous command plus one acceleration step, a number nothing downstream could tell apart.
    """
    if not (math.isfinite(v) and math.isfinite(w)):
        return 0.0, 0.0
    v, w = saturate_wheels(v, w, limits)
    pv, pw = previous
    dv_max, dw_max = max_linear_accel * dt, max_angular_accel * dt
    v = pv + max(-dv_max, min(dv_max, v - pv))
    w = pw + max(-dw_max, min(dw_max, w - pw))
    return saturate_wheels(v, w, limits)
