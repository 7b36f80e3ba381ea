"""`sim.waiting.wait_for`: returns once the condition holds, names what it waited for if not."""

from __future__ import annotations

import asyncio

import pytest

from sim.errors import SimError
from sim.waiting import wait_for


def test_returns_once_the_condition_holds() -> None:
    calls = []

    def third_time() -> bool:
        calls.append(1)
        return len(calls) >= 3

    asyncio.run(wait_for(third_time, 60.0, "the third call"))
    assert len(calls) == 3


def test_a_condition_that_never_holds_names_what_was_awaited() -> None:
    with pytest.raises(SimError, match="timed out after 0 s waiting for the router"):
        asyncio.run(wait_for(lambda: False, 0.0, "the router"))


def test_a_condition_may_give_up_early_by_raising() -> None:
    def dead() -> bool:
        raise SimError("world exited during start-up")

    with pytest.raises(SimError, match="world exited"):
        asyncio.run(wait_for(dead, 60.0, "all to be alive"))
