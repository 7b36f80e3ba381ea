"""Pose estimator: an extended Kalman filter on the unicycle, fed by mocap poses and commands.

Theory of operation.
- State (x, y, theta) with a 3x3 covariance. Between measurements it is predicted with the
  unicycle driven by the (v, w) the driver was actually sent, integrated exactly over each
  constant-command segment (`unicycle_step`), so through a gap the robot is followed along
  its arc, not along a tangent. Process noise grows with time and with speed (wheel slip,
  motor lag and saturation), so the covariance says how far the prediction can be trusted.
- A measurement (x, y, yaw) corrects the state; the yaw innovation is wrapped to (-pi, pi].
  Before that it must pass two gates, either of which rejects it, counted by reason:
  a physical one, "jump": it lies farther from the last accepted (filtered) pose than the
  robot could have moved at `max_speed_mps` / `max_turn_radps` since then, plus a margin
  that widens with the measurement noise; and a statistical one, "gate": its Mahalanobis
  distance under the innovation covariance exceeds the chi-square bound (3 degrees of
  freedom). Only the physical gate is independent of the model, so only it guards the
  re-initialisations below.
- Noise adaptation. The measurement noise actually present may exceed the configured one
  (another mocap, worse calibration, injected noise); the chi-square gate would then throw
  away good poses. The configured covariance is scaled by a factor (>= 1, <=
  `max_noise_scale`^2) that follows the innovations: each physically plausible pose nudges
  it up when its squared Mahalanobis distance (clipped at the gate) exceeds its expected 3,
  and down when below, so it settles where the innovations are as large as predicted. It
  never falls below 1: the configuration is a floor, never tightened.
- Recovery. Rejections that agree with one another (each within the physical bound of the
  one before) form a candidate track; after `reset_after_rejections` of them the filter
  re-initialises on the latest ("reset"), so a robot that was carried elsewhere, or a filter
  that drifted, is not locked out forever, while scattered glitches never reset it.
  After a gap longer than `gap_limit_s` the prediction is not trusted: the next pose that
  passes the physical bound re-initialises the filter ("reinit") without the chi-square gate.
- Status, from the age of the last accepted pose: "tracking" (fresh), "predicting" (in a gap,
  the estimate is the prediction), "lost" (older than `gap_limit_s`, or no pose yet): the
  agent must stop. It returns to "tracking" by itself with the next accepted pose.
- Time. Nothing here reads a clock: every call carries the time, all on one clock (the
  agent's monotonic loop clock). `command(v, w, t)` records that from t on the robot is
  driven at (v, w); `update(..., t)` takes the measurement time, which may lie slightly in
  the past (mocap and transport latency). The filter keeps the posterior at an anchor time
  and the log of commands since then, and predicts lazily from the anchor. A late
  measurement is thereby applied at the time it was taken (predict from the anchor to t,
  correct, and the commands after t are replayed on the next query), not at its receipt.
  The anchor follows the newest accepted pose, and the log is folded into the anchor once
  older than `history_s`, which bounds the work per call. A measurement older than the
  anchor is applied at the anchor time ("late", counted); one older than the last accepted
  pose is out of order and dropped ("stale"). Callers without a latency estimate may pass
  the receipt time: the filter is then a few milliseconds behind, nothing worse.
- Arithmetic. The state is a tuple of three floats and the covariance the six entries of a
  symmetric 3x3 (`Cov`), written out by hand: the filter runs at the mocap rate in every
  agent, and at this size numpy's per-call overhead was most of its cost (an update took
  about 100 us with numpy and 22 us without, an estimate 28 and 8 us). The structure is
  used where it saves work: the motion Jacobian differs from the identity in one column,
  and the measurement noise is diagonal.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np

from swarm.config import EstimatorSection, SwarmConfig, TimeoutsSection
from swarm.geometry import FloatArray, unicycle_step, wrap_angle

Status = Literal["tracking", "predicting", "lost"]
Reason = Literal["init", "ok", "late", "reinit", "reset", "jump", "gate", "stale", "invalid"]

# The swarm file's models hold the defaults; this module only reads them. The chi-square
# gate's default is the 99.9 % quantile with 3 degrees of freedom.
_SHIPPED = EstimatorSection()
_SHIPPED_TIMEOUTS = TimeoutsSection()


@dataclass(frozen=True)
class FilterConfig:
    """The filter's parameters. The defaults are the swarm file's (`swarm.config`); a running
    agent's come from its swarm file through `from_config`."""

    # Beyond this without an accepted pose: "lost", the robot stops (`timeouts.pose_s`).
    gap_limit_s: float = _SHIPPED_TIMEOUTS.pose_s
    tracking_age_s: float = _SHIPPED.tracking_age_s  # an accepted pose younger: "tracking"
    history_s: float = _SHIPPED.history_s  # how far back a late measurement is applied in time
    measurement_std_m: float = _SHIPPED.measurement_std_m
    measurement_std_rad: float = _SHIPPED.measurement_std_rad
    # Process noise: velocity errors as white noise, std = floor + ratio * |commanded|.
    speed_noise_mps: float = _SHIPPED.speed_noise_mps
    speed_noise_ratio: float = _SHIPPED.speed_noise_ratio
    turn_noise_radps: float = _SHIPPED.turn_noise_radps
    turn_noise_ratio: float = _SHIPPED.turn_noise_ratio
    # Physical jump bound: what the robot can do between two accepted poses, plus margins.
    max_speed_mps: float = _SHIPPED.max_speed_mps
    max_turn_radps: float = _SHIPPED.max_turn_radps
    jump_margin_m: float = _SHIPPED.jump_margin_m
    jump_margin_rad: float = _SHIPPED.jump_margin_rad
    gate_chi2: float = _SHIPPED.gate_chi2
    reset_after_rejections: int = _SHIPPED.reset_after_rejections
    max_noise_scale: float = _SHIPPED.max_noise_scale  # times the configured measurement std
    noise_adapt_rate: float = _SHIPPED.noise_adapt_rate  # per pose: 0.01 follows in ~100

    @classmethod
    def from_config(cls, config: SwarmConfig) -> FilterConfig:
        est = config.estimator.model_dump(exclude={"max_latency_s"})
        return cls(gap_limit_s=config.timeouts.pose_s, **est)


