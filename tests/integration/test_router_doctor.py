"""`swarm doctor` against a real router on 127.0.0.1: unreachable, reachable, clock offsets."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from doctor.cli import register
from swarm.protocol import Keys, Status, encode

pytestmark = pytest.mark.integration
zenoh = pytest.importorskip("zenoh")

SWARM = """
name = "lab"
[[robots]]
name = "tb3_1"
[[robots]]
name = "tb3_2"
[graph]
edges = [["tb3_1", "tb3_2"]]
informed = ["tb3_1"]
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def app() -> typer.Typer:
    a = typer.Typer()
    register(a)
    a.command("noop")(lambda: None)
    return a


def offset_ms(line: str) -> float:
    found = re.search(r"([+-]\d+\.\d) ms", line)
    assert found, line
    return float(found.group(1))


def line_of(output: str, name: str) -> list[str]:
    return [line for line in output.splitlines() if line[6:].startswith(f"{name} ")]


@pytest.fixture
def router() -> Iterator[int]:
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm", "router", "--listen", f"tcp/127.0.0.1:{port}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 20
        while True:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.05)
        yield port
    finally:
        proc.terminate()
        proc.wait(10)


def test_unreachable_router(tmp_path: Path) -> None:
    port = free_port()  # bound and released: nothing listens there
    res = CliRunner().invoke(app(), ["doctor", "--bus", f"local:{port}", "--timeout", "0.5"])
    assert res.exit_code == 1, res.output
    (line,) = line_of(res.output, "zenoh endpoint")
    assert line.startswith("FAIL") and f"tcp/127.0.0.1:{port}" in line
    assert "connection refused, nothing listening" in line
    assert "swarm router" in res.output
    # Only that endpoint was dialled; the clock was not measured behind a dead router.
    assert "not measured" in line_of(res.output, "clock offset")[0]


def test_reachable_router_and_several_endpoints(router: int) -> None:
    dead = free_port()
    spec = f"client:tcp/127.0.0.1:{router},tcp/127.0.0.1:{dead}"
    res = CliRunner().invoke(app(), ["doctor", "--bus", spec, "--timeout", "0.5"])
    lines = line_of(res.output, "zenoh endpoint")
    assert [line[:4] for line in lines] == ["OK  ", "FAIL"], res.output
    ok = CliRunner().invoke(app(), ["doctor", "--bus", f"local:{router}"])
    assert ok.exit_code == 0, ok.output


def publish_status(port: int, stop: threading.Event, skew: dict[str, float]) -> None:
    """Members whose wall clocks run `skew[source]` seconds behind this machine's."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["tcp/127.0.0.1:{port}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    keys = Keys("lab")
    try:
        while not stop.is_set():
            for source, behind in skew.items():
                msg = Status(source=source, role="agent", stamp=time.time() - behind, fields={})
                session.put(keys.status(source), encode(msg))
            stop.wait(0.05)
    finally:
        session.close()


def test_clock_offset_from_the_members_status(router: int, tmp_path: Path) -> None:
    cfg = tmp_path / "swarm.toml"
    cfg.write_text(SWARM)
    stop = threading.Event()
    skew = {"tb3_2": 0.0, "leader": 0.5, "tb3_1": 3.0}  # tb3_1 is the robot being checked
    pub = threading.Thread(target=publish_status, args=(router, stop, skew), daemon=True)
    pub.start()
    try:
        res = CliRunner().invoke(
            app(),
            [
                "doctor",
                "--config",
                str(cfg),
                "--robot",
                "tb3_1",
                "--bus",
                f"local:{router}",
                "--clock-window",
                "1.5",
            ],
        )
    finally:
        stop.set()
        pub.join(10)
    lines = line_of(res.output, "clock offset")
    assert len(lines) == 2, res.output  # its own status is not an "other member"
    leader, tb3_2 = lines
    assert leader.startswith("WARN") and "leader" in leader
    ms = offset_ms(leader)
    assert 480 <= ms <= 600, leader  # 500 ms plus at most the latency of this machine
    assert tb3_2.startswith("OK") and "tb3_2" in tb3_2
    assert abs(offset_ms(tb3_2)) < 50
    assert res.exit_code == 0, res.output  # an offset warns: control does not depend on it
