"""Up-axis conventions: the README's worked example, and the emitter's inverse mapping."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mocap_bridge.axes import FloorPose, UpAxis, floor_pose, natnet_pose
from swarm.geometry import yaw_from_quaternion

FRAME_162734_POSITION = (0.1744466, 1.4471314, -0.7343040)
FRAME_162734_Q = (-0.05459423, 0.5099482, 0.04370357, -0.8573577)


def test_worked_example_frame_162734_y_up() -> None:
    p = floor_pose(FRAME_162734_POSITION, FRAME_162734_Q, UpAxis.Y)
    assert p.x == pytest.approx(0.1744466)
    assert p.y == pytest.approx(0.7343040)  # Y = -z
    assert p.height == pytest.approx(1.4471314)
    assert p.yaw == pytest.approx(-1.0699, abs=5e-5)


def test_y_up_is_the_default() -> None:
    assert floor_pose(FRAME_162734_POSITION, FRAME_162734_Q) == floor_pose(
        FRAME_162734_POSITION, FRAME_162734_Q, UpAxis.Y
    )


def test_motive_z_up_of_the_same_pose_gives_the_same_floor_pose() -> None:
    # Motive's Z-up stream is its Y-up stream turned +90 degrees about x:
    # (x, y, z) -> (x, -z, y), and the orientation likewise.
    x, y, z = FRAME_162734_POSITION
    qx, qy, qz, qw = FRAME_162734_Q
    h = math.sqrt(0.5)
    rx, ry, rz, rw = (h, 0.0, 0.0, h)  # +90 degrees about x
    q = (
        rw * qx + rx * qw + ry * qz - rz * qy,
        rw * qy - rx * qz + ry * qw + rz * qx,
        rw * qz + rx * qy - ry * qx + rz * qw,
        rw * qw - rx * qx - ry * qy - rz * qz,
    )
    z_up = floor_pose((x, -z, y), q, UpAxis.Z)
    y_up = floor_pose(FRAME_162734_POSITION, FRAME_162734_Q, UpAxis.Y)
    assert (z_up.x, z_up.y, z_up.yaw, z_up.height) == pytest.approx(
        (y_up.x, y_up.y, y_up.yaw, y_up.height), abs=1e-6
    )


def test_z_up_yaw_agrees_with_the_kernel_for_unit_quaternions() -> None:
    q = (0.1, -0.2, 0.3, 0.9)
    n = math.sqrt(sum(c * c for c in q))
    unit = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
    assert floor_pose((0, 0, 0), unit, UpAxis.Z).yaw == pytest.approx(yaw_from_quaternion(*unit))
    # The norm-free form gives the same heading for the denormalised quaternion.
    assert floor_pose((0, 0, 0), q, UpAxis.Z).yaw == pytest.approx(yaw_from_quaternion(*unit))


def test_quarter_turn_left_in_y_up() -> None:
    # A rotation of +90 degrees about +y turns +x into -z, which is +Y on the floor.
    s = math.sqrt(0.5)
    assert floor_pose((0, 0, 0), (0.0, s, 0.0, s)).yaw == pytest.approx(math.pi / 2)


def test_parse() -> None:
    assert UpAxis.parse("Y") is UpAxis.Y and UpAxis.parse(" z ") is UpAxis.Z
    with pytest.raises(ValueError, match="expected 'y'"):
        UpAxis.parse("x")


angles = st.floats(-math.pi + 1e-9, math.pi)
coords = st.floats(-50, 50)


@given(x=coords, y=coords, yaw=angles, height=st.floats(0, 3), up=st.sampled_from(UpAxis))
def test_natnet_pose_inverts_floor_pose(
    x: float, y: float, yaw: float, height: float, up: UpAxis
) -> None:
    position, q = natnet_pose(x, y, yaw, height, up)
    p = floor_pose(position, q, up)
    assert isinstance(p, FloorPose)
    assert (p.x, p.y, p.height) == pytest.approx((x, y, height))
    assert math.remainder(p.yaw - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert -math.pi < p.yaw <= math.pi
