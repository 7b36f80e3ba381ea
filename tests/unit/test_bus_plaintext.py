"""Which buses carry the swarm in plain text beyond this machine."""

from __future__ import annotations

from pathlib import Path

from swarm.bus import BusProfile
from swarm.bus._plaintext import plaintext_reason


def test_loopback_and_tls_buses_are_accepted() -> None:
    assert plaintext_reason(BusProfile.parse("local:7447")) is None
    assert plaintext_reason(BusProfile.parse("client:tcp/127.0.0.1:7447")) is None
    assert plaintext_reason(BusProfile.parse("client:tls/192.168.1.10:7447")) is None
    assert plaintext_reason(BusProfile.parse("peer:lo")) is None


def test_plain_text_off_loopback_is_named() -> None:
    why = plaintext_reason(BusProfile.parse("client:tcp/192.168.1.10:7447"))
    assert why is not None and "tcp/192.168.1.10:7447" in why
    why = plaintext_reason(BusProfile.parse("peer:eth0"))
    assert why is not None and "eth0" in why


def test_config_files_are_read(tmp_path: Path) -> None:
    plain = tmp_path / "plain.json5"
    plain.write_text('{ mode: "client", connect: { endpoints: ["tcp/10.0.0.1:7447"] } }')
    assert plaintext_reason(BusProfile.parse(str(plain))) is not None
    tls = tmp_path / "tls.json5"
    tls.write_text('{ mode: "client", connect: { endpoints: ["tls/10.0.0.1:7447"] } }')
    assert plaintext_reason(BusProfile.parse(str(tls))) is None
