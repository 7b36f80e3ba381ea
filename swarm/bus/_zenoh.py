"""The Zenoh adapter: sessions, publish/subscribe and liveliness, handed to asyncio.

zenoh-python has no asyncio API. A callback subscriber runs its callback on a Python thread
of its own; the callbacks here do only one thing: append to a deque and, if the loop is not
already due to drain it, wake the loop once. That coalescing keeps the hand-off cheap at
high rates, and every handler then runs on the loop thread, where an exception is caught
and counted instead of vanishing inside Zenoh's thread.

A `latest` subscription keeps at most one undelivered sample per key: a newer one replaces
it in place. Poses are the case: a controller that falls behind (pose frames at 120 Hz on a
busy Pi) must act on the newest pose of each robot, not work through a backlog of old
ones while its control loop starves, or it would run behind the world (0.1-0.3 s when
loaded) and avoid where the others were rather than are. A drain handles what
was queued when it began and yields, so a flood can never hold the loop.

A bus that delivers on demand (a fixed-rate loop that reads its inputs once a tick: the
agent, the leader, the simulated world) declares its later subscriptions with a Zenoh ring
channel instead of a callback: the samples wait in Rust until the drain polls them, at most
a ring's worth each (`POLLED_CAPACITY`), and a `latest` one then delivers the newest of
each key.
That saves the thread switch and GIL hand-off of a callback per sample: about a fifth of
the simulated world's CPU at 16 robots (docs/scaling.md).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

import zenoh

from swarm.bus._base import Handler, LivelinessHandler
from swarm.bus._profiles import BusProfile

log = logging.getLogger(__name__)
INBOX_LIMIT = 100_000
# What a polled subscription keeps between two polls, shared by every key it matches; when
# full, the oldest sample goes (a FIFO channel would instead block Zenoh's receiving thread,
# and with it every subscription of the session, while a stalled loop does not poll). Room
# for far more than the 50 frames of a 500 Hz source against 10 Hz control, or the 40
# garbage samples a key per tick of tests/integration/test_hostile_payloads.py's flood: a
# poll that finds its ring full is counted in `overflowed` (Zenoh does not count what the
# ring dropped), and that many samples a tick is a flood no agent keeps up with anyway.
POLLED_CAPACITY = 1024

# Zenoh closes the TCP link of a peer that vanished without a word (a robot off the WiFi,
# a cut cable) with SO_LINGER set, so close() blocks its thread until the linger runs out
# (eclipse-zenoh/zenoh#1101 and #2718; about 2 s in tests/netns). When that thread is the
# only worker of Zenoh's "net" runtime, as it is by default, every other link of the
# process stalls with it: a process in peer mode stops delivering to everyone, and every
# robot stops for want of a pose. A second worker carries the other links meanwhile.
DEFAULT_ZENOH_RUNTIME = "(net: (worker_threads: 2))"


def use_two_net_workers() -> None:
    """Ask for DEFAULT_ZENOH_RUNTIME unless the user set ZENOH_RUNTIME.

    Zenoh reads the variable when the process's first session starts its runtimes, so this
    runs on import, before any session of this process can open.
    """
    os.environ.setdefault("ZENOH_RUNTIME", DEFAULT_ZENOH_RUNTIME)


use_two_net_workers()


def zenoh_config(profile: BusProfile) -> zenoh.Config:
    """The Zenoh configuration of a profile (for probes that need a raw session)."""
    conf = (
        zenoh.Config.from_file(str(profile.config_file))
        if profile.config_file is not None
        else zenoh.Config()
    )
    for key, value in profile.json5_items():
        conf.insert_json5(key, value)
    return conf


class _Inbox:
    """Thread-to-loop hand-off shared by every subscription of one bus."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        # Bounded: a flood cannot grow memory without end; the oldest samples go first.
        self._queue: deque[tuple[Callable[..., None], tuple[Any, ...]]] = deque(maxlen=INBOX_LIMIT)
        self.overflowed = 0  # samples the queue lost, and polls that found a ring full
        self._lock = threading.Lock()
        self._wake_pending = False
        self.handler_errors = 0
        # Undelivered samples of `latest` subscriptions, by (handler, key).
        self._latest: dict[tuple[Handler, str], bytes] = {}
        self.replaced = 0  # samples superseded before delivery (latest subscriptions)
        self.on_demand = False  # the owner drains; no wake-up per sample
        self.polled: list[_Polled] = []  # subscriptions whose samples wait in Zenoh

    def push(self, fn: Callable[..., None], *args: Any) -> None:
        if len(self._queue) == INBOX_LIMIT:
            self.overflowed += 1
        self._queue.append((fn, args))
        self._wake()

    def push_latest(self, handler: Handler, key: str, payload: bytes) -> None:
        slot = (handler, key)
        with self._lock:
            if slot in self._latest:
                self._latest[slot] = payload
                self.replaced += 1
                return  # already queued: the delivery will take this newer payload
            self._latest[slot] = payload
        self.push(self._deliver_latest, slot)

    def pending_latest(self) -> list[bytes]:
        """The payloads waiting in latest slots (for tests and diagnostics)."""
        with self._lock:
            return list(self._latest.values())

    def _deliver_latest(self, slot: tuple[Handler, str]) -> None:
        with self._lock:
            payload = self._latest.pop(slot)
        slot[0](slot[1], payload)

    def _wake(self) -> None:
        if self.on_demand:
            return
        with self._lock:
            if self._wake_pending:
                return
            self._wake_pending = True
        # RuntimeError: the loop closed while Zenoh still had samples in flight.
        with contextlib.suppress(RuntimeError):
            self._loop.call_soon_threadsafe(self.drain)

    def drain(self) -> None:
        with self._lock:
            self._wake_pending = False
        # Polled subscriptions first, one after the other, then what callbacks queued (the
        # subscriptions declared before delivery went on demand, liveliness): the order of
        # arrival holds within a subscription, not across them.
        for polled in list(self.polled):  # a handler may close a subscription
            polled.poll(self)
        # Only what is queued now: later pushes have scheduled their own drain, and the
        # loop's other work (the control tick) runs in between.
        for _ in range(len(self._queue)):
            fn, args = self._queue.popleft()
            self.run(fn, *args)

    def run(self, fn: Callable[..., None], *args: Any) -> None:
        try:
            fn(*args)
        except Exception:
            self.handler_errors += 1
            log.exception("bus handler failed")


