"""A polled Zenoh subscription's drain, on a stand-in for Zenoh's ring channel (no network)."""

from __future__ import annotations

import asyncio
from collections import deque
from dataclasses import dataclass

from swarm.bus._zenoh import POLLED_CAPACITY, _Inbox, _Polled


@dataclass
class _Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass
class _Sample:
    key_expr: str
    payload: _Payload


class _Ring:
    """What the drain uses of a Zenoh subscriber with a RingChannel: try_recv and undeclare."""

    def __init__(self, samples: list[tuple[str, bytes]]) -> None:
        self.samples = deque(_Sample(k, _Payload(p)) for k, p in samples)

    def try_recv(self) -> _Sample | None:
        return self.samples.popleft() if self.samples else None

    def undeclare(self) -> None:
        pass


def _inbox() -> _Inbox:
    loop = asyncio.new_event_loop()
    inbox = _Inbox(loop)
    loop.close()
    return inbox


def test_a_latest_poll_delivers_the_newest_of_every_key_and_counts_the_rest() -> None:
    inbox = _inbox()
    sent = [(f"poses/{k}", b"%d" % i) for i in range(5) for k in ("a", "b", "c")]
    got: list[tuple[str, bytes]] = []
    _Polled(_Ring(sent), lambda k, p: got.append((k, p)), True, inbox.polled)
    inbox.drain()
    assert got == [("poses/a", b"4"), ("poses/b", b"4"), ("poses/c", b"4")]
    assert inbox.replaced == 12 and inbox.overflowed == 0


def test_a_plain_poll_delivers_every_sample_in_order_and_counts_failures() -> None:
    inbox = _inbox()
    got: list[bytes] = []

    def handler(key: str, payload: bytes) -> None:
        if payload == b"2":
            raise RuntimeError("boom")
        got.append(payload)

    _Polled(_Ring([("f", b"%d" % i) for i in range(5)]), handler, False, inbox.polled)
    inbox.drain()
    assert got == [b"0", b"1", b"3", b"4"] and inbox.handler_errors == 1


def test_a_poll_takes_at_most_a_ring_and_says_when_it_found_one_full() -> None:
    inbox = _inbox()
    ring = _Ring([("f", b"x")] * (POLLED_CAPACITY + 5))
    got: list[bytes] = []
    _Polled(ring, lambda k, p: got.append(p), False, inbox.polled)
    inbox.drain()
    assert len(got) == POLLED_CAPACITY and inbox.overflowed == 1
    inbox.drain()
    assert len(got) == POLLED_CAPACITY + 5 and inbox.overflowed == 1


def test_a_subscription_closed_by_its_handler_gets_no_more_of_the_batch() -> None:
    inbox = _inbox()
    got: list[bytes] = []
    polled = _Polled(
        _Ring([("f", b"%d" % i) for i in range(4)]), lambda k, p: stop(p), False, inbox.polled
    )

    def stop(payload: bytes) -> None:
        got.append(payload)
        polled.close()

    inbox.drain()
    assert got == [b"0"] and inbox.polled == []
    inbox.drain()  # closed: never polled again
    assert got == [b"0"]