def check_config(c: FilterConfig) -> list[str]:
    """Problems with a filter configuration (empty when usable)."""
    problems = []
    for name in (
        "gap_limit_s",
        "tracking_age_s",
        "measurement_std_m",
        "measurement_std_rad",
        "max_speed_mps",
        "max_turn_radps",
        "gate_chi2",
    ):
        if not getattr(c, name) > 0:
            problems.append(f"{name} must be > 0")
    if c.tracking_age_s > c.gap_limit_s:
        problems.append("tracking_age_s must not exceed gap_limit_s")
    if c.history_s < 0:
        problems.append("history_s must be >= 0")
    if c.reset_after_rejections < 1:
        problems.append("reset_after_rejections must be >= 1")
    if c.max_noise_scale < 1:
        problems.append("max_noise_scale must be >= 1")
    if not 0 <= c.noise_adapt_rate < 1:
        problems.append("noise_adapt_rate must be in [0, 1)")
    return problems


@dataclass(frozen=True)
class UpdateResult:
    accepted: bool
    reason: Reason
    mahalanobis2: float = math.nan  # squared Mahalanobis distance of the innovation
    jump_m: float = math.nan  # distance from the last accepted pose


@dataclass(frozen=True)
class Estimate:
    x: float
    y: float
    theta: float
    std_xy: float  # std along the worst direction of the position covariance (m)
    std_theta: float
    age_s: float  # since the last accepted pose (inf when there has been none)
    status: Status
    noise_scale: float = 1.0  # measurement std in use / configured std

    @property
    def usable(self) -> bool:
        return self.status != "lost"

    def pose(self) -> FloatArray:
        return np.array([self.x, self.y, self.theta])


