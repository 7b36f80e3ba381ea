"""What a recording holds: raw channels (the wire bytes) and decoded channels for viewers.

A raw channel is one bus key (`swarm/<name>/pose/tb3_1`), its messages the exact msgpack
payloads, so a replay puts the same bytes on the same keys. Its schema is the pydantic JSON
Schema of the message kind (named `swarm.v1.<kind>`): MCAP has no well-known msgpack schema
encoding, and a JSON Schema at least tells a reader the map's fields. Liveliness changes go on
a channel of their own per token key, as JSON `{"alive": bool}`.

The decoded channels are derived from the raw ones by `Decoder`: Foxglove's well-known types
in JSON (see docs/observe.md for the choice), each robot's pose and target, the formation
frame, the graph and the footprints as a scene, and each process's status. Pure: no I/O.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import msgpack

from swarm.protocol import (
    AgentState,
    Command,
    Fault,
    Formation,
    LeaderState,
    Message,
    Pose,
    PoseFrame,
    ProtocolError,
    Status,
    Truth,
    decode,
)

RAW_ENCODING = "msgpack"
ROLE_KEY = "observe.role"  # channel metadata: raw, liveliness or decoded
RAW, LIVELINESS, DECODED = "raw", "liveliness", "decoded"
LIVELINESS_SCHEMA = "swarm.v1.liveliness"
UNKNOWN_SCHEMA = "swarm.v1.unknown"
SCENE_PERIOD_S = 0.1
FOOTPRINT_RADIUS_M = 0.105  # TurtleBot3 Burger: 178 mm wide at the wheels, 138 mm long

KINDS: dict[str, type[Message]] = {
    cls.kind: cls
    for cls in (Pose, PoseFrame, AgentState, LeaderState, Formation, Command, Status, Truth, Fault)
}


@dataclass(frozen=True)
class SchemaDef:
    name: str
    encoding: str
    data: bytes


TRUSTED_KINDS = frozenset({"pose", "poses"})


def unpack_map(payload: bytes) -> dict[str, Any] | None:
    """A v1 payload's msgpack map, unvalidated (None if it is not one)."""
    try:
        body = msgpack.unpackb(payload, raw=False, max_bin_len=0)
    except Exception:  # msgpack raises several unrelated types for bad input
        return None
    if not isinstance(body, dict) or body.get("schema") != 1:
        return None
    return body


def peek_kind(payload: bytes) -> str | None:
    """The `type` a payload says it is, without validating it (None if not a v1 map)."""
    body = unpack_map(payload)
    kind = None if body is None else body.get("type")
    return kind if isinstance(kind, str) and kind in KINDS else None


@functools.cache
def raw_schema(kind: str | None) -> SchemaDef:
    if kind is None:
        return SchemaDef(UNKNOWN_SCHEMA, "jsonschema", b"{}")
    model = KINDS[kind]
    return SchemaDef(f"swarm.v1.{kind}", "jsonschema", json.dumps(model_schema(model)).encode())


def model_schema(model: type[Message]) -> dict[str, Any]:
    schema = model.model_json_schema()
    schema["title"] = f"swarm.v1.{model.kind}"
    return schema


@functools.cache
def liveliness_schema() -> SchemaDef:
    body = {
        "title": LIVELINESS_SCHEMA,
        "type": "object",
        "properties": {"alive": {"type": "boolean"}},
    }
    return SchemaDef(LIVELINESS_SCHEMA, "jsonschema", json.dumps(body).encode())


@functools.cache
def decoded_schema(name: str) -> SchemaDef:
    from observe.foxglove_schemas import BY_NAME, schema_bytes

    if name in BY_NAME:
        return SchemaDef(name, "jsonschema", schema_bytes(name))
    kind = name.removeprefix("swarm.v1.")
    return SchemaDef(name, "jsonschema", json.dumps(model_schema(KINDS[kind])).encode())


@dataclass(frozen=True)
class Decoded:
    topic: str
    schema: str
    body: dict[str, Any]
    stamp: float

    def payload(self) -> bytes:
        return json.dumps(self.body, separators=(",", ":")).encode()


