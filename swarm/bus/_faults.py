"""A bus wrapper that can cut one process off the network, for fault-injection runs.

While partitioned, nothing this process publishes leaves it, nothing published elsewhere
reaches its handlers, its liveliness tokens are withdrawn and its liveliness handlers are
told every other member left, which is what a real cut link looks like once the Zenoh lease
expires. When the partition heals, tokens are declared again and the members still alive
are reported back. Only the fault key itself (`swarm/<s>/sim/fault/<name>`) gets through.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from swarm.bus._base import Bus, Handler, LivelinessHandler, Subscription, Token
from swarm.protocol import Fault, ProtocolError, decode


@dataclass
class _Watch:
    keyexpr: str
    handler: LivelinessHandler
    members: set[str] = field(default_factory=set)


class _WrappedToken:
    def __init__(self, bus: FaultyBus, key: str) -> None:
        self.bus = bus
        self.key = key
        self.inner: Token | None = None if bus.partitioned else bus.inner.declare_token(key)

    def close(self) -> None:
        if self in self.bus._tokens:
            self.bus._tokens.remove(self)
        if self.inner is not None:
            self.inner.close()
            self.inner = None


class FaultyBus:
    def __init__(self, inner: Bus, fault_key: str) -> None:
        self.inner = inner
        self.fault_key = fault_key
        self.partitioned = False
        self.partitions = 0
        self._tokens: list[_WrappedToken] = []
        self._watches: list[_Watch] = []
        self._control = inner.subscribe(fault_key, self._on_fault)

    def _on_fault(self, key: str, payload: bytes) -> None:
        try:
            fault = decode(payload, Fault)
        except ProtocolError:
            return
        self.set_partitioned(fault.partitioned)

    def set_partitioned(self, on: bool) -> None:
        if on == self.partitioned:
            return
        self.partitioned = on
        if on:
            self.partitions += 1
            for t in self._tokens:
                if t.inner is not None:
                    t.inner.close()
                    t.inner = None
            for w in self._watches:
                for member in sorted(w.members):
                    w.handler(member, False)
        else:
            for t in self._tokens:
                t.inner = self.inner.declare_token(t.key)
            for w in self._watches:
                for member in sorted(w.members):
                    w.handler(member, True)

    def deliver_on_demand(self) -> Callable[[], None]:
        return self.inner.deliver_on_demand()

    def put(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        if not self.partitioned:
            self.inner.put(key, payload, attachment)

    @property
    def replaced(self) -> int | None:
        return getattr(self.inner, "replaced", None)

    @property
    def overflowed(self) -> int | None:
        return getattr(self.inner, "overflowed", None)

    @property
    def handler_errors(self) -> int | None:
        return getattr(self.inner, "handler_errors", None)

    def subscribe(self, keyexpr: str, handler: Handler, latest: bool = False) -> Subscription:
        def gated(key: str, payload: bytes) -> None:
            if not self.partitioned:
                handler(key, payload)

        return self.inner.subscribe(keyexpr, gated, latest)

    def declare_token(self, key: str) -> Token:
        token = _WrappedToken(self, key)
        self._tokens.append(token)
        return token

    def watch_liveliness(self, keyexpr: str, handler: LivelinessHandler) -> Subscription:
        watch = _Watch(keyexpr, handler)
        self._watches.append(watch)

        def gated(key: str, alive: bool) -> None:
            (watch.members.add if alive else watch.members.discard)(key)
            if not self.partitioned:
                handler(key, alive)

        return self.inner.watch_liveliness(keyexpr, gated)

    async def close(self) -> None:
        self._control.close()
        await self.inner.close()
