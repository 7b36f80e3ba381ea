"""CDR bytes of Twist, TwistStamped and Odometry: exact layouts, round trips, bad input."""

from __future__ import annotations

import contextlib
import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tb3_driver import cdr

HEADER = bytes.fromhex("00010000")

# Twist(linear.x=0.1, angular.z=0.5): header, then six little-endian float64s.
TWIST_0_1_0_5 = bytes.fromhex(
    "000100009a9999999999b93f" + "00" * 8 + "00" * 8 + "00" * 8 + "00" * 8 + "000000000000e03f"
)

# TwistStamped: sec=1700000000, nanosec=123, frame_id "base_link" (length 10 with NUL, 22
# bytes of header so far, 2 of padding to align the first float64 on 8), then the Twist.
TWIST_STAMPED_BASE_LINK = (
    bytes.fromhex(
        "00010000"
        "00f15365"  # sec 1700000000
        "7b000000"  # nanosec 123
        "0a000000" + b"base_link\x00".hex() + "0000"
    )
    + TWIST_0_1_0_5[4:]
)

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
names = st.text(st.characters(blacklist_characters="\x00", codec="utf-8"), max_size=40)


def test_twist_is_52_bytes_with_plain_cdr_header() -> None:
    data = cdr.encode_twist(cdr.Twist.planar(0.1, 0.5))
    assert len(data) == 52
    assert data[:4] == HEADER
    assert data == TWIST_0_1_0_5


def test_twist_stamped_layout_pads_the_header_to_eight() -> None:
    msg = cdr.TwistStamped(
        cdr.Header(cdr.Time(1_700_000_000, 123), "base_link"), cdr.Twist.planar(0.1, 0.5)
    )
    data = cdr.encode_twist_stamped(msg)
    assert data == TWIST_STAMPED_BASE_LINK
    assert len(data) == 76
    assert cdr.decode_twist_stamped(data) == msg


@pytest.mark.parametrize(("frame_id", "size"), [("", 4 + 16 + 48), ("abc", 4 + 16 + 48)])
def test_short_frame_ids_share_one_padded_size(frame_id: str, size: int) -> None:
    # 4 + 4 + 4 + len+1 bytes of header, rounded up to 8 before the float64s.
    msg = cdr.TwistStamped(cdr.Header(cdr.Time(1, 2), frame_id), cdr.Twist())
    assert len(cdr.encode_twist_stamped(msg)) == size


def test_time_from_ns_splits_seconds() -> None:
    stamp = cdr.Time.from_ns(1_700_000_000_123_456_789)
    assert stamp == cdr.Time(1_700_000_000, 123_456_789)
    assert stamp.to_ns() == 1_700_000_000_123_456_789


@given(finite, finite, finite, finite, finite, finite)
def test_twist_round_trip(lx: float, ly: float, lz: float, ax: float, ay: float, az: float) -> None:
    twist = cdr.Twist(cdr.Vector3(lx, ly, lz), cdr.Vector3(ax, ay, az))
    assert cdr.decode_twist(cdr.encode_twist(twist)) == twist


@given(st.integers(-(2**31), 2**31 - 1), st.integers(0, 10**9 - 1), names, finite, finite)
def test_twist_stamped_round_trip(sec: int, nanosec: int, frame: str, v: float, w: float) -> None:
    msg = cdr.TwistStamped(cdr.Header(cdr.Time(sec, nanosec), frame), cdr.Twist.planar(v, w))
    data = cdr.encode_twist_stamped(msg)
    assert (len(data) - 4) % 8 == 0
    assert cdr.decode_twist_stamped(data) == msg


@given(names, names, finite, finite, finite, finite)
def test_odometry_round_trip(
    frame: str, child: str, x: float, y: float, qz: float, v: float
) -> None:
    msg = cdr.Odometry(
        cdr.Header(cdr.Time(5, 6), frame),
        child,
        cdr.Vector3(x, y, 0.0),
        cdr.Quaternion(0.0, 0.0, qz, 1.0),
        cdr.Twist.planar(v, -v),
    )
    assert cdr.decode_odometry(cdr.encode_odometry(msg)) == msg


def test_big_endian_twist_is_read_too() -> None:
    data = b"\x00\x00\x00\x00" + struct.pack(">6d", 0.1, 0, 0, 0, 0, 0.5)
    assert cdr.decode_twist(data) == cdr.Twist.planar(0.1, 0.5)


