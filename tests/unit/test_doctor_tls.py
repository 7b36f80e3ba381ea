"""The doctor's pure TLS decisions: a config's tls section, certificate facts, a handshake."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from pathlib import Path

from doctor.checks import (
    CertFacts,
    check_certificate,
    check_tls_handshake,
    check_tls_section,
)

NOW = datetime(2027, 1, 1, tzinfo=UTC)
GOOD = CertFacts("tb3_1", NOW - timedelta(days=1), NOW + timedelta(days=400), True, True)
FILES = {
    "root_ca_certificate": "ca.pem",
    "connect_certificate": "tb3_1.pem",
    "connect_private_key": "tb3_1.key",
    "enable_mtls": True,
}


def verdicts(facts: CertFacts, robot: str | None = "tb3_1") -> dict[str, str]:
    return {c.name: c.status for c in check_certificate(facts, NOW, robot)}


def test_a_good_certificate() -> None:
    assert verdicts(GOOD) == {
        "cert and key": "OK",
        "cert issuer": "OK",
        "cert validity": "OK",
        "cert name": "OK",
    }
    assert "cert name" not in verdicts(GOOD, robot=None)


def test_expired_soon_and_not_yet_valid() -> None:
    expired = CertFacts("tb3_1", NOW - timedelta(days=900), NOW - timedelta(days=1), True, True)
    soon = CertFacts("tb3_1", NOW - timedelta(days=1), NOW + timedelta(days=10), True, True)
    early = CertFacts("tb3_1", NOW + timedelta(hours=1), NOW + timedelta(days=9), True, True)
    assert verdicts(expired)["cert validity"] == "FAIL"
    assert verdicts(soon)["cert validity"] == "WARN"
    assert verdicts(early)["cert validity"] == "FAIL"


def test_wrong_key_issuer_or_name() -> None:
    assert verdicts(CertFacts("tb3_1", GOOD.not_before, GOOD.not_after, True, False)) == {
        "cert and key": "FAIL",
        "cert issuer": "OK",
        "cert validity": "OK",
        "cert name": "OK",
    }
    rogue = verdicts(CertFacts("tb3_1", GOOD.not_before, GOOD.not_after, False, True))
    assert rogue["cert issuer"] == "FAIL"
    other = check_certificate(GOOD, NOW, "tb3_2")
    name = next(c for c in other if c.name == "cert name")
    assert name.status == "FAIL" and "'tb3_1'" in name.detail and name.fix


def test_the_tls_section_needs_every_file_and_mtls() -> None:
    f = Path("client.json5")
    assert check_tls_section(f, FILES, None).status == "OK"
    missing = check_tls_section(f, {**FILES, "connect_private_key": ""}, None)
    assert missing.status == "FAIL" and "connect_private_key" in missing.detail
    assert check_tls_section(f, None, None).status == "FAIL"
    assert check_tls_section(f, {**FILES, "enable_mtls": False}, None).status == "FAIL"
    broken = check_tls_section(f, None, "expected a value at line 3")
    assert broken.status == "FAIL" and "line 3" in broken.detail


def test_the_handshake_verdicts() -> None:
    assert check_tls_handshake("tls/h:7447", None, None).status == "OK"
    bad = check_tls_handshake("tls/h:7447", "the router's certificate does not verify", None)
    assert bad.status == "FAIL" and "swarm's router" in bad.fix
    assert check_tls_handshake("tls/h:7447", None, "UNKNOWN_CA").status == "FAIL"
