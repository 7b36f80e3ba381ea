"""asyncio UDP client of a NatNet server (Motive, or the sim world's emitter).

A thin shell around `NatNetSession`: it owns two UDP sockets and a timer, and hands every
datagram to the session, whose events go to the caller's `on_event`.

* Data socket. Multicast (`multicast_group` set): bound to the data port and joined to the
  group on the interface whose address is `interface` (the one facing the Motive host).
  Unicast: bound to `interface`:`data_port`, where the server sends this client's frames.
* Command socket: bound to `interface`, an ephemeral port; it sends NAT_CONNECT to the
  server's command port until the server info arrives (that is where the version and the
  tick clock come from), then, in unicast, NAT_KEEPALIVE every `keepalive_s` so the server
  keeps streaming; on request, NAT_REQUEST_MODELDEF. Whatever the server answers there,
  frames included (some servers send unicast frames to the command socket), goes to the
  session like data-socket traffic; only there is a server info taken as the server's.

An exception in `on_event` is logged and counted (`handler_errors`), never raised into the
event loop, so one bad frame cannot stop the stream.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mocap_bridge.natnet import DisconnectMessage, NatNetVersion, ServerInfo, encode_packet
from mocap_bridge.session import Event, NatNetSession, ServerInfoReceived

log = logging.getLogger(__name__)

SocketFactory = Callable[[int, int, int], Any]


@dataclass(frozen=True)
class ClientSettings:
    server: str = "127.0.0.1"  # the NatNet server's address (command channel)
    interface: str = "127.0.0.1"  # local address to bind, and to join the group on
    command_port: int = 1510
    data_port: int = 1511
    multicast_group: str | None = None  # e.g. "239.255.42.99"; None: unicast
    version: NatNetVersion | None = None  # the bitstream rules; None: from the server info
    connect: bool = True  # ask the server for its info (version, tick clock)
    keepalive_s: float = 1.0
    request_models: bool = True
    receive_buffer_bytes: int = 4 * 1024 * 1024

    @property
    def unicast(self) -> bool:
        return self.multicast_group is None


def membership_request(group: str, interface: str) -> bytes:
    """The `ip_mreq` for IP_ADD_MEMBERSHIP: join `group` on the interface with that address."""
    try:
        group_ip = ipaddress.IPv4Address(group)
        iface_ip = ipaddress.IPv4Address(interface)
    except ipaddress.AddressValueError as exc:
        raise ValueError(f"multicast join: {exc}") from None
    if not group_ip.is_multicast:
        raise ValueError(f"{group} is not a multicast group (224.0.0.0/4)")
    return group_ip.packed + iface_ip.packed


def open_data_socket(settings: ClientSettings, factory: SocketFactory = socket.socket) -> Any:
    sock = factory(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    try:
        with contextlib.suppress(OSError):  # the kernel may cap it; a smaller buffer still works
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, settings.receive_buffer_bytes)
        if settings.multicast_group is not None:
            mreq = membership_request(settings.multicast_group, settings.interface)
            # Several listeners may share a multicast port; a unicast port must stay ours
            # alone, or a second bridge would silently take the frames.
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            # On Linux binding the group address filters out other groups on the same port;
            # Windows only binds unicast addresses.
            host = settings.multicast_group if sys.platform != "win32" else ""
            sock.bind((host, settings.data_port))
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
        else:
            sock.bind((settings.interface, settings.data_port))
        sock.setblocking(False)
    except BaseException:
        sock.close()
        raise
    return sock


def open_command_socket(settings: ClientSettings, factory: SocketFactory = socket.socket) -> Any:
    sock = factory(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    try:
        sock.bind((settings.interface, 0))
        sock.setblocking(False)
    except BaseException:
        sock.close()
        raise
    return sock


class _Endpoint(asyncio.DatagramProtocol):
    def __init__(self, client: NatNetClient, control: bool) -> None:
        self.client = client
        self.control = control

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self.client._from(data, self.control, addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable while the server is down, for instance: keep going.
        self.client.socket_errors += 1


FOREIGN_SENDERS_MAX = 32


class NatNetClient:
    def __init__(
        self,
        settings: ClientSettings,
        on_event: Callable[[Event], None] | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.settings = settings
        self.on_event = on_event
        self.clock = clock
        self.session = NatNetSession(settings.version)
        self.handler_errors = 0
        self.socket_errors = 0
        self._data: asyncio.DatagramTransport | None = None
        self._command: asyncio.DatagramTransport | None = None
        self._timer: asyncio.Task[None] | None = None
        self._server_info = asyncio.Event()
        self._warned_version = False
        # Datagrams from anyone but the server, by sender "ip:port" (bounded: a flood of
        # spoofed sources must not grow it without end).
        self.foreign: dict[str, int] = {}
        self.foreign_total = 0
        self._server_ip = settings.server

    @property
    def server_address(self) -> tuple[str, int]:
        return (self.settings.server, self.settings.command_port)

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        # Frames are taken from the server's address only: resolve a host name once.
        infos = await loop.getaddrinfo(self.settings.server, None, family=socket.AF_INET)
        self._server_ip = str(infos[0][4][0])
        log.info("taking NatNet datagrams from %s only (others are counted)", self._server_ip)
        data_sock = open_data_socket(self.settings)
        self._data, _ = await loop.create_datagram_endpoint(
            lambda: _Endpoint(self, control=False), sock=data_sock
        )
        if self.settings.connect:
            command_sock = open_command_socket(self.settings)
            self._command, _ = await loop.create_datagram_endpoint(
                lambda: _Endpoint(self, control=True), sock=command_sock
            )
            self._timer = asyncio.create_task(self._keepalive_loop(), name="natnet-keepalive")

    @property
    def data_address(self) -> tuple[str, int]:
        if self._data is None:
            raise RuntimeError("the client is not started")
        host, port = self._data.get_extra_info("sockname")[:2]
        return host, port

    def send(self, packet: bytes) -> None:
        """Send a request to the server's command port (dropped when not connected)."""
        if self._command is not None and not self._command.is_closing():
            self._command.sendto(packet, self.server_address)

    def request_model_definitions(self) -> None:
        self.send(self.session.model_definitions_request())

    async def wait_for_server_info(self, timeout: float) -> ServerInfo | None:
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._server_info.wait(), timeout)
        return self.session.server_info

    async def _keepalive_loop(self) -> None:
        session = self.session
        while True:
            if session.server_info is None:
                self.send(session.connect_request())
            else:
                if self.settings.unicast:
                    self.send(session.keepalive())
                if self.settings.request_models and session.model_definitions is None:
                    self.request_model_definitions()
            await asyncio.sleep(self.settings.keepalive_s)

    def accepts(self, addr: tuple[str | Any, int], control: bool) -> bool:
        """Whether a datagram from `addr` is the server's: its address (and, on the command
        socket, its command port). Anyone who can reach the data port or the multicast
        group could otherwise inject rigid bodies."""
        if str(addr[0]) != self._server_ip:
            return False
        return not control or addr[1] == self.settings.command_port

    def _from(self, data: bytes, control: bool, addr: tuple[str | Any, int]) -> None:
        if self.accepts(addr, control):
            self._datagram(data, control)
            return
        self.foreign_total += 1
        sender = f"{addr[0]}:{addr[1]}"
        if sender in self.foreign or len(self.foreign) < FOREIGN_SENDERS_MAX:
            self.foreign[sender] = self.foreign.get(sender, 0) + 1
        if self.foreign_total == 1 or self.foreign_total % 1000 == 0:
            log.warning(
                "ignored %d datagram(s) not from the NatNet server %s (last from %s)",
                self.foreign_total,
                self._server_ip,
                sender,
            )

    def _datagram(self, data: bytes, control: bool) -> None:
        event = self.session.receive(data, self.clock(), control)
        if isinstance(event, ServerInfoReceived):
            self._on_server_info(event)
        if self.on_event is not None:
            try:
                self.on_event(event)
            except Exception:
                self.handler_errors += 1
                log.exception("NatNet event handler failed")

    def _on_server_info(self, event: ServerInfoReceived) -> None:
        info = event.info
        forced = self.settings.version
        if event.version_changed:
            log.info("NatNet server %r streams bitstream %s", info.app_name, info.version)
        if (
            forced is not None
            and (forced.major, forced.minor) != (info.version.major, info.version.minor)
            and not self._warned_version
        ):
            self._warned_version = True
            log.warning(
                "the server reports NatNet %s but --natnet-version %s was given: using %s",
                info.version,
                forced,
                forced,
            )
        self._server_info.set()
        if self.settings.request_models and self.session.model_definitions is None:
            self.request_model_definitions()

    async def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._timer
            self._timer = None
        if self._command is not None:
            if self.settings.unicast and self.session.server_info is not None:
                # Tell a unicast server to stop streaming to us now rather than at its timeout.
                self.send(encode_packet(DisconnectMessage(), NatNetVersion(3, 0)))
            self._command.close()
            self._command = None
        if self._data is not None:
            self._data.close()
            self._data = None
