"""`swarm doctor --bus client.json5` on a mutual-TLS bus: files, certificate, handshake.

The genuine router and a man in the middle (another authority's router) run on 127.0.0.1,
from the fixtures of test_router_tls_acl.py; each broken set-up is a copy of a genuine
client config with one thing changed.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
import typer
from test_router_tls_acl import client_conf, rogue, secure, write_swarm_file
from typer.testing import CliRunner

from doctor.cli import register

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl"),
]
pytest.importorskip("cryptography")
__all__ = ["rogue", "secure"]  # the fixtures, used by name

TLS_LINES = (
    "tls config",
    "CA certificate",
    "client certificate",
    "client key",
    "cert and key",
    "cert issuer",
    "cert validity",
    "cert name",
    "tls handshake",
)


def app() -> typer.Typer:
    a = typer.Typer()
    register(a)
    a.command("noop")(lambda: None)
    return a


def doctor(tmp_path: Path, conf: dict[str, Any], robot: str = "tb3_1") -> dict[str, str]:
    """The report lines by check name (the TLS ones), from a config written as given."""
    bus = tmp_path / "client.json5"
    bus.write_text(json.dumps(conf))
    swarm = write_swarm_file(tmp_path / "swarm.toml")
    res = CliRunner().invoke(
        app(), ["doctor", "--config", str(swarm), "--robot", robot, "--bus", str(bus)]
    )
    lines = {}
    for line in res.output.splitlines():
        for name in TLS_LINES:
            if line[6:].startswith(f"{name} "):
                lines[name] = line
    return lines


def test_a_genuine_client_config_passes_every_tls_check(
    secure: tuple[Path, int], tmp_path: Path
) -> None:
    out, port = secure
    lines = doctor(tmp_path, client_conf(out, "tb3_1"))
    assert set(lines) == set(TLS_LINES), lines
    assert all(line.startswith("OK") for line in lines.values()), lines
    assert f"tls/127.0.0.1:{port}" in lines["tls handshake"]


def test_a_missing_key_file_is_named(secure: tuple[Path, int], tmp_path: Path) -> None:
    out, _ = secure
    conf = client_conf(out, "tb3_1")
    conf["transport"]["link"]["tls"]["connect_private_key"] = str(tmp_path / "gone.key")
    lines = doctor(tmp_path, conf)
    assert lines["client key"].startswith("FAIL") and "gone.key" in lines["client key"]
    assert "tls handshake" not in lines  # not attempted without the files


def test_a_key_of_another_certificate_fails(secure: tuple[Path, int], tmp_path: Path) -> None:
    out, _ = secure
    conf = client_conf(out, "tb3_1")
    tls = conf["transport"]["link"]["tls"]
    tls["connect_private_key"] = tls["connect_private_key"].replace("tb3_1", "tb3_2")
    lines = doctor(tmp_path, conf)
    assert lines["cert and key"].startswith("FAIL"), lines
    assert lines["cert issuer"].startswith("OK")


def test_a_certificate_from_another_authority_fails(
    secure: tuple[Path, int], rogue: tuple[Path, Path, int], tmp_path: Path
) -> None:
    out, _ = secure
    rogue_certs, _, _ = rogue
    conf = client_conf(out, "tb3_1")
    tls = conf["transport"]["link"]["tls"]
    tls["connect_certificate"] = str(rogue_certs / "tb3_1.pem")
    tls["connect_private_key"] = str(rogue_certs / "tb3_1.key")
    lines = doctor(tmp_path, conf)
    assert lines["cert issuer"].startswith("FAIL"), lines
    assert lines["cert and key"].startswith("OK")


def test_a_man_in_the_middle_router_fails_the_handshake(
    secure: tuple[Path, int], rogue: tuple[Path, Path, int], tmp_path: Path
) -> None:
    out, _ = secure
    _, _, rogue_port = rogue
    conf = client_conf(out, "tb3_1")
    conf["connect"]["endpoints"] = [f"tls/127.0.0.1:{rogue_port}"]
    lines = doctor(tmp_path, conf)
    assert lines["tls handshake"].startswith("FAIL"), lines
    assert "does not verify" in lines["tls handshake"]
    assert lines["cert issuer"].startswith("OK")  # our own files are fine


def test_another_members_certificate_is_named(secure: tuple[Path, int], tmp_path: Path) -> None:
    out, _ = secure
    lines = doctor(tmp_path, client_conf(out, "tb3_1"), robot="tb3_2")
    assert lines["cert name"].startswith("FAIL") and "'tb3_1'" in lines["cert name"]
