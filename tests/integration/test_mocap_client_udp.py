"""The asyncio NatNet client against the sim's emitter as a fake Motive, all on 127.0.0.1."""

from __future__ import annotations

import asyncio
import socket
import time
from collections.abc import Callable

import pytest

from mocap_bridge.axes import floor_pose
from mocap_bridge.client import ClientSettings, NatNetClient
from mocap_bridge.natnet import (
    KeepAlive,
    NatNetVersion,
    Request,
    Response,
    decode_packet,
    encode_packet,
)
from mocap_bridge.session import Event, FrameReceived, ModelDefinitionsReceived
from sim.natnet_mocap import NatNetEmitter

pytestmark = pytest.mark.integration


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


async def until(cond: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        await asyncio.sleep(0.01)


class Streamer:
    """Sends the emitter's frames at about 200 Hz on the test's loop (and serves requests)."""

    def __init__(self, emitter: NatNetEmitter, skip: set[int] | None = None) -> None:
        self.emitter = emitter
        self.skip = skip or set()
        self.n = 0
        self.task: asyncio.Task[None] | None = None

    async def run(self) -> None:
        while True:
            self.n += 1
            if self.n not in self.skip:
                x = 0.01 * self.n
                self.emitter.send_frame(
                    self.n, time.time(), {1: (x, -0.5, 0.25), 2: (0.0, x, -3.0)}
                )
            else:
                self.emitter.serve_commands()
            await asyncio.sleep(0.005)

    def __enter__(self) -> Streamer:
        self.task = asyncio.get_running_loop().create_task(self.run())
        return self

    def __exit__(self, *exc: object) -> None:
        assert self.task is not None
        self.task.cancel()


@pytest.mark.parametrize("version", ["2.5", "2.9", "3.0", "4.1", "4.2"])
def test_unicast_client_learns_the_version_and_gets_frames(version: str) -> None:
    async def main() -> None:
        data_port, command_port = free_port(), free_port()
        events: list[Event] = []
        with NatNetEmitter(
            version, ("127.0.0.1", data_port), command_port, bodies={1: "tb3_1", 2: "tb3_2"}
        ) as emitter:
            settings = ClientSettings(
                server="127.0.0.1",
                command_port=command_port,
                data_port=data_port,
                keepalive_s=0.05,
            )
            client = NatNetClient(settings, events.append)
            await client.start()
            try:
                with Streamer(emitter, skip={30, 31, 32}):
                    info = await client.wait_for_server_info(5.0)
                    assert info is not None and info.version == NatNetVersion.parse(version)
                    assert client.session.version == NatNetVersion.parse(version)
                    await until(
                        lambda: client.session.model_definitions is not None, 5, "model definitions"
                    )
                    frames = lambda: [e for e in events if isinstance(e, FrameReceived)]  # noqa: E731
                    await until(lambda: len(frames()) >= 60, 10, "60 frames")
                    # Keep-alives reach the server: it counts every request it read.
                    before = emitter.requests
                    await until(lambda: emitter.requests > before + 2, 5, "keep-alives")
            finally:
                await client.close()
        defs = [e for e in events if isinstance(e, ModelDefinitionsReceived)]
        assert defs[0].definitions.rigid_body_names() == {1: "tb3_1", 2: "tb3_2"}
        got = [e for e in events if isinstance(e, FrameReceived)]
        last = got[-1]
        rb1 = next(rb for rb in last.frame.rigid_bodies if rb.id == 1)
        p = floor_pose(rb1.position, rb1.orientation)
        n = last.frame.frame_number
        assert (p.x, p.y, p.yaw) == pytest.approx((0.01 * n, -0.5, 0.25), abs=1e-6)
        stats = client.session.stats
        assert stats.decode_errors == 0
        assert stats.sequence.lost >= 3 and stats.sequence.gaps >= 1  # frames 30-32 skipped
        if NatNetVersion.parse(version) >= NatNetVersion(3, 0):
            assert last.server_latency_s is not None and 0 <= last.server_latency_s < 0.1
            assert stats.latency_s.samples
        else:
            assert last.server_latency_s is None

    asyncio.run(main())


def test_forced_version_without_a_command_channel() -> None:
    async def main() -> None:
        data_port = free_port()
        events: list[Event] = []
        with NatNetEmitter("4.1", ("127.0.0.1", data_port)) as emitter:
            client = NatNetClient(
                ClientSettings(data_port=data_port, version=NatNetVersion(4, 1), connect=False),
                events.append,
            )
            await client.start()
            try:
                with Streamer(emitter):
                    await until(lambda: client.session.stats.frames.count >= 20, 10, "20 frames")
            finally:
                await client.close()
        assert client.session.server_info is None
        assert client.session.stats.decode_errors == 0

    asyncio.run(main())


def test_bitstream_command_switches_the_emitter() -> None:
    with NatNetEmitter("3.0", ("127.0.0.1", free_port())) as emitter:
        v = NatNetVersion(3, 0)
        ask = emitter.answer(encode_packet(Request("Bitstream"), v))
        assert ask is not None and decode_packet(ask, v) == Response(text="Bitstream,3.0")
        switch = emitter.answer(encode_packet(Request("Bitstream,4.1"), v))
        assert switch is not None and decode_packet(switch, v) == Response(code=0)
        assert emitter.version == NatNetVersion(4, 1)
        assert emitter.answer(encode_packet(KeepAlive(), v)) is None
        assert decode_packet(emitter.answer(b"\x55\x55\x00\x00") or b"", v).MESSAGE_ID == 100


def test_emitter_refuses_non_loopback_destinations() -> None:
    with pytest.raises(ValueError, match="loopback"):
        NatNetEmitter("3.0", ("192.168.1.10", 1511))
