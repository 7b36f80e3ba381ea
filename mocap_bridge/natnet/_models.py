"""Model definitions (NAT_MODELDEF): what the frames will contain, dataset by dataset."""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, TypeAlias

from mocap_bridge.natnet._primitives import (
    I32,
    QUAT,
    VEC3,
    MessageId,
    NatNetDecodeError,
    NatNetEncodeError,
    Quat,
    Reader,
    Vec3,
    float_array,
    put_cstr,
)
from mocap_bridge.natnet._versions import NatNetVersion, Rules, rules_for_decoding


@dataclass(frozen=True, slots=True)
class MarkerSetDescription:
    DATASET_TYPE: ClassVar[int] = 0
    name: str
    marker_names: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class RigidBodyMarkerDescription:
    """A marker of a rigid body's model (3.0+): offset, active label, name (4.0+)."""

    offset: Vec3
    active_label: int = 0
    name: str | None = None


@dataclass(frozen=True, slots=True)
class RigidBodyDescription:
    DATASET_TYPE: ClassVar[int] = 1
    name: str
    id: int
    parent_id: int = -1
    offset: Vec3 = (0.0, 0.0, 0.0)
    rotation_offset: Quat | None = None  # 4.2+
    markers: tuple[RigidBodyMarkerDescription, ...] = ()  # 3.0+


@dataclass(frozen=True, slots=True)
class SkeletonDescription:
    DATASET_TYPE: ClassVar[int] = 2
    name: str
    id: int
    rigid_bodies: tuple[RigidBodyDescription, ...] = ()


@dataclass(frozen=True, slots=True)
class ForcePlateDescription:
    """A force plate (3.0+): geometry, 12x12 calibration matrix, 4 corners, channels."""

    DATASET_TYPE: ClassVar[int] = 3
    id: int
    serial: str
    width: float
    length: float
    origin: Vec3
    calibration: tuple[float, ...]  # 144 values, row-major
    corners: tuple[float, ...]  # 12 values: 4 corners x (x, y, z)
    plate_type: int
    channel_data_type: int
    channel_names: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class DeviceDescription:
    DATASET_TYPE: ClassVar[int] = 4
    id: int
    name: str
    serial: str
    device_type: int
    channel_data_type: int
    channel_names: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class CameraDescription:
    DATASET_TYPE: ClassVar[int] = 5
    name: str
    position: Vec3
    orientation: Quat


@dataclass(frozen=True, slots=True)
class AssetMarkerDescription:
    name: str
    id: int
    position: Vec3
    size: float
    params: int


@dataclass(frozen=True, slots=True)
class AssetDescription:
    DATASET_TYPE: ClassVar[int] = 6
    name: str
    asset_type: int
    id: int
    rigid_bodies: tuple[RigidBodyDescription, ...] = ()
    markers: tuple[AssetMarkerDescription, ...] = ()


@dataclass(frozen=True, slots=True)
class UnknownDataset:
    """A 4.1+ dataset of a type this decoder does not know, skipped by its byte count."""

    dataset_type: int
    payload: bytes


Dataset: TypeAlias = (
    MarkerSetDescription
    | RigidBodyDescription
    | SkeletonDescription
    | ForcePlateDescription
    | DeviceDescription
    | CameraDescription
    | AssetDescription
    | UnknownDataset
)


@dataclass(frozen=True, slots=True)
class ModelDefinitions:
    """NAT_MODELDEF, the reply to NAT_REQUEST_MODELDEF: what the frames will contain."""

    MESSAGE_ID: ClassVar[int] = MessageId.MODELDEF
    datasets: tuple[Dataset, ...] = ()

    def rigid_body_names(self) -> dict[int, str]:
        return {d.id: d.name for d in self.datasets if isinstance(d, RigidBodyDescription)}


_RB_DESC_HEAD = struct.Struct("<ii3f")  # id, parent id, offset
_ASSET_MARKER_DESC = struct.Struct("<i3ffH")
_FP_DIMS = struct.Struct("<ff3f")
_CAMERA = struct.Struct("<3f4f")


# --- decoding


def decode_model_definitions(r: Reader, version: NatNetVersion) -> ModelDefinitions:
    rules = rules_for_decoding(version)
    n = r.count("datasets", 8 if rules.dataset_sizes else 5)
    datasets: list[Dataset] = []
    for _ in range(n):
        kind = r.int32("dataset type")
        if rules.dataset_sizes:
            size = r.int32("dataset byte count")
            if size < 0 or size > r.remaining():
                raise NatNetDecodeError(
                    f"dataset byte count {size} with {r.remaining()} bytes left"
                )
            outer_end = r.end
            start = r.pos
            r.end = start + size
            if kind in _DATASET_DECODERS:
                datasets.append(_DATASET_DECODERS[kind](r, rules))
                if r.pos != r.end:
                    raise NatNetDecodeError(
                        f"dataset type {kind} declares {size} bytes, its fields use {r.pos - start}"
                    )
            else:
                datasets.append(UnknownDataset(kind, r.buf[start : r.end]))
                r.pos = r.end
            r.end = outer_end
        else:
            decoder = _DATASET_DECODERS.get(kind)
            if decoder is None:
                raise NatNetDecodeError(f"unknown dataset type {kind} in NatNet {version}")
            datasets.append(decoder(r, rules))
    return ModelDefinitions(tuple(datasets))


