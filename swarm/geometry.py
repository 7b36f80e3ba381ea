"""SE(2) geometry and differential-drive kinematics (report eqs. 3.1-3.5), pure numpy.

The Burger's constants come from ROBOTIS' published parameters (wheel radius and separation)
and from the clamps its motor board's firmware really applies, lower than the advertised 0.22 m/s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class DiffDriveLimits:
    """Physical limits of a differential-drive robot."""

    wheel_radius_m: float
    wheel_separation_m: float
    robot_radius_m: float
    max_wheel_speed_mps: float
    max_linear_mps: float
    max_angular_radps: float

    def wheel_speeds(self, v: float, w: float) -> tuple[float, float]:
        """Rim speeds of the left and right wheels (m/s) for body velocities (eq. 3.4 times r)."""
        half = 0.5 * self.wheel_separation_m
        return v - w * half, v + w * half

    def body_velocity(self, left_mps: float, right_mps: float) -> tuple[float, float]:
        """Body (v, w) from wheel rim speeds (eq. 3.3 times r)."""
        return 0.5 * (left_mps + right_mps), (right_mps - left_mps) / self.wheel_separation_m


# Firmware clamp 0.033 m * 2 pi * 61 rpm / 60 = 0.2108 m/s; the angular clamp is 2.635 rad/s.
BURGER = DiffDriveLimits(
    wheel_radius_m=0.033,
    wheel_separation_m=0.160,
    robot_radius_m=0.105,
    max_wheel_speed_mps=0.21,
    max_linear_mps=0.21,
    max_angular_radps=2.63,
)


def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


def wrap_angles(a: FloatArray) -> FloatArray:
    """Vectorised `wrap_angle`: result in (-pi, pi]."""
    w = np.mod(a + np.pi, 2.0 * np.pi)
    w = np.where(w <= 0.0, w + 2.0 * np.pi, w)
    return np.asarray(w - np.pi, dtype=np.float64)


def rot2(theta: float) -> FloatArray:
    """2-D rotation matrix R(theta)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def formation_points(xi: FloatArray | Sequence[float], offsets: FloatArray) -> FloatArray:
    """Report eq. 3.37 with the scale, for every robot: offsets (N, 2) -> points (N, 2)."""
    x = np.asarray(xi, dtype=np.float64)
    r = rot2(float(x[2]))
    return np.asarray(x[:2] + float(x[3]) * np.asarray(offsets) @ r.T, dtype=np.float64)


def unicycle_step(
    x: float, y: float, theta: float, v: float, w: float, dt: float
) -> tuple[float, float, float]:
    """Exact integration of the unicycle (eq. 3.2) over dt at constant (v, w)."""
    # The chord form: travel v dt sinc(w dt / 2) along the mid-step heading. Written as
    # r (sin th1 - sin th) it cancels catastrophically for tiny w, where r is huge.
    half = 0.5 * w * dt
    chord = v * dt * (math.sin(half) / half if abs(half) > 1e-12 else 1.0 - half * half / 6.0)
    mid = theta + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), wrap_angle(theta + w * dt)


def saturate_wheels(v: float, w: float, limits: DiffDriveLimits) -> tuple[float, float]:
    """Scale (v, w) down together so no wheel exceeds its limit; the curvature w/v is kept."""
    left, right = limits.wheel_speeds(v, w)
    peak = max(abs(left), abs(right))
    scale = 1.0
    if peak > limits.max_wheel_speed_mps:
        scale = limits.max_wheel_speed_mps / peak
    if abs(v) * scale > limits.max_linear_mps:
        scale = limits.max_linear_mps / abs(v)
    if abs(w) * scale > limits.max_angular_radps:
        scale = limits.max_angular_radps / abs(w)
    return v * scale, w * scale


def yaw_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw about +z of a z-up quaternion (x, y, z, w)."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
