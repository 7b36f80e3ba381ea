"""Wire protocol v1: codec round trips for every message type, and rejection of bad payloads."""

from __future__ import annotations

import math
from typing import Any

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.protocol import (
    MAX_PAYLOAD_BYTES,
    SCHEMA_VERSION,
    AgentState,
    Command,
    Formation,
    Keys,
    LeaderState,
    Message,
    Pose,
    PoseFrame,
    ProtocolError,
    Status,
    Truth,
    decode,
    encode,
    pose_frame_messages,
)

ALL_TYPES: list[type[Message]] = [
    Pose,
    PoseFrame,
    AgentState,
    LeaderState,
    Formation,
    Command,
    Status,
    Truth,
]

names = st.from_regex(r"[A-Za-z0-9_\-]{1,64}", fullmatch=True)
finite = st.floats(allow_nan=False, allow_infinity=False)
seqs = st.integers(min_value=0, max_value=2**63 - 1)
vec2 = st.tuples(finite, finite)
vec3 = st.tuples(finite, finite, finite)
vec4 = st.tuples(finite, finite, finite, finite)


def text(max_size: int) -> st.SearchStrategy[str]:
    return st.text(max_size=max_size)


poses = st.builds(
    Pose, robot=names, x=finite, y=finite, yaw=finite, stamp=finite, frame=seqs, valid=st.booleans()
)
pose_frames = st.builds(
    PoseFrame,
    source=names,
    frame=seqs,
    stamp=finite,
    poses=st.dictionaries(names, vec3, max_size=6),
)
agent_states = st.builds(
    AgentState,
    robot=names,
    seq=seqs,
    stamp=finite,
    xi=vec4,
    xi_rate=vec4,
    xi_accel=vec4,
    pose=vec3,
    target=vec2,
    mode=text(32),
    informed=st.booleans(),
)
leader_states = st.builds(
    LeaderState,
    seq=seqs,
    stamp=finite,
    formation=text(64),
    xi=vec4,
    xi_rate=vec4,
    xi_accel=vec4,
)
formations = st.builds(
    Formation,
    formation=text(64),
    version=seqs,
    offsets=st.dictionaries(names, vec2, max_size=6),
)
commands = st.builds(Command, robot=names, seq=seqs, stamp=finite, v=finite, w=finite)
status_values = st.one_of(
    finite, st.integers(min_value=-(2**63), max_value=2**63 - 1), st.booleans(), text(256)
)
statuses = st.builds(
    Status,
    source=names,
    role=st.sampled_from(["agent", "leader", "world", "mocap", "router", "driver", "sim"]),
    stamp=finite,
    fields=st.dictionaries(text(64), status_values, max_size=8),
)
truths = st.builds(
    Truth,
    stamp=finite,
    poses=st.dictionaries(names, vec3, max_size=6),
    velocities=st.dictionaries(names, vec2, max_size=6),
)
any_message = st.one_of(
    poses, pose_frames, agent_states, leader_states, formations, commands, statuses, truths
)


def sample_pose() -> Pose:
    return Pose(robot="tb3_1", x=0.5, y=-0.25, yaw=1.0, stamp=1.7e9, frame=7)


def body_of(message: Message) -> dict[str, Any]:
    body: dict[str, Any] = msgpack.unpackb(encode(message), raw=False)
    return body


def pack(body: Any) -> bytes:
    packed: bytes = msgpack.packb(body, use_bin_type=True)
    return packed


def tampered(message: Message, **changes: Any) -> bytes:
    body = body_of(message)
    body.update(changes)
    return pack(body)


# ---- round trips ----


STRATEGIES: dict[type[Message], st.SearchStrategy[Any]] = {
    Pose: poses,
    PoseFrame: pose_frames,
    AgentState: agent_states,
    LeaderState: leader_states,
    Formation: formations,
    Command: commands,
    Status: statuses,
    Truth: truths,
}


@pytest.mark.parametrize("kind", ALL_TYPES, ids=lambda t: t.kind)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_every_message_type_round_trips(kind: type[Message], data: st.DataObject) -> None:
    message = data.draw(STRATEGIES[kind])
    payload = encode(message)
    assert len(payload) <= MAX_PAYLOAD_BYTES
    back = decode(payload, kind)
    assert back == message
    assert encode(back) == payload


def test_payload_carries_schema_version_and_type() -> None:
    body = body_of(sample_pose())
    assert body["schema"] == SCHEMA_VERSION == 1
    assert body["type"] == "pose"


