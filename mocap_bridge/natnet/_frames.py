"""Frames (NAT_FRAMEOFDATA): one motion-capture frame, laid out by the version's rules."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import ClassVar

from mocap_bridge.natnet._primitives import (
    F32,
    F64,
    I32,
    U16,
    VEC3,
    MessageId,
    NatNetDecodeError,
    Quat,
    Reader,
    Vec3,
    float_array,
    put_cstr,
)
from mocap_bridge.natnet._versions import NatNetVersion, Rules, rules_for_decoding


@dataclass(frozen=True, slots=True)
class MarkerSet:
    name: str
    markers: tuple[Vec3, ...] = ()


@dataclass(frozen=True, slots=True)
class RigidBodyMarker:
    """A marker carried inside a rigid body before 3.0."""

    position: Vec3
    id: int = 0
    size: float = 0.0


@dataclass(frozen=True, slots=True)
class RigidBody:
    id: int
    position: Vec3
    orientation: Quat  # qx, qy, qz, qw
    mean_error: float = 0.0
    params: int | None = None  # 2.6+; bit 0x01: tracked in this frame
    markers: tuple[RigidBodyMarker, ...] = ()  # before 3.0 only

    @property
    def tracking_valid(self) -> bool:
        """Bit 0x01 of params; before 2.6 the stream has no such bit, so True."""
        return self.params is None or bool(self.params & 0x01)


@dataclass(frozen=True, slots=True)
class Skeleton:
    id: int
    rigid_bodies: tuple[RigidBody, ...] = ()


@dataclass(frozen=True, slots=True)
class AssetRigidBody:
    id: int
    position: Vec3
    orientation: Quat
    mean_error: float
    params: int


@dataclass(frozen=True, slots=True)
class AssetMarker:
    id: int
    position: Vec3
    size: float
    params: int
    residual: float


@dataclass(frozen=True, slots=True)
class Asset:
    id: int
    rigid_bodies: tuple[AssetRigidBody, ...] = ()
    markers: tuple[AssetMarker, ...] = ()


@dataclass(frozen=True, slots=True)
class LabeledMarker:
    id: int  # model id in the high 16 bits, marker id in the low 16 (passive markers)
    position: Vec3
    size: float
    params: int | None = None  # 2.6+
    residual: float | None = None  # 3.0+, metres

    @property
    def model_id(self) -> int:
        return (self.id >> 16) & 0xFFFF

    @property
    def marker_id(self) -> int:
        return self.id & 0xFFFF


@dataclass(frozen=True, slots=True)
class ForcePlate:
    id: int
    channels: tuple[tuple[float, ...], ...] = ()  # per channel, its sub-frame samples


@dataclass(frozen=True, slots=True)
class Device:
    id: int
    channels: tuple[tuple[float, ...], ...] = ()


@dataclass(frozen=True, slots=True)
class FrameOfData:
    """NAT_FRAMEOFDATA: one motion-capture frame."""

    MESSAGE_ID: ClassVar[int] = MessageId.FRAMEOFDATA
    frame_number: int
    marker_sets: tuple[MarkerSet, ...] = ()
    legacy_markers: tuple[Vec3, ...] = ()
    rigid_bodies: tuple[RigidBody, ...] = ()
    skeletons: tuple[Skeleton, ...] = ()
    assets: tuple[Asset, ...] = ()  # 4.1+
    labeled_markers: tuple[LabeledMarker, ...] = ()  # 2.3+
    force_plates: tuple[ForcePlate, ...] = ()  # 2.9+
    devices: tuple[Device, ...] = ()  # 2.11+
    latency: float | None = None  # software latency, before 3.0
    timecode: int = 0
    timecode_sub: int = 0
    timestamp: float | None = None  # seconds since Motive started; 2.6+
    stamp_camera_mid_exposure: int | None = None  # ticks, 3.0+
    stamp_data_received: int | None = None
    stamp_transmit: int | None = None
    precision_timestamp: tuple[int, int] | None = None  # (seconds, fraction), 4.1+, optional
    params: int | None = None  # 2.6+; 0x01 recording, 0x02 tracked models changed

    def server_latency_s(self, clock_frequency: int) -> float | None:
        """Motive's own latency, mid-exposure to transmit, from the 3.0+ tick stamps."""
        if (
            self.stamp_transmit is None
            or self.stamp_camera_mid_exposure is None
            or clock_frequency <= 0
        ):
            return None
        return (self.stamp_transmit - self.stamp_camera_mid_exposure) / clock_frequency