@dataclass(frozen=True)
class FilterStats:
    accepted: int
    rejected_jump: int
    rejected_gate: int
    stale: int
    late: int
    invalid: int
    reinits: int
    resets: int


@dataclass(frozen=True)
class _Fix:
    """An accepted (or candidate) measurement: its time and values."""

    t: float
    x: float
    y: float
    yaw: float


# A symmetric 3x3 matrix by its upper triangle: (m00, m01, m02, m11, m12, m22).
Cov = tuple[float, float, float, float, float, float]
State = tuple[float, float, float]


def _diag(a: float, b: float, c: float) -> Cov:
    return (a, 0.0, 0.0, b, 0.0, c)


@dataclass(frozen=True)
class _Segment:
    t: float  # the command (v, w) applies from t on
    v: float
    w: float


def _within_reach(a: _Fix, b: _Fix, c: FilterConfig, noise_scale: float) -> tuple[bool, float]:
    """Whether pose b could follow pose a physically; and the distance between them.

    The margins widen with the measurement noise in use (4 sigma of one measurement).
    """
    dt = max(0.0, b.t - a.t)
    dist = math.hypot(b.x - a.x, b.y - a.y)
    turn = abs(wrap_angle(b.yaw - a.yaw))
    margin_m = c.jump_margin_m + 4.0 * noise_scale * c.measurement_std_m
    margin_rad = c.jump_margin_rad + 4.0 * noise_scale * c.measurement_std_rad
    ok = dist <= c.max_speed_mps * dt + margin_m and turn <= c.max_turn_radps * dt + margin_rad
    return ok, dist


def _predict(x: State, p: Cov, v: float, w: float, dt: float, c: FilterConfig) -> tuple[State, Cov]:
    """One constant-command segment: exact arc for the mean, linearised for the covariance.

    The covariance is F P F^T + G diag(sv^2, sw^2) G^T dt, with F the identity but for its
    heading column (a, b, 1) and G = [[cos m, 0], [sin m, 0], [0, 1]] at the mid heading m.
    """
    if dt <= 0.0:
        return x, p
    x0, y0, th0 = x
    x1, y1, th1 = unicycle_step(x0, y0, th0, v, w, dt)
    # The exact arc's derivative with respect to the initial heading is the displacement
    # turned by +90 deg; this holds for straight segments too.
    a, b = -(y1 - y0), x1 - x0
    mid = th0 + 0.5 * w * dt
    cm, sm = math.cos(mid), math.sin(mid)
    sv = c.speed_noise_mps + c.speed_noise_ratio * abs(v)
    sw = c.turn_noise_radps + c.turn_noise_ratio * abs(w)
    qv, qw = sv * sv * dt, sw * sw * dt
    p00, p01, p02, p11, p12, p22 = p
    return (x1, y1, th1), (
        p00 + 2.0 * a * p02 + a * a * p22 + cm * cm * qv,
        p01 + a * p12 + b * p02 + a * b * p22 + cm * sm * qv,
        p02 + a * p22,
        p11 + 2.0 * b * p12 + b * b * p22 + sm * sm * qv,
        p12 + b * p22,
        p22 + qw,
    )


