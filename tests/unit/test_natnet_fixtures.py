"""Every real Motive capture decodes to the values its README (from OptiTrack's samples) gives."""

from __future__ import annotations

from pathlib import Path

import pytest

from mocap_bridge.natnet import (
    ConnectMessage,
    DiscoveryMessage,
    EchoRequest,
    EchoResponse,
    FrameOfData,
    MarkerSetDescription,
    ModelDefinitions,
    NatNetDecodeError,
    NatNetVersion,
    RequestModelDefinitions,
    RigidBodyDescription,
    ServerInfo,
    decode_packet,
    encode_packet,
)

V3 = NatNetVersion(3, 0)


def fixture_dir() -> Path:
    return Path(__file__).resolve().parents[1] / "fixtures" / "natnet"


def load(name: str) -> bytes:
    return (fixture_dir() / name).read_bytes()


def frame(name: str, version: NatNetVersion) -> FrameOfData:
    msg = decode_packet(load(name), version)
    assert isinstance(msg, FrameOfData)
    return msg


def test_every_fixture_is_one_complete_datagram() -> None:
    files = sorted(fixture_dir().glob("natnet*/*.bin"))
    assert len(files) == 18
    for f in files:
        data = f.read_bytes()
        assert int.from_bytes(data[2:4], "little") == len(data) - 4, f.name


def test_connect_and_discovery_sender_block() -> None:
    connect = decode_packet(load("natnet3/connect_packet_v3.bin"), V3)
    assert connect == ConnectMessage("NatNetLib", (3, 0, 0, 0), (3, 0, 0, 0))
    discovery = decode_packet(load("natnet3/discovery_packet_v3.bin"), V3)
    assert discovery == DiscoveryMessage("NatNetLib", (3, 0, 0, 0), (3, 0, 0, 0))


def test_server_info_v3() -> None:
    info = decode_packet(load("natnet3/serverinfo_packet_v3.bin"), V3)
    assert isinstance(info, ServerInfo)
    assert info.app_name == "Motive"  # the bytes after the name's NUL are junk
    assert info.app_version == (2, 1, 0, 0)
    assert info.natnet_version == (3, 0, 0, 0)
    assert info.version == NatNetVersion(3, 0)
    assert info.connection is not None
    assert info.connection.clock_frequency == 3312787
    assert info.connection.data_port == 1511
    assert info.connection.multicast is True
    assert info.connection.multicast_group == "239.255.42.99"


def test_request_model_definitions_has_no_payload() -> None:
    assert decode_packet(load("natnet3/requestmodeldef_packet_v3.bin"), V3) == (
        RequestModelDefinitions()
    )


def test_model_definitions_v3() -> None:
    defs = decode_packet(load("natnet3/modeldef_packet_v3.bin"), V3)
    assert isinstance(defs, ModelDefinitions)
    assert len(defs.datasets) == 3
    rb, quad, everything = defs.datasets
    assert isinstance(rb, RigidBodyDescription)
    assert (rb.name, rb.id, rb.parent_id, rb.offset) == ("RaceQuad", 2, -1, (0.0, 0.0, 0.0))
    assert rb.rotation_offset is None  # 4.2+ only
    assert len(rb.markers) == 5
    assert rb.markers[0].offset == pytest.approx((0.16115899, 0.0350516, -0.0321813))
    assert quad == MarkerSetDescription("RaceQuad", tuple(f"Marker{i}" for i in range(1, 6)))
    assert isinstance(everything, MarkerSetDescription)
    assert everything.name == "all"
    assert everything.marker_names == tuple(f"RaceQuad_{i}" for i in range(1, 6))
    assert defs.rigid_body_names() == {2: "RaceQuad"}


def test_echo_request_and_response() -> None:
    assert decode_packet(load("natnet3/echorequest_packet_v3.bin"), V3) == EchoRequest(278554190)
    assert decode_packet(load("natnet3/echoresponse_packet_v3.bin"), V3) == EchoResponse(
        278554190, 1416498545924
    )


def test_frame_162734() -> None:
    f = frame("natnet3/mocapframe_packet_v3.bin", V3)
    assert f.frame_number == 162734
    assert f.marker_sets == ()
    assert len(f.legacy_markers) == 5
    (rb,) = f.rigid_bodies
    assert rb.id == 2
    assert rb.position == pytest.approx((0.1744466, 1.4471314, -0.7343040), abs=1e-7)
    assert rb.orientation == pytest.approx(
        (-0.05459423, 0.5099482, 0.04370357, -0.8573577), abs=1e-7
    )
    assert rb.mean_error == pytest.approx(0.0005152203)
    assert rb.params == 1 and rb.tracking_valid
    assert rb.markers == ()
    assert f.skeletons == ()
    assert len(f.labeled_markers) == 6
    first, last = f.labeled_markers[0], f.labeled_markers[5]
    assert (first.model_id, first.marker_id, first.params) == (2, 1, 10)
    assert (last.model_id, last.marker_id, last.params) == (0, 50007, 18)
    assert f.force_plates == () and f.devices == ()
    assert (f.timecode, f.timecode_sub) == (0, 0)
    assert f.timestamp == 1356.1166666666666
    assert f.stamp_camera_mid_exposure == 1416497730518
    assert f.stamp_data_received == 1416497745808
    assert f.stamp_transmit == 1416497748722
    assert f.params == 0
    assert f.latency is None and f.precision_timestamp is None
    latency = f.server_latency_s(3312787)
    assert latency is not None
    assert latency * 1000 == pytest.approx(5.495, abs=5e-4)


