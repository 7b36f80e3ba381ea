"""One command for the secure deployment of a swarm file: certificates, router, clients.

    python deploy/zenoh/secure_init.py --config swarm.toml --out secure \
        --router-host mocap-pc.local

writes, for every member of the swarm (its robots, `leader`, `mocap`, `observer`, and
`world` with --sim):

- `OUT/tls/`: a certificate authority and one certificate per member, its common name the
  member's name (deploy/zenoh/gen_certs.sh; existing certificates are kept, so running it
  again after adding a robot keys only the new one);
- `OUT/router.json5`: the router, TLS only, client certificates required, the per-member
  access rules (deploy/zenoh/gen_acl.py);
- `OUT/client-<member>.json5`: each member's client, which verifies the router's
  certificate against the authority and presents its own.

The configs name the certificates where they will be on each machine (`--certs`, default
/etc/swarm/tls); `OUT/tls/ca.key` stays on the machine that made it. It prints which files
go to which machine.
"""

from __future__ import annotations

import argparse
import ipaddress
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # gen_acl sits next to this script, outside any package

import gen_acl  # noqa: E402


def san_for(host: str) -> str:
    """The subjectAltName the clients will verify: `IP:` for an address, else `DNS:`."""
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return f"DNS:{host}"
    return f"IP:{host}"


def _args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", type=Path, required=True, help="the swarm file (TOML)")
    p.add_argument("--out", type=Path, required=True, help="folder to write everything into")
    p.add_argument(
        "--router-host",
        required=True,
        help="the name or address the clients dial (it goes in the router's certificate)",
    )
    p.add_argument(
        "--router-san",
        help="the router certificate's subjectAltName (default: from --router-host), "
        "e.g. DNS:mocap-pc.local,IP:192.168.1.10",
    )
    p.add_argument(
        "--certs", default="/etc/swarm/tls", help="where the certificates are on each machine"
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
        members = [m.name for m in gen_acl.members_for(cfg.robot_names, simulation=args.sim)]
    except (ConfigError, ValueError) as exc:
        print(f"secure_init: {exc}", file=sys.stderr)
        return 2
    if shutil.which("openssl") is None:
        print("secure_init: openssl is needed (sudo apt install openssl)", file=sys.stderr)
        return 2
    tls = args.out / "tls"
    san = args.router_san or san_for(args.router_host)
    made = subprocess.run(
        ["bash", str(HERE / "gen_certs.sh"), str(tls), san, *members],
        capture_output=True,
        text=True,
    )
    if made.returncode != 0:
        print(f"secure_init: gen_certs.sh failed:\n{made.stderr}", file=sys.stderr)
        return made.returncode
    acl_args = [
        "--config",
        str(args.config),
        "--out",
        str(args.out),
        "--certs",
        args.certs,
        "--router-host",
        args.router_host,
        "--port",
        str(args.port),
    ]
    for endpoint in args.listen or []:
        acl_args += ["--listen", endpoint]
    if args.sim:
        acl_args.append("--sim")
    code: int = gen_acl.main(acl_args)
    if code != 0:
        return code
    print(f"secure_init: certificates for {', '.join(members)} in {tls} (router SAN {san})")
    print(f"copy into {args.certs} on each machine:")
    print(f"  the router's machine: ca.pem router.pem router.key, and {args.out}/router.json5")
    for m in members:
        print(f"  {m}: ca.pem {m}.pem {m}.key, and {args.out}/client-{m}.json5")
    print(f"keep {tls}/ca.key off the robots: it signs new members")
    return 0


if __name__ == "__main__":
    sys.exit(main())
