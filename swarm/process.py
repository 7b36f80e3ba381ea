"""Process plumbing shared by every long-running `swarm` command.

`run_until_signal` runs a coroutine with an event that SIGINT and SIGTERM set, so each
component shuts down through its own `finally` blocks (robots stopped, tokens withdrawn)
instead of dying mid-command.
"""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Awaitable, Callable

from swarm.bus import BusProfile

DEFAULT_BUS = "local:7447"
BUS_HELP = (
    "How to join Zenoh: local:PORT (router on 127.0.0.1), client:ENDPOINT[,ENDPOINT], "
    "peer:INTERFACE, or a .json5 Zenoh config file."
)


def run_until_signal(main: Callable[[asyncio.Event], Awaitable[None]]) -> None:
    async def runner() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await main(stop)

    asyncio.run(runner())


def parse_bus(spec: str) -> BusProfile:
    return BusProfile.parse(spec)
