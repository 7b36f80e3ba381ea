"""Collision avoidance: a control-barrier-function safety filter for unicycles. Pure numpy.

Theory of operation.
- A unicycle cannot move sideways, so barriers are written on a point ahead of the axle,
  q = p + l (cos th, sin th). That point is fully actuated: its velocity is u = R(th) z
  with z = (v, l w), so every constraint below is a half-plane in z, and |z - z_nominal| is
  the distance between the point velocities asked for and granted.
- For every other robot j within `sensing_range_m` (centre distance) the barrier is
  h_ij = |q_i - q_j|^2 - D^2 with D = min_distance_m + 2 l: the points keep D apart, so the
  centres keep at least `min_distance_m` whatever the headings. The pair condition
  dh/dt = 2 (q_i - q_j) . (u_i - u_j) >= -gamma h keeps h >= 0 forward in time and drives
  it back up from below. Each robot enforces its share, a half-plane on its own u_i
  (d = q_i - q_j below). Cooperative others (agents of this swarm, running this same
  filter) share the pair's condition equally, 2 d . u_i >= -gamma h / 2: the two halves
  add up to the pair's condition, and no velocity estimate is needed, so the guarantee
  does not depend on one. (Sharing it about both robots' current velocities instead, as
  ORCA does, would let robots that move together stay closer; in closed-loop runs it made
  the problem infeasible in crowds and bought no speed once the symmetry is broken, so it
  was left out.) Others that do not cooperate (stopped, lost or unknown robots) are this
  robot's whole responsibility and are assumed to keep their last known point velocity
  (from `MotionTracker`), or to stand still when it is unknown:
  2 d . u_i >= -gamma h + 2 d . u_j.
- The wheel limits |v +- w L/2| <= max wheel speed, |v| <= max_linear, |w| <= max_angular
  are half-planes in z too, and always hard. The command is the solution of
  min |z - z_nominal|^2 over all the half-planes, the nominal first saturated with its
  curvature kept (as the tracker's limiter does), so with no constraint binding the
  nominal comes back unchanged.
- When the barriers and the wheel limits cannot all hold (robots already too close, or a
  non-cooperative robot closing faster than this one can escape), the barriers are relaxed
  by the least common slack that makes the problem feasible (a 3-variable LP), the wheel
  limits stay hard, and the result says `relaxed`. Nothing else can make it infeasible:
  while every h >= 0 and no other robot closes in by itself, standing still satisfies
  every barrier.
- Walls and static obstacles (the swarm file's `[arena]`) add half-planes of the same
  kind, each this robot's whole responsibility (agent.obstacles), so a robot tracking a
  target past an obstacle never cuts the corner into it.
- Deadlock escape. A symmetric encounter (two robots head-on, a ring of robots converging
  on one point) can freeze where the barriers cancel the nominal exactly. When the filtered
  point speed falls below `deadlock_ratio` of the nominal's while a barrier binds, the
  nominal is turned right by `escape_angle_rad` and the problem solved again. Every robot
  yields to its right, so a head-on pair passes side by side and a converging ring turns
  into a roundabout that its members leave toward their goals. The rule is stateless, the
  same for every robot, and changes only the nominal, never the constraints.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agent.obstacles import StaticMap, static_halfplanes
from swarm.config import LimitsSection, SafetySection, SwarmConfig
from swarm.geometry import DiffDriveLimits, FloatArray, rot2, saturate_wheels

FEAS_TOL = 1e-9  # m/s on unit-normal rows: round-off allowance when checking a vertex
ACTIVE_TOL = 1e-6  # a constraint within this of its bound counts as active
_PARALLEL = 1e-12
MIN_NOMINAL_MPS = 0.01  # a nominal point speed below this is a stop, not a deadlock

# The swarm file's models hold the defaults; these classes only read them.
_SHIPPED = SafetySection()
_SHIPPED_LIMITS = LimitsSection().diff_drive()


@dataclass(frozen=True)
class SafetyParams:
    """The filter's parameters. The defaults are the swarm file's (`swarm.config`); a
    running agent's come from its swarm file through `from_config`."""

    limits: DiffDriveLimits = _SHIPPED_LIMITS
    look_ahead_m: float = _SHIPPED.look_ahead_m
    min_distance_m: float = _SHIPPED.min_distance_m  # between centres
    gamma: float = _SHIPPED.gamma  # 1/s: how fast a pair may use up its margin
    sensing_range_m: float = _SHIPPED.sensing_range_m
    deadlock_ratio: float = _SHIPPED.deadlock_ratio
    escape_angle_rad: float = math.radians(_SHIPPED.escape_angle_deg)
    static: StaticMap | None = None  # the arena's walls and obstacles (agent.obstacles)

    @classmethod
    def from_config(cls, config: SwarmConfig) -> SafetyParams:
        sf = config.safety
        return cls(
            limits=config.limits.diff_drive(),
            look_ahead_m=sf.look_ahead_m,
            min_distance_m=sf.min_distance_m,
            gamma=sf.gamma,
            sensing_range_m=sf.sensing_range_m,
            deadlock_ratio=sf.deadlock_ratio,
            escape_angle_rad=math.radians(sf.escape_angle_deg),
            static=StaticMap.from_arena(
                config.arena, config.limits.robot_radius_m, sf.obstacle_clearance_m
            ),
        )

    @property
    def barrier_distance_m(self) -> float:
        return self.min_distance_m + 2.0 * self.look_ahead_m


