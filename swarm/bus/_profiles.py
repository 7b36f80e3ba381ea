"""Zenoh session profiles for the topologies in docs/architecture.md, as typed settings."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

Mode = Literal["client", "peer", "router"]


@dataclass(frozen=True)
class BusProfile:
    """How a process joins the swarm's Zenoh network.

    `lease_ms` is announced to the other side and bounds how long a hung process or a cut
    link stays "alive": Zenoh's 10 s default is far too slow to stop a formation safely.
    """

    mode: Mode = "client"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    scouting_interface: str | None = None
    lease_ms: int = 1000
    timestamping: bool = True
    # Express: every put leaves at once, unbatched (lowest latency for one message). A
    # process that publishes bursts (a frame of poses, then one put per robot) is
    # faster with it off, as Zenoh then batches the burst into fewer writes.
    express: bool = True
    # Lossless: a put waits for room in a full queue instead of dropping the sample. Control
    # traffic must drop (the newest pose matters, a stale one in a queue does harm); a
    # replay or a test that counts every sample must not.
    lossless: bool = False
    # (key, Hz): samples of `key` reach this process at most that often; Zenoh drops the
    # rest before they reach Python (its ingress downsampling, one rule per key).
    downsample: tuple[tuple[str, float], ...] = ()
    config_file: Path | None = None
    extra: dict[str, str] = field(default_factory=dict)

    @classmethod
    def local(cls, port: int) -> BusProfile:
        """A client of a router on 127.0.0.1:port; no scouting (one-machine simulation)."""
        return cls(mode="client", connect=(f"tcp/127.0.0.1:{port}",))

    @classmethod
    def lan_peer(cls, interface: str, listen: tuple[str, ...] = ()) -> BusProfile:
        """A peer that finds the others by multicast scouting on one named interface.

        Gossip scouting is off: with it on (eclipse-zenoh 1.10), cutting one peer's link
        stalled delivery between the surviving peers for up to 10 s in the multi-host
        tests; multicast alone rebuilds the mesh.
        """
        return cls(
            mode="peer",
            listen=listen,
            multicast_scouting=True,
            scouting_interface=interface,
            extra={"scouting/gossip/enabled": "false"},
        )

    @classmethod
    def client_of(cls, *endpoints: str) -> BusProfile:
        """A client of one or more routers (the lab's router, for instance)."""
        return cls(mode="client", connect=tuple(endpoints))

    @classmethod
    def router(cls, listen: tuple[str, ...], connect: tuple[str, ...] = ()) -> BusProfile:
        return cls(mode="router", listen=listen, connect=connect)

    @classmethod
    def parse(cls, spec: str) -> BusProfile:
        """From a CLI option: `local:PORT`, `client:EP[,EP]`, `peer:IFACE`, or a .json5 path."""
        kind, _, rest = spec.partition(":")
        if kind == "local" and rest.isdigit():
            return cls.local(int(rest))
        if kind == "client" and rest:
            return cls.client_of(*rest.split(","))
        if kind == "peer" and rest:
            return cls.lan_peer(rest)
        path = Path(spec)
        if path.suffix in (".json5", ".json") and path.exists():
            return cls(config_file=path)
        raise ValueError(
            f"bus profile {spec!r}: expected local:PORT, client:ENDPOINT[,ENDPOINT], "
            "peer:INTERFACE, or an existing .json5 Zenoh config file"
        )

    def json5_items(self) -> list[tuple[str, str]]:
        """The (key, JSON5 value) pairs to insert into a Zenoh config."""
        items: list[tuple[str, str]] = []
        if self.config_file is None:
            items.append(("mode", json.dumps(self.mode)))
            items.append(("scouting/multicast/enabled", json.dumps(self.multicast_scouting)))
            if self.scouting_interface is not None:
                items.append(("scouting/multicast/interface", json.dumps(self.scouting_interface)))
            if self.connect:
                items.append(("connect/endpoints", json.dumps(list(self.connect))))
            if self.listen:
                items.append(("listen/endpoints", json.dumps(list(self.listen))))
            elif self.mode == "peer" and self.scouting_interface is None:
                items.append(("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"])))
        items.append(("transport/link/tx/lease", str(self.lease_ms)))
        items.append(("timestamping/enabled", json.dumps(self.timestamping)))
        if self.downsample:
            rules = [{"key_expr": key, "freq": hz} for key, hz in self.downsample]
            item = {"id": "ingress", "flows": ["ingress"], "messages": ["put"], "rules": rules}
            items.append(("downsampling", json.dumps([item])))
        items.extend(self.extra.items())
        return items
