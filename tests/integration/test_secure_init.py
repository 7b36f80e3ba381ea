"""`deploy/zenoh/secure_init.py`: one command, and the router and clients it makes work.

The command runs as a user would run it (a subprocess, from a swarm file); its router is
started with `swarm router` on 127.0.0.1 and members connect with the client configs it
wrote: a robot's state reaches the observer, and the robot still cannot write another's.
"""

from __future__ import annotations

import asyncio
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from test_router_tls_acl import (
    ROBOTS,
    ZENOH,
    free_port,
    profile,
    publish_until,
    router_running,
    write_swarm_file,
)

from swarm.bus import open_bus

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl"),
]

SCRIPT = ZENOH / "secure_init.py"


def secure_init(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=120
    )


def test_one_command_makes_a_working_router_and_clients(tmp_path: Path) -> None:
    swarm = write_swarm_file(tmp_path / "swarm.toml")
    out = tmp_path / "secure"
    port = free_port()
    done = secure_init(
        "--config",
        str(swarm),
        "--out",
        str(out),
        "--router-host",
        "127.0.0.1",
        "--port",
        str(port),
        "--listen",
        f"tls/127.0.0.1:{port}",
        "--certs",
        str(out / "tls"),
    )
    assert done.returncode == 0, done.stderr
    members = [*ROBOTS, "leader", "mocap", "observer"]
    for m in members:
        assert (out / "tls" / f"{m}.pem").is_file() and (out / "tls" / f"{m}.key").is_file()
        assert (out / f"client-{m}.json5").is_file()
        assert f"{m}: ca.pem {m}.pem {m}.key" in done.stdout
    # The router's certificate names the address the clients dial.
    cert = subprocess.run(
        ["openssl", "x509", "-in", str(out / "tls" / "router.pem"), "-noout", "-text"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "IP Address:127.0.0.1" in cert
    # No config needs the authority's private key.
    for conf in out.glob("*.json5"):
        assert "ca.key" not in conf.read_text()

    async def main() -> None:
        t1 = await open_bus(profile(out, "tb3_1"))
        observer = await open_bus(profile(out, "observer"))
        try:
            got: list[str] = []
            observer.subscribe("swarm/lab/**", lambda k, p: got.append(k))
            t1.put("swarm/lab/state/tb3_2", b"spoof")  # denied: not its own key
            await publish_until(t1, "swarm/lab/state/tb3_1", got, "tb3_1's state")
            assert "swarm/lab/state/tb3_2" not in got
        finally:
            await t1.close()
            await observer.close()

    with router_running(out / "router.json5", port, out / "router.log"):
        asyncio.run(main())


def test_running_it_again_keeps_the_keys_and_adds_a_new_robot(tmp_path: Path) -> None:
    swarm = write_swarm_file(tmp_path / "swarm.toml")
    out = tmp_path / "secure"
    common = ("--config", str(swarm), "--out", str(out), "--router-host", "mocap-pc.local")
    assert secure_init(*common).returncode == 0
    ca, key = (out / "tls" / "ca.pem").read_bytes(), (out / "tls" / "tb3_1.key").read_bytes()
    swarm.write_text(
        'name = "lab"\n'
        + "".join(f'[[robots]]\nname = "{r}"\n' for r in [*ROBOTS, "tb3_3"])
        + '[graph]\nedges = [["tb3_1", "tb3_2"], ["tb3_2", "tb3_3"]]\ninformed = ["tb3_1"]\n'
    )
    again = secure_init(*common)
    assert again.returncode == 0, again.stderr
    assert (out / "tls" / "ca.pem").read_bytes() == ca
    assert (out / "tls" / "tb3_1.key").read_bytes() == key
    assert (out / "tls" / "tb3_3.pem").is_file() and (out / "client-tb3_3.json5").is_file()
    assert '"tls/mocap-pc.local:7447"' in (out / "client-tb3_3.json5").read_text()


def test_a_bad_swarm_file_names_the_problem_and_writes_nothing(tmp_path: Path) -> None:
    swarm = tmp_path / "swarm.toml"
    # A robot named like a member with its own rules: it would get the leader's.
    swarm.write_text(
        'name = "lab"\n[[robots]]\nname = "tb3_1"\n[[robots]]\nname = "leader"\n'
        '[graph]\nedges = [["tb3_1", "leader"]]\ninformed = ["tb3_1"]\n'
    )
    out = tmp_path / "secure"
    done = secure_init("--config", str(swarm), "--out", str(out), "--router-host", "h")
    assert done.returncode == 2
    assert "clash with reserved member names" in done.stderr and "leader" in done.stderr
    assert not out.exists()
