"""`swarm mocap` as a process over real Zenoh on loopback: good poses survive garbage."""

from __future__ import annotations

import asyncio
import random
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import tomli_w

from sim.natnet_mocap import NatNetEmitter
from swarm.bus import BusProfile, open_bus
from swarm.config import default_config
from swarm.protocol import Keys, Pose, Status, decode

pytestmark = pytest.mark.integration


def free_udp_port() -> int:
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


def garbage(rng: random.Random, good: bytes) -> bytes:
    kind = rng.randrange(4)
    if kind == 0:
        return rng.randbytes(rng.randint(0, 200))
    if kind == 1:
        return good[: rng.randrange(len(good))]
    if kind == 2:  # a plausible header over junk
        body = rng.randbytes(rng.randint(4, 120))
        return b"\x07\x00" + len(body).to_bytes(2, "little") + body
    b = bytearray(good)
    for _ in range(4):
        b[rng.randrange(8, len(b))] ^= 0xFF
    return bytes(b)


@pytest.mark.parametrize("version", ["3.0", "4.1"])
def test_bridge_keeps_publishing_good_poses_through_garbage(
    router_port: int, tmp_path: Path, version: str
) -> None:
    cfg = tmp_path / "swarm.toml"
    cfg.write_text(tomli_w.dumps(default_config(2)))
    data_port, command_port = free_udp_port(), free_udp_port()
    log = tmp_path / "mocap.log"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarm",
            "mocap",
            "--config",
            str(cfg),
            "--data-port",
            str(data_port),
            "--command-port",
            str(command_port),
            "--bus",
            f"local:{router_port}",
            "--status-period",
            "0.2",
        ],
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
    )

    async def main() -> None:
        keys = Keys()
        bus = await open_bus(BusProfile.local(router_port))
        poses: list[Pose] = []
        status: list[Status] = []
        bus.subscribe(keys.pose("*"), lambda k, p: poses.append(decode(p, Pose)))
        bus.subscribe(keys.status("mocap"), lambda k, p: status.append(decode(p, Status)))
        rng = random.Random(7)
        sent_good: list[int] = []
        try:
            with NatNetEmitter(version, ("127.0.0.1", data_port), command_port) as emitter:
                n = 0
                deadline = time.monotonic() + 60
                while len({p.frame for p in poses}) < 300:
                    assert proc.poll() is None, log.read_text()
                    assert time.monotonic() < deadline, f"poses: {len(poses)}\n{log.read_text()}"
                    n += 1
                    x = 0.001 * n
                    untracked = {2} if n % 10 == 0 else set()
                    good = emitter.send_frame(
                        n, time.time(), {1: (x, 0.5, 0.3), 2: (-0.5, x, -2.0)}, untracked
                    )
                    sent_good.append(n)
                    for _ in range(3):
                        emitter.send_raw(garbage(rng, good))
                    await asyncio.sleep(0.004)
                await until(
                    lambda: bool(status) and int(status[-1].fields["published"]) >= 300,
                    10,
                    "a status counting the published poses",
                )
        finally:
            await bus.close()
        frames = {p.frame for p in poses}
        assert frames <= set(sent_good)  # nothing made up from garbage
        for p in poses:
            if p.robot == "tb3_1":
                assert (p.x, p.y, p.yaw) == pytest.approx((0.001 * p.frame, 0.5, 0.3), abs=1e-5)
            else:
                assert p.robot == "tb3_2" and p.frame % 10 != 0  # untracked frames skipped
                assert (p.x, p.y, p.yaw) == pytest.approx((-0.5, 0.001 * p.frame, -2.0), abs=1e-5)
        f = status[-1].fields
        assert f["natnet_version"] == version
        assert int(f["decode_errors"]) > 100
        assert int(f["untracked"]) > 0
        assert "latency_p99_ms" in f and float(f["latency_p99_ms"]) < 100

    try:
        asyncio.run(main())
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(15) == 0, log.read_text()
