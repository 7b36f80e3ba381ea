"""`swarm goto`: put one goal to a robot's agent and follow its status until it is settled.

The command plans nothing: the agent does (agent/navigate.py). It puts the `Goal` on
`goal/<robot>` every `REPEAT_S` until the agent's status echoes its (epoch, seq), since a
single put can land before the agent's subscription reaches the router; then it reads the
`goal_state` the agent reports and prints each change. Exit codes: 0 arrived (or cancel
acknowledged), 1 the agent reports the goal failed (or it was cancelled or released by a new
formation), 3 the robot's agent is not alive, 4 no answer or no arrival within the timeout
(the goal is then cancelled, so the robot does not carry on unwatched).
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass

from swarm.bus import Bus
from swarm.freshness import new_epoch
from swarm.protocol import Goal, Keys, ProtocolError, Status, decode, encode

REPEAT_S = 0.5
ALIVE_WAIT_S = 5.0
ARRIVED, FAILED, NOT_ALIVE, TIMED_OUT = 0, 1, 3, 4


@dataclass
class Verdict:
    code: int
    message: str


class GoalWatch:
    """The goal this command sent and what the agent's status says about it (pure)."""

    def __init__(self, goal: Goal) -> None:
        self.goal = goal
        self.acknowledged = False
        self.state = ""
        self.reason = ""

    def read(self, fields: dict[str, object]) -> tuple[bool, Verdict | None]:
        """(whether the state changed, the verdict once the goal is settled)."""
        if (fields.get("goal_epoch"), fields.get("goal_seq")) != (self.goal.epoch, self.goal.seq):
            return False, None
        self.acknowledged = True
        state, reason = str(fields.get("goal_state", "")), str(fields.get("goal_reason", ""))
        changed = (state, reason) != (self.state, self.reason)
        self.state, self.reason = state, reason
        if self.goal.cancel and state == "cancelled":
            return changed, Verdict(ARRIVED, "cancelled: the robot is back on its formation slot")
        if state == "arrived":
            return changed, Verdict(ARRIVED, f"arrived: {reason}")
        if state in ("failed", "cancelled", "released"):
            return changed, Verdict(FAILED, f"{state}: {reason}")
        return changed, None


async def send_goal(
    bus: Bus,
    keys: Keys,
    goal: Goal,
    timeout_s: float,
    echo: bool = True,
    alive_wait_s: float = ALIVE_WAIT_S,
) -> Verdict:
    """Put `goal` until acknowledged and follow it to a verdict."""
    loop = asyncio.get_running_loop()
    watch = GoalWatch(goal)
    alive = asyncio.Event()
    gone = asyncio.Event()
    settled: asyncio.Future[Verdict] = loop.create_future()

    def on_alive(key: str, up: bool) -> None:
        if up:
            alive.set()
        elif alive.is_set():
            gone.set()

    def on_status(key: str, payload: bytes) -> None:
        try:
            status = decode(payload, Status)
        except ProtocolError:
            return
        if status.source != goal.robot or settled.done():
            return
        changed, verdict = watch.read(dict(status.fields))
        if changed and echo:
            remaining = status.fields.get("goal_remaining_m", -1.0)
            left = f", {remaining:.2f} m to go" if isinstance(remaining, float) else ""
            print(f"goto {goal.robot}: {watch.state}{left} {watch.reason}".rstrip(), flush=True)
        if verdict is not None:
            settled.set_result(verdict)

    subs = [
        bus.watch_liveliness(keys.alive(goal.robot), on_alive),
        bus.subscribe(keys.status(goal.robot), on_status),
    ]
    try:
        try:
            await asyncio.wait_for(alive.wait(), alive_wait_s)
        except TimeoutError:
            return Verdict(NOT_ALIVE, f"robot {goal.robot!r} is not alive (no agent on the bus)")
        deadline = loop.time() + timeout_s
        payload = encode(goal)
        while loop.time() < deadline:
            if not watch.acknowledged:
                bus.put(keys.goal(goal.robot), payload)
            if gone.is_set():
                return Verdict(NOT_ALIVE, f"robot {goal.robot!r} left the bus")
            wait = min(REPEAT_S, max(deadline - loop.time(), 0.0))
            done, _ = await asyncio.wait([settled], timeout=wait)
            if done:
                return settled.result()
        what = "no answer from the agent" if not watch.acknowledged else f"still {watch.state}"
        return Verdict(TIMED_OUT, f"timed out after {timeout_s:.0f} s: {what}")
    finally:
        for s in subs:
            s.close()


def make_goal(
    robot: str,
    to: tuple[float, float, float | None] | None,
    planner: str,
    cancel: bool,
    epoch: int | None = None,
) -> Goal:
    """The goal message; each command run is a new session (epoch), seq 1."""
    x, y, theta = to if to is not None else (0.0, 0.0, None)
    return Goal(
        robot=robot,
        seq=1,
        epoch=new_epoch() if epoch is None else epoch,
        stamp=time.time(),
        x=x,
        y=y,
        theta=None if theta is None else math.remainder(theta, 2 * math.pi),
        planner=planner,  # type: ignore[arg-type]
        cancel=cancel,
    )
