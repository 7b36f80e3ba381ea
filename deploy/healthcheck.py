"""A container's health check: is this process's Zenoh link to the router up?

`healthcheck.py listening PORT` (the router): something listens on PORT.
`healthcheck.py connected PORT` (every client): a TCP connection to PORT is established.

It reads the container's own /proc/net/tcp{,6} instead of opening a Zenoh session: a session
per check would cost each container a second of CPU every interval on a small machine, and
the link it proves is the one every message of the swarm goes through. Standard library only.
"""

from __future__ import annotations

import sys
from pathlib import Path

ESTABLISHED = "01"
LISTEN = "0A"


def sockets(port: int) -> list[tuple[int, int, str]]:
    """(local port, remote port, state) of every TCP socket touching PORT."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        path = Path(table)
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            local, remote, state = fields[1], fields[2], fields[3]
            lport, rport = int(local.rsplit(":", 1)[1], 16), int(remote.rsplit(":", 1)[1], 16)
            if port in (lport, rport):
                found.append((lport, rport, state))
    return found


def healthy(check: str, port: int) -> bool:
    table = sockets(port)
    if check == "listening":
        return any(lport == port and state == LISTEN for lport, _, state in table)
    if check == "connected":
        return any(rport == port and state == ESTABLISHED for _, rport, state in table)
    raise ValueError(f"unknown check {check!r}: listening or connected")


def main(argv: list[str]) -> int:
    if len(argv) != 2 or not argv[1].isdigit():
        print("usage: healthcheck.py listening|connected PORT", file=sys.stderr)
        return 2
    ok = healthy(argv[0], int(argv[1]))
    print(f"{argv[0]} :{argv[1]}: {'yes' if ok else 'no'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