def test_message_kinds_are_distinct() -> None:
    kinds = [t.kind for t in ALL_TYPES]
    assert len(set(kinds)) == len(kinds)


def test_tuple_fields_come_back_as_tuples() -> None:
    msg = LeaderState(seq=1, stamp=2.0, formation="circle", xi=(1, 2, 3, 1), xi_rate=(0, 0, 0, 0))
    back = decode(encode(msg), LeaderState)
    assert back.xi == (1.0, 2.0, 3.0, 1.0)
    assert isinstance(back.xi, tuple)
    assert back.xi_accel == (0.0, 0.0, 0.0, 0.0)


def test_status_bool_and_string_values_keep_their_type() -> None:
    msg = Status(source="tb3_1", role="agent", stamp=1.0, fields={"b": True, "s": "x", "f": 1.5})
    back = decode(encode(msg), Status)
    assert back.fields["b"] is True
    assert back.fields["s"] == "x"
    assert back.fields["f"] == 1.5


def test_status_int_values_stay_ints() -> None:
    msg = Status(source="tb3_1", role="agent", stamp=1.0, fields={"ticks": 3})
    back = decode(encode(msg), Status)
    assert type(msg.fields["ticks"]) is int
    assert type(back.fields["ticks"]) is int


# ---- rejection ----


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", ["x", "y", "yaw", "stamp"])
def test_nan_and_infinity_are_rejected(field: str, bad: float) -> None:
    with pytest.raises(ProtocolError, match=field):
        decode(tampered(sample_pose(), **{field: bad}), Pose)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_nan_inside_a_vector_is_rejected(bad: float) -> None:
    msg = LeaderState(seq=1, stamp=2.0, formation="c", xi=(0, 0, 0, 1), xi_rate=(0, 0, 0, 0))
    with pytest.raises(ProtocolError, match="xi"):
        decode(tampered(msg, xi=[0.0, bad, 0.0, 1.0]), LeaderState)


def test_nan_in_a_status_value_is_rejected() -> None:
    msg = Status(source="w", role="world", stamp=1.0, fields={"a": 1.0})
    with pytest.raises(ProtocolError):
        decode(tampered(msg, fields={"a": math.nan}), Status)


@pytest.mark.parametrize(
    "value",
    ["1.5", True, False, None, [1.0], {"v": 1.0}],
    ids=["str", "true", "false", "none", "list", "map"],
)
def test_wrong_types_for_numbers_are_rejected(value: Any) -> None:
    with pytest.raises(ProtocolError, match=r"pose\.x"):
        decode(tampered(sample_pose(), x=value), Pose)


def test_command_velocity_as_string_is_rejected() -> None:
    cmd = Command(robot="tb3_1", seq=1, stamp=1.0, v=0.1, w=0.0)
    with pytest.raises(ProtocolError, match=r"cmd\.v"):
        decode(tampered(cmd, v="0.1"), Command)


@pytest.mark.parametrize(
    "changes",
    [{"xi": [0.0, 0.0, 0.0]}, {"xi": [0.0, 0.0, 0.0, 1.0, 5.0]}, {"xi": "0,0,0,1"}],
    ids=["short", "long", "string"],
)
def test_wrong_vector_shapes_are_rejected(changes: dict[str, Any]) -> None:
    msg = LeaderState(seq=1, stamp=2.0, formation="c", xi=(0, 0, 0, 1), xi_rate=(0, 0, 0, 0))
    with pytest.raises(ProtocolError):
        decode(tampered(msg, **changes), LeaderState)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        pytest.param(
            "frame",
            True,
        ),
        pytest.param(
            "valid",
            "true",
        ),
        pytest.param(
            "valid",
            1,
        ),
        pytest.param(
            "frame",
            "7",
        ),
        ("frame", -1),
        ("frame", 2**63),
        ("frame", 1.5),
        ("robot", 5),
    ],
)
def test_wrong_types_for_ints_bools_and_names_are_rejected(field: str, value: Any) -> None:
    with pytest.raises(ProtocolError, match=field):
        decode(tampered(sample_pose(), **{field: value}), Pose)


@pytest.mark.parametrize("version", [0, 2, "1", None, -1, [1]])
def test_unknown_schema_versions_are_rejected(version: Any) -> None:
    with pytest.raises(ProtocolError, match="schema version"):
        decode(tampered(sample_pose(), schema=version), Pose)