_TIMECODE = struct.Struct("<II")
_STAMPS = struct.Struct("<QQQ")
_PRECISION = struct.Struct("<II")
_ID_POSE = struct.Struct("<i3f4f")  # id, position, orientation
_RB_3 = struct.Struct("<i3f4ffH")  # 3.0+: id, position, orientation, mean error, params
_LM_23 = struct.Struct("<i3ff")
_LM_26 = struct.Struct("<i3ffH")
_LM_30 = struct.Struct("<i3ffHf")
_ASSET_MARKER = struct.Struct("<i3ffHf")


# --- decoding


class _Section:
    """A frame section's count, and under 4.1 rules its byte count, narrowing the reader."""

    __slots__ = ("outer_end", "r", "sized", "start", "what")

    def __init__(self, r: Reader, rules: Rules, what: str) -> None:
        self.r = r
        self.what = what
        self.sized = rules.section_sizes
        self.outer_end = r.end
        self.start = r.pos

    def open(self, min_item_size: int) -> int:
        r = self.r
        n = r.int32(f"{self.what} count")
        if self.sized:
            size = r.int32(f"{self.what} byte count")
            if size < 0 or size > r.remaining():
                raise NatNetDecodeError(
                    f"{self.what} byte count {size} with {r.remaining()} bytes left"
                )
            self.start = r.pos
            r.end = r.pos + size
        if n < 0:
            raise NatNetDecodeError(f"negative {self.what} count {n}")
        if n * min_item_size > r.remaining():
            raise NatNetDecodeError(
                f"{self.what} count {n} needs at least {n * min_item_size} bytes, "
                f"{r.remaining()} left"
            )
        return n

    def close(self) -> None:
        r = self.r
        if self.sized:
            if r.pos != r.end:
                raise NatNetDecodeError(
                    f"{self.what} declares {r.end - self.start} bytes, its items use "
                    f"{r.pos - self.start}"
                )
            r.end = self.outer_end


def _rb_min(rules: Rules) -> int:
    if not rules.rigid_body_markers:
        return _RB_3.size
    return _ID_POSE.size + 4 + 4 + (2 if rules.params else 0)


def _decode_rigid_bodies(r: Reader, rules: Rules, n: int) -> tuple[RigidBody, ...]:
    if not rules.rigid_body_markers:
        # 3.0+ fast path: fixed-size items, the count already checked against the bytes left.
        buf = r.buf
        p = r.take(n * _RB_3.size, "rigid bodies")
        out = []
        for rb_id, x, y, z, qx, qy, qz, qw, err, params in _RB_3.iter_unpack(
            buf[p : p + n * _RB_3.size]
        ):
            out.append(RigidBody(rb_id, (x, y, z), (qx, qy, qz, qw), err, params))
        return tuple(out)
    bodies = []
    for _ in range(n):
        rb_id, x, y, z, qx, qy, qz, qw = r.unpack(_ID_POSE, "rigid body")
        m = r.count("rigid body markers", 20)
        positions = [r.vec3("rigid body marker") for _ in range(m)]
        ids = [r.int32("rigid body marker id") for _ in range(m)]
        sizes = [r.float32("rigid body marker size") for _ in range(m)]
        err = r.float32("rigid body mean error")
        params = r.uint16("rigid body params") if rules.params else None
        bodies.append(
            RigidBody(
                rb_id,
                (x, y, z),
                (qx, qy, qz, qw),
                err,
                params,
                tuple(
                    RigidBodyMarker(pos, i, s)
                    for pos, i, s in zip(positions, ids, sizes, strict=True)
                ),
            )
        )
    return tuple(bodies)


