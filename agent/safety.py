"""Collision avoidance: a control-barrier-function safety filter for unicycles. Pure (no I/O).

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
  add up to the pair's condition whatever either robot does next. That share alone stops
  a robot from following one that drives away: 0.47 m behind it may close in at no more
  than about 0.15 m/s, so a ring of 16 turning at 0.16 m/s fell apart. A cooperative
  other's measured retreat, 2 d . u_j < 0, is therefore added to the share (less
  `RETREAT_NOISE_MPS` per metre of d, so that the pose noise of a robot standing still buys
  almost nothing, and capped at the top speed, so that a glitch in a pose buys no more): the
  robot behind may close in as fast as the one ahead pulls away, plus its share. Only a
  retreat loosens the bound; an approaching other is left to its own half, as before. The
  guarantee then holds while the measured retreats are no larger than the real ones: if the
  one ahead brakes, the follower's bound tightens as the measurement sees it (half the
  velocity window, plus the frame's latency and a tick, late: at 0.17 m/s a few cm of the
  margin between D and `min_distance_m`), and two robots driving apart credit each other,
  so if both turned back at once they could use both credits for as long. The one ahead is
  never made to keep going. (Sharing the pair's condition about both robots' current
  velocities, as ORCA does, would also oblige the robot ahead to keep its speed; in
  closed-loop runs it made the problem infeasible in crowds, so it was left out.) Others
  that do not cooperate (stopped, lost or unknown robots) are this robot's whole
  responsibility and are assumed to keep their last known point velocity (from
  `MotionTracker`), or to stand still when it is unknown:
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
from swarm.geometry import DiffDriveLimits, FloatArray, saturate_wheels

FEAS_TOL = 1e-9  # m/s on unit-normal rows: round-off allowance when checking a vertex
ACTIVE_TOL = 1e-6  # a constraint within this of its bound counts as active
_PARALLEL = 1e-12
MIN_NOMINAL_MPS = 0.01  # a nominal point speed below this is a stop, not a deadlock
# Twice the measured velocity's noise for the shipped window (0.3 s) and 2 mm poses: a
# shorter window or noisier poses would need more.
RETREAT_NOISE_MPS = 0.02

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
    # robot is assumed to keep it; a cooperative one's retreat loosens this robot's share.
    velocity: tuple[float, float] | None = None
    cooperative: bool = True


class MotionTracker:
    """Point velocities of the others, by differencing their poses across a short window.

    The window (`safety.velocity_window_s`) trades noise for lag: with 2 mm pose noise a
    single 8 ms frame difference would be +- 0.35 m/s, over 0.1 s it is about 0.03 m/s and
    over the shipped 0.3 s about 0.01 m/s, half the `RETREAT_NOISE_MPS` a retreat must exceed
    before it is credited.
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
        self._tracks: dict[str, deque[tuple[float, float, float, float]]] = {}

    def observe(self, name: str, x: float, y: float, yaw: float, t: float) -> None:
        """A pose taken at `t` (the agent's loop clock: when the frame was taken, not when
        it came); `velocity`'s `now` and its age limit are on the same clock."""
        # Poses are kept as they came and turned into look-ahead points only when a velocity
        # is asked for: every robot arrives at the mocap rate, and only the window's two
        # ends of the robots the agent keeps (in its frame cut) are ever used.
        track = self._tracks.get(name)
        if track is None:
            track = self._tracks[name] = deque()
        elif track and t <= track[-1][0]:
            return  # out of order or repeated
        track.append((t, x, y, yaw))
        while len(track) > 2 and track[1][0] <= t - self.window_s:
            track.popleft()

    def velocity(self, name: str, now: float) -> tuple[float, float] | None:
        """World-frame point velocity, or None when unknown (too few or too old samples)."""
        track = self._tracks.get(name)
        if not track or len(track) < 2 or now - track[-1][0] > self.max_age_s:
            return None
        t0, x0, y0, yaw0 = track[0]
        t1, x1, y1, yaw1 = track[-1]
        if t1 - t0 < 0.5 * self.window_s:
            return None
        ahead = self.look_ahead_m
        dx = (x1 + ahead * math.cos(yaw1)) - (x0 + ahead * math.cos(yaw0))
        dy = (y1 + ahead * math.sin(yaw1)) - (y0 + ahead * math.sin(yaw0))
        return dx / (t1 - t0), dy / (t1 - t0)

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
# Written by hand: the problem has two variables and a few to some twenty half-planes, small
# enough to solve exactly by enumerating candidate points. The projection runs on plain
# floats: at these sizes numpy's per-call overhead costs more than the arithmetic. The rare
# relaxation LP stays in numpy. Neither pulls scipy into the agent process (importing
# scipy.optimize adds about 45 MB of peak RSS, measured with numpy 2.4 on x86_64).

