"""ROS 2 message types as Cyclone DDS sees them, declared for cyclonedds-python.

A ROS 2 node built on rmw_cyclonedds names its DDS types `<package>::msg::dds_::<Name>_`
and matches endpoints by that name and the topic alone, so these dataclasses, declared
with the same names and the same field order, are interchangeable with the robot's own.
cyclonedds-python makes structs final by default and writes them as plain CDR (XCDR1),
the only representation ROS 2 readers accept; `tb3_driver.cdr` holds the same layouts
without DDS, and the tests check both serialise to the same bytes.

Field names follow the .msg files; only the order and types matter on the wire.
"""

# No `from __future__ import annotations` here: cyclonedds reads the field types at class
# creation and cannot resolve string annotations of aliased names.
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Annotated

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int32, uint32

from tb3_driver.rmw_zenoh import ODOMETRY, TWIST, TWIST_STAMPED

# What `array[float64, 36]` expands to, spelled out so mypy needs no cyclonedds plugin.
Covariance = Annotated[Sequence[float64], array(float64, 36)]


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str = ""


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Twist(IdlStruct, typename=TWIST):
    linear: Vector3
    angular: Vector3


@dataclass
class TwistStamped(IdlStruct, typename=TWIST_STAMPED):
    header: Header
    twist: Twist


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: Covariance


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: Covariance


@dataclass
class Odometry(IdlStruct, typename=ODOMETRY):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance
