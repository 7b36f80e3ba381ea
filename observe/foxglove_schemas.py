"""JSON Schemas of the few well-known Foxglove message types the decoded channels use.

Foxglove (and other MCAP tools) recognise these by schema name (`foxglove.PoseInFrame`,
...) with the `jsonschema` schema encoding and `json` messages, and draw them in the 3D,
Plot and Map panels without any plugin. Written here because no installed package ships
them as JSON Schema; the shapes follow Foxglove's published message definitions.
"""

from __future__ import annotations

import json
from typing import Any

_NUM = {"type": "number"}
_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}
_VEC3 = {"type": "object", "properties": {"x": _NUM, "y": _NUM, "z": _NUM}}
_QUAT = {"type": "object", "properties": {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_COLOR = {"type": "object", "properties": {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM}}
_STR = {"type": "string"}


def _obj(title: str, **props: Any) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": props}


def _array(item: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": item}


POSE_IN_FRAME = _obj("foxglove.PoseInFrame", timestamp=_TIME, frame_id=_STR, pose=_POSE)
POSES_IN_FRAME = _obj("foxglove.PosesInFrame", timestamp=_TIME, frame_id=_STR, poses=_array(_POSE))
FRAME_TRANSFORM = _obj(
    "foxglove.FrameTransform",
    timestamp=_TIME,
    parent_frame_id=_STR,
    child_frame_id=_STR,
    translation=_VEC3,
    rotation=_QUAT,
)
FRAME_TRANSFORMS = _obj("foxglove.FrameTransforms", transforms=_array(FRAME_TRANSFORM))
_LINE = _obj(
    "foxglove.LinePrimitive",
    type={"type": "integer", "description": "0 strip, 1 loop, 2 list"},
    pose=_POSE,
    thickness=_NUM,
    scale_invariant={"type": "boolean"},
    points=_array(_VEC3),
    color=_COLOR,
    colors=_array(_COLOR),
    indices=_array({"type": "integer"}),
)
_CYLINDER = _obj(
    "foxglove.CylinderPrimitive",
    pose=_POSE,
    size=_VEC3,
    bottom_scale=_NUM,
    top_scale=_NUM,
    color=_COLOR,
)
_ARROW = _obj(
    "foxglove.ArrowPrimitive",
    pose=_POSE,
    shaft_length=_NUM,
    shaft_diameter=_NUM,
    head_length=_NUM,
    head_diameter=_NUM,
    color=_COLOR,
)
_SPHERE = _obj("foxglove.SpherePrimitive", pose=_POSE, size=_VEC3, color=_COLOR)
_TEXT = _obj(
    "foxglove.TextPrimitive",
    pose=_POSE,
    billboard={"type": "boolean"},
    font_size=_NUM,
    scale_invariant={"type": "boolean"},
    color=_COLOR,
    text=_STR,
)
_ENTITY = _obj(
    "foxglove.SceneEntity",
    timestamp=_TIME,
    frame_id=_STR,
    id=_STR,
    lifetime={"type": "object", "properties": {"sec": {}, "nsec": {}}},
    frame_locked={"type": "boolean"},
    metadata=_array(_obj("foxglove.KeyValuePair", key=_STR, value=_STR)),
    arrows=_array(_ARROW),
    cubes=_array({"type": "object"}),
    spheres=_array(_SPHERE),
    cylinders=_array(_CYLINDER),
    lines=_array(_LINE),
    triangles=_array({"type": "object"}),
    texts=_array(_TEXT),
    models=_array({"type": "object"}),
)
SCENE_UPDATE = _obj(
    "foxglove.SceneUpdate",
    deletions=_array({"type": "object"}),
    entities=_array(_ENTITY),
)

BY_NAME: dict[str, dict[str, Any]] = {
    s["title"]: s for s in (POSE_IN_FRAME, POSES_IN_FRAME, FRAME_TRANSFORMS, SCENE_UPDATE)
}


def schema_bytes(name: str) -> bytes:
    """The schema's JSON text, as stored in an MCAP Schema record."""
    return json.dumps(BY_NAME[name], separators=(",", ":")).encode()