def _innovation(p: Cov, r: State, nu: State) -> tuple[float, Cov]:
    """The squared Mahalanobis distance of innovation `nu`, and S^-1 for S = P + diag(r)."""
    p00, p01, p02, p11, p12, p22 = p
    s00, s11, s22 = p00 + r[0], p11 + r[1], p22 + r[2]
    # S^-1 = adj(S) / det(S): S is symmetric, and so its adjugate.
    a00 = s11 * s22 - p12 * p12
    a01 = p02 * p12 - p01 * s22
    a02 = p01 * p12 - p02 * s11
    a11 = s00 * s22 - p02 * p02
    a12 = p01 * p02 - s00 * p12
    a22 = s00 * s11 - p01 * p01
    det = s00 * a00 + p01 * a01 + p02 * a02
    if not det > 0.0:
        raise ArithmeticError("innovation covariance is not positive definite")
    i00, i01, i02, i11, i12, i22 = (a / det for a in (a00, a01, a02, a11, a12, a22))
    n0, n1, n2 = nu
    d2 = (
        n0 * (i00 * n0 + i01 * n1 + i02 * n2)
        + n1 * (i01 * n0 + i11 * n1 + i12 * n2)
        + n2 * (i02 * n0 + i12 * n1 + i22 * n2)
    )
    return d2, (i00, i01, i02, i11, i12, i22)


Mat = tuple[float, float, float, float, float, float, float, float, float]  # 3x3, row-major


