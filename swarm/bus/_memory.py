"""An in-process bus: same interface and delivery semantics as `ZenohBus`.

Delivery is deferred with `call_soon`, as samples from Zenoh arrive on a later loop turn;
several `MemoryBus` objects on one `MemoryHub` behave like processes on one router. It
serves the unit tests and `swarm sim --engine inproc`. A bus's `downsample` rules thin what
it receives as `BusProfile.downsample` does Zenoh's ingress: a sample of a matching key
within 1/freq (loop time) of the last one let through is dropped.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass, field

from swarm.bus._base import Handler, LivelinessHandler, key_matches

ROUTES_MAX = 65536  # distinct keys remembered; a 1000-robot swarm uses about 8000


@dataclass(eq=False)  # one subscription is itself only: found by identity, not by fields
class _Sub:
    keyexpr: str
    handler: Handler
    hub: MemoryHub
    latest: bool = False
    open: bool = True
    pending: dict[str, bytes] = field(default_factory=dict)  # latest: undelivered, by key
    downsample: tuple[tuple[str, float], ...] = ()  # (keyexpr, min period s) of its bus
    passed: dict[tuple[str, str], float] = field(default_factory=dict)  # (rule, key) -> at
    rules: dict[str, tuple[tuple[str, float], ...]] = field(default_factory=dict)  # by key

    def thinned(self, key: str, now: float) -> bool:
        """Whether a downsampling rule of the bus drops this sample."""
        rules = self.rules.get(key)
        if rules is None:
            if len(self.rules) >= ROUTES_MAX:  # keys made up by a test: stay bounded
                self.rules.clear()
                self.passed.clear()
            rules = tuple((k, period) for k, period in self.downsample if key_matches(k, key))
            self.rules[key] = rules
        for keyexpr, period in rules:
            last = self.passed.get((keyexpr, key))
            if last is not None and now - last < period:
                return True
            self.passed[(keyexpr, key)] = now
        return False

    order: int = 0  # when it subscribed: delivery follows subscription order

    def close(self) -> None:
        self.open = False
        self.hub.remove(self)


@dataclass
class _LiveSub:
    keyexpr: str
    handler: LivelinessHandler
    hub: MemoryHub
    open: bool = True

    def close(self) -> None:
        self.open = False
        if self in self.hub.live_subs:
            self.hub.live_subs.remove(self)


@dataclass
class _Token:
    key: str
    hub: MemoryHub
    open: bool = True

    def close(self) -> None:
        if self.open:
            self.open = False
            self.hub.tokens.remove(self)
            self.hub.notify_liveliness(self.key, False)


@dataclass
class MemoryHub:
    """What several in-memory buses share, like a router."""

    subs: list[_Sub] = field(default_factory=list)
    live_subs: list[_LiveSub] = field(default_factory=list)
    tokens: list[_Token] = field(default_factory=list)
    published: int = 0
    attachments: dict[str, bytes] = field(default_factory=dict)
    # key -> the subscriptions it matches, in subscription order. Matching a key against
    # every key expression on every put made the in-process engine's bus cost
    # O(subscriptions) per message (a third of a 16-robot run's time), and rebuilding that
    # for every key whenever anyone subscribed, O(swarm^2) at a 1000-robot start-up: the
    # subscriptions are indexed by key expression, a wildcard one matched once per key.
    routes: dict[str, tuple[_Sub, ...]] = field(default_factory=dict)
    exact: dict[str, list[_Sub]] = field(default_factory=dict)
    patterns: dict[str, list[_Sub]] = field(default_factory=dict)  # with a wildcard
    added: int = 0

    def add(self, sub: _Sub) -> None:
        self.added += 1
        sub.order = self.added
        self.subs.append(sub)
        wild = "*" in sub.keyexpr
        (self.patterns if wild else self.exact).setdefault(sub.keyexpr, []).append(sub)
        self._changed(sub.keyexpr, wild)

    def remove(self, sub: _Sub) -> None:
        if sub not in self.subs:
            return
        self.subs.remove(sub)
        wild = "*" in sub.keyexpr
        index = self.patterns if wild else self.exact
        same = index.get(sub.keyexpr, [])
        if sub in same:
            same.remove(sub)
        if not same:
            index.pop(sub.keyexpr, None)
        self._changed(sub.keyexpr, wild)

    def _changed(self, keyexpr: str, wild: bool) -> None:
        if wild:
            self.routes.clear()  # may concern any key
        else:
            self.routes.pop(keyexpr, None)

    def matching(self, key: str) -> tuple[_Sub, ...]:
        found = self.routes.get(key)
        if found is None:
            if len(self.routes) >= ROUTES_MAX:  # keys made up by a test: stay bounded
                self.routes.clear()
            subs = list(self.exact.get(key, ()))
            for keyexpr, same in self.patterns.items():
                if key_matches(keyexpr, key):
                    subs += same
            subs.sort(key=lambda s: s.order)
            found = self.routes[key] = tuple(subs)
        return found

    def deliver(self, key: str, payload: bytes) -> None:
        self.published += 1
        loop = asyncio.get_running_loop()
        for sub in self.matching(key):
            if sub.downsample and sub.thinned(key, loop.time()):
                continue
            if sub.latest:
                queued = key in sub.pending
                sub.pending[key] = payload
                if not queued:
                    loop.call_soon(_deliver_latest, sub, key)
            else:
                loop.call_soon(_deliver_if_open, sub, key, payload)

    def notify_liveliness(self, key: str, alive: bool) -> None:
        loop = asyncio.get_running_loop()
        for sub in list(self.live_subs):
            if key_matches(sub.keyexpr, key):
                loop.call_soon(_notify_if_open, sub, key, alive)


def _deliver_if_open(sub: _Sub, key: str, payload: bytes) -> None:
    if sub.open:
        sub.handler(key, payload)


def _deliver_latest(sub: _Sub, key: str) -> None:
    payload = sub.pending.pop(key)
    if sub.open:
        sub.handler(key, payload)


def _notify_if_open(sub: _LiveSub, key: str, alive: bool) -> None:
    if sub.open:
        sub.handler(key, alive)


class MemoryBus:
    """A bus whose messages stay in this process; share a hub to connect several."""

    def __init__(
        self, hub: MemoryHub | None = None, downsample: tuple[tuple[str, float], ...] = ()
    ) -> None:
        self.hub = hub if hub is not None else MemoryHub()
        self._own: list[_Sub | _LiveSub | _Token] = []
        for keyexpr, hz in downsample:
            if not hz > 0:
                raise ValueError(f"downsample {keyexpr}: frequency must be > 0, got {hz}")
        self._downsample = tuple((k, 1.0 / hz) for k, hz in downsample)

    def put(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        self.hub.deliver(key, payload)
        if attachment is not None:
            self.hub.attachments[key] = attachment

    def subscribe(self, keyexpr: str, handler: Handler, latest: bool = False) -> _Sub:
        sub = _Sub(keyexpr, handler, self.hub, latest, downsample=self._downsample)
        self.hub.add(sub)
        self._own.append(sub)
        return sub

    def declare_token(self, key: str) -> _Token:
        token = _Token(key, self.hub)
        self.hub.tokens.append(token)
        self._own.append(token)
        self.hub.notify_liveliness(key, True)
        return token

    def deliver_on_demand(self) -> Callable[[], None]:
        # Deliveries are callbacks scheduled on the loop, as cheap as a drain would be: they
        # stay as they are, and a run on the memory bus does not change with the consumer.
        return _nothing

    def watch_liveliness(self, keyexpr: str, handler: LivelinessHandler) -> _LiveSub:
        sub = _LiveSub(keyexpr, handler, self.hub)
        self.hub.live_subs.append(sub)
        self._own.append(sub)
        loop = asyncio.get_running_loop()
        for token in self.hub.tokens:  # history, as Zenoh's liveliness subscriber gives
            if key_matches(keyexpr, token.key):
                loop.call_soon(_notify_if_open, sub, token.key, True)
        return sub

    async def close(self) -> None:
        for item in reversed(self._own):
            item.close()
        self._own.clear()


def _nothing() -> None:
    return None
