"""The interface both buses implement, and Zenoh's key-expression matching rules."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

Handler = Callable[[str, bytes], None]
"""Called on the event loop with (key, payload) for every sample received."""

LivelinessHandler = Callable[[str, bool], None]
"""Called on the event loop with (key, alive) when a liveliness token appears or goes."""


class Subscription(Protocol):
    def close(self) -> None: ...


class Token(Protocol):
    def close(self) -> None: ...


class Bus(Protocol):
    """Publish/subscribe with liveliness; every call is non-blocking."""

    def put(self, key: str, payload: bytes, attachment: bytes | None = None) -> None: ...

    def subscribe(self, keyexpr: str, handler: Handler, latest: bool = False) -> Subscription:
        """Deliver matching samples to handler; with `latest`, only the newest undelivered
        sample of each key (older ones still waiting are replaced, never queued)."""
        ...

    def declare_token(self, key: str) -> Token: ...

    def watch_liveliness(self, keyexpr: str, handler: LivelinessHandler) -> Subscription: ...

    def deliver_on_demand(self) -> Callable[[], None]:
        """From now on, run the handlers only when the returned function is called.

        For a fixed-rate loop that reads its inputs once a tick: the bus then stops waking
        the event loop for every sample. A bus that does not wake the loop on its own
        returns a function that does nothing.
        """
        ...

    async def close(self) -> None: ...


# What a transport skipped or lost before a handler saw it, as a status reports it, by the
# bus attribute that counts it (only the Zenoh bus counts; FaultyBus passes them through).
BUS_COUNTERS = {
    "bus_replaced": "replaced",  # samples skipped because a newer one of their key came
    # Samples the hand-off queue dropped, and polls that found a ring full (each lost an
    # unknown number of its oldest samples: Zenoh does not count them).
    "bus_overflowed": "overflowed",
    "bus_handler_errors": "handler_errors",  # handlers that raised (a bug: each is logged)
}


def bus_counters(bus: object) -> dict[str, int]:
    """The `BUS_COUNTERS` this bus keeps, for a status."""
    out = {}
    for name, attribute in BUS_COUNTERS.items():
        count = getattr(bus, attribute, None)
        if isinstance(count, int):
            out[name] = count
    return out


def key_matches(keyexpr: str, key: str) -> bool:
    """Whether a concrete key matches a key expression (`*` one chunk, `**` any number)."""
    return _match(keyexpr.split("/"), key.split("/"))


def _match(pattern: list[str], chunks: list[str]) -> bool:
    if not pattern:
        return not chunks
    head = pattern[0]
    if head == "**":
        return any(_match(pattern[1:], chunks[i:]) for i in range(len(chunks) + 1))
    if not chunks:
        return False
    if head == "*" or head == chunks[0]:
        return _match(pattern[1:], chunks[1:])
    return False
