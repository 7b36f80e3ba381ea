"""The client's socket set-up, checked on a recording fake: no packet leaves the process."""

from __future__ import annotations

import socket
import sys
from typing import Any

import pytest

from mocap_bridge.client import (
    ClientSettings,
    membership_request,
    open_command_socket,
    open_data_socket,
)


class FakeSocket:
    def __init__(self, family: int, kind: int, proto: int) -> None:
        assert (family, kind) == (socket.AF_INET, socket.SOCK_DGRAM)
        self.calls: list[tuple[str, Any]] = []
        self.closed = False

    def setsockopt(self, level: int, name: int, value: Any) -> None:
        self.calls.append(("setsockopt", (level, name, value)))

    def bind(self, addr: tuple[str, int]) -> None:
        self.calls.append(("bind", addr))

    def setblocking(self, flag: bool) -> None:
        self.calls.append(("setblocking", flag))

    def close(self) -> None:
        self.closed = True


made: list[FakeSocket] = []


def factory(family: int, kind: int, proto: int) -> FakeSocket:
    s = FakeSocket(family, kind, proto)
    made.append(s)
    return s


def test_membership_request_is_group_then_interface() -> None:
    assert membership_request("239.255.42.99", "192.168.1.20") == bytes(
        [239, 255, 42, 99, 192, 168, 1, 20]
    )
    with pytest.raises(ValueError, match="not a multicast group"):
        membership_request("192.168.1.1", "192.168.1.20")
    with pytest.raises(ValueError, match="multicast join"):
        membership_request("239.255.42.999", "192.168.1.20")


def test_multicast_data_socket_joins_the_group_on_the_chosen_interface() -> None:
    settings = ClientSettings(multicast_group="239.255.42.99", interface="10.0.0.7", data_port=1511)
    sock = open_data_socket(settings, factory)
    assert isinstance(sock, FakeSocket)
    joins = [
        v for kind, v in sock.calls if kind == "setsockopt" and v[1] == socket.IP_ADD_MEMBERSHIP
    ]
    assert joins == [
        (socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, bytes([239, 255, 42, 99, 10, 0, 0, 7]))
    ]
    binds = [v for kind, v in sock.calls if kind == "bind"]
    assert binds == [("239.255.42.99" if sys.platform != "win32" else "", 1511)]
    assert ("setsockopt", (socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)) in sock.calls
    assert ("setblocking", False) in sock.calls


def test_unicast_data_socket_binds_the_interface_and_the_data_port() -> None:
    sock = open_data_socket(ClientSettings(interface="127.0.0.1", data_port=4242), factory)
    assert [v for kind, v in sock.calls if kind == "bind"] == [("127.0.0.1", 4242)]
    assert not [
        v for kind, v in sock.calls if kind == "setsockopt" and v[1] == socket.IP_ADD_MEMBERSHIP
    ]
    # No SO_REUSEADDR: a second bridge on the same port must fail, not share the frames.
    assert ("setsockopt", (socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)) not in sock.calls


def test_command_socket_uses_an_ephemeral_port_on_the_interface() -> None:
    sock = open_command_socket(ClientSettings(interface="127.0.0.1"), factory)
    assert [v for kind, v in sock.calls if kind == "bind"] == [("127.0.0.1", 0)]


def test_a_bad_group_closes_the_socket() -> None:
    made.clear()
    with pytest.raises(ValueError):
        open_data_socket(ClientSettings(multicast_group="10.1.1.1"), factory)
    assert made[-1].closed