def test_frame_269007_occluded() -> None:
    f = frame("natnet3/mocapframe_packet_occluded_v3.bin", V3)
    assert f.frame_number == 269007
    assert [(m.name, len(m.markers)) for m in f.marker_sets] == [("FakeTree", 5), ("all", 5)]
    (rb,) = f.rigid_bodies
    assert rb.id == 7
    assert rb.position == pytest.approx((-0.15413156, 0.28294480, 0.47066432), abs=1e-7)
    assert rb.orientation == pytest.approx(
        (-0.00033393, -0.00014821, 0.00524858, -0.99998617), abs=1e-7
    )
    assert rb.tracking_valid
    assert len(f.labeled_markers) == 4


@pytest.mark.parametrize(
    ("motive", "version", "frames"),
    [
        ("1.5.0", (2, 5), (92881, 92882)),
        ("1.7.2", (2, 7), (411213, 411214)),
        ("1.9.0", (2, 9), (11823217, 11823218)),
    ],
)
def test_natnet2_server_info_and_frames(
    motive: str, version: tuple[int, int], frames: tuple[int, int]
) -> None:
    v = NatNetVersion(*version)
    info = decode_packet(load(f"natnet2/frame-motive-{motive}-000.bin"), v)
    assert isinstance(info, ServerInfo)
    assert info.app_name == "NatNetLib"
    assert info.natnet_version == (*version, 0, 0)
    assert info.connection is None  # a 2.x server info is the bare 264-byte sender block
    assert info.version == v
    for k, number in zip("12", frames, strict=True):
        f = frame(f"natnet2/frame-motive-{motive}-00{k}.bin", v)
        assert f.frame_number == number
        (rb,) = f.rigid_bodies
        assert [m.id for m in rb.markers] == [1, 2, 3]  # per-body marker arrays before 3.0
        assert len(f.labeled_markers) == 3
        assert f.latency is not None
        assert f.stamp_transmit is None


def test_natnet25_has_no_timestamp_nor_params() -> None:
    f = frame("natnet2/frame-motive-1.5.0-001.bin", NatNetVersion(2, 5))
    assert [m.name for m in f.marker_sets] == ["Rigid Body 1", "all"]
    assert f.timestamp is None and f.params is None
    assert f.rigid_bodies[0].params is None
    assert f.rigid_bodies[0].tracking_valid  # no bit before 2.6: taken as tracked
    assert f.labeled_markers[0].params is None


def test_natnet27_timestamp_and_valid_bit() -> None:
    a = frame("natnet2/frame-motive-1.7.2-001.bin", NatNetVersion(2, 7))
    b = frame("natnet2/frame-motive-1.7.2-002.bin", NatNetVersion(2, 7))
    assert a.timestamp == pytest.approx(3426.775)
    assert b.timestamp == pytest.approx(3426.78333, abs=1e-5)
    assert a.rigid_bodies[0].params == 1 and a.params == 0


def test_natnet29_force_plates_but_no_devices() -> None:
    f = frame("natnet2/frame-motive-1.9.0-001.bin", NatNetVersion(2, 9))
    assert [m.name for m in f.marker_sets] == ["Triangle", "all"]
    assert f.rigid_bodies[0].id == 2
    assert f.force_plates == () and f.devices == ()
    assert f.timestamp == pytest.approx(98526.80833, abs=1e-5)


@pytest.mark.parametrize("version", ["2.5", "2.9", "4.1", "4.2"])
def test_wrong_version_is_an_error_not_shifted_counts(version: str) -> None:
    with pytest.raises(NatNetDecodeError):
        decode_packet(load("natnet3/mocapframe_packet_v3.bin"), NatNetVersion.parse(version))


@pytest.mark.parametrize(
    ("name", "version"),
    [
        ("natnet3/mocapframe_packet_v3.bin", (3, 0)),
        ("natnet3/mocapframe_packet_occluded_v3.bin", (3, 0)),
        ("natnet3/modeldef_packet_v3.bin", (3, 0)),
        ("natnet3/connect_packet_v3.bin", (3, 0)),
        ("natnet3/echoresponse_packet_v3.bin", (3, 0)),
        ("natnet2/frame-motive-1.5.0-001.bin", (2, 5)),
        ("natnet2/frame-motive-1.7.2-002.bin", (2, 7)),
        ("natnet2/frame-motive-1.9.0-001.bin", (2, 9)),
    ],
)
def test_reencoding_a_capture_gives_its_bytes_back(name: str, version: tuple[int, int]) -> None:
    data = load(name)
    v = NatNetVersion(*version)
    assert encode_packet(decode_packet(data, v), v) == data