def stamp_of(t: float) -> dict[str, int]:
    sec = math.floor(t)
    return {"sec": int(sec), "nsec": min(round((t - sec) * 1e9), 999_999_999)}


def _quat(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def _pose(x: float, y: float, yaw: float) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": 0.0}, "orientation": _quat(yaw)}


def _pose_in_frame(stamp: float, x: float, y: float, yaw: float) -> dict[str, Any]:
    return {"timestamp": stamp_of(stamp), "frame_id": "world", "pose": _pose(x, y, yaw)}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


@dataclass
class Decoder:
    """Turns raw samples into decoded samples; keeps the latest poses for the scene."""

    edges: list[tuple[str, str]] = field(default_factory=list)
    poses: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    targets: dict[str, tuple[float, float]] = field(default_factory=dict)
    formation: tuple[float, float, float, float] | None = None
    next_scene: float = 0.0
    rejected: int = 0
    # Robots whose pose has its own key: their /robots/<r>/pose comes from it, the rest's
    # from the frames (the simulated world puts frames only).
    keyed: set[str] = field(default_factory=set)
    from_frames: dict[str, int] = field(default_factory=dict)  # robot -> frame number put

    def decode(self, key: str, payload: bytes) -> list[Decoded]:
        """The decoded samples of one raw sample (none for a payload that is not valid)."""
        body = unpack_map(payload)
        kind = body.get("type") if body is not None else None
        if body is None or not isinstance(kind, str) or kind not in KINDS:
            return []
        if kind in TRUSTED_KINDS:
            # The hot kinds (poses at the mocap rate): full validation costs more than the
            # rest of the recorder, and a malformed one only fails its own conversion.
            fields = {k: v for k, v in body.items() if k not in ("schema", "type")}
            try:
                return list(self._convert(KINDS[kind].model_construct(**fields), key))
            except (TypeError, ValueError, KeyError, AttributeError):
                self.rejected += 1
                return []
        try:
            message = decode(payload, KINDS[kind])
        except ProtocolError:
            self.rejected += 1
            return []
        return list(self._convert(message, key))

    def _convert(self, m: Message, key: str) -> Iterable[Decoded]:
        if isinstance(m, Pose):
            if m.valid:
                self.poses[m.robot] = (m.x, m.y, m.yaw)
            if key.endswith(f"/pose/{m.robot}"):
                self.keyed.add(m.robot)  # a pose on another key must not end its frames' copy
            if m.frame > 0 and self.from_frames.pop(m.robot, None) == m.frame:
                return  # this frame's pose of it is on its channel already
            body = _pose_in_frame(m.stamp, m.x, m.y, m.yaw)
            yield Decoded(f"/robots/{m.robot}/pose", "foxglove.PoseInFrame", body, m.stamp)
        elif isinstance(m, PoseFrame):
            self.poses.update(m.poses)
            for name, (x, y, yaw) in m.poses.items():
                if name not in self.keyed:
                    self.from_frames[name] = m.frame
                    body = _pose_in_frame(m.stamp, x, y, yaw)
                    yield Decoded(f"/robots/{name}/pose", "foxglove.PoseInFrame", body, m.stamp)
            transforms = [
                {
                    "timestamp": stamp_of(m.stamp),
                    "parent_frame_id": "world",
                    "child_frame_id": name,
                    "translation": {"x": x, "y": y, "z": 0.0},
                    "rotation": _quat(yaw),
                }
                for name, (x, y, yaw) in m.poses.items()
            ]
            yield Decoded("/tf", "foxglove.FrameTransforms", {"transforms": transforms}, m.stamp)
            if m.stamp >= self.next_scene:
                self.next_scene = (math.floor(m.stamp / SCENE_PERIOD_S) + 1) * SCENE_PERIOD_S
                yield Decoded("/scene", "foxglove.SceneUpdate", self.scene(m.stamp), m.stamp)
        elif isinstance(m, AgentState):
            self.targets[m.robot] = m.target
            yaw = m.xi[2]
            body = _pose_in_frame(m.stamp, m.target[0], m.target[1], yaw)
            yield Decoded(f"/robots/{m.robot}/target", "foxglove.PoseInFrame", body, m.stamp)
            yield Decoded(
                f"/robots/{m.robot}/state", "swarm.v1.state", m.model_dump(mode="json"), m.stamp
            )
        elif isinstance(m, LeaderState):
            self.formation = m.xi
            x, y, theta, _ = m.xi
            yield Decoded(
                "/formation", "foxglove.PoseInFrame", _pose_in_frame(m.stamp, x, y, theta), m.stamp
            )
            tf = {
                "timestamp": stamp_of(m.stamp),
                "parent_frame_id": "world",
                "child_frame_id": "formation",
                "translation": {"x": x, "y": y, "z": 0.0},
                "rotation": _quat(theta),
            }
            yield Decoded("/tf", "foxglove.FrameTransforms", {"transforms": [tf]}, m.stamp)
        elif isinstance(m, Status):
            yield Decoded(
                f"/status/{m.source}", "swarm.v1.status", m.model_dump(mode="json"), m.stamp
            )
        elif isinstance(m, Truth):
            body = {
                "timestamp": stamp_of(m.stamp),
                "frame_id": "world",
                "poses": [_pose(*p) for p in m.poses.values()],
            }
            yield Decoded("/sim/truth", "foxglove.PosesInFrame", body, m.stamp)

    def scene(self, stamp: float) -> dict[str, Any]:
        """Footprints with heading, targets, graph edges and the formation frame."""
        ts = stamp_of(stamp)
        none = {"sec": 0, "nsec": 0}
        entities: list[dict[str, Any]] = []

        def entity(eid: str, **parts: list[dict[str, Any]]) -> dict[str, Any]:
            base: dict[str, Any] = {
                "timestamp": ts,
                "frame_id": "world",
                "id": eid,
                "lifetime": none,
                "frame_locked": False,
                "metadata": [],
            }
            for kind in (
                "arrows",
                "cubes",
                "spheres",
                "cylinders",
                "lines",
                "triangles",
                "texts",
                "models",
            ):
                base[kind] = parts.get(kind, [])
            return base

        for name, (x, y, yaw) in sorted(self.poses.items()):
            cylinder = {
                "pose": _pose(x, y, 0.0),
                "size": {"x": 2 * FOOTPRINT_RADIUS_M, "y": 2 * FOOTPRINT_RADIUS_M, "z": 0.19},
                "bottom_scale": 1.0,
                "top_scale": 1.0,
                "color": _color(0.2, 0.45, 0.8, 0.6),
            }
            arrow = {
                "pose": {"position": {"x": x, "y": y, "z": 0.2}, "orientation": _quat(yaw)},
                "shaft_length": 0.12,
                "shaft_diameter": 0.02,
                "head_length": 0.05,
                "head_diameter": 0.05,
                "color": _color(0.9, 0.9, 0.9),
            }
            text = {
                "pose": {"position": {"x": x, "y": y, "z": 0.3}, "orientation": _quat(0.0)},
                "billboard": True,
                "font_size": 14.0,
                "scale_invariant": True,
                "color": _color(1, 1, 1),
                "text": name,
            }
            entities.append(
                entity(f"robot/{name}", cylinders=[cylinder], arrows=[arrow], texts=[text])
            )
        spheres = [
            {
                "pose": _pose(tx, ty, 0.0),
                "size": {"x": 0.05, "y": 0.05, "z": 0.05},
                "color": _color(1.0, 0.55, 0.1),
            }
            for _, (tx, ty) in sorted(self.targets.items())
        ]
        entities.append(entity("targets", spheres=spheres))
        points = []
        for a, b in self.edges:
            if a in self.poses and b in self.poses:
                points += [
                    {"x": self.poses[a][0], "y": self.poses[a][1], "z": 0.01},
                    {"x": self.poses[b][0], "y": self.poses[b][1], "z": 0.01},
                ]
        line = {
            "type": 2,
            "pose": _pose(0, 0, 0),
            "thickness": 0.01,
            "scale_invariant": False,
            "points": points,
            "color": _color(0.6, 0.6, 0.6, 0.8),
            "colors": [],
            "indices": [],
        }
        entities.append(entity("graph", lines=[line]))
        return {"deletions": [], "entities": entities}