def _decode_markerset_desc(r: Reader, rules: Rules) -> Dataset:
    name = r.string("markerset name")
    n = r.count("markerset marker names", 1)
    return MarkerSetDescription(name, tuple(r.string("marker name") for _ in range(n)))


def _rb_desc_min(rules: Rules) -> int:
    return (
        1
        + _RB_DESC_HEAD.size
        + (16 if rules.description_rotation else 0)
        + (4 if rules.description_markers else 0)
    )


def _decode_rb_desc(r: Reader, rules: Rules) -> RigidBodyDescription:
    name = r.string("rigid body name")
    rb_id, parent, ox, oy, oz = r.unpack(_RB_DESC_HEAD, "rigid body description")
    rotation = r.quat("rigid body rotation offset") if rules.description_rotation else None
    markers: tuple[RigidBodyMarkerDescription, ...] = ()
    if rules.description_markers:
        n = r.count("rigid body markers", 16 + (1 if rules.description_marker_names else 0))
        offsets = [r.vec3("marker offset") for _ in range(n)]
        labels = [r.int32("marker active label") for _ in range(n)]
        names: list[str | None] = (
            [r.string("marker name") for _ in range(n)]
            if rules.description_marker_names
            else [None] * n
        )
        markers = tuple(
            RigidBodyMarkerDescription(o, lab, nm)
            for o, lab, nm in zip(offsets, labels, names, strict=True)
        )
    return RigidBodyDescription(
        name,
        int(rb_id),
        int(parent),
        (ox, oy, oz),
        rotation,
        markers,
    )


def _decode_skeleton_desc(r: Reader, rules: Rules) -> Dataset:
    name = r.string("skeleton name")
    sk_id = r.int32("skeleton id")
    n = r.count("skeleton bones", _rb_desc_min(rules))
    return SkeletonDescription(name, sk_id, tuple(_decode_rb_desc(r, rules) for _ in range(n)))


def _need_3(rules: Rules, what: str) -> None:
    if not rules.descriptions_3:
        raise NatNetDecodeError(f"{what} descriptions exist from NatNet 3.0 on")


def _decode_force_plate_desc(r: Reader, rules: Rules) -> Dataset:
    _need_3(rules, "force plate")
    fp_id = r.int32("force plate id")
    serial = r.string("force plate serial")
    width, length, ox, oy, oz = r.unpack(_FP_DIMS, "force plate dimensions")
    calibration = r.floats(144, "force plate calibration matrix")
    corners = r.floats(12, "force plate corners")
    plate_type = r.int32("force plate type")
    channel_type = r.int32("force plate channel data type")
    n = r.count("force plate channel names", 1)
    names = tuple(r.string("channel name") for _ in range(n))
    return ForcePlateDescription(
        fp_id,
        serial,
        width,
        length,
        (ox, oy, oz),
        calibration,
        corners,
        plate_type,
        channel_type,
        names,
    )


def _decode_device_desc(r: Reader, rules: Rules) -> Dataset:
    _need_3(rules, "device")
    dev_id = r.int32("device id")
    name = r.string("device name")
    serial = r.string("device serial")
    device_type = r.int32("device type")
    channel_type = r.int32("device channel data type")
    n = r.count("device channel names", 1)
    names = tuple(r.string("channel name") for _ in range(n))
    return DeviceDescription(dev_id, name, serial, device_type, channel_type, names)


def _decode_camera_desc(r: Reader, rules: Rules) -> Dataset:
    _need_3(rules, "camera")
    name = r.string("camera name")
    px, py, pz, qx, qy, qz, qw = r.unpack(_CAMERA, "camera pose")
    return CameraDescription(name, (px, py, pz), (qx, qy, qz, qw))


def _decode_asset_desc(r: Reader, rules: Rules) -> Dataset:
    if not rules.assets:
        raise NatNetDecodeError("asset descriptions exist from NatNet 4.1 on")
    name = r.string("asset name")
    asset_type = r.int32("asset type")
    asset_id = r.int32("asset id")
    n = r.count("asset rigid bodies", _rb_desc_min(rules))
    bodies = tuple(_decode_rb_desc(r, rules) for _ in range(n))
    m = r.count("asset markers", 1 + _ASSET_MARKER_DESC.size)
    markers = []
    for _ in range(m):
        marker_name = r.string("asset marker name")
        mid, x, y, z, size, params = r.unpack(_ASSET_MARKER_DESC, "asset marker")
        markers.append(AssetMarkerDescription(marker_name, mid, (x, y, z), size, params))
    return AssetDescription(name, asset_type, asset_id, bodies, tuple(markers))


