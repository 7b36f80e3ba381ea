"""Whether a bus profile would carry the swarm in plain text beyond this machine.

An agent, the leader or the mocap bridge on such a bus refuses to start unless told
`--insecure` (docs/security.md): without TLS anyone on the network can read every pose and
publish commands, formations and leader states.
"""

from __future__ import annotations

import ipaddress
from typing import Any

from swarm.bus._profiles import BusProfile

SECURE_PROTOCOLS = ("tls", "quic")  # both authenticate the router with TLS
INSECURE_HELP = (
    "use a TLS bus (a .json5 config with tls/ endpoints, see docs/security.md) or pass "
    "--insecure to accept it"
)


def _endpoints(value: Any) -> list[str]:
    """Endpoint strings from a Zenoh config value (a list, or a per-mode map of lists)."""
    if isinstance(value, str):
        return [value]
    if isinstance(value, list):
        return [e for e in value if isinstance(e, str)]
    if isinstance(value, dict):
        return [e for v in value.values() for e in _endpoints(v)]
    return []


def _plain_remote(endpoint: str) -> bool:
    protocol, _, address = endpoint.partition("/")
    if protocol in SECURE_PROTOCOLS:
        return False
    host = address.split("#", 1)[0].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return False
    try:
        return not ipaddress.ip_address(host).is_loopback
    except ValueError:
        return True  # a host name or an interface: assume it leaves the machine


def _from_file(profile: BusProfile) -> tuple[list[str], bool, str | None]:
    import json

    import zenoh

    assert profile.config_file is not None
    conf = zenoh.Config.from_file(str(profile.config_file))

    def get(key: str) -> Any:
        try:
            return json.loads(conf.get_json(key))
        except Exception:  # a key the file does not set
            return None

    mode = get("mode") or "peer"
    connect, listen = get("connect/endpoints"), get("listen/endpoints")
    # Unset, Zenoh reports its per-mode defaults: only this mode's apply, and a client
    # listens on nothing.
    if isinstance(connect, dict):
        connect = connect.get(mode, [])
    if isinstance(listen, dict):
        listen = listen.get(mode, [])
    endpoints = _endpoints(connect) + ([] if mode == "client" else _endpoints(listen))
    scouting = bool(get("scouting/multicast/enabled"))
    interface = get("scouting/multicast/interface")
    return endpoints, scouting, interface if isinstance(interface, str) else None


def plaintext_reason(profile: BusProfile) -> str | None:
    """Why this bus would be plain text off loopback, or None when it is not."""
    if profile.config_file is not None:
        endpoints, scouting, interface = _from_file(profile)
    else:
        endpoints = [*profile.connect, *profile.listen]
        scouting, interface = profile.multicast_scouting, profile.scouting_interface
    plain = [e for e in endpoints if _plain_remote(e)]
    if plain:
        return f"the bus uses plain-text endpoints off this machine ({', '.join(plain)})"
    if scouting and interface not in (None, "lo", "127.0.0.1"):
        return f"the bus is a plain-text peer on interface {interface!r}"
    listens_everywhere = profile.config_file is None and profile.mode == "peer"
    if listens_everywhere and not profile.listen and interface not in ("lo", "127.0.0.1"):
        return "the bus is a plain-text peer listening on every interface"
    return None


def require_secure(profile: BusProfile, insecure: bool) -> None:
    """Raise ValueError saying why, for a plain-text bus off loopback without `insecure`."""
    why = plaintext_reason(profile)
    if why is not None and not insecure:
        raise ValueError(f"refusing to start: {why}; {INSECURE_HELP}")
