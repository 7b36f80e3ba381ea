"""Wire protocol v1: key expressions, message models and the msgpack codec.

Every payload is a msgpack map carrying `schema` (the schema version) and `type` (the message
kind) next to the model's fields. Units are SI, angles in radians wrapped to (-pi, pi], the
world frame is the floor plane with yaw counter-clockwise from +x. `decode` raises only
`ProtocolError`, for any payload that is too large, not msgpack, of an unknown version or kind,
of the wrong shape, or carrying NaN or infinity; receivers count those and drop them. See
docs/protocol.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, ClassVar, Literal, TypeVar

import msgpack
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    StrictBool,
    StrictInt,
    ValidationError,
)

SCHEMA_VERSION = 1
MAX_PAYLOAD_BYTES = 64 * 1024
NAME_PATTERN = r"^[A-Za-z0-9_\-]{1,64}$"


class ProtocolError(ValueError):
    """A payload that is not a valid v1 message; the text says which rule it broke."""


# Strict: lax pydantic would turn "1.5" or True into a float, and the wire must carry real
# numbers (an int is one). Finiteness is the models' allow_inf_nan=False. Both are checked in
# pydantic's core: a Python validator per number was the largest cost of decoding a big frame.
Finite = Annotated[float, Strict()]
Vec2 = tuple[Finite, Finite]
Vec3 = tuple[Finite, Finite, Finite]
Vec4 = tuple[Finite, Finite, Finite, Finite]
Name = Annotated[str, Field(pattern=NAME_PATTERN)]
Seq = Annotated[StrictInt, Field(ge=0, lt=2**63)]


class Message(BaseModel):
    """Base of every wire message: immutable, closed (unknown fields are rejected)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
    kind: ClassVar[str]


class Pose(Message):
    """A robot's measured pose, from motion capture or a simulated world."""

    kind: ClassVar[str] = "pose"
    robot: Name
    x: Finite
    y: Finite
    yaw: Finite
    stamp: Finite  # source time, seconds since the Unix epoch
    frame: Seq = 0
    valid: StrictBool = True


class PoseFrame(Message):
    """Every tracked robot's pose from one motion-capture frame (or simulated tick), in one message.

    Published beside the per-robot `pose/<robot>` messages, first: a subscriber that needs
    every robot (collision avoidance) takes one sample per frame instead of one per
    robot, and the last robot of a big frame is not delivered after all the others.
    """

    kind: ClassVar[str] = "poses"
    source: Name
    frame: Seq
    stamp: Finite  # source time, seconds since the Unix epoch
    poses: Annotated[dict[Name, Vec3], Field(max_length=1024)]  # robot -> (x, y, yaw)


class AgentState(Message):
    """An agent's formation-state estimate xi = (x, y, theta, scale), its rate, and context."""

    kind: ClassVar[str] = "state"
    robot: Name
    seq: Seq
    epoch: Seq = 0  # the publisher's session (swarm/freshness.py); 0: not numbered
    stamp: Finite
    xi: Vec4
    xi_rate: Vec4
    xi_accel: Vec4 = (0.0, 0.0, 0.0, 0.0)
    pose: Vec3
    target: Vec2
    mode: Annotated[str, Field(max_length=32)]
    informed: StrictBool


class LeaderState(Message):
    """The virtual leader's desired formation state xi_d, its first and second derivatives."""

    kind: ClassVar[str] = "leader"
    seq: Seq
    epoch: Seq = 0  # the publisher's session (swarm/freshness.py); 0: not numbered
    stamp: Finite
    formation: Annotated[str, Field(max_length=64)]
    xi: Vec4
    xi_rate: Vec4
    xi_accel: Vec4 = (0.0, 0.0, 0.0, 0.0)


class Formation(Message):
    """The formation template: each robot's offset r_iF in the formation frame."""

    kind: ClassVar[str] = "formation"
    formation: Annotated[str, Field(max_length=64)]
    version: Seq
    epoch: Seq = 0  # the leader's session: (epoch, version) never goes back
    offsets: Annotated[dict[Name, Vec2], Field(max_length=1024)]
    # The reference's frame xi_d(0): an agent's first estimate takes its heading and scale,
    # so that agents starting apart agree on the frame (a guess of heading 0 and scale 1
    # swings every target while consensus corrects it, far when the formation starts small).
    start: Vec4 | None = None


class Command(Message):
    """Body velocities for a simulated robot (the wire format of its driver)."""

    kind: ClassVar[str] = "cmd"
    robot: Name
    seq: Seq
    stamp: Finite
    v: Finite
    w: Finite


# Order matters: pydantic tries the members left to right, and a bool is also an int.
StatusValue = StrictBool | StrictInt | Finite | Annotated[str, Field(max_length=256)]


class Status(Message):
    """A process's health: rates, timings, counters of dropped and rejected input."""

    kind: ClassVar[str] = "status"
    source: Name
    role: Literal["agent", "leader", "world", "mocap", "router", "driver", "sim"]
    stamp: Finite
    fields: Annotated[
        dict[Annotated[str, Field(max_length=64)], StatusValue], Field(max_length=256)
    ]


