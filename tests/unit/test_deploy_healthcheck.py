"""deploy/healthcheck.py, the compose containers' health check, against real sockets here."""

from __future__ import annotations

import socket
from pathlib import Path
from types import ModuleType

import pytest
from repo_scripts import load_script

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def healthcheck() -> ModuleType:
    return load_script(DEPLOY / "healthcheck.py", "healthcheck")


def test_listening_and_connected_follow_the_sockets() -> None:
    hc = healthcheck()
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    try:
        assert hc.healthy("listening", port)
        assert not hc.healthy("connected", port)
        client = socket.create_connection(("127.0.0.1", port), 1)
        peer, _ = server.accept()
        assert hc.healthy("connected", port)
        assert hc.main(["connected", str(port)]) == 0
        client.close()
        peer.close()
    finally:
        server.close()
    assert not hc.healthy("listening", port)
    assert hc.main(["listening", str(port)]) == 1


def test_bad_arguments_are_refused() -> None:
    hc = healthcheck()
    assert hc.main(["listening"]) == 2
    assert hc.main(["connected", "router"]) == 2
    with pytest.raises(ValueError, match="unknown check"):
        hc.healthy("alive", 7447)