@pytest.mark.parametrize(
    "version",
    [True, 1.0],
    ids=["bool", "float"],
)
def test_schema_version_must_be_the_integer_1(version: Any) -> None:
    with pytest.raises(ProtocolError, match="schema version"):
        decode(tampered(sample_pose(), schema=version), Pose)


def test_missing_schema_is_rejected() -> None:
    body = body_of(sample_pose())
    del body["schema"]
    with pytest.raises(ProtocolError, match="schema version"):
        decode(pack(body), Pose)


@pytest.mark.parametrize("kind", [t for t in ALL_TYPES if t is not Pose], ids=lambda t: t.kind)
def test_wrong_message_type_is_rejected(kind: type[Message]) -> None:
    with pytest.raises(ProtocolError, match="expected"):
        decode(encode(sample_pose()), kind)


@pytest.mark.parametrize("kind", ["cmd", "", None, 3, "POSE"])
def test_wrong_or_missing_type_field_is_rejected(kind: Any) -> None:
    with pytest.raises(ProtocolError, match="expected a 'pose' message"):
        decode(tampered(sample_pose(), type=kind), Pose)


def test_extra_fields_are_rejected() -> None:
    with pytest.raises(ProtocolError, match=r"pose\.speed"):
        decode(tampered(sample_pose(), speed=1.0), Pose)


def test_missing_fields_are_rejected() -> None:
    body = body_of(sample_pose())
    del body["x"]
    with pytest.raises(ProtocolError, match=r"pose\.x"):
        decode(pack(body), Pose)


@pytest.mark.parametrize(
    "name",
    ["", "tb3 1", "tb3/1", "tb3_*", "**", "a" * 65, "tb3\n", "tb3\x00", "é", "tb3.1"],
)
def test_bad_robot_names_are_rejected(name: str) -> None:
    with pytest.raises(ProtocolError, match="robot"):
        decode(tampered(sample_pose(), robot=name), Pose)


def test_bad_names_as_formation_offset_keys_are_rejected() -> None:
    msg = Formation(formation="circle", version=1, offsets={"tb3_1": (0.5, 0.0)})
    with pytest.raises(ProtocolError, match="offsets"):
        decode(tampered(msg, offsets={"tb3/1": [0.5, 0.0]}), Formation)


def test_unknown_status_role_is_rejected() -> None:
    msg = Status(source="tb3_1", role="agent", stamp=1.0, fields={})
    with pytest.raises(ProtocolError, match="role"):
        decode(tampered(msg, role="admin"), Status)


def test_overlong_strings_are_rejected() -> None:
    msg = Status(source="tb3_1", role="agent", stamp=1.0, fields={"k": "v"})
    with pytest.raises(ProtocolError):
        decode(tampered(msg, fields={"k": "v" * 257}), Status)


def _status_of_exact_size(size: int) -> bytes:
    # str8 values (32-255 chars) cost one byte per char plus a 2-byte header: add entries
    # while there is room, then grow the pad char by char to exactly `size` bytes.
    fields: dict[str, float | int | bool | str] = {"pad": "x" * 32}

    def payload() -> bytes:
        return encode(Status(source="w", role="world", stamp=1.0, fields=fields))

    while (room := size - len(payload())) > 223:
        fields[f"k{len(fields):03d}"] = "x" * max(32, min(255, room - 7 - 100))
    fields["pad"] = "x" * (32 + size - len(payload()))
    assert len(payload()) == size
    return payload()


def test_payload_of_exactly_64_kib_is_accepted() -> None:
    payload = _status_of_exact_size(MAX_PAYLOAD_BYTES)
    assert len(decode(payload, Status).fields) > 200


def test_oversized_payload_is_rejected_even_if_valid() -> None:
    payload = _status_of_exact_size(MAX_PAYLOAD_BYTES + 1)
    with pytest.raises(ProtocolError, match="exceeds"):
        decode(payload, Status)


def test_oversized_formation_is_rejected() -> None:
    offsets = {f"robot_{i:04d}_" + "n" * 50: (float(i), -float(i)) for i in range(1000)}
    payload = encode(Formation(formation="big", version=1, offsets=offsets))
    assert len(payload) > MAX_PAYLOAD_BYTES
    with pytest.raises(ProtocolError, match="exceeds"):
        decode(payload, Formation)


@pytest.mark.parametrize(
    "payload",
    [b"", b"\xc1", b"\x93\x01\x02\x03", pack([1, 2]), pack("pose"), pack(None), b"\x81\xa1x"],
    ids=["empty", "reserved", "array", "list", "str", "nil", "truncated"],
)
def test_non_maps_and_broken_msgpack_are_rejected(payload: bytes) -> None:
    with pytest.raises(ProtocolError):
        decode(payload, Pose)