def check_params(p: SafetyParams) -> list[str]:
    """Problems with the parameters (empty when usable)."""
    problems = []
    for name in ("look_ahead_m", "min_distance_m", "gamma", "sensing_range_m"):
        if not getattr(p, name) > 0:
            problems.append(f"{name} must be > 0")
    if not 0 < p.escape_angle_rad < math.pi:
        problems.append("escape_angle_rad must be in (0, pi)")
    if not 0 < p.deadlock_ratio < 1:
        problems.append("deadlock_ratio must be in (0, 1)")
    r, d = p.sensing_range_m, p.barrier_distance_m
    if r <= d:
        problems.append(f"sensing_range_m must exceed min_distance_m + 2 look_ahead_m = {d:.3f}")
    else:
        # A robot entering the range must not bring an already binding constraint with it
        # (which would be a jump in the command): the closing speed its barrier allows at
        # the range's edge, gamma (R^2 - D^2) / (4 R) for a cooperative pair with R the
        # point distance, must exceed the top speed.
        r_point = r - 2.0 * p.look_ahead_m
        allowed = p.gamma * (r_point**2 - d**2) / (4.0 * r_point) if r_point > d else 0.0
        if allowed < p.limits.max_linear_mps:
            problems.append(
                f"at the sensing range a barrier already binds (allows {allowed:.3f} m/s "
                f"< {p.limits.max_linear_mps} m/s): raise sensing_range_m or gamma"
            )
    return problems


@dataclass(frozen=True)
class Other:
    """Another robot as this one sees it in the pose frames (poses/*)."""

    name: str
    x: float
    y: float
    yaw: float
    # World-frame velocity of its look-ahead point (m/s), when known: a non-cooperative
    # robot is assumed to keep it; a cooperative one avoids by itself and it is not used.
    velocity: tuple[float, float] | None = None
    cooperative: bool = True


