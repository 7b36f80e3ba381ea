"""What the simulated world puts on the bus for each pose frame."""

from __future__ import annotations

import asyncio

from sim.world import DirectPoses
from swarm.bus import MemoryBus
from swarm.config import default_config, parse_config
from swarm.protocol import Keys, PoseFrame, decode

KEYS = Keys()
POSES = {"tb3_1": (0.1, 0.2, 0.3), "tb3_2": (1.0, -1.0, 0.0)}


def put(per_robot: bool | None) -> list[tuple[str, bytes]]:
    async def run() -> list[tuple[str, bytes]]:
        bus = MemoryBus()
        got: list[tuple[str, bytes]] = []
        bus.subscribe(f"{KEYS.root}/**", lambda key, payload: got.append((key, payload)))
        out = DirectPoses(bus, KEYS) if per_robot is None else DirectPoses(bus, KEYS, per_robot)
        out.publish(7, 1.7e9, POSES)
        # The memory bus hands each sample over in a callback scheduled with call_soon: one
        # pass of the loop runs every one scheduled before it.
        await asyncio.sleep(0)
        return got

    return asyncio.run(run())


def test_by_default_a_frame_goes_out_once_with_every_robot_in_it() -> None:
    [(key, payload)] = put(per_robot=None)
    assert key == KEYS.poses("world")
    frame = decode(payload, PoseFrame)
    assert (frame.source, frame.frame) == ("world", 7)
    assert frame.poses == POSES


def test_per_robot_copies_follow_the_frame_when_asked_for() -> None:
    assert [key for key, _ in put(per_robot=True)] == [
        KEYS.poses("world"),
        KEYS.pose("tb3_1"),
        KEYS.pose("tb3_2"),
    ]


def test_the_world_puts_per_robot_poses_only_when_asked_or_when_frames_are_thinned() -> None:
    data = default_config(2)
    assert not parse_config(data).world_puts_per_robot_poses
    asked = {**data, "world": {"per_robot_poses": True}}
    assert parse_config(asked).world_puts_per_robot_poses
    # Thinned frames would thin the agents' own poses too: their own key carries them.
    thinned = {**data, "safety": {"others_pose_rate_hz": 30.0}}
    assert parse_config(thinned).world_puts_per_robot_poses