def test_binary_values_are_rejected() -> None:
    with pytest.raises(ProtocolError, match="msgpack"):
        decode(tampered(sample_pose(), x=b"\x00"), Pose)


def test_trailing_garbage_is_rejected() -> None:
    with pytest.raises(ProtocolError):
        decode(encode(sample_pose()) + b"\x00", Pose)


def test_non_string_map_keys_are_rejected() -> None:
    body: dict[Any, Any] = body_of(sample_pose())
    body[7] = 1
    with pytest.raises(ProtocolError):
        decode(pack(body), Pose)


def _decode_only_protocol_error(payload: bytes) -> None:
    for kind in ALL_TYPES:
        try:
            result = decode(payload, kind)
        except ProtocolError:
            continue
        assert isinstance(result, kind)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=512))
def test_random_bytes_raise_only_protocol_error(payload: bytes) -> None:
    _decode_only_protocol_error(payload)


msgpack_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**63), max_value=2**64 - 1)
    | st.floats()
    | st.text(max_size=20)
    | st.binary(max_size=8),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=12,
)


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from(ALL_TYPES),
    st.dictionaries(
        st.sampled_from(["robot", "x", "y", "yaw", "stamp", "seq", "xi", "offsets", "fields"])
        | st.text(max_size=6),
        msgpack_values,
        max_size=8,
    ),
)
def test_random_maps_with_a_valid_header_raise_only_protocol_error(
    kind: type[Message], fields: dict[str, Any]
) -> None:
    body = {**fields, "schema": SCHEMA_VERSION, "type": kind.kind}
    _decode_only_protocol_error(pack(body))


@settings(max_examples=300, deadline=None)
@given(any_message, st.data())
def test_corrupted_valid_payloads_raise_only_protocol_error(
    message: Message, data: st.DataObject
) -> None:
    payload = bytearray(encode(message))
    index = data.draw(st.integers(min_value=0, max_value=len(payload) - 1))
    payload[index] = data.draw(st.integers(min_value=0, max_value=255))
    cut = data.draw(st.integers(min_value=0, max_value=len(payload)))
    _decode_only_protocol_error(bytes(payload[:cut]))


def test_constructing_a_message_with_nan_fails() -> None:
    with pytest.raises(ValueError):
        Pose(robot="tb3_1", x=math.nan, y=0.0, yaw=0.0, stamp=0.0)


def test_messages_are_frozen() -> None:
    pose = sample_pose()
    with pytest.raises(ValueError):
        pose.x = 2.0


# ---- key expressions ----


def test_keys_follow_the_documented_layout() -> None:
    k = Keys("lab")
    assert k.pose("tb3_1") == "swarm/lab/pose/tb3_1"
    assert k.state("tb3_2") == "swarm/lab/state/tb3_2"
    assert k.cmd("tb3_3") == "swarm/lab/cmd/tb3_3"
    assert k.status("world") == "swarm/lab/status/world"
    assert k.alive("tb3_1") == "swarm/lab/alive/tb3_1"
    assert k.leader_state == "swarm/lab/leader/state"
    assert k.leader_formation == "swarm/lab/leader/formation"
    assert k.truth == "swarm/lab/sim/truth"
    assert k.last_chunk(k.pose("tb3_9")) == "tb3_9"
    assert Keys().root == "swarm/default"


def test_a_frame_goes_out_whole_first_then_robot_by_robot() -> None:
    keys = Keys("lab")
    poses = {"tb3_2": (0.5, -0.25, 1.0), "tb3_1": (0.0, 0.1, -2.0)}
    out = pose_frame_messages(keys, "mocap", 42, 1.7e9, poses)
    assert [k for k, _ in out] == [keys.poses("mocap"), keys.pose("tb3_2"), keys.pose("tb3_1")]
    whole = decode(out[0][1], PoseFrame)
    assert (whole.source, whole.frame, whole.stamp) == ("mocap", 42, 1.7e9)
    assert whole.poses == poses
    one = decode(out[1][1], Pose)
    assert (one.robot, one.x, one.y, one.yaw, one.frame) == ("tb3_2", 0.5, -0.25, 1.0, 42)
    assert pose_frame_messages(keys, "mocap", 43, 1.7e9, {}) == []  # nothing tracked: nothing
