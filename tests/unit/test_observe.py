"""observe's pure parts: decoded channels, the file round trip, the view's model, progress."""

from __future__ import annotations

import asyncio
import io
import json
from pathlib import Path

import pytest

from observe.channels import Decoder, peek_kind, raw_schema
from observe.recording import McapRecording, iter_raw, read_config_text
from observe.replay import replay_into
from observe.view_model import SwarmModel
from swarm.bus import MemoryBus
from swarm.config import parse_config
from swarm.progress import Progress, format_line
from swarm.protocol import (
    AgentState,
    Keys,
    LeaderState,
    Pose,
    Status,
    encode,
    pose_frame_messages,
)

KEYS = Keys("default")
CFG = parse_config(
    {
        "robots": [{"name": "a"}, {"name": "b"}],
        "graph": {"edges": [["a", "b"]], "informed": ["a"]},
        "arena": {"x_min": -2, "x_max": 2, "y_min": -1.5, "y_max": 1.5},
    }
)


def frame(n: int, stamp: float, per_robot: bool = True) -> list[tuple[str, bytes]]:
    poses = {"a": (0.1, 0.2, 0.3), "b": (1.0, 1.0, 0.0)}
    return pose_frame_messages(KEYS, "world", n, stamp, poses, per_robot)


@pytest.mark.parametrize("per_robot", [True, False])
def test_a_frame_decodes_to_transforms_poses_and_a_scene_at_ten_hertz(per_robot: bool) -> None:
    # Each robot's pose channel once per frame, from its own key or, without one, the frame.
    d = Decoder(edges=[("a", "b")])
    topics: list[str] = []
    for n in range(1, 13):
        for key, payload in frame(n, 100.0 + n / 120, per_robot):
            topics += [x.topic for x in d.decode(key, payload)]
    assert topics.count("/tf") == 12
    assert topics.count("/robots/a/pose") == 12
    assert topics.count("/robots/b/pose") == 12
    assert topics.count("/scene") == 1  # 12 frames at 120 Hz span less than 0.1 s
    scene = d.scene(100.0)
    graph = next(e for e in scene["entities"] if e["id"] == "graph")
    assert len(graph["lines"][0]["points"]) == 2


def test_a_pose_on_another_key_does_not_end_a_robots_poses_from_the_frames() -> None:
    d = Decoder()
    stray = encode(Pose(robot="a", x=5.0, y=5.0, yaw=0.0, stamp=100.0, frame=1))
    d.decode(KEYS.pose("b"), stray)  # not a's key: a keeps its poses from the frames
    topics = [x.topic for key, p in frame(2, 100.01, per_robot=False) for x in d.decode(key, p)]
    assert topics.count("/robots/a/pose") == 1


def test_garbage_is_recorded_raw_but_decodes_to_nothing() -> None:
    d = Decoder()
    assert d.decode("swarm/default/pose/a", b"\xc1 not msgpack") == []
    assert peek_kind(b"\xc1") is None
    assert raw_schema(None).name == "swarm.v1.unknown"
    assert json.loads(raw_schema("pose").data)["title"] == "swarm.v1.pose"


