"""`swarm goto`: its arguments, and how it reads the agent's goal status (agent/goto.py)."""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path

import tomli_w
import typer
from typer.testing import CliRunner

from agent import cli
from agent.goto import ARRIVED, FAILED, NOT_ALIVE, TIMED_OUT, GoalWatch, make_goal, send_goal
from agent.navigate import GoalFollower
from swarm.bus import MemoryBus, MemoryHub
from swarm.config import default_config, parse_config
from swarm.protocol import Keys, Status, encode


def test_the_watch_reads_only_its_own_goal() -> None:
    goal = make_goal("tb3_1", (1.0, 2.0, -1.5), "astar", False, epoch=7)
    watch = GoalWatch(goal)
    # An older goal's status says nothing about this one.
    assert watch.read({"goal_epoch": 6, "goal_seq": 1, "goal_state": "arrived"}) == (False, None)
    assert not watch.acknowledged
    changed, verdict = watch.read({"goal_epoch": 7, "goal_seq": 1, "goal_state": "driving"})
    assert changed and verdict is None and watch.acknowledged
    changed, verdict = watch.read({"goal_epoch": 7, "goal_seq": 1, "goal_state": "driving"})
    assert not changed and verdict is None
    fields = {"goal_epoch": 7, "goal_seq": 1, "goal_state": "failed", "goal_reason": "no path"}
    _, verdict = watch.read(fields)
    assert verdict is not None and verdict.code == FAILED and "no path" in verdict.message
    _, verdict = watch.read({"goal_epoch": 7, "goal_seq": 1, "goal_state": "arrived"})
    assert verdict is not None and verdict.code == ARRIVED


def test_a_cancel_is_settled_once_the_robot_is_back() -> None:
    watch = GoalWatch(make_goal("tb3_1", None, "astar", True, epoch=7))
    assert watch.read({"goal_epoch": 7, "goal_seq": 1, "goal_state": "returning"})[1] is None
    _, verdict = watch.read({"goal_epoch": 7, "goal_seq": 1, "goal_state": "cancelled"})
    assert verdict is not None and verdict.code == ARRIVED


def test_theta_is_wrapped() -> None:
    goal = make_goal("tb3_1", (0.0, 0.0, 3 * math.pi / 2), "astar", False)
    assert math.isclose(goal.theta or 0.0, -math.pi / 2)


def test_bad_arguments_exit_2_naming_the_problem(tmp_path: Path) -> None:
    cfg = tmp_path / "swarm.toml"
    cfg.write_text(tomli_w.dumps(default_config(2)))
    runner = CliRunner()
    app = typer.Typer()
    cli.register(app)
    base = ["goto", "--config", str(cfg), "--robot", "tb3_1"]
    cases = [
        ([], "either --to"),
        (["--to", "1", "2", "--cancel"], "either --to"),
        (["--to", "1", "2", "0.5", "9"], "extra"),
        (["--to", "1", "2", "north"], "THETA 'north' is not a number"),
        (["--to", "-1", "-2", "-1.5", "--planner", "rrt"], "rrt"),  # negatives parse
        (["--to", "1", "2", "--planner", "rrt"], "rrt"),
        (["--to", "1", "2", "--timeout", "0"], "timeout"),
    ]
    for extra, why in cases:
        res = runner.invoke(app, base + extra)
        assert res.exit_code == 2, (extra, res.output)
        assert why in res.output, (extra, res.output)
    res = runner.invoke(app, ["goto", "--config", str(cfg), "--robot", "nobody", "--cancel"])
    assert res.exit_code == 2 and "nobody" in res.output


def _agent(hub: MemoryHub, keys: Keys, answer: bool) -> tuple[MemoryBus, GoalFollower]:
    """A stand-in agent: takes goals like the real one and reports them as arrived."""
    bus = MemoryBus(hub)
    cfg = parse_config(default_config(2))
    nav = GoalFollower(cfg, "tb3_1")

    def on_goal(key: str, payload: bytes) -> None:
        nav.offer(keys.last_chunk(key), payload, 0.0, time.time_ns())
        nav.state = "cancelled" if nav.goal is not None and nav.goal.cancel else "arrived"
        if answer:
            fields = nav.status_fields()
            status = Status(source="tb3_1", role="agent", stamp=time.time(), fields=fields)
            bus.put(keys.status("tb3_1"), encode(status))

    bus.subscribe(keys.goal("tb3_1"), on_goal)
    bus.declare_token(keys.alive("tb3_1"))
    return bus, nav


def test_send_goal_against_a_stand_in_agent() -> None:
    keys = Keys()

    async def main() -> None:
        hub = MemoryHub()
        me = MemoryBus(hub)
        goal = make_goal("tb3_1", (1.0, 0.0, None), "astar", False)
        gone = await send_goal(me, keys, goal, 1.0, echo=False, alive_wait_s=0.05)
        assert gone.code == NOT_ALIVE and "not alive" in gone.message
        _, nav = _agent(hub, keys, answer=True)
        done = await send_goal(me, keys, goal, 5.0, echo=False)
        assert done.code == ARRIVED and nav.goal is not None and nav.goal.x == 1.0
        mute = MemoryHub()
        _agent(mute, keys, answer=False)
        late = await send_goal(MemoryBus(mute), keys, goal, 0.2, echo=False)
        assert late.code == TIMED_OUT and "no answer" in late.message

    asyncio.run(main())
