"""Spoofed NatNet datagrams (another loopback address, another port): counted, never used."""

from __future__ import annotations

import asyncio
import socket
import time

import pytest
from test_mocap_client_udp import Streamer, free_port, until

from mocap_bridge.axes import floor_pose
from mocap_bridge.client import ClientSettings, NatNetClient
from mocap_bridge.natnet import encode_packet
from mocap_bridge.session import Event, FrameReceived
from sim.natnet_mocap import NatNetEmitter

pytestmark = pytest.mark.integration


def test_frames_from_anyone_but_the_server_are_counted_and_dropped() -> None:
    async def main() -> None:
        data_port, command_port = free_port(), free_port()
        events: list[Event] = []
        with NatNetEmitter(
            "3.0", ("127.0.0.1", data_port), command_port, bodies={1: "tb3_1", 2: "tb3_2"}
        ) as emitter:
            settings = ClientSettings(
                server="127.0.0.1", command_port=command_port, data_port=data_port, keepalive_s=0.05
            )
            client = NatNetClient(settings, events.append)
            await client.start()
            # 127.0.0.2 is loopback too: a host on the mocap network that is not the server.
            spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            spoofer.bind(("127.0.0.2", 0))
            try:
                with Streamer(emitter):
                    await client.wait_for_server_info(5.0)
                    frames = lambda: [e for e in events if isinstance(e, FrameReceived)]  # noqa: E731
                    await until(lambda: len(frames()) >= 10, 10, "genuine frames")
                    forged = encode_packet(
                        emitter.frame(10**6, time.time(), {1: (99.0, 99.0, 0.0)}), emitter.version
                    )
                    for _ in range(20):
                        spoofer.sendto(forged, client.data_address)
                    await until(lambda: client.foreign_total >= 20, 5, "the forged datagrams")
                    await until(lambda: len(frames()) >= 40, 10, "more genuine frames")
            finally:
                spoofer.close()
                await client.close()
        assert client.foreign_total >= 20
        assert any(k.startswith("127.0.0.2:") for k in client.foreign)
        for e in events:
            if isinstance(e, FrameReceived):
                for rb in e.frame.rigid_bodies:
                    p = floor_pose(rb.position, rb.orientation)
                    assert abs(p.x) < 50 and abs(p.y) < 50, "a forged body got through"

    asyncio.run(main())


def test_the_command_socket_takes_only_the_servers_command_port() -> None:
    settings = ClientSettings(server="127.0.0.1", command_port=1510)
    client = NatNetClient(settings)
    assert client.accepts(("127.0.0.1", 1510), control=True)
    assert not client.accepts(("127.0.0.1", 4000), control=True)
    assert not client.accepts(("127.0.0.2", 1510), control=True)
    # Data: the server's address from any port (Motive's data source port is its own).
    assert client.accepts(("127.0.0.1", 4000), control=False)
    assert not client.accepts(("127.0.0.2", 1511), control=False)
