"""ROS 2 names on DDS and Zenoh, and rmw_zenoh's attachment, byte for byte."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm.bus import key_matches
from tb3_driver import rmw_zenoh as rz

TWIST_STAMPED_HASH = "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
TWIST_HASH = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"


@pytest.mark.parametrize(
    ("namespace", "topic", "name"),
    [
        ("", "cmd_vel", "cmd_vel"),
        ("/", "/cmd_vel", "cmd_vel"),
        ("tb3_1", "cmd_vel", "tb3_1/cmd_vel"),
        ("/tb3_1/", "cmd_vel", "tb3_1/cmd_vel"),
        ("lab/tb3_1", "odom", "lab/tb3_1/odom"),
    ],
)
def test_names_on_each_middleware(namespace: str, topic: str, name: str) -> None:
    assert rz.ros_name(namespace, topic) == name
    assert rz.dds_topic(namespace, topic) == "rt/" + name
    assert rz.bridge_key(namespace, topic) == name


@pytest.mark.parametrize(
    ("namespace", "topic"),
    [
        ("", ""),
        ("1robot", "cmd_vel"),
        ("tb3 1", "cmd_vel"),
        ("a//b", "cmd_vel"),
        ("", "~/x"),
        ("", "cmd-vel"),
        ("{ns}", "cmd_vel"),
    ],
)
def test_names_ros_2_would_refuse(namespace: str, topic: str) -> None:
    with pytest.raises(rz.RosNameError):
        rz.ros_name(namespace, topic)


def test_rmw_key_of_the_reference_example() -> None:
    key = rz.rmw_key(30, "", "cmd_vel", rz.TWIST_STAMPED, rz.TYPE_HASHES[rz.TWIST_STAMPED])
    assert key == f"30/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/{TWIST_STAMPED_HASH}"


def test_rmw_key_with_namespace_and_twist() -> None:
    key = rz.rmw_key(0, "/tb3_1", "cmd_vel", rz.TWIST, rz.TYPE_HASHES[rz.TWIST])
    assert key == f"0/tb3_1/cmd_vel/geometry_msgs::msg::dds_::Twist_/{TWIST_HASH}"


def test_any_hash_expression_matches_the_robots_odometry_key() -> None:
    expr = rz.rmw_key_any_hash(30, "tb3_1", "odom", rz.ODOMETRY)
    assert expr == "30/tb3_1/odom/nav_msgs::msg::dds_::Odometry_/*"
    assert key_matches(expr, "30/tb3_1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_" + "ab" * 32)
    assert not key_matches(expr, "31/tb3_1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_00")


@pytest.mark.parametrize("bad", ["RIHS01_xyz", "RIHS02_" + "0" * 64, TWIST_HASH.upper(), ""])
def test_bad_type_hash(bad: str) -> None:
    with pytest.raises(rz.RosNameError, match="type hash"):
        rz.rmw_key(30, "", "cmd_vel", rz.TWIST, bad)


@pytest.mark.parametrize("domain", [-1, 233])
def test_domain_out_of_range(domain: int) -> None:
    with pytest.raises(rz.RosNameError, match="domain"):
        rz.rmw_key(domain, "", "cmd_vel", rz.TWIST, TWIST_HASH)


def test_subscriber_tokens_match_the_robots_subscription_only() -> None:
    expr = rz.subscriber_tokens(30, "tb3_1", "cmd_vel", rz.TWIST_STAMPED)
    qos = "::,10:,:,:,,"
    robot = (
        "@ros2_lv/30/aac3178e146ba6f1fc6e6a4085e77f21/0/11/MS/%/%tb3_1/turtlebot3_node/"
        f"%tb3_1%cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/{TWIST_STAMPED_HASH}/{qos}"
    )
    assert key_matches(expr, robot)
    assert not key_matches(expr, robot.replace("/MS/", "/MP/"))  # a publisher, not the robot
    assert not key_matches(expr, robot.replace("%tb3_1%cmd_vel", "%tb3_2%cmd_vel"))
    assert not key_matches(expr, robot.replace("TwistStamped_", "Twist_"))
    assert not key_matches(expr, robot.replace("@ros2_lv/30/", "@ros2_lv/0/"))


def test_attachment_layout() -> None:
    gid = bytes(range(16))
    data = rz.Attachment(1, 0x0102030405060708, gid).encode()
    assert data == (
        bytes.fromhex("0100000000000000")  # int64 sequence number 1, little-endian
        + bytes.fromhex("0807060504030201")  # int64 timestamp, little-endian
        + b"\x10"  # gid length 16 as LEB128
        + gid
    )
    assert len(data) == rz.ATTACHMENT_SIZE == 33


def test_attachment_negative_values_are_twos_complement() -> None:
    data = rz.Attachment(-1, -2, bytes(16)).encode()
    assert data[:16] == b"\xff" * 8 + b"\xfe" + b"\xff" * 7


@given(
    st.integers(-(2**63), 2**63 - 1),
    st.integers(-(2**63), 2**63 - 1),
    st.binary(min_size=16, max_size=16),
)
def test_attachment_round_trip(seq: int, stamp: int, gid: bytes) -> None:
    att = rz.Attachment(seq, stamp, gid)
    assert rz.Attachment.decode(att.encode()) == att


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"", "too short"),
        (bytes(16), "too short"),
        (bytes(16) + b"\x0f" + bytes(15), "gid length 15"),
        (bytes(16) + b"\x10" + bytes(15), "expected 33"),
        (bytes(16) + b"\x10" + bytes(17), "expected 33"),
        (bytes(16) + b"\x90\x01" + bytes(16), "gid length 144"),  # two-byte LEB128
        (bytes(16) + b"\x80", "LEB128"),
    ],
)
def test_bad_attachment(data: bytes, message: str) -> None:
    with pytest.raises(rz.AttachmentError, match=message):
        rz.Attachment.decode(data)


def test_attachment_refuses_what_rmw_zenoh_cannot_read() -> None:
    with pytest.raises(rz.AttachmentError, match="16"):
        rz.Attachment(1, 2, bytes(15))
    with pytest.raises(rz.AttachmentError, match="int64"):
        rz.Attachment(2**63, 0, bytes(16))


def test_type_hashes_are_well_formed() -> None:
    assert rz.TYPE_HASHES == {rz.TWIST: TWIST_HASH, rz.TWIST_STAMPED: TWIST_STAMPED_HASH}
    for value in rz.TYPE_HASHES.values():
        assert rz.check_type_hash(value) == value
