"""Decoded NatNet records as plain JSON-ready dicts (what `swarm mocap decode` prints).

Every object has `message_id` and `message` (the NAT_ name without its prefix); `swarm
mocap decode` adds `rules` (the bitstream version it decoded with) and where the packet came
from. Frames spell rigid bodies as {"id", "position": [x, y, z], "quaternion": [qx, qy, qz,
qw], "mean_error", "tracking_valid", "params"}. Non-finite floats become null and bytes hex,
so the output is strict JSON.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from mocap_bridge.natnet import FrameOfData, LabeledMarker, Message, MessageId, RigidBody


def _clean(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, bytes):
        return value.hex()
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    return value


def _rigid_body(rb: RigidBody) -> dict[str, Any]:
    out: dict[str, Any] = {
        "id": rb.id,
        "position": list(rb.position),
        "quaternion": list(rb.orientation),
        "mean_error": rb.mean_error,
        "tracking_valid": rb.tracking_valid,
        "params": rb.params,
    }
    if rb.markers:
        out["markers"] = [
            {"id": m.id, "position": list(m.position), "size": m.size} for m in rb.markers
        ]
    return out


def _labeled(m: LabeledMarker) -> dict[str, Any]:
    return {
        "id": m.id,
        "model_id": m.model_id,
        "marker_id": m.marker_id,
        "position": list(m.position),
        "size": m.size,
        "params": m.params,
        "residual": m.residual,
    }


def _frame(f: FrameOfData) -> dict[str, Any]:
    return {
        "frame_number": f.frame_number,
        "timestamp": f.timestamp,
        "rigid_bodies": [_rigid_body(rb) for rb in f.rigid_bodies],
        "marker_sets": [{"name": m.name, "markers": m.markers} for m in f.marker_sets],
        "legacy_markers": f.legacy_markers,
        "skeletons": [
            {"id": s.id, "rigid_bodies": [_rigid_body(rb) for rb in s.rigid_bodies]}
            for s in f.skeletons
        ],
        "assets": [dataclasses.asdict(a) for a in f.assets],
        "labeled_markers": [_labeled(m) for m in f.labeled_markers],
        "force_plates": [dataclasses.asdict(p) for p in f.force_plates],
        "devices": [dataclasses.asdict(d) for d in f.devices],
        "latency": f.latency,
        "timecode": f.timecode,
        "timecode_sub": f.timecode_sub,
        "stamp_camera_mid_exposure": f.stamp_camera_mid_exposure,
        "stamp_data_received": f.stamp_data_received,
        "stamp_transmit": f.stamp_transmit,
        "precision_timestamp": f.precision_timestamp,
        "params": f.params,
    }


def to_json(message: Message) -> dict[str, Any]:
    mid = message.MESSAGE_ID
    out: dict[str, Any] = {"message_id": mid, "message": MessageId(mid).name}
    if isinstance(message, FrameOfData):
        out.update(_frame(message))
    else:
        for f in dataclasses.fields(message):
            out[f.name] = _as_plain(getattr(message, f.name))
    return dict(_clean(out))


def _as_plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        plain = {f.name: _as_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        kind = getattr(type(value), "DATASET_TYPE", None)
        if kind is not None:
            plain = {"dataset_type": kind, "kind": type(value).__name__, **plain}
        return plain
    if isinstance(value, tuple | list):
        return [_as_plain(v) for v in value]
    return value
