"""Formation targets (report eq. 3.37, extended with the scale s of xi) and their derivatives.

    r_i^d = c + s R(theta) r_iF
    d/dt  = c' + s' R r + s theta' J R r                                   (J: +90 deg turn)
    d2/dt2 = c'' + s'' R r + 2 s' theta' J R r + s theta'' J R r - s theta'^2 R r

Pure numpy; xi = (x, y, theta, s) with its rate and accel from the consensus estimator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.geometry import FloatArray, rot2

_J = np.array([[0.0, -1.0], [1.0, 0.0]])


@dataclass(frozen=True)
class Target:
    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray


def target(xi: FloatArray, xi_rate: FloatArray, xi_accel: FloatArray, offset: FloatArray) -> Target:
    c = np.asarray(xi[:2], dtype=np.float64)
    theta, s = float(xi[2]), float(xi[3])
    c_dot, th_dot, s_dot = np.asarray(xi_rate[:2]), float(xi_rate[2]), float(xi_rate[3])
    c_dd, th_dd, s_dd = np.asarray(xi_accel[:2]), float(xi_accel[2]), float(xi_accel[3])
    rr = rot2(theta) @ np.asarray(offset, dtype=np.float64)
    jrr = _J @ rr
    position = c + s * rr
    velocity = c_dot + s_dot * rr + s * th_dot * jrr
    acceleration = (
        c_dd + s_dd * rr + 2.0 * s_dot * th_dot * jrr + s * th_dd * jrr - s * th_dot**2 * rr
    )
    return Target(position, velocity, acceleration)


def frame_for(
    position: FloatArray, offset: FloatArray, theta: float = 0.0, scale: float = 1.0
) -> FloatArray:
    """The xi with this heading and scale whose target for `offset` is exactly `position`:
    a bumpless start."""
    c = np.asarray(position[:2], dtype=np.float64) - scale * rot2(theta) @ np.asarray(offset)
    return np.array([c[0], c[1], theta, scale])
