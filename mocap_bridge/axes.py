"""Axis conventions: Motive's 3-D rigid-body pose <-> the swarm's floor pose (x, y, yaw).

Theory of operation
-------------------
The swarm's world frame is the floor plane: x and y on the floor, z up, yaw counter-clockwise
from +x seen from above (right-handed). Motive streams in one of two right-handed conventions,
chosen in its streaming settings ("Up Axis"), and the bridge's `up_axis` setting must match it:

* Y-up (Motive's default): x and z span the floor, y points up. The floor frame is
  X = x, Y = -z (so that X, Y, up = x, -z, y is right-handed), and the yaw is the heading of
  the body's +x axis projected on the floor:
  yaw = atan2(2 (qw qy - qx qz), qw^2 + qx^2 - qy^2 - qz^2).
* Z-up: x and y span the floor, z points up: X = x, Y = y,
  yaw = atan2(2 (qw qz + qx qy), qw^2 + qx^2 - qy^2 - qz^2).

Motive's Z-up output is its Y-up output turned +90 degrees about x, so the same physical
pose gives the same floor pose under either setting, provided the setting matches Motive's.
For a unit quaternion, qw^2 + qx^2 - qy^2 - qz^2 = 1 - 2 (qy^2 + qz^2), the textbook form;
the form used here needs no normalisation, so a slightly denormalised quaternion off the
wire gives the same heading.

Worked example (fixture natnet3/mocapframe_packet_v3.bin, frame 162734, Y-up): rigid body 2
at (0.1744466, 1.4471314, -0.7343040), q = (-0.05459423, 0.5099482, 0.04370357, -0.8573577):

    X = 0.1744466, Y = 0.7343040, height = 1.4471314
    2 (qw qy - qx qz) = 2 (-0.4372080 + 0.0023860) = -0.8696441
    qw^2 + qx^2 - qy^2 - qz^2 = 0.7350622 + 0.0029805 - 0.2600472 - 0.0019100 = 0.4760856
    yaw = atan2(-0.8696441, 0.4760856) = -1.0699 rad

The inverse (`natnet_pose`) is what the sim world's emitter uses to stream a floor pose as
Motive would: a rotation about the up axis by yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class UpAxis(StrEnum):
    """Motive's streaming "Up Axis" setting."""

    Y = "y"
    Z = "z"

    @classmethod
    def parse(cls, text: str) -> UpAxis:
        try:
            return cls(text.strip().lower())
        except ValueError:
            raise ValueError(f"up axis {text!r}: expected 'y' (Motive's default) or 'z'") from None


@dataclass(frozen=True, slots=True)
class FloorPose:
    x: float
    y: float
    yaw: float  # radians, (-pi, pi]
    height: float  # along the up axis


def floor_pose(position: Vec3, orientation: Quat, up: UpAxis = UpAxis.Y) -> FloorPose:
    """The floor pose of a rigid body streamed in the `up` convention."""
    px, py, pz = position
    qx, qy, qz, qw = orientation
    heading_x = qw * qw + qx * qx - qy * qy - qz * qz
    if up is UpAxis.Y:
        yaw = math.atan2(2.0 * (qw * qy - qx * qz), heading_x)
        return FloorPose(px, -pz, _wrap(yaw), py)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), heading_x)
    return FloorPose(px, py, _wrap(yaw), pz)


def natnet_pose(
    x: float, y: float, yaw: float, height: float = 0.0, up: UpAxis = UpAxis.Y
) -> tuple[Vec3, Quat]:
    """Position and quaternion (qx, qy, qz, qw) that Motive would stream for a floor pose."""
    s, c = math.sin(yaw / 2.0), math.cos(yaw / 2.0)
    if up is UpAxis.Y:
        return (x, height, -y), (0.0, s, 0.0, c)
    return (x, y, height), (0.0, 0.0, s, c)


def quaternion_norm(orientation: Quat) -> float:
    return math.sqrt(sum(q * q for q in orientation))


def _wrap(a: float) -> float:
    # atan2 already lands in [-pi, pi]; the protocol's interval is (-pi, pi].
    return math.pi if a <= -math.pi else a
