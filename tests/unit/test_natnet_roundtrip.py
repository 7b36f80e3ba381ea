"""Encode then decode is the identity, for every bitstream version 2.5 to 4.2 (hypothesis)."""

from __future__ import annotations

from typing import TypeVar

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mocap_bridge.natnet import (
    Asset,
    AssetDescription,
    AssetMarker,
    AssetMarkerDescription,
    AssetRigidBody,
    CameraDescription,
    ConnectionInfo,
    ConnectMessage,
    Dataset,
    Device,
    DeviceDescription,
    DisconnectMessage,
    DiscoveryMessage,
    EchoRequest,
    EchoResponse,
    ForcePlate,
    ForcePlateDescription,
    FrameOfData,
    KeepAlive,
    LabeledMarker,
    MarkerSet,
    MarkerSetDescription,
    Message,
    MessageString,
    ModelDefinitions,
    NatNetVersion,
    Request,
    RequestFrameOfData,
    RequestModelDefinitions,
    Response,
    RigidBody,
    RigidBodyDescription,
    RigidBodyMarker,
    RigidBodyMarkerDescription,
    Rules,
    ServerInfo,
    Skeleton,
    SkeletonDescription,
    UnknownDataset,
    UnrecognizedRequest,
    decode_packet,
    encode_packet,
)

T = TypeVar("T")
VERSIONS = [
    NatNetVersion.parse(v)
    for v in ("2.5", "2.6", "2.7", "2.9", "2.11", "3.0", "3.1", "4.0", "4.1", "4.2")
]

f32 = st.floats(width=32, allow_nan=False)
f64 = st.floats(allow_nan=False)
i32 = st.integers(-(2**31), 2**31 - 1)
u16 = st.integers(0, 2**16 - 1)
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
vec3 = st.tuples(f32, f32, f32)
quat = st.tuples(f32, f32, f32, f32)
name = st.text(st.characters(exclude_categories=["Cs"], exclude_characters="\0"), max_size=12)
version4 = st.tuples(*[st.integers(0, 255)] * 4)


def small(elements: st.SearchStrategy[T], n: int = 3) -> st.SearchStrategy[tuple[T, ...]]:
    return st.lists(elements, max_size=n).map(tuple)


def rigid_bodies(r: Rules) -> st.SearchStrategy[RigidBody]:
    markers = (
        small(st.builds(RigidBodyMarker, vec3, i32, f32)) if r.rigid_body_markers else st.just(())
    )
    return st.builds(
        RigidBody,
        i32,
        vec3,
        quat,
        f32,
        u16 if r.params else st.none(),
        markers,
    )


@st.composite
def frames(draw: st.DrawFn, v: NatNetVersion) -> FrameOfData:
    r = Rules.of(v)
    analog = small(small(f32, 4), 2)
    timestamp: st.SearchStrategy[float | None] = (
        f64 if r.timestamp_double else f32 if r.params else st.none()
    )
    return FrameOfData(
        frame_number=draw(i32),
        marker_sets=draw(small(st.builds(MarkerSet, name, small(vec3)))),
        legacy_markers=draw(small(vec3)),
        rigid_bodies=draw(small(rigid_bodies(r), 4)),
        skeletons=draw(small(st.builds(Skeleton, i32, small(rigid_bodies(r))), 2))
        if r.skeletons
        else (),
        assets=draw(
            small(
                st.builds(
                    Asset,
                    i32,
                    small(st.builds(AssetRigidBody, i32, vec3, quat, f32, u16)),
                    small(st.builds(AssetMarker, i32, vec3, f32, u16, f32)),
                ),
                2,
            )
        )
        if r.assets
        else (),
        labeled_markers=draw(
            small(
                st.builds(
                    LabeledMarker,
                    i32,
                    vec3,
                    f32,
                    u16 if r.params else st.none(),
                    f32 if r.labeled_residual else st.none(),
                ),
                4,
            )
        )
        if r.labeled_markers
        else (),
        force_plates=draw(small(st.builds(ForcePlate, i32, analog), 2)) if r.force_plates else (),
        devices=draw(small(st.builds(Device, i32, analog), 2)) if r.devices else (),
        latency=draw(f32) if r.latency else None,
        timecode=draw(u32),
        timecode_sub=draw(u32),
        timestamp=draw(timestamp),
        stamp_camera_mid_exposure=draw(u64) if r.hires_stamps else None,
        stamp_data_received=draw(u64) if r.hires_stamps else None,
        stamp_transmit=draw(u64) if r.hires_stamps else None,
        precision_timestamp=draw(st.none() | st.tuples(u32, u32))
        if r.precision_timestamp
        else None,
        params=draw(u16) if r.params else None,
    )