_DATASET_DECODERS: dict[int, Callable[[Reader, Rules], Dataset]] = {
    0: _decode_markerset_desc,
    1: _decode_rb_desc,
    2: _decode_skeleton_desc,
    3: _decode_force_plate_desc,
    4: _decode_device_desc,
    5: _decode_camera_desc,
    6: _decode_asset_desc,
}


# --- encoding


def encode_model_definitions(out: bytearray, m: ModelDefinitions, rules: Rules) -> None:
    carried = [d for d in m.datasets if _dataset_carried(d, rules)]
    out += I32.pack(len(carried))
    for d in carried:
        body = bytearray()
        if isinstance(d, UnknownDataset):
            out += I32.pack(d.dataset_type)
            body += d.payload
        else:
            out += I32.pack(d.DATASET_TYPE)
            _DATASET_ENCODERS[type(d)](body, d, rules)
        if rules.dataset_sizes:
            out += I32.pack(len(body))
        out += body


def _dataset_carried(d: Dataset, rules: Rules) -> bool:
    if isinstance(d, UnknownDataset):
        return rules.dataset_sizes
    if isinstance(d, AssetDescription):
        return rules.assets
    if isinstance(d, ForcePlateDescription | DeviceDescription | CameraDescription):
        return rules.descriptions_3
    return True


def _enc_markerset_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, MarkerSetDescription)
    put_cstr(out, d.name)
    out += I32.pack(len(d.marker_names))
    for name in d.marker_names:
        put_cstr(out, name)


def _enc_rb_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, RigidBodyDescription)
    put_cstr(out, d.name)
    out += _RB_DESC_HEAD.pack(d.id, d.parent_id, *d.offset)
    if rules.description_rotation:
        out += QUAT.pack(*(d.rotation_offset or (0.0, 0.0, 0.0, 1.0)))
    if rules.description_markers:
        out += I32.pack(len(d.markers))
        for mk in d.markers:
            out += VEC3.pack(*mk.offset)
        for mk in d.markers:
            out += I32.pack(mk.active_label)
        if rules.description_marker_names:
            for mk in d.markers:
                put_cstr(out, mk.name or "")


def _enc_skeleton_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, SkeletonDescription)
    put_cstr(out, d.name)
    out += I32.pack(d.id)
    out += I32.pack(len(d.rigid_bodies))
    for rb in d.rigid_bodies:
        _enc_rb_desc(out, rb, rules)


def _enc_force_plate_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, ForcePlateDescription)
    if len(d.calibration) != 144 or len(d.corners) != 12:
        raise NatNetEncodeError("a force plate has 144 calibration values and 12 corner values")
    out += I32.pack(d.id)
    put_cstr(out, d.serial)
    out += _FP_DIMS.pack(d.width, d.length, *d.origin)
    out += float_array(144).pack(*d.calibration)
    out += float_array(12).pack(*d.corners)
    out += I32.pack(d.plate_type)
    out += I32.pack(d.channel_data_type)
    out += I32.pack(len(d.channel_names))
    for name in d.channel_names:
        put_cstr(out, name)


def _enc_device_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, DeviceDescription)
    out += I32.pack(d.id)
    put_cstr(out, d.name)
    put_cstr(out, d.serial)
    out += I32.pack(d.device_type)
    out += I32.pack(d.channel_data_type)
    out += I32.pack(len(d.channel_names))
    for name in d.channel_names:
        put_cstr(out, name)


def _enc_camera_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, CameraDescription)
    put_cstr(out, d.name)
    out += _CAMERA.pack(*d.position, *d.orientation)


def _enc_asset_desc(out: bytearray, d: Dataset, rules: Rules) -> None:
    assert isinstance(d, AssetDescription)
    put_cstr(out, d.name)
    out += I32.pack(d.asset_type)
    out += I32.pack(d.id)
    out += I32.pack(len(d.rigid_bodies))
    for rb in d.rigid_bodies:
        _enc_rb_desc(out, rb, rules)
    out += I32.pack(len(d.markers))
    for mk in d.markers:
        put_cstr(out, mk.name)
        out += _ASSET_MARKER_DESC.pack(mk.id, *mk.position, mk.size, mk.params)


_DATASET_ENCODERS: dict[type, Callable[[bytearray, Dataset, Rules], None]] = {
    MarkerSetDescription: _enc_markerset_desc,
    RigidBodyDescription: _enc_rb_desc,
    SkeletonDescription: _enc_skeleton_desc,
    ForcePlateDescription: _enc_force_plate_desc,
    DeviceDescription: _enc_device_desc,
    CameraDescription: _enc_camera_desc,
    AssetDescription: _enc_asset_desc,
}
