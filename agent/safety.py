"""Collision avoidance: a control-barrier-function safety filter for unicycles. Pure numpy.

Theory of operation.
- A unicycle cannot move sideways, so barriers are written on a point ahead of the axle,
  q = p + l (cos th, sin th). That point is fully actuated: its velocity is
  u = R(th) z with z = (v, l w), a rotation of the body command scaled on w. Every
  constraint below is therefore a half-plane in z, and the distance |z - z_nominal| is the
  distance between the point velocities asked and granted.
- For every other robot j within `sensing_range_m` (centre distance) the barrier is
  h_ij = |q_i - q_j|^2 - D^2 with D = min_distance_m + 2 l: the points keep D apart, so the
  centres keep at least `min_distance_m` whatever the headings. The condition
  dh/dt >= -gamma h keeps h >= 0 forward in time (and drives it back up from below).
  Others are handled two ways:
  cooperative (an agent of this swarm, running this same filter): each of the pair takes
  half, 2 (q_i - q_j) . u_i >= -gamma h / 2, and the other's velocity is not used; since
  both halves hold, the pair's condition holds, with no velocity estimates needed;
  not cooperative (stopped, lost, or foreign): this robot takes it all and the other is
  assumed to keep its last known point velocity (static when unknown):
  2 (q_i - q_j) . u_i >= -gamma h + 2 (q_i - q_j) . u_j.
- The wheel limits |v +- w L/2| <= max wheel speed, |v| <= max_linear, |w| <= max_angular
  are half-planes in z too, and always hard. The command sent is the solution of
  min |z - z_nominal|^2 over all these half-planes, the nominal first saturated with its
  curvature kept (as the tracker's limiter does): with no constraint active it is returned
  unchanged.
- When the barriers and the wheel limits cannot all hold (robots already too close, or a
  non-cooperative robot closing faster than this one can escape), the barriers are relaxed
  by the smallest common slack that makes the problem feasible (a small LP), the wheel
  limits stay hard, and the result says `relaxed`.
- Deadlock escape. A symmetric encounter (two robots head-on, a ring of robots converging
  on a point) can freeze on a point where the barrier exactly cancels the nominal. When the
  filtered point speed falls below `deadlock_ratio` of the nominal while a barrier is active,
  the nominal is bent to its right, z_nom + escape_gain |z_nom| R(-90 deg) z_nom, and the
  problem solved again: every robot yields to the right, so a head-on pair passes side by
  side and a converging ring turns into a roundabout whose members leave it toward their
  goals. The rule is stateless, the same for every robot, and changes only the nominal,
  never the constraints.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm.geometry import BURGER, DiffDriveLimits, FloatArray, rot2, saturate_wheels

FEAS_TOL = 1e-9  # m/s on unit-normal rows: round-off allowance when checking a vertex
ACTIVE_TOL = 1e-6  # a constraint within this of its bound counts as active
_PARALLEL = 1e-12


@dataclass(frozen=True)
class SafetyParams:
    limits: DiffDriveLimits = BURGER
    look_ahead_m: float = 0.05
    min_distance_m: float = 0.22  # between centres: 2 x Burger radius (0.105) + 1 cm
    gamma: float = 2.0  # 1/s: how fast a pair may use up its margin
    sensing_range_m: float = 1.0
    deadlock_ratio: float = 0.2
    escape_gain: float = 0.6
    min_nominal_mps: float = 0.01  # a nominal point speed below this is a stop, not a deadlock

    @property
    def barrier_distance_m(self) -> float:
        return self.min_distance_m + 2.0 * self.look_ahead_m


def check_params(p: SafetyParams) -> list[str]:
    """Problems with the parameters (empty when usable)."""
    problems = []
    for name in ("look_ahead_m", "min_distance_m", "gamma", "sensing_range_m", "escape_gain"):
        if not getattr(p, name) > 0:
            problems.append(f"{name} must be > 0")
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
    """Another robot as this one sees it on pose/*."""

    name: str
    x: float
    y: float
    yaw: float
    velocity: tuple[float, float] | None = None  # world frame, m/s; used if not cooperative
    cooperative: bool = True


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
# microseconds and without pulling scipy (about 40 MB resident) into the agent process.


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
    i, j = np.triu_indices(len(b), 1)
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
    idx = np.array(list(_triples(len(rhs))), dtype=np.intp)
    mats = rows[idx]
    dets = np.linalg.det(mats)
    ok = np.abs(dets) > _PARALLEL
    sols = np.linalg.solve(mats[ok], rhs[idx[ok]][..., None])[..., 0]
    feasible = np.all(sols @ rows.T - rhs >= -1e-7, axis=1)
    sols = sols[feasible]
    if len(sols) == 0:  # only if the hard polygon itself is empty, which the limits exclude
        raise ValueError("wheel-limit polygon is empty")
    best = int(np.argmin(sols[:, 2]))
    return float(sols[best, 2]), np.asarray(sols[best, :2], dtype=np.float64)


def _triples(n: int) -> list[tuple[int, int, int]]:
    return [(i, j, k) for i in range(n) for j in range(i + 1, n) for k in range(j + 1, n)]


# ---- the filter ----


def wheel_halfplanes(limits: DiffDriveLimits, look_ahead_m: float) -> tuple[FloatArray, FloatArray]:
    """The wheel and body limits as unit-normal half-planes a @ z >= b in z = (v, l w)."""
    k = 0.5 * limits.wheel_separation_m / look_ahead_m  # rim speed = v +- k z1
    wheel, lin = limits.max_wheel_speed_mps, limits.max_linear_mps
    ang = limits.max_angular_radps * look_ahead_m
    n = math.hypot(1.0, k)
    a = np.array(
        [
            [-1.0 / n, -k / n],
            [1.0 / n, k / n],
            [-1.0 / n, k / n],
            [1.0 / n, -k / n],
            [-1.0, 0.0],
            [1.0, 0.0],
            [0.0, -1.0],
            [0.0, 1.0],
        ]
    )
    b = -np.array([wheel / n, wheel / n, wheel / n, wheel / n, lin, lin, ang, ang])
    return a, b


def barrier_halfplanes(
    pose: FloatArray, others: Sequence[Other], p: SafetyParams
) -> tuple[FloatArray, FloatArray, list[str], float]:
    """Barrier half-planes in z for the others in range; their names; the least distance."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    l = p.look_ahead_m
    q_i = np.array([x + l * math.cos(th), y + l * math.sin(th)])
    r_t = rot2(th).T
    d2 = p.barrier_distance_m**2
    rows, rhs, names = [], [], []
    nearest = math.inf
    for o in others:
        centre = math.hypot(o.x - x, o.y - y)
        if centre > p.sensing_range_m:
            continue
        nearest = min(nearest, centre)
        delta = q_i - np.array([o.x + l * math.cos(o.yaw), o.y + l * math.sin(o.yaw)])
        h = float(delta @ delta) - d2
        normal = 2.0 * (r_t @ delta)
        size = float(np.hypot(*normal))
        if size < 1e-9:  # coincident points give no direction to push in
            continue
        if o.cooperative:
            bound = -0.5 * p.gamma * h
        else:
            vel = np.zeros(2) if o.velocity is None else np.asarray(o.velocity, dtype=np.float64)
            bound = -p.gamma * h + 2.0 * float(delta @ vel)
        rows.append(normal / size)
        rhs.append(bound / size)
        names.append(o.name)
    a = np.array(rows, dtype=np.float64).reshape(-1, 2)
    return a, np.array(rhs, dtype=np.float64), names, nearest


def safe_command(
    pose: FloatArray | Sequence[float],
    nominal: tuple[float, float],
    others: Sequence[Other],
    params: SafetyParams | None = None,
) -> SafetyResult:
    """The admissible (v, w) closest to the nominal, for a robot at pose (x, y, theta)."""
    p = params or SafetyParams()
    pose_a = np.asarray(pose, dtype=np.float64)
    l = p.look_ahead_m
    v_n, w_n = saturate_wheels(float(nominal[0]), float(nominal[1]), p.limits)
    z_nom = np.array([v_n, l * w_n])
    a_w, b_w = wheel_halfplanes(p.limits, l)
    a_b, b_b, names, nearest = barrier_halfplanes(pose_a, others, p)
    if not names:
        return SafetyResult(v_n, w_n, (), nearest, False, False, False)

    relaxed = False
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
        speed_nom > p.min_nominal_mps
        and bool(binding.any())
        and float(np.hypot(*z)) < p.deadlock_ratio * speed_nom
    ):
        right = np.array([z_nom[1], -z_nom[0]])  # nominal turned by -90 deg
        bent = project(z_nom + p.escape_gain * right, a, b)
        if bent is not None:
            z, escaping = bent, True
            binding = np.abs(a_b @ z - b[len(b_w) :]) < ACTIVE_TOL

    v, w = _clip_to_wheels(float(z[0]), float(z[1]) / l, p.limits)
    modified = abs(v - v_n) > 1e-12 or abs(w - w_n) > 1e-12
    active = tuple(n for n, on in zip(names, binding, strict=True) if on)
    return SafetyResult(v, w, active, nearest, modified, escaping, relaxed)


def _clip_to_wheels(v: float, w: float, limits: DiffDriveLimits) -> tuple[float, float]:
    """Remove the round-off that could leave a vertex a hair outside the wheel limits."""
    return saturate_wheels(v, w, limits)