class _ZSub:
    def __init__(self, sub: Any) -> None:
        self._sub = sub

    def close(self) -> None:
        if self._sub is not None:
            self._sub.undeclare()
            self._sub = None


class _Polled:
    """A subscription whose samples wait in a Zenoh ring channel until the drain polls it."""

    def __init__(self, sub: Any, handler: Handler, latest: bool, polled: list[_Polled]) -> None:
        self._sub: Any = sub
        self._handler = handler
        self._latest = latest
        self._polled = polled
        polled.append(self)

    def _received(self, inbox: _Inbox) -> list[Any]:
        # At most a ring's worth: a flood that refills it while it is read cannot hold the loop.
        receive = self._sub.try_recv
        samples = []
        for _ in range(POLLED_CAPACITY):
            sample = receive()
            if sample is None:
                break
            samples.append(sample)
        else:
            inbox.overflowed += 1
        return samples

    def poll(self, inbox: _Inbox) -> None:
        if self._sub is None:
            return
        keyed = [(str(sample.key_expr), sample) for sample in self._received(inbox)]
        if self._latest:
            newest = dict(keyed)  # a key keeps its first place and takes its last sample
            inbox.replaced += len(keyed) - len(newest)
            keyed = list(newest.items())
        for key, sample in keyed:
            if self._sub is None:
                return  # closed by a handler of this batch: deliver no more, as the memory bus
            inbox.run(self._handler, key, sample.payload.to_bytes())

    def close(self) -> None:
        if self._sub is not None:
            self._polled.remove(self)
            self._sub.undeclare()
            self._sub = None


