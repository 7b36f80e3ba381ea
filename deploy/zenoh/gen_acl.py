"""Mutual-TLS Zenoh configs with one access-control rule and subject per swarm member.

Theory of operation
-------------------
Zenoh's access control has no templating: a rule cannot say "a robot may publish under its
own name". So this script reads the swarm file and writes the rules out, one set per
member, where a member is identified by the common name of its client certificate
(deploy/zenoh/gen_certs.sh issues them; the CN is the member's name):

- every member may declare subscribers (and liveliness subscribers and queries) on the
  swarm's keys, and the router may deliver the swarm's samples and tokens to it: poses
  are public on purpose, each robot's safety filter needs every robot's pose;
- robot R may publish only `state/R`, `status/R`, `cmd/R` (the sim back end's commands)
  and hold only the liveliness token `alive/R`;
- only `leader` may publish `leader/**`; only `mocap` (and, in simulation, `world`) may
  publish `pose/<robot>`, and each only its own pose frames `poses/<itself>` (every robot
  in one message: the agents' safety filters read the others from them); `world` alone
  publishes `sim/**`;
- `operator` (`swarm goto`) may publish the robots' goals `goal/<robot>` and nothing else
  (no liveliness token); robots may not put goals, to each other or to themselves;
- `observer` (a recorder, a dashboard, `swarm doctor`) may only read.

Everything else is denied (`default_permission: "deny"`), which also avoids the trap in
which a deny on `a/secret/**` is bypassed by subscribing to `a/**`. A denied publication
fails silently at the publisher: `swarm doctor` and the router's log are where it shows.

The router config enables TLS only (`transport/link/protocols: ["tls"]`) with client
certificates required; each client config dials the router by the name in the router's
certificate (the SAN given to gen_certs.sh).

Usage::

    python deploy/zenoh/gen_acl.py --config swarm.toml --router-host mocap-pc.local \
        --certs /etc/swarm/tls --out deploy/zenoh/secure

writes `secure/router.json5` and one `secure/client-<member>.json5` per member.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

LEADER = "leader"
MOCAP = "mocap"
WORLD = "world"
OBSERVER = "observer"
OPERATOR = "operator"

# Zenoh 1.x access-control message kinds, grouped by what a member does with them.
READ_INGRESS = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
# Egress declare_subscriber too: a client publisher sends a sample only to where the router
# has told it a subscriber is (Zenoh 1.x write-side filtering); denying those declarations
# makes delivery depend on who declared first.
DELIVER_EGRESS = [
    "put",
    "delete",
    "liveliness_token",
    "reply",
    "declare_subscriber",
    "declare_liveliness_subscriber",
]
PUBLISH_INGRESS = ["put", "delete"]
TOKEN_INGRESS = ["liveliness_token"]


@dataclass(frozen=True)
class Member:
    """One certificate common name and the keys (relative to the swarm root) it may write."""

    name: str
    publishes: tuple[str, ...]
    token: bool = True


def members_for(robots: Sequence[str], simulation: bool = False) -> list[Member]:
    """Every member of a swarm with these robots; `simulation` adds the sim world."""
    out = [Member(r, (f"state/{r}", f"status/{r}", f"cmd/{r}")) for r in robots]
    out.append(Member(LEADER, ("leader/**", f"status/{LEADER}")))
    poses = tuple(f"pose/{r}" for r in robots)
    out.append(Member(MOCAP, (*poses, f"poses/{MOCAP}", f"status/{MOCAP}")))
    if simulation:
        out.append(Member(WORLD, (*poses, f"poses/{WORLD}", "sim/**", f"status/{WORLD}")))
    out.append(Member(OPERATOR, tuple(f"goal/{r}" for r in robots), token=False))
    out.append(Member(OBSERVER, (), token=False))
    names = [m.name for m in out]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise ValueError(f"robot names {clash} clash with reserved member names")
    return out


def access_control(swarm: str, members: Sequence[Member]) -> dict[str, Any]:
    """The `access_control` section: default deny, one rule set and subject per member."""
    root = f"swarm/{swarm}"
    everyone = "all-members"
    rules: list[dict[str, Any]] = [
        {
            "id": "read-swarm",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": READ_INGRESS,
            "key_exprs": [f"{root}/**"],
        },
        {
            "id": "deliver-swarm",
            "permission": "allow",
            "flows": ["egress"],
            "messages": DELIVER_EGRESS,
            "key_exprs": [f"{root}/**"],
        },
    ]
    subjects: list[dict[str, Any]] = [
        {"id": everyone, "cert_common_names": [m.name for m in members]}
    ]
    policies: list[dict[str, Any]] = [
        {"rules": ["read-swarm", "deliver-swarm"], "subjects": [everyone]}
    ]
    for m in members:
        own: list[str] = []
        if m.publishes:
            rules.append(
                {
                    "id": f"publish-{m.name}",
                    "permission": "allow",
                    "flows": ["ingress"],
                    "messages": PUBLISH_INGRESS,
                    "key_exprs": [f"{root}/{k}" for k in m.publishes],
                }
            )
            own.append(f"publish-{m.name}")
        if m.token:
            rules.append(
                {
                    "id": f"alive-{m.name}",
                    "permission": "allow",
                    "flows": ["ingress"],
                    "messages": TOKEN_INGRESS,
                    "key_exprs": [f"{root}/alive/{m.name}"],
                }
            )
            own.append(f"alive-{m.name}")
        if own:
            subjects.append({"id": f"cn-{m.name}", "cert_common_names": [m.name]})
            policies.append({"rules": own, "subjects": [f"cn-{m.name}"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _common() -> dict[str, Any]:
    return {
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "timestamping": {"enabled": True},
    }


def router_config(
    swarm: str, members: Sequence[Member], certs: str, listen: Sequence[str]
) -> dict[str, Any]:
    return {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": []},
        **_common(),
        "transport": {
            "link": {
                "protocols": ["tls"],
                "tx": {"lease": 1000},
                "tls": {
                    "root_ca_certificate": f"{certs}/ca.pem",
                    "listen_certificate": f"{certs}/router.pem",
                    "listen_private_key": f"{certs}/router.key",
                    "enable_mtls": True,
                },
            }
        },
        "access_control": access_control(swarm, members),
    }


def client_config(member: str, certs: str, connect: Sequence[str]) -> dict[str, Any]:
    return {
        "mode": "client",
        "connect": {
            "endpoints": list(connect),
            "timeout_ms": {"client": -1},
            "exit_on_failure": {"client": False},
        },
        **_common(),
        "transport": {
            "link": {
                "protocols": ["tls"],
                "tx": {"lease": 1000},
                "tls": {
                    "root_ca_certificate": f"{certs}/ca.pem",
                    # A client presents its certificate only when it also enables mTLS.
                    "enable_mtls": True,
                    "connect_certificate": f"{certs}/{member}.pem",
                    "connect_private_key": f"{certs}/{member}.key",
                },
            }
        },
    }


def render(config: dict[str, Any], header: str) -> str:
    """JSON is valid JSON5; the header says where the file came from."""
    lines = "".join(f"// {line}\n" for line in header.splitlines())
    return lines + json.dumps(config, indent=2) + "\n"


def _args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", type=Path, required=True, help="the swarm file (TOML)")
    p.add_argument("--out", type=Path, required=True, help="folder to write the configs into")
    p.add_argument(
        "--certs", default="/etc/swarm/tls", help="where the certificates are on each machine"
    )
    p.add_argument(
        "--router-host",
        default="mocap-pc.local",
        help="the router's name or address, as in its certificate's SAN",
    )
    p.add_argument("--port", type=int, default=7447)
    p.add_argument(
        "--listen",
        action="append",
        help="router listen endpoint (repeatable; default tls/0.0.0.0:PORT)",
    )
    p.add_argument("--sim", action="store_true", help="also a member 'world' (the sim world)")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = _args(argv)
    from swarm.config import ConfigError, load_config

    try:
        cfg = load_config(args.config)
        members = members_for(cfg.robot_names, simulation=args.sim)
    except (ConfigError, ValueError) as exc:
        print(f"gen_acl: {exc}", file=sys.stderr)
        return 2
    listen = args.listen or [f"tls/0.0.0.0:{args.port}"]
    connect = [f"tls/{args.router_host}:{args.port}"]
    args.out.mkdir(parents=True, exist_ok=True)
    made = (
        f"Generated by deploy/zenoh/gen_acl.py from {args.config.name}: "
        "edit the swarm file and regenerate."
    )
    (args.out / "router.json5").write_text(
        render(router_config(cfg.name, members, args.certs, listen), made)
    )
    for m in members:
        (args.out / f"client-{m.name}.json5").write_text(
            render(client_config(m.name, args.certs, connect), made)
        )
    names = ", ".join(m.name for m in members)
    print(f"gen_acl: wrote {args.out}/router.json5 and client configs for {names}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
