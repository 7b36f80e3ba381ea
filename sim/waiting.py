"""Waiting, with a deadline, for state that bus callbacks fill in (liveliness, status)."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

from sim.errors import SimError

POLL_S = 0.05


async def wait_for(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Return once `cond()` holds; SimError naming `what` after `timeout_s` seconds.

    Polled: the conditions read sets and dicts that callbacks on this loop update, so a poll
    per 50 ms costs nothing and needs no event wired into every callback. `cond` may raise
    to give up early (a child that died).
    """
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise SimError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        await asyncio.sleep(POLL_S)