def test_odometry_with_nan_covariance_is_accepted() -> None:
    data = bytearray(cdr.encode_odometry(cdr.Odometry(position=cdr.Vector3(1.0, 2.0, 0.0))))
    # The first covariance float64 follows header (4+4+4+1 -> 16), child "" (4+1 -> 24 after
    # alignment) and the 7 pose values: offset 4 + 24 + 56.
    struct.pack_into("<d", data, 4 + 24 + 56, math.nan)
    assert cdr.decode_odometry(bytes(data)).position == cdr.Vector3(1.0, 2.0, 0.0)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"", "shorter than the 4-byte"),
        (b"\x00\x01", "shorter than the 4-byte"),
        (b"\x00\x07\x00\x00" + bytes(48), "expected plain CDR"),  # XCDR2
        (b"\x00\x03\x00\x00" + bytes(48), "expected plain CDR"),  # parameter list
        (TWIST_0_1_0_5[:51], "truncated"),
        (HEADER + struct.pack("<6d", math.nan, 0, 0, 0, 0, 0), "non-finite"),
        (HEADER + struct.pack("<6d", 0, 0, 0, 0, 0, math.inf), "non-finite"),
    ],
)
def test_bad_twist_is_a_cdr_error(data: bytes, message: str) -> None:
    with pytest.raises(cdr.CdrError, match=message):
        cdr.decode_twist(data)


@pytest.mark.parametrize(
    ("header_body", "message"),
    [
        (struct.pack("<iII", 1, 2, 0), "string length 0"),
        (struct.pack("<iII", 1, 2, 10**6), "string length"),
        (struct.pack("<iII", 1, 2, 4) + b"abcd", "not NUL-terminated"),
        (struct.pack("<iII", 1, 2, 3) + b"\xff\xfe\x00", "not UTF-8"),
        (struct.pack("<iII", 1, 10**9, 1) + b"\x00", "nanosec"),
    ],
)
def test_bad_header_is_a_cdr_error(header_body: bytes, message: str) -> None:
    with pytest.raises(cdr.CdrError, match=message):
        cdr.decode_twist_stamped(HEADER + header_body + bytes(64))


def test_encoding_refuses_what_no_robot_should_get() -> None:
    with pytest.raises(cdr.CdrError, match="NaN"):
        cdr.encode_twist(cdr.Twist.planar(math.nan, 0.0))
    with pytest.raises(cdr.CdrError, match="NUL"):
        cdr.encode_twist_stamped(cdr.TwistStamped(cdr.Header(frame_id="a\x00b")))
    with pytest.raises(cdr.CdrError, match="stamp"):
        cdr.encode_twist_stamped(cdr.TwistStamped(cdr.Header(cdr.Time(0, 10**9))))


@given(st.binary(max_size=200))
def test_any_bytes_decode_or_raise_cdr_error(data: bytes) -> None:
    for decode in (cdr.decode_twist, cdr.decode_twist_stamped, cdr.decode_odometry):
        with contextlib.suppress(cdr.CdrError):
            decode(HEADER + data)


class TestAgreesWithCycloneDds:
    """The hand-written layouts give the bytes cyclonedds-python gives for ROS 2's IDL."""

    @pytest.fixture(autouse=True)
    def _need_cyclonedds(self) -> None:
        pytest.importorskip("cyclonedds")

    def test_twist(self) -> None:
        from tb3_driver import ros2_types as r

        idl = r.Twist(r.Vector3(0.1, -0.2, 0.3), r.Vector3(-0.4, 0.5, -0.6))
        mine = cdr.Twist(cdr.Vector3(0.1, -0.2, 0.3), cdr.Vector3(-0.4, 0.5, -0.6))
        assert idl.serialize() == cdr.encode_twist(mine)

    @pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "abcd", "base_link", "ünï"])
    def test_twist_stamped(self, frame_id: str) -> None:
        from tb3_driver import ros2_types as r

        idl = r.TwistStamped(
            r.Header(r.Time(1_700_000_000, 999_999_999), frame_id),
            r.Twist(r.Vector3(0.2, 0, 0), r.Vector3(0, 0, -1.5)),
        )
        mine = cdr.TwistStamped(
            cdr.Header(cdr.Time(1_700_000_000, 999_999_999), frame_id), cdr.Twist.planar(0.2, -1.5)
        )
        assert idl.serialize() == cdr.encode_twist_stamped(mine)
        assert r.TwistStamped.deserialize(cdr.encode_twist_stamped(mine)) == idl

    def test_odometry(self) -> None:
        from tb3_driver import ros2_types as r

        idl = r.Odometry(
            r.Header(r.Time(12, 34), "odom"),
            "base_footprint",
            r.PoseWithCovariance(
                r.Pose(r.Point(1.5, -0.5, 0.0), r.Quaternion(0.0, 0.0, 0.6, 0.8)), [0.0] * 36
            ),
            r.TwistWithCovariance(r.Twist(r.Vector3(0.1, 0, 0), r.Vector3(0, 0, 0.2)), [0.0] * 36),
        )
        data = idl.serialize()
        odom = cdr.decode_odometry(data)
        assert odom.child_frame_id == "base_footprint"
        assert odom.position == cdr.Vector3(1.5, -0.5, 0.0)
        assert odom.orientation == cdr.Quaternion(0.0, 0.0, 0.6, 0.8)
        assert odom.twist == cdr.Twist.planar(0.1, 0.2)
        assert cdr.encode_odometry(odom) == data