class MotionTracker:
    """Point velocities of the others, by differencing their poses across a short window.

    The window (`safety.velocity_window_s`) trades noise for lag: with 2 mm pose noise a
    single 8 ms frame difference would be +- 0.35 m/s, over 0.1 s it is about 0.03 m/s.
    """

    def __init__(
        self,
        look_ahead_m: float,
        window_s: float = _SHIPPED.velocity_window_s,
        max_age_s: float = 0.3,
    ):
        self.look_ahead_m = look_ahead_m
        self.window_s = window_s
        self.max_age_s = max_age_s
        self._tracks: dict[str, deque[tuple[float, float, float]]] = {}

    def observe(self, name: str, x: float, y: float, yaw: float, t: float) -> None:
        track = self._tracks.setdefault(name, deque())
        if track and t <= track[-1][0]:
            return  # out of order or repeated
        ahead = self.look_ahead_m
        track.append((t, x + ahead * math.cos(yaw), y + ahead * math.sin(yaw)))
        while len(track) > 2 and track[1][0] <= t - self.window_s:
            track.popleft()

    def velocity(self, name: str, now: float) -> tuple[float, float] | None:
        """World-frame point velocity, or None when unknown (too few or too old samples)."""
        track = self._tracks.get(name)
        if not track or len(track) < 2 or now - track[-1][0] > self.max_age_s:
            return None
        t0, x0, y0 = track[0]
        t1, x1, y1 = track[-1]
        if t1 - t0 < 0.5 * self.window_s:
            return None
        return (x1 - x0) / (t1 - t0), (y1 - y0) / (t1 - t0)

    def forget(self, name: str) -> None:
        self._tracks.pop(name, None)


@dataclass(frozen=True)
class SafetyResult:
    v: float
    w: float
    active: tuple[str, ...]  # others whose barrier binds the result
    min_distance_m: float  # smallest centre distance to another robot in range (inf if none)
    modified: bool  # the command differs from the (saturated) nominal
    escaping: bool  # the deadlock escape bent the nominal
    relaxed: bool  # barriers could not all hold: relaxed by the least common slack


# ---- the 2-D solvers ----
#
# Written by hand: the problem has two variables and some twenty half-planes, small enough
# to solve exactly by enumerating candidate points in vectorised numpy, in tens of
# microseconds, and without pulling scipy into the agent process (importing scipy.optimize
# adds about 45 MB of peak RSS, measured with numpy 2.4 on x86_64).