Row = tuple[float, float, float]  # (a0, a1, b): the half-plane a0 z0 + a1 z1 >= b, |a| = 1


def project(z0: tuple[float, float], rows: Sequence[Row]) -> tuple[float, float] | None:
    """argmin |z - z0| subject to every row; None if infeasible.

    The optimum of a projection onto a convex polygon is z0 itself, the foot on one violated
    line, or a vertex (two lines active). A feasible foot is the optimum (up to FEAS_TOL): it
    is the nearest point of a half-plane that contains the whole polygon. A vertex can be
    the optimum only if one of its two lines is violated at z0: were both satisfied, z - z0,
    a non-negative combination of their normals, would have a non-positive dot product with
    itself, so z = z0, which is infeasible. Only those vertices are enumerated, nearest
    first, and the first feasible one wins.
    """
    zx, zy = z0
    slack = [a0 * zx + a1 * zy - b for a0, a1, b in rows]
    if all(s >= -FEAS_TOL for s in slack):  # (a NaN slack is not feasible)
        return z0

    def feasible(px: float, py: float) -> bool:
        return all(a0 * px + a1 * py - b >= -FEAS_TOL for a0, a1, b in rows)

    violated = [k for k, s in enumerate(slack) if s < 0.0]
    for k in violated:
        a0, a1, _ = rows[k]
        foot = (zx - slack[k] * a0, zy - slack[k] * a1)
        if feasible(*foot):
            return foot
    vertices = []
    for k in violated:
        a0, a1, b = rows[k]
        for j, (c0, c1, d) in enumerate(rows):
            det = a0 * c1 - a1 * c0
            if j == k or abs(det) <= _PARALLEL:
                continue
            vx = (b * c1 - d * a1) / det
            vy = (a0 * d - c0 * b) / det
            vertices.append(((vx - zx) ** 2 + (vy - zy) ** 2, vx, vy))
    vertices.sort()
    for _, vx, vy in vertices:
        if feasible(vx, vy):
            return vx, vy
    return None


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


@functools.cache
def _wheel_rows(limits: DiffDriveLimits, look_ahead_m: float) -> tuple[Row, ...]:
    a, b = wheel_halfplanes(limits, look_ahead_m)
    return tuple((float(r[0]), float(r[1]), float(c)) for r, c in zip(a, b, strict=True))


@dataclass(frozen=True)
class Barriers:
    rows: list[Row]
    names: list[str]
    nearest_m: float  # smallest centre distance in range (inf if nobody is)
    coincident: bool  # some look-ahead points coincide: no barrier can hold there