class Truth(Message):
    """A simulated world's ground truth: every robot's exact pose and applied (v, w)."""

    kind: ClassVar[str] = "truth"
    stamp: Finite
    poses: Annotated[dict[Name, Vec3], Field(max_length=1024)]
    velocities: Annotated[dict[Name, Vec2], Field(max_length=1024)]


class Fault(Message):
    """A fault injected into one process's bus in a simulated run (see swarm.bus.FaultyBus)."""

    kind: ClassVar[str] = "fault"
    target: Name
    partitioned: StrictBool
    stamp: Finite


class Goal(Message):
    """An operator's order to one robot: drive to (x, y[, theta]) around the obstacles, or stop.

    Numbered like the other streams: an agent takes a goal only if its (epoch, seq) is newer
    than the last one it took (swarm/freshness.py), and the same goal put again (a sender
    repeating it until the agent acknowledges it in its status) changes nothing.
    """

    kind: ClassVar[str] = "goal"
    robot: Name
    seq: Seq
    epoch: Seq = 0
    stamp: Finite
    x: Finite = 0.0
    y: Finite = 0.0
    theta: Finite | None = None  # None: arrive with any heading
    planner: Literal["astar", "potential", "quintic"] = "astar"
    cancel: StrictBool = False  # True: drop the current goal, back to the formation slot


_KINDS: dict[str, type[Message]] = {
    cls.kind: cls
    for cls in (
        Pose,
        PoseFrame,
        AgentState,
        LeaderState,
        Formation,
        Command,
        Status,
        Truth,
        Fault,
        Goal,
    )
}
M = TypeVar("M", bound=Message)


def encode(message: Message) -> bytes:
    body = message.model_dump(mode="python")
    body["schema"] = SCHEMA_VERSION
    body["type"] = message.kind
    packed: bytes = msgpack.packb(body, use_bin_type=True)
    return packed


def decode(payload: bytes, expected: type[M]) -> M:
    """Decode a payload that must be a message of type `expected`."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ProtocolError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        body = msgpack.unpackb(payload, raw=False, strict_map_key=True, max_bin_len=0)
    except Exception as exc:  # msgpack raises several unrelated types for bad input
        raise ProtocolError(f"not a msgpack map: {exc.__class__.__name__}") from None
    if not isinstance(body, dict):
        raise ProtocolError("not a msgpack map")
    version = body.pop("schema", None)
    if type(version) is not int or version != SCHEMA_VERSION:
        raise ProtocolError(f"unsupported schema version {version!r}")
    kind = body.pop("type", None)
    if kind != expected.kind:
        raise ProtocolError(f"expected a {expected.kind!r} message, got {kind!r}")
    try:
        return expected.model_validate(body)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "message"
        raise ProtocolError(f"{expected.kind}.{where}: {first['msg']}") from None


class Keys:
    """Key expressions of one swarm (`swarm/<name>/...`), per docs/protocol.md."""

    def __init__(self, swarm: str = "default") -> None:
        self.root = f"swarm/{swarm}"

    def pose(self, robot: str) -> str:
        return f"{self.root}/pose/{robot}"

    def poses(self, source: str) -> str:
        return f"{self.root}/poses/{source}"

    def state(self, robot: str) -> str:
        return f"{self.root}/state/{robot}"

    def cmd(self, robot: str) -> str:
        return f"{self.root}/cmd/{robot}"

    def status(self, source: str) -> str:
        return f"{self.root}/status/{source}"

    def alive(self, name: str) -> str:
        return f"{self.root}/alive/{name}"

    @property
    def leader_state(self) -> str:
        return f"{self.root}/leader/state"

    @property
    def leader_formation(self) -> str:
        return f"{self.root}/leader/formation"

    @property
    def truth(self) -> str:
        return f"{self.root}/sim/truth"

    def fault(self, target: str) -> str:
        return f"{self.root}/sim/fault/{target}"

    def goal(self, robot: str) -> str:
        return f"{self.root}/goal/{robot}"

    def last_chunk(self, key: str) -> str:
        """The robot or process name a concrete key ends with."""
        return key.rsplit("/", 1)[-1]


def pose_frame_messages(
    keys: Keys,
    source: str,
    frame: int,
    stamp: float,
    poses: Mapping[str, tuple[float, float, float]],
    per_robot: bool = True,
) -> list[tuple[str, bytes]]:
    """One frame's messages in the order every pose source puts them (docs/protocol.md).

    The whole frame first, as one `poses` message (a subscriber reads every robot from it),
    then, if `per_robot`, one `pose` per robot; nothing at all for a frame with no tracked
    robot.
    """
    if not poses:
        return []
    together = PoseFrame(source=source, frame=frame, stamp=stamp, poses=dict(poses))
    out = [(keys.poses(source), encode(together))]
    if not per_robot:
        return out
    for name, (x, y, yaw) in poses.items():
        one = Pose(robot=name, x=x, y=y, yaw=yaw, stamp=stamp, frame=frame)
        out.append((keys.pose(name), encode(one)))
    return out