def project(z0: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray | None:
    """argmin |z - z0| subject to a @ z >= b (rows of a of unit norm); None if infeasible.

    The optimum of a projection onto a convex polygon is z0 itself, the foot on one violated
    line, or a vertex (two lines active). All are enumerated; the nearest feasible one wins.
    """
    slack = a @ z0 - b
    if bool(np.all(slack >= -FEAS_TOL)):
        return z0
    violated = slack < 0
    feet = z0 - slack[violated, None] * a[violated]
    i, j = _pairs(len(b))
    det = a[i, 0] * a[j, 1] - a[i, 1] * a[j, 0]
    ok = np.abs(det) > _PARALLEL
    i, j, det = i[ok], j[ok], det[ok]
    vx = (b[i] * a[j, 1] - b[j] * a[i, 1]) / det
    vy = (a[i, 0] * b[j] - a[j, 0] * b[i]) / det
    cands = np.concatenate([feet, np.column_stack([vx, vy])])
    feasible = np.all(cands @ a.T - b >= -FEAS_TOL, axis=1)
    if not bool(feasible.any()):
        return None
    cands = cands[feasible]
    best = int(np.argmin(np.sum((cands - z0) ** 2, axis=1)))
    return np.asarray(cands[best], dtype=np.float64)


def least_slack(
    a_hard: FloatArray, b_hard: FloatArray, a_soft: FloatArray, b_soft: FloatArray
) -> tuple[float, FloatArray]:
    """min s over (z, s) with a_hard z >= b_hard and a_soft z + s >= b_soft.

    A 3-variable LP; the hard set is a bounded polygon, so the optimum is a vertex of the
    (z, s) polyhedron: three active planes. All triples are solved at once.
    """
    m_h, m_s = len(b_hard), len(b_soft)
    rows = np.concatenate(
        [np.column_stack([a_hard, np.zeros(m_h)]), np.column_stack([a_soft, np.ones(m_s)])]
    )
    rhs = np.concatenate([b_hard, b_soft])
    idx = _triples(m_h, m_s)
    mats = rows[idx]
    dets = np.einsum("ij,ij->i", mats[:, 0], np.cross(mats[:, 1], mats[:, 2]))
    ok = np.abs(dets) > _PARALLEL
    sols = np.linalg.solve(mats[ok], rhs[idx[ok]][..., None])[..., 0]
    residual = np.min(sols @ rows.T - rhs, axis=1)
    feasible = residual >= -FEAS_TOL
    if not bool(feasible.any()):  # round-off on ill-conditioned vertices only
        feasible = residual >= -1e-6
    sols = sols[feasible]
    if len(sols) == 0:  # only if the hard polygon itself is empty, which the limits exclude
        raise ValueError("wheel-limit polygon is empty")
    best = int(np.argmin(sols[:, 2]))
    return float(sols[best, 2]), np.asarray(sols[best, :2], dtype=np.float64)


@functools.cache
def _pairs(n: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    i, j = np.triu_indices(n, 1)
    i.flags.writeable = j.flags.writeable = False
    return i, j


@functools.cache
def _triples(n_hard: int, n_soft: int) -> npt.NDArray[np.intp]:
    """Row triples with at least one soft row (three hard rows never fix s)."""
    n = n_hard + n_soft
    t = [c for c in itertools.combinations(range(n), 3) if c[2] >= n_hard]
    out = np.array(t, dtype=np.intp).reshape(-1, 3)
    out.flags.writeable = False
    return out


# ---- the filter ----


@functools.cache
def wheel_halfplanes(limits: DiffDriveLimits, look_ahead_m: float) -> tuple[FloatArray, FloatArray]:
    """The wheel and body limits as unit-normal half-planes a @ z >= b in z = (v, l w).

    Body limits already implied by the wheels' (as on the Burger) are left out: fewer rows,
    fewer candidate vertices.
    """
    k = 0.5 * limits.wheel_separation_m / look_ahead_m  # rim speed = v +- k z1
    wheel = limits.max_wheel_speed_mps
    n = math.hypot(1.0, k)
    rows = [[-1.0 / n, -k / n], [1.0 / n, k / n], [-1.0 / n, k / n], [1.0 / n, -k / n]]
    rhs = [-wheel / n] * 4
    if limits.max_linear_mps < wheel:
        rows += [[-1.0, 0.0], [1.0, 0.0]]
        rhs += [-limits.max_linear_mps] * 2
    ang = limits.max_angular_radps * look_ahead_m
    if ang < wheel / k:
        rows += [[0.0, -1.0], [0.0, 1.0]]
        rhs += [-ang] * 2
    a, b = np.array(rows), np.array(rhs)
    a.flags.writeable = b.flags.writeable = False  # cached: shared by every call
    return a, b


@dataclass(frozen=True)
class Barriers:
    a: FloatArray  # unit-normal rows: a @ z >= b
    b: FloatArray
    names: list[str]
    nearest_m: float  # smallest centre distance in range (inf if nobody is)
    coincident: bool  # some look-ahead points coincide: no barrier can hold there


def barrier_halfplanes(pose: FloatArray, others: Sequence[Other], p: SafetyParams) -> Barriers:
    """Barrier half-planes in z for the others in range."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    ahead = p.look_ahead_m
    none = Barriers(np.zeros((0, 2)), np.zeros(0), [], math.inf, False)
    if not others:
        return none
    o = np.array(
        [(q.x, q.y, q.yaw, *(q.velocity or (0.0, 0.0)), q.cooperative) for q in others],
        dtype=np.float64,
    )
    centre = np.hypot(o[:, 0] - x, o[:, 1] - y)
    near = centre <= p.sensing_range_m
    if not bool(near.any()):
        return none
    o, centre = o[near], centre[near]
    names = [q.name for q, n in zip(others, near, strict=True) if n]
    c, s = math.cos(th), math.sin(th)
    delta = np.column_stack(
        [
            x + ahead * c - o[:, 0] - ahead * np.cos(o[:, 2]),
            y + ahead * s - o[:, 1] - ahead * np.sin(o[:, 2]),
        ]
    )
    h = np.sum(delta * delta, axis=1) - p.barrier_distance_m**2
    vel = o[:, 3:5]  # zero where unknown
    coop = o[:, 5] > 0.5
    bound = np.where(coop, -0.5 * p.gamma * h, -p.gamma * h + 2.0 * np.sum(delta * vel, axis=1))
    # Rows in z: 2 delta . R(th) z = 2 (R(th)^T delta) . z
    normal = 2.0 * np.column_stack(
        [c * delta[:, 0] + s * delta[:, 1], -s * delta[:, 0] + c * delta[:, 1]]
    )
    size = np.hypot(normal[:, 0], normal[:, 1])
    rhs = bound / np.maximum(size, 1e-300)
    flat = size < 1e-9
    if bool(flat.any()):
        # Coincident points: dh/dt is zero whatever the command, so no barrier can hold.
        # Push apart as hard as the wheels allow, along the centres' offset or, when even
        # the centres coincide, straight back; the caller reports the result as relaxed.
        for k in np.flatnonzero(flat):
            dx, dy = x - o[k, 0], y - o[k, 1]
            d = np.array([c * dx + s * dy, -s * dx + c * dy])
            size_d = float(np.hypot(*d))
            normal[k] = d / size_d if size_d > 1e-9 else (-1.0, 0.0)
            size[k] = 1.0
            rhs[k] = p.limits.max_wheel_speed_mps
    return Barriers(normal / size[:, None], rhs, names, float(centre.min()), bool(flat.any()))


def safe_command(
    pose: FloatArray | Sequence[float],
    nominal: tuple[float, float],
    others: Sequence[Other],
    params: SafetyParams | None = None,
) -> SafetyResult:
    """The admissible (v, w) closest to the nominal, for a robot at pose (x, y, theta)."""
    p = params or SafetyParams()
    pose_a = np.asarray(pose, dtype=np.float64)
    ahead = p.look_ahead_m
    v_n, w_n = saturate_wheels(float(nominal[0]), float(nominal[1]), p.limits)
    z_nom = np.array([v_n, ahead * w_n])
    a_w, b_w = wheel_halfplanes(p.limits, ahead)
    bars = barrier_halfplanes(pose_a, others, p)
    walls = static_halfplanes(pose_a, p.static, ahead, p.gamma, p.sensing_range_m)
    a_b, b_b = np.concatenate([bars.a, walls.a]), np.concatenate([bars.b, walls.b])
    names, nearest = bars.names + walls.names, bars.nearest_m
    if not names:
        return SafetyResult(v_n, w_n, (), nearest, False, False, False)

    relaxed = bars.coincident
    a = np.concatenate([a_w, a_b])
    b = np.concatenate([b_w, b_b])
    z = project(z_nom, a, b)
    if z is None:
        relaxed = True
        slack, vertex = least_slack(a_w, b_w, a_b, b_b)
        b = np.concatenate([b_w, b_b - slack - 1e-7])
        z = project(z_nom, a, b)
        if z is None:  # round-off at a single-point feasible set: the LP vertex is feasible
            z = vertex

    escaping = False
    speed_nom = float(np.hypot(*z_nom))
    binding = np.abs(a_b @ z - b[len(b_w) :]) < ACTIVE_TOL
    if (
        speed_nom > MIN_NOMINAL_MPS
        and bool(binding.any())
        and float(np.hypot(*z)) < p.deadlock_ratio * speed_nom
    ):
        bent = project(rot2(-p.escape_angle_rad) @ z_nom, a, b)
        if bent is not None:
            z, escaping = bent, True
            binding = np.abs(a_b @ z - b[len(b_w) :]) < ACTIVE_TOL

    v, w = _clip_to_wheels(float(z[0]), float(z[1]) / ahead, p.limits)
    modified = abs(v - v_n) > 1e-12 or abs(w - w_n) > 1e-12
    active = tuple(n for n, on in zip(names, binding, strict=True) if on)
    return SafetyResult(v, w, active, nearest, modified, escaping, relaxed)


def _clip_to_wheels(v: float, w: float, limits: DiffDriveLimits) -> tuple[float, float]:
    """Remove the round-off that could leave a vertex a hair outside the wheel limits."""
    return saturate_wheels(v, w, limits)
