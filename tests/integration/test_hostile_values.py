"""Well-formed but absurd values, over real Zenoh, against a running swarm of real agents.

The attacker reads the bus (so it knows each stream's epoch and sequence number) and
publishes plausible-looking messages with absurd values on the leader's and a neighbour's
keys. Every robot must stay within its wheel limits, every agent alive, the refusals
counted by reason, and the formation unaffected.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from pathlib import Path

import pytest
from threeswarm import three_robot_swarm, tracking_error, wait_while_alive

from swarm.bus import BusProfile, open_bus
from swarm.config import default_config, parse_config
from swarm.protocol import (
    AgentState,
    Keys,
    LeaderState,
    ProtocolError,
    Status,
    Truth,
    decode,
    encode,
)

pytestmark = pytest.mark.integration
Vec4 = tuple[float, float, float, float]
REST: Vec4 = (0.0, 0.0, 0.0, 0.0)
# (xi, rate, accel) per attack, and the reason it must be counted under.
ATTACKS: list[tuple[Vec4, Vec4, Vec4, str]] = [
    ((1e6, 0.0, 0.0, 1.0), REST, REST, "position"),
    ((0.0, 0.0, 0.0, 0.0), REST, REST, "scale"),
    ((0.0, 0.0, 0.0, 1e6), REST, REST, "scale"),
    ((0.0, 0.0, 0.0, 1.0), (100.0, 0.0, 0.0, 0.0), REST, "rate"),
    ((0.0, 0.0, 0.0, 1.0), (1e200, 0.0, 0.0, 0.0), REST, "rate"),
    ((0.0, 0.0, 0.0, 1.0), REST, (1e308, 0.0, 0.0, 0.0), "accel"),
]


def test_absurd_values_never_move_a_robot(router_port: int, tmp_path: Path) -> None:
    data = default_config(3)
    limits = parse_config(data).limits.diff_drive()

    async def main() -> None:
        keys = Keys()
        bus = await open_bus(BusProfile.local(router_port))
        states: dict[str, AgentState] = {}
        leader: list[LeaderState] = []
        status: dict[str, dict[str, object]] = {}
        fastest = [0.0]  # the largest wheel speed the world applied, during the attack
        attacking = [False]

        def on_state(key: str, payload: bytes) -> None:
            with contextlib.suppress(ProtocolError):
                states[keys.last_chunk(key)] = decode(payload, AgentState)

        def on_leader(key: str, payload: bytes) -> None:
            with contextlib.suppress(ProtocolError):
                leader.append(decode(payload, LeaderState))
                del leader[:-1]

        def on_status(key: str, payload: bytes) -> None:
            status[keys.last_chunk(key)] = dict(decode(payload, Status).fields)

        def on_truth(key: str, payload: bytes) -> None:
            if attacking[0]:
                for v, w in decode(payload, Truth).velocities.values():
                    left, right = limits.wheel_speeds(v, w)
                    fastest[0] = max(fastest[0], abs(left), abs(right))

        bus.subscribe(keys.state("*"), on_state)
        bus.subscribe(keys.leader_state, on_leader)
        bus.subscribe(keys.status("*"), on_status)
        bus.subscribe(keys.truth, on_truth)

        async def wait(cond: Callable[[], bool], timeout: float, what: str) -> None:
            await wait_while_alive(procs, cond, timeout, what)

        def error(r: str) -> float:
            return tracking_error(states[r])

        robots = ("tb3_1", "tb3_2", "tb3_3")
        await wait(lambda: all(r in states and error(r) < 0.02 for r in robots), 90, "formation")
        await wait(lambda: bool(leader) and "tb3_1" in status, 5, "leader and status")
        before = dict(status["tb3_1"])
        attacking[0] = True
        for xi, rate, accel, _ in ATTACKS:
            for _ in range(25):  # 0.5 s of each, as the next message of each stream
                genuine = leader[-1]
                forged = genuine.model_copy(
                    update={"seq": genuine.seq + 1, "xi": xi, "xi_rate": rate, "xi_accel": accel}
                )
                bus.put(keys.leader_state, encode(forged))
                n = states["tb3_2"]
                fake = n.model_copy(
                    update={"seq": n.seq + 1, "xi": xi, "xi_rate": rate, "xi_accel": accel}
                )
                bus.put(keys.state("tb3_2"), encode(fake))
                await asyncio.sleep(0.02)
        attacking[0] = False
        await asyncio.sleep(1.0)  # a status period or two
        after = dict(status["tb3_1"])
        for reason in {a[3] for a in ATTACKS}:
            key = f"envelope_{reason}"
            assert int(str(after[key])) > int(str(before[key])), f"{key} not counted"
        assert fastest[0] <= limits.max_wheel_speed_mps + 1e-9
        assert all(p.poll() is None for p in procs), "an agent died"
        await wait(lambda: all(error(r) < 0.02 for r in robots), 10, "the formation, unaffected")
        await bus.close()

    with three_robot_swarm(data, router_port, tmp_path) as procs:
        asyncio.run(main())