def decode_frame(r: Reader, version: NatNetVersion) -> FrameOfData:
    rules = rules_for_decoding(version)
    frame_number = r.int32("frame number")

    sec = _Section(r, rules, "marker sets")
    n = sec.open(5)
    marker_sets = []
    for _ in range(n):
        name = r.string("markerset name")
        m = r.count("markerset markers", 12)
        p = r.take(12 * m, "markerset markers")
        marker_sets.append(MarkerSet(name, tuple(VEC3.iter_unpack(r.buf[p : p + 12 * m]))))
    sec.close()

    sec = _Section(r, rules, "legacy markers")
    n = sec.open(12)
    p = r.take(12 * n, "legacy markers")
    legacy: tuple[Vec3, ...] = tuple(VEC3.iter_unpack(r.buf[p : p + 12 * n]))
    sec.close()

    sec = _Section(r, rules, "rigid bodies")
    n = sec.open(_rb_min(rules))
    rigid_bodies = _decode_rigid_bodies(r, rules, n)
    sec.close()

    skeletons: tuple[Skeleton, ...] = ()
    if rules.skeletons:
        sec = _Section(r, rules, "skeletons")
        n = sec.open(8)
        sk = []
        for _ in range(n):
            sk_id = r.int32("skeleton id")
            m = r.count("skeleton bones", _rb_min(rules))
            sk.append(Skeleton(sk_id, _decode_rigid_bodies(r, rules, m)))
        skeletons = tuple(sk)
        sec.close()

    assets: tuple[Asset, ...] = ()
    if rules.assets:
        sec = _Section(r, rules, "assets")
        n = sec.open(12)
        out = []
        for _ in range(n):
            asset_id = r.int32("asset id")
            m = r.count("asset rigid bodies", _RB_3.size)
            bodies = tuple(
                AssetRigidBody(rb.id, rb.position, rb.orientation, rb.mean_error, rb.params or 0)
                for rb in _decode_rigid_bodies(r, rules, m)
            )
            k = r.count("asset markers", _ASSET_MARKER.size)
            p = r.take(k * _ASSET_MARKER.size, "asset markers")
            markers = tuple(
                AssetMarker(mid, (x, y, z), size, params, residual)
                for mid, x, y, z, size, params, residual in _ASSET_MARKER.iter_unpack(
                    r.buf[p : p + k * _ASSET_MARKER.size]
                )
            )
            out.append(Asset(asset_id, bodies, markers))
        assets = tuple(out)
        sec.close()

    labeled: tuple[LabeledMarker, ...] = ()
    if rules.labeled_markers:
        st = _LM_30 if rules.labeled_residual else _LM_26 if rules.params else _LM_23
        sec = _Section(r, rules, "labeled markers")
        n = sec.open(st.size)
        p = r.take(n * st.size, "labeled markers")
        chunk = r.buf[p : p + n * st.size]
        if st is _LM_30:
            labeled = tuple(
                LabeledMarker(i, (x, y, z), s, prm, res)
                for i, x, y, z, s, prm, res in _LM_30.iter_unpack(chunk)
            )
        elif st is _LM_26:
            labeled = tuple(
                LabeledMarker(i, (x, y, z), s, prm)
                for i, x, y, z, s, prm in _LM_26.iter_unpack(chunk)
            )
        else:
            labeled = tuple(
                LabeledMarker(i, (x, y, z), s) for i, x, y, z, s in _LM_23.iter_unpack(chunk)
            )
        sec.close()

    force_plates: tuple[ForcePlate, ...] = ()
    if rules.force_plates:
        force_plates = tuple(
            ForcePlate(i, ch) for i, ch in _decode_analog(r, rules, "force plates")
        )
    devices: tuple[Device, ...] = ()
    if rules.devices:
        devices = tuple(Device(i, ch) for i, ch in _decode_analog(r, rules, "devices"))

    latency = r.float32("latency") if rules.latency else None
    timecode, timecode_sub = r.unpack(_TIMECODE, "timecode")
    timestamp: float | None = None
    if rules.timestamp_double:
        timestamp = r.float64("timestamp")
    elif rules.params:
        timestamp = r.float32("timestamp")
    mid = received = transmit = None
    if rules.hires_stamps:
        mid, received, transmit = r.unpack(_STAMPS, "high-resolution stamps")
    precision: tuple[int, int] | None = None
    tail = (2 if rules.params else 0) + 4
    if rules.precision_timestamp and r.remaining() == tail + _PRECISION.size:
        secs, frac = r.unpack(_PRECISION, "precision timestamp")
        precision = (secs, frac)
    params = r.uint16("frame params") if rules.params else None
    r.int32("end-of-data tag")
    return FrameOfData(
        frame_number=frame_number,
        marker_sets=tuple(marker_sets),
        legacy_markers=legacy,
        rigid_bodies=rigid_bodies,
        skeletons=skeletons,
        assets=assets,
        labeled_markers=labeled,
        force_plates=force_plates,
        devices=devices,
        latency=latency,
        timecode=timecode,
        timecode_sub=timecode_sub,
        timestamp=timestamp,
        stamp_camera_mid_exposure=mid,
        stamp_data_received=received,
        stamp_transmit=transmit,
        precision_timestamp=precision,
        params=params,
    )


def _decode_analog(
    r: Reader, rules: Rules, what: str
) -> list[tuple[int, tuple[tuple[float, ...], ...]]]:
    sec = _Section(r, rules, what)
    n = sec.open(8)
    out = []
    for _ in range(n):
        item_id = r.int32(f"{what} id")
        c = r.count(f"{what} channels", 4)
        channels = []
        for _ in range(c):
            frames = r.count(f"{what} channel frames", 4)
            channels.append(r.floats(frames, f"{what} channel samples"))
        out.append((item_id, tuple(channels)))
    sec.close()
    return out