class ZenohBus:
    """A Zenoh session whose handlers run on the asyncio loop that opened it."""

    def __init__(
        self,
        session: Any,
        loop: asyncio.AbstractEventLoop,
        express: bool = True,
        lossless: bool = False,
    ) -> None:
        self.session = session
        self.express = express
        self._congestion = (
            zenoh.CongestionControl.BLOCK if lossless else zenoh.CongestionControl.DROP
        )
        self._inbox = _Inbox(loop)
        self._publishers: dict[str, Any] = {}
        self._closeables: list[_ZSub | _Polled] = []

    @property
    def handler_errors(self) -> int:
        return self._inbox.handler_errors

    @property
    def overflowed(self) -> int:
        return self._inbox.overflowed

    def put(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self.session.declare_publisher(
                key, express=self.express, congestion_control=self._congestion
            )
            self._publishers[key] = pub
        if attachment is None:
            pub.put(payload)
        else:
            pub.put(payload, attachment=attachment)

    @property
    def replaced(self) -> int:
        return self._inbox.replaced

    def deliver_on_demand(self) -> Callable[[], None]:
        # Each wake-up is a write to the loop's self-pipe and a loop iteration; at an agent's
        # few hundred samples a second that was a fifth of its CPU. Subscriptions declared
        # from now on are polled (the module's docstring); earlier ones stay on callbacks.
        self._inbox.on_demand = True
        return self._inbox.drain

    def subscribe(self, keyexpr: str, handler: Handler, latest: bool = False) -> _ZSub | _Polled:
        inbox = self._inbox
        if inbox.on_demand:
            ring: zenoh.handlers.RingChannel[zenoh.Sample] = zenoh.handlers.RingChannel(
                POLLED_CAPACITY
            )
            sub = self.session.declare_subscriber(keyexpr, ring)
            polled = _Polled(sub, handler, latest, inbox.polled)
            self._closeables.append(polled)
            return polled

        def on_sample(sample: Any) -> None:
            inbox.push(handler, str(sample.key_expr), sample.payload.to_bytes())

        def on_sample_latest(sample: Any) -> None:
            inbox.push_latest(handler, str(sample.key_expr), sample.payload.to_bytes())

        callback = on_sample_latest if latest else on_sample
        sub = _ZSub(self.session.declare_subscriber(keyexpr, callback))
        self._closeables.append(sub)
        return sub

    def declare_token(self, key: str) -> _ZSub:
        token = _ZSub(self.session.liveliness().declare_token(key))
        self._closeables.append(token)
        return token

    def watch_liveliness(self, keyexpr: str, handler: LivelinessHandler) -> _ZSub:
        inbox = self._inbox
        put_kind = zenoh.SampleKind.PUT

        def on_change(sample: Any) -> None:
            inbox.push(handler, str(sample.key_expr), sample.kind == put_kind)

        sub = _ZSub(self.session.liveliness().declare_subscriber(keyexpr, on_change, history=True))
        self._closeables.append(sub)
        return sub

    async def close(self) -> None:
        for item in reversed(self._closeables):
            item.close()
        self._closeables.clear()
        for pub in self._publishers.values():
            pub.undeclare()
        self._publishers.clear()
        # Closing flushes the transport; keep it off the loop so other tasks keep running.
        await asyncio.get_running_loop().run_in_executor(None, self.session.close)


async def open_bus(profile: BusProfile) -> ZenohBus:
    """Open a session for this profile without blocking the loop while it connects."""
    loop = asyncio.get_running_loop()
    session = await loop.run_in_executor(None, zenoh.open, zenoh_config(profile))
    return ZenohBus(session, loop, profile.express, profile.lossless)


def run_router(profile: BusProfile, stop: threading.Event) -> None:
    """Run a Zenoh router in this process until `stop` is set (blocking)."""
    session = zenoh.open(zenoh_config(profile))
    try:
        stop.wait()
    finally:
        session.close()  # type: ignore[no-untyped-call]