def barrier_halfplanes(
    pose: FloatArray | Sequence[float], others: Sequence[Other], p: SafetyParams
) -> Barriers:
    """Barrier half-planes in z for the others in range."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    ahead, gamma, reach = p.look_ahead_m, p.gamma, p.sensing_range_m
    keep2 = p.barrier_distance_m**2
    c, s = math.cos(th), math.sin(th)
    qx, qy = x + ahead * c, y + ahead * s
    rows: list[Row] = []
    names: list[str] = []
    nearest = math.inf
    coincident = False
    for o in others:
        centre = math.hypot(o.x - x, o.y - y)
        if not centre <= reach:  # out of range, or a NaN pose: no barrier
            continue
        nearest = min(nearest, centre)
        dx = qx - o.x - ahead * math.cos(o.yaw)
        dy = qy - o.y - ahead * math.sin(o.yaw)
        h = dx * dx + dy * dy - keep2
        if o.cooperative:
            bound = -0.5 * gamma * h
            if o.velocity is not None:
                # Plus the other's own retreat (docstring): the robot behind may follow.
                gap = math.sqrt(dx * dx + dy * dy)
                closing = dx * o.velocity[0] + dy * o.velocity[1] + RETREAT_NOISE_MPS * gap
                bound += 2.0 * min(0.0, max(closing, -p.limits.max_linear_mps * gap))
        else:
            vx, vy = o.velocity or (0.0, 0.0)
            bound = -gamma * h + 2.0 * (dx * vx + dy * vy)
        # Rows in z: 2 d . R(th) z = 2 (R(th)^T d) . z
        n0, n1 = 2.0 * (c * dx + s * dy), 2.0 * (-s * dx + c * dy)
        size = math.hypot(n0, n1)
        if size < 1e-9:
            # Coincident points: dh/dt is zero whatever the command, so no barrier can hold.
            # Push apart as hard as the wheels allow, along the centres' offset or, when even
            # the centres coincide, straight back; the caller reports the result as relaxed.
            coincident = True
            ex, ey = x - o.x, y - o.y
            d0, d1 = c * ex + s * ey, -s * ex + c * ey
            size_d = math.hypot(d0, d1)
            n0, n1 = (d0 / size_d, d1 / size_d) if size_d > 1e-9 else (-1.0, 0.0)
            rows.append((n0, n1, p.limits.max_wheel_speed_mps))
        else:
            rows.append((n0 / size, n1 / size, bound / size))
        names.append(o.name)
    return Barriers(rows, names, nearest, coincident)


def safe_command(
    pose: FloatArray | Sequence[float],
    nominal: tuple[float, float],
    others: Sequence[Other],
    params: SafetyParams | None = None,
    keep_escaping: bool = False,
) -> SafetyResult:
    """The admissible (v, w) closest to the nominal, for a robot at pose (x, y, theta).

    `keep_escaping`: the caller escaped a moment ago; while a barrier still binds, turn the
    nominal right again even if the filtered speed is no longer below `deadlock_ratio`.
    """
    p = params or SafetyParams()
    ahead = p.look_ahead_m
    v_n, w_n = saturate_wheels(float(nominal[0]), float(nominal[1]), p.limits)
    z_nom = (v_n, ahead * w_n)
    bars = barrier_halfplanes(pose, others, p)
    walls = static_halfplanes(pose, p.static, ahead, p.gamma, p.sensing_range_m)
    walls_rows = [
        (a0, a1, b) for (a0, a1), b in zip(walls.a.tolist(), walls.b.tolist(), strict=True)
    ]
    limiting = bars.rows + walls_rows
    names, nearest = bars.names + walls.names, bars.nearest_m
    if not names:
        return SafetyResult(v_n, w_n, (), nearest, False, False, False)

    relaxed = bars.coincident
    wheels = _wheel_rows(p.limits, ahead)
    rows = wheels + tuple(limiting)
    z = project(z_nom, rows)
    if z is None:
        relaxed = True
        a_w, b_w = wheel_halfplanes(p.limits, ahead)
        lim = np.array(limiting)
        slack, vertex = least_slack(a_w, b_w, lim[:, :2], lim[:, 2])
        limiting = [(a0, a1, b - slack - 1e-7) for a0, a1, b in limiting]
        rows = wheels + tuple(limiting)
        # None only from round-off at a single-point feasible set: the LP vertex is feasible
        z = project(z_nom, rows) or (float(vertex[0]), float(vertex[1]))

    def binding_at(z: tuple[float, float]) -> list[bool]:
        return [abs(a0 * z[0] + a1 * z[1] - b) < ACTIVE_TOL for a0, a1, b in limiting]

    escaping = False
    speed_nom = math.hypot(*z_nom)
    binding = binding_at(z)
    if (
        speed_nom > MIN_NOMINAL_MPS
        and any(binding)
        and (keep_escaping or math.hypot(*z) < p.deadlock_ratio * speed_nom)
    ):
        c, s = math.cos(p.escape_angle_rad), math.sin(p.escape_angle_rad)
        turned_right = (c * z_nom[0] + s * z_nom[1], -s * z_nom[0] + c * z_nom[1])
        bent = project(turned_right, rows)
        if bent is not None:
            z, escaping = bent, True
            binding = binding_at(z)

    v, w = _clip_to_wheels(z[0], z[1] / ahead, p.limits)
    modified = abs(v - v_n) > 1e-12 or abs(w - w_n) > 1e-12
    active = tuple(n for n, on in zip(names, binding, strict=True) if on)
    return SafetyResult(v, w, active, nearest, modified, escaping, relaxed)


def _clip_to_wheels(v: float, w: float, limits: DiffDriveLimits) -> tuple[float, float]:
    """Remove the round-off that could leave a vertex a hair outside the wheel limits."""
    return saturate_wheels(v, w, limits)