def test_recording_round_trip_and_replay_keep_bytes_and_order(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    rec = McapRecording(path, Decoder(), config_text="name = 'x'\n")
    sent: list[tuple[str, bytes]] = []
    rec.add_liveliness(KEYS.alive("a"), True, log_ns=1_000_000_000)
    for n in range(20):
        for key, payload in frame(n, 1.0 + n / 100):
            rec.add_sample(key, payload, log_ns=1_000_000_000 + n * 1_000_000)
            sent.append((key, payload))
    rec.add_sample("swarm/default/odd", b"\x00junk", log_ns=1_030_000_000)
    sent.append(("swarm/default/odd", b"\x00junk"))
    rec.add_liveliness(KEYS.alive("a"), False, log_ns=1_040_000_000)
    rec.close()
    assert read_config_text(path) == "name = 'x'\n"
    events = list(iter_raw(path))
    assert [(e.key, e.payload) for e in events if e.payload is not None] == sent
    assert [e.alive for e in events if e.alive is not None] == [True, False]

    async def go() -> tuple[list[tuple[str, bytes]], list[tuple[str, bool]]]:
        bus = MemoryBus()
        got: list[tuple[str, bytes]] = []
        live: list[tuple[str, bool]] = []
        bus.subscribe("swarm/default/**", lambda k, p: got.append((k, p)))
        bus.watch_liveliness("swarm/default/alive/*", lambda k, a: live.append((k, a)))
        stats = await replay_into(bus, path, asyncio.Event(), speed=50.0)
        await asyncio.sleep(0)
        assert stats.samples == len(sent)
        return got, live

    got, live = asyncio.run(go())
    assert got == sent
    assert live == [(KEYS.alive("a"), True), (KEYS.alive("a"), False)]


def test_view_model_badges_and_errors_from_the_leader() -> None:
    m = SwarmModel(config=CFG)
    for key, payload in frame(1, 10.0):
        m.on_sample(key, payload, now=10.0)
    m.on_alive(KEYS.alive("a"), True)
    leader = LeaderState(seq=1, stamp=10.0, formation="line", xi=(0, 0, 0, 1), xi_rate=(0,) * 4)
    m.on_sample(KEYS.leader_state, encode(leader), now=10.0)
    from swarm.protocol import Formation

    template = Formation(formation="line", version=1, offsets={"a": (0.1, 0.2), "b": (0, 0)})
    m.on_sample(KEYS.leader_formation, encode(template), now=10.0)
    state = AgentState(
        robot="b",
        seq=1,
        stamp=10.0,
        xi=(0, 0, 0, 1),
        xi_rate=(0,) * 4,
        pose=(1, 1, 0),
        target=(0, 0),
        mode="tracking",
        informed=False,
    )
    m.on_sample(KEYS.state("b"), encode(state), now=10.0)
    status = Status(source="b", role="agent", stamp=10.0, fields={"stop_reason": "no-pose"})
    m.on_sample(KEYS.status("b"), encode(status), now=10.0)
    snap = {r["name"]: r for r in m.snapshot(now=10.25)["robots"]}
    assert snap["a"]["alive"] and not snap["b"]["alive"]
    assert snap["a"]["error"] == pytest.approx(0.0, abs=1e-9)
    assert snap["b"]["error"] == pytest.approx(2**0.5)
    assert snap["b"]["mode"] == "tracking" and snap["b"]["stop_reason"] == "no-pose"
    assert snap["a"]["pose_age_ms"] == pytest.approx(250.0)
    assert m.arena() is not None and m.arena()["x_max"] == 2  # type: ignore[index]
    m.on_sample(KEYS.pose("a"), b"junk", now=11.0)  # counted as seen, changes nothing
    assert m.snapshot(now=11.0)["bus_age_s"] == 0.0


def test_progress_line_and_quiet_off_a_terminal() -> None:
    line = format_line("replay", 15.0, 30.0, elapsed_s=5.0)
    assert "50%" in line and "~5 s left" in line
    stream = io.StringIO()
    p = Progress("replay", 10.0, stream=stream)  # a StringIO is not a terminal
    p.update(5.0)
    p.close()
    assert stream.getvalue() == ""
    loud = Progress("x", 10.0, stream=stream, enabled=True)
    loud.update(10.0)
    loud.close()
    assert "100%" in stream.getvalue()


def test_mode_spans_merge_repeats() -> None:
    from observe.plots import mode_spans

    samples = [(0.0, "a"), (1.0, "a"), (2.0, "b"), (3.0, "a"), (4.0, "a")]
    assert mode_spans(samples) == [(0.0, 2.0, "a"), (2.0, 3.0, "b"), (3.0, 4.0, "a")]