# --- encoding


def _put_section(out: bytearray, rules: Rules, n: int, body: bytes | bytearray) -> None:
    out += I32.pack(n)
    if rules.section_sizes:
        out += I32.pack(len(body))
    out += body


def _enc_rigid_bodies(out: bytearray, bodies: tuple[RigidBody, ...], rules: Rules) -> None:
    for rb in bodies:
        # No params in the record means "no tracking information": write it as tracked.
        params = 1 if rb.params is None else rb.params
        if not rules.rigid_body_markers:
            out += _RB_3.pack(rb.id, *rb.position, *rb.orientation, rb.mean_error, params)
            continue
        out += _ID_POSE.pack(rb.id, *rb.position, *rb.orientation)
        out += I32.pack(len(rb.markers))
        for mk in rb.markers:
            out += VEC3.pack(*mk.position)
        for mk in rb.markers:
            out += I32.pack(mk.id)
        for mk in rb.markers:
            out += F32.pack(mk.size)
        out += F32.pack(rb.mean_error)
        if rules.params:
            out += U16.pack(params)


def _enc_analog(
    out: bytearray, rules: Rules, items: tuple[ForcePlate, ...] | tuple[Device, ...]
) -> None:
    body = bytearray()
    for item in items:
        body += I32.pack(item.id)
        body += I32.pack(len(item.channels))
        for samples in item.channels:
            body += I32.pack(len(samples))
            body += float_array(len(samples)).pack(*samples)
    _put_section(out, rules, len(items), body)


def encode_frame(out: bytearray, m: FrameOfData, rules: Rules) -> None:
    out += I32.pack(m.frame_number)

    body = bytearray()
    for ms in m.marker_sets:
        put_cstr(body, ms.name)
        body += I32.pack(len(ms.markers))
        for pos in ms.markers:
            body += VEC3.pack(*pos)
    _put_section(out, rules, len(m.marker_sets), body)

    body = bytearray()
    for pos in m.legacy_markers:
        body += VEC3.pack(*pos)
    _put_section(out, rules, len(m.legacy_markers), body)

    body = bytearray()
    _enc_rigid_bodies(body, m.rigid_bodies, rules)
    _put_section(out, rules, len(m.rigid_bodies), body)

    if rules.skeletons:
        body = bytearray()
        for sk in m.skeletons:
            body += I32.pack(sk.id)
            body += I32.pack(len(sk.rigid_bodies))
            _enc_rigid_bodies(body, sk.rigid_bodies, rules)
        _put_section(out, rules, len(m.skeletons), body)

    if rules.assets:
        body = bytearray()
        for asset in m.assets:
            body += I32.pack(asset.id)
            body += I32.pack(len(asset.rigid_bodies))
            for arb in asset.rigid_bodies:
                body += _RB_3.pack(
                    arb.id, *arb.position, *arb.orientation, arb.mean_error, arb.params
                )
            body += I32.pack(len(asset.markers))
            for am in asset.markers:
                body += _ASSET_MARKER.pack(am.id, *am.position, am.size, am.params, am.residual)
        _put_section(out, rules, len(m.assets), body)

    if rules.labeled_markers:
        body = bytearray()
        for lm in m.labeled_markers:
            body += _LM_23.pack(lm.id, *lm.position, lm.size)
            if rules.params:
                body += U16.pack(lm.params or 0)
            if rules.labeled_residual:
                body += F32.pack(lm.residual or 0.0)
        _put_section(out, rules, len(m.labeled_markers), body)

    if rules.force_plates:
        _enc_analog(out, rules, m.force_plates)
    if rules.devices:
        _enc_analog(out, rules, m.devices)

    if rules.latency:
        out += F32.pack(m.latency or 0.0)
    out += _TIMECODE.pack(m.timecode, m.timecode_sub)
    if rules.timestamp_double:
        out += F64.pack(m.timestamp or 0.0)
    elif rules.params:
        out += F32.pack(m.timestamp or 0.0)
    if rules.hires_stamps:
        out += _STAMPS.pack(
            m.stamp_camera_mid_exposure or 0, m.stamp_data_received or 0, m.stamp_transmit or 0
        )
    if rules.precision_timestamp and m.precision_timestamp is not None:
        out += _PRECISION.pack(*m.precision_timestamp)
    if rules.params:
        out += U16.pack(m.params or 0)
    out += I32.pack(0)  # end-of-data tag