def _times_sym(m: Mat, s: Cov) -> Mat:
    """m @ s for a full m and a symmetric s."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    s00, s01, s02, s11, s12, s22 = s
    return (
        m00 * s00 + m01 * s01 + m02 * s02,
        m00 * s01 + m01 * s11 + m02 * s12,
        m00 * s02 + m01 * s12 + m02 * s22,
        m10 * s00 + m11 * s01 + m12 * s02,
        m10 * s01 + m11 * s11 + m12 * s12,
        m10 * s02 + m11 * s12 + m12 * s22,
        m20 * s00 + m21 * s01 + m22 * s02,
        m20 * s01 + m21 * s11 + m22 * s12,
        m20 * s02 + m21 * s12 + m22 * s22,
    )


def _correct(x: State, p: Cov, nu: State, s_inv: Cov, r: State) -> tuple[State, Cov]:
    """The Kalman correction by innovation `nu`, with the gain K = P S^-1.

    The covariance is in Joseph form, (I - K) P (I - K)^T + K diag(r) K^T, which stays
    symmetric positive definite.
    """
    p00, p01, p02, p11, p12, p22 = p
    k = _times_sym((p00, p01, p02, p01, p11, p12, p02, p12, p22), s_inv)
    k00, k01, k02, k10, k11, k12, k20, k21, k22 = k
    n0, n1, n2 = nu
    post = (
        x[0] + k00 * n0 + k01 * n1 + k02 * n2,
        x[1] + k10 * n0 + k11 * n1 + k12 * n2,
        wrap_angle(x[2] + k20 * n0 + k21 * n1 + k22 * n2),
    )
    # L = I - K, B = L P; then the upper triangle of B L^T + K R K^T.
    lm: Mat = (1.0 - k00, -k01, -k02, -k10, 1.0 - k11, -k12, -k20, -k21, 1.0 - k22)
    l00, l01, l02, l10, l11, l12, l20, l21, l22 = lm
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = _times_sym(lm, p)
    r0, r1, r2 = r
    cov = (
        b00 * l00 + b01 * l01 + b02 * l02 + k00 * k00 * r0 + k01 * k01 * r1 + k02 * k02 * r2,
        b00 * l10 + b01 * l11 + b02 * l12 + k00 * k10 * r0 + k01 * k11 * r1 + k02 * k12 * r2,
        b00 * l20 + b01 * l21 + b02 * l22 + k00 * k20 * r0 + k01 * k21 * r1 + k02 * k22 * r2,
        b10 * l10 + b11 * l11 + b12 * l12 + k10 * k10 * r0 + k11 * k11 * r1 + k12 * k12 * r2,
        b10 * l20 + b11 * l21 + b12 * l22 + k10 * k20 * r0 + k11 * k21 * r1 + k12 * k22 * r2,
        b20 * l20 + b21 * l21 + b22 * l22 + k20 * k20 * r0 + k21 * k21 * r1 + k22 * k22 * r2,
    )
    return post, cov


class PoseFilter:
    """The filter of one robot. Not thread-safe; call from one loop."""

    def __init__(self, config: FilterConfig | None = None) -> None:
        self.cfg = config or FilterConfig()
        problems = check_config(self.cfg)
        if problems:
            raise ValueError("; ".join(problems))
        c = self.cfg
        self._r0: State = (
            c.measurement_std_m**2,
            c.measurement_std_m**2,
            c.measurement_std_rad**2,
        )  # the measurement noise's diagonal
        self._scale2 = 1.0  # variance scale on _r0, adapted to the innovations
        self._r = self._r0
        self._x: State | None = None  # posterior at the anchor time
        self._p: Cov = _diag(*self._r)
        self._t = 0.0  # anchor time
        self._cmd = (0.0, 0.0)  # command in effect at the anchor time
        self._log: deque[_Segment] = deque()  # commands after the anchor, in time order
        self._last_cmd_t = -math.inf
        self._fix: _Fix | None = None  # last accepted measurement
        self._candidate: _Fix | None = None  # last rejected one, and how many agree
        self._candidate_count = 0
        self._n = dict.fromkeys(FilterStats.__dataclass_fields__, 0)

    # ---- inputs ----

    def command(self, v: float, w: float, t: float) -> None:
        """From time t on the robot is driven at (v, w) (what the driver was just sent)."""
        if not (math.isfinite(v) and math.isfinite(w) and math.isfinite(t)):
            raise ValueError(f"command must be finite, got v={v}, w={w}, t={t}")
        t = max(t, self._last_cmd_t)  # a clock never runs backwards; keep the log ordered
        self._last_cmd_t = t
        if self._x is None or t <= self._t:
            self._cmd = (v, w)
            if self._x is None:
                return
            # A command at (or before) the anchor replaces what was in effect there.
            self._log.clear()
            return
        if self._log and self._log[-1].t == t:
            self._log.pop()
        self._log.append(_Segment(t, v, w))
        self._fold(t - self.cfg.history_s)

    def update(self, x: float, y: float, yaw: float, t: float) -> UpdateResult:
        """Fuse a measured pose taken at time t."""
        if not all(math.isfinite(a) for a in (x, y, yaw, t)):
            self._n["invalid"] += 1
            return UpdateResult(False, "invalid")
        z = _Fix(t, x, y, wrap_angle(yaw))
        if self._x is None or self._fix is None:
            self._reinitialise(z)
            return UpdateResult(True, "init")
        if t < self._fix.t:
            self._n["stale"] += 1
            return UpdateResult(False, "stale")

        c = self.cfg
        reachable, dist = _within_reach(self._fix, z, c, math.sqrt(self._scale2))
        if t - self._fix.t > c.gap_limit_s and reachable:
            self._n["reinits"] += 1
            self._reinitialise(z)
            return UpdateResult(True, "reinit", jump_m=dist)

        late = t < self._t
        t_eff = max(t, self._t)
        prior_x, prior_p = self._propagate(t_eff)
        nu = (x - prior_x[0], y - prior_x[1], wrap_angle(z.yaw - prior_x[2]))
        d2, s_inv = _innovation(prior_p, self._r, nu)
        if reachable:
            self._adapt_noise(d2)

        if not reachable or d2 > c.gate_chi2:
            if self._note_rejection(z):
                self._n["resets"] += 1
                self._reinitialise(z)
                return UpdateResult(True, "reset", d2, dist)
            reason: Reason = "jump" if not reachable else "gate"
            self._n["rejected_jump" if not reachable else "rejected_gate"] += 1
            return UpdateResult(False, reason, d2, dist)

        post_x, post_p = _correct(prior_x, prior_p, nu, s_inv, self._r)
        self._move_anchor(t_eff, post_x, post_p)
        # The jump bound is measured from the filtered pose, which carries less noise than
        # the raw one it came from.
        self._fix = _Fix(t, *post_x)
        self._candidate, self._candidate_count = None, 0
        self._n["accepted"] += 1
        if late:
            self._n["late"] += 1
            return UpdateResult(True, "late", d2, dist)
        return UpdateResult(True, "ok", d2, dist)

    # ---- outputs ----

    def estimate(self, now: float) -> Estimate:
        """The pose predicted to `now`, its confidence and the status."""
        if self._x is None or self._fix is None:
            return Estimate(math.nan, math.nan, math.nan, math.inf, math.inf, math.inf, "lost")
        x, p = self._propagate(max(now, self._t))
        age = max(0.0, now - self._fix.t)
        c = self.cfg
        status: Status = (
            "tracking"
            if age <= c.tracking_age_s
            else ("predicting" if age <= c.gap_limit_s else "lost")
        )
        return Estimate(
            x[0],
            x[1],
            x[2],
            _largest_std(p),
            math.sqrt(max(0.0, p[5])),
            age,
            status,
            math.sqrt(self._scale2),
        )

    @property
    def stats(self) -> FilterStats:
        return FilterStats(**self._n)

    # ---- internals ----

    def _adapt_noise(self, d2: float) -> None:
        c = self.cfg
        step = c.noise_adapt_rate * (min(d2, c.gate_chi2) / 3.0 - 1.0)
        self._scale2 = min(max(self._scale2 * math.exp(step), 1.0), c.max_noise_scale**2)
        self._r = (
            self._r0[0] * self._scale2,
            self._r0[1] * self._scale2,
            self._r0[2] * self._scale2,
        )

    def _note_rejection(self, z: _Fix) -> bool:
        """Track consistent rejections; True when there are enough of them to reset."""
        scale = math.sqrt(self._scale2)
        if self._candidate is not None and _within_reach(self._candidate, z, self.cfg, scale)[0]:
            self._candidate_count += 1
        else:
            self._candidate_count = 1
        self._candidate = z
        return self._candidate_count >= self.cfg.reset_after_rejections

    def _reinitialise(self, z: _Fix) -> None:
        self._move_anchor(z.t, (z.x, z.y, z.yaw), _diag(*self._r))
        self._fix = z
        self._candidate, self._candidate_count = None, 0

    def _segments(self, t_end: float) -> list[tuple[float, float, float]]:
        """(v, w, dt) pieces from the anchor to t_end."""
        out = []
        t, (v, w) = self._t, self._cmd
        for seg in self._log:
            if seg.t >= t_end:
                break
            out.append((v, w, seg.t - t))
            t, v, w = seg.t, seg.v, seg.w
        out.append((v, w, t_end - t))
        return out

    def _propagate(self, t_end: float) -> tuple[State, Cov]:
        assert self._x is not None
        x, p = self._x, self._p
        for v, w, dt in self._segments(t_end):
            x, p = _predict(x, p, v, w, dt, self.cfg)
        return x, p

    def _move_anchor(self, t: float, x: State, p: Cov) -> None:
        """Make (x, p) the posterior at time t; commands before t are then in the past."""
        while self._log and self._log[0].t <= t:
            seg = self._log.popleft()
            self._cmd = (seg.v, seg.w)
        self._x, self._p, self._t = x, p, t

    def _fold(self, before: float) -> None:
        """Advance the anchor over logged commands older than `before` (bounds the replay)."""
        if self._x is None:
            return
        while self._log and self._log[0].t < before:
            seg = self._log[0]
            x, p = _predict(self._x, self._p, *self._cmd, seg.t - self._t, self.cfg)
            self._move_anchor(seg.t, x, p)


def _largest_std(p: Cov) -> float:
    """Square root of the largest eigenvalue of the 2x2 position block (closed form)."""
    a, b, d = p[0], p[1], p[3]
    half_trace = 0.5 * (a + d)
    root = math.sqrt(max(0.0, 0.25 * (a - d) ** 2 + b * b))
    return math.sqrt(max(0.0, half_trace + root))