def rb_descriptions(r: Rules) -> st.SearchStrategy[RigidBodyDescription]:
    marker = st.builds(
        RigidBodyMarkerDescription,
        vec3,
        i32,
        name if r.description_marker_names else st.none(),
    )
    return st.builds(
        RigidBodyDescription,
        name,
        i32,
        i32,
        vec3,
        quat if r.description_rotation else st.none(),
        small(marker) if r.description_markers else st.just(()),
    )


def datasets(r: Rules) -> st.SearchStrategy[Dataset]:
    options: list[st.SearchStrategy[Dataset]] = [
        st.builds(MarkerSetDescription, name, small(name)),
        rb_descriptions(r),
        st.builds(SkeletonDescription, name, i32, small(rb_descriptions(r), 2)),
    ]
    if r.descriptions_3:
        options += [
            st.builds(
                ForcePlateDescription,
                i32,
                name,
                f32,
                f32,
                vec3,
                st.lists(f32, min_size=144, max_size=144).map(tuple),
                st.lists(f32, min_size=12, max_size=12).map(tuple),
                i32,
                i32,
                small(name),
            ),
            st.builds(DeviceDescription, i32, name, name, i32, i32, small(name)),
            st.builds(CameraDescription, name, vec3, quat),
        ]
    if r.assets:
        options.append(
            st.builds(
                AssetDescription,
                name,
                i32,
                i32,
                small(rb_descriptions(r), 2),
                small(st.builds(AssetMarkerDescription, name, i32, vec3, f32, u16)),
            )
        )
    if r.dataset_sizes:
        options.append(st.builds(UnknownDataset, st.integers(7, 1000), st.binary(max_size=20)))
    return st.one_of(options)


def control_messages() -> st.SearchStrategy[Message]:
    connection = st.builds(
        ConnectionInfo,
        u64,
        u16,
        st.booleans(),
        st.tuples(*[st.integers(0, 255)] * 4).map(lambda q: ".".join(map(str, q))),
    )
    fixed_name = name.filter(lambda s: len(s.encode()) < 256)
    return st.one_of(
        st.builds(ConnectMessage, fixed_name, version4, version4),
        st.builds(DiscoveryMessage, fixed_name, version4, version4),
        st.builds(ServerInfo, fixed_name, version4, version4, st.none() | connection),
        st.builds(Request, name),
        st.builds(Response, code=i32),
        st.builds(Response, text=name),
        st.builds(MessageString, name),
        st.builds(EchoRequest, u64),
        st.builds(EchoResponse, u64, u64),
        st.builds(UnrecognizedRequest, st.binary(max_size=300)),
        st.sampled_from(
            [
                RequestModelDefinitions(),
                RequestFrameOfData(),
                KeepAlive(),
                DisconnectMessage(),
            ]
        ),
    )


@pytest.mark.parametrize("version", VERSIONS, ids=str)
@settings(max_examples=80, deadline=None)
@given(data=st.data())
def test_frame_round_trip(version: NatNetVersion, data: st.DataObject) -> None:
    frame = data.draw(frames(version))
    assert decode_packet(encode_packet(frame, version), version) == frame


@pytest.mark.parametrize("version", VERSIONS, ids=str)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_model_definitions_round_trip(version: NatNetVersion, data: st.DataObject) -> None:
    defs = ModelDefinitions(data.draw(small(datasets(Rules.of(version)), 4)))
    assert decode_packet(encode_packet(defs, version), version) == defs


@settings(max_examples=300, deadline=None)
@given(message=control_messages(), version=st.sampled_from(VERSIONS))
def test_control_message_round_trip(message: Message, version: NatNetVersion) -> None:
    assert decode_packet(encode_packet(message, version), version) == message
