"""The doctor's facts about a TLS bus given as a Zenoh client config file, judged in order.

The config is parsed by Zenoh itself (`swarm.bus.zenoh_config`). Then: each file its
`transport/link/tls` section names is read; the client certificate is checked against its
key and the CA (with `cryptography`, the `tls` extra; skipped with the reason without it);
and each `tls/` connect endpoint gets a real handshake (the standard library's `ssl`): the
router's certificate must verify against the CA for the name dialled, which is what a
robot pointed at a man-in-the-middle router refuses. TLS 1.3 servers judge the client's
certificate after the handshake, so a refusal is read for up to the timeout afterwards.
"""

from __future__ import annotations

import json
import socket
import ssl
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from doctor.checks import (
    TLS_FILES,
    CertFacts,
    check_certificate,
    check_tls_file,
    check_tls_handshake,
    check_tls_section,
    parse_endpoint,
)
from swarm.checks import Check


def read_tls_section(file: Path) -> tuple[dict[str, Any] | None, list[str], str | None]:
    """The tls section and the connect endpoints of a Zenoh config, or why it failed."""
    from swarm.bus import BusProfile, zenoh_config

    try:
        conf = zenoh_config(BusProfile(config_file=file))
        tls = json.loads(conf.get_json("transport/link/tls"))
        connect = json.loads(conf.get_json("connect/endpoints"))
    except Exception as exc:  # zenoh's error type is not importable outside swarm.bus
        return None, [], str(exc)
    if isinstance(connect, dict):  # unset: Zenoh's per-mode defaults
        connect = connect.get("client", [])
    endpoints = [e for e in connect if isinstance(e, str)] if isinstance(connect, list) else []
    return (tls if isinstance(tls, dict) else None), endpoints, None


def cert_facts(ca_pem: bytes, cert_pem: bytes, key_pem: bytes) -> CertFacts | str:
    """What the client certificate says, or why it could not be read."""
    try:
        from cryptography import x509
        from cryptography.exceptions import InvalidSignature
        from cryptography.hazmat.primitives import serialization
        from cryptography.x509.oid import NameOID
    except ImportError:
        return "not judged: pip install 'swarm-formation[tls]' (the cryptography package)"
    try:
        ca = x509.load_pem_x509_certificate(ca_pem)
        cert = x509.load_pem_x509_certificate(cert_pem)
        key = serialization.load_pem_private_key(key_pem, password=None)
    except (ValueError, TypeError) as exc:
        return f"not a PEM certificate or an unencrypted key: {exc}"
    der = serialization.Encoding.DER
    spki = serialization.PublicFormat.SubjectPublicKeyInfo
    matches = cert.public_key().public_bytes(der, spki) == key.public_key().public_bytes(der, spki)
    try:
        cert.verify_directly_issued_by(ca)
        signed = True
    except (InvalidSignature, ValueError, TypeError):  # or another issuer's name
        signed = False
    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    cn = names[0].value if names else None
    return CertFacts(
        common_name=cn if isinstance(cn, str) else None,
        not_before=cert.not_valid_before_utc,
        not_after=cert.not_valid_after_utc,
        signed_by_ca=signed,
        matches_key=matches,
    )


def handshake(
    host: str, port: int, tls: Mapping[str, Any], timeout_s: float
) -> tuple[str | None, str | None]:
    """(why the handshake failed, why the router refused us after it); None, None: fine."""
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    try:
        ctx.load_verify_locations(str(tls["root_ca_certificate"]))
        ctx.load_cert_chain(str(tls["connect_certificate"]), str(tls["connect_private_key"]))
    except (OSError, ssl.SSLError) as exc:
        return f"cannot load the certificates: {exc}", None
    try:
        with (
            socket.create_connection((host, port), timeout=timeout_s) as raw,
            ctx.wrap_socket(raw, server_hostname=host) as conn,
        ):
            try:
                # A Zenoh router waits for the client to speak first: silence is acceptance.
                conn.recv(1)
            except TimeoutError:
                return None, None
            except ssl.SSLError as exc:
                return None, exc.reason or str(exc)
            return None, None
    except ssl.SSLCertVerificationError as exc:
        return f"the router's certificate does not verify: {exc.verify_message}", None
    except (OSError, ssl.SSLError) as exc:
        return str(exc), None


def uses_tls(file: Path) -> bool:
    """Whether the file dials a tls/ endpoint or sets a tls section (else: not judged here)."""
    tls, endpoints, error = read_tls_section(file)
    return error is not None or any(e.startswith("tls/") for e in endpoints) or bool(tls)


def tls_checks(file: Path, robot: str | None, timeout_s: float) -> list[Check]:
    """The checks of a TLS client config, in order; later ones need the earlier ones."""
    tls, endpoints, error = read_tls_section(file)
    section = check_tls_section(file, tls, error)
    if section.status != "OK" or tls is None:
        return [section]
    out = [section]
    contents: dict[str, bytes] = {}
    for key, role in TLS_FILES.items():
        path = str(tls[key])
        try:
            contents[key] = Path(path).read_bytes()
        except OSError as exc:
            out.append(check_tls_file(role, path, exc.strerror or str(exc)))
        else:
            out.append(check_tls_file(role, path, None))
    if len(contents) < len(TLS_FILES):
        return out
    facts = cert_facts(
        contents["root_ca_certificate"],
        contents["connect_certificate"],
        contents["connect_private_key"],
    )
    if isinstance(facts, str):
        out.append(Check("client certificate", "SKIP" if "pip" in facts else "FAIL", facts))
    else:
        out += check_certificate(facts, datetime.now(UTC), robot)
    tls_endpoints = [e for e in endpoints if e.startswith("tls/")]
    if not tls_endpoints:
        out.append(Check("tls handshake", "FAIL", f"{file} connects to no tls/ endpoint"))
    for text in tls_endpoints:
        ep = parse_endpoint(text)
        if ep is None:
            out.append(Check("tls handshake", "FAIL", f"{text}: not HOST:PORT"))
            continue
        failed, refused = handshake(ep.host, ep.port, tls, timeout_s)
        out.append(check_tls_handshake(text, failed, refused))
    return out
