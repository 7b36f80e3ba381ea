"""Watch a swarm from inside a namespace and print what it sees as JSON lines on stdout.

The netns tests run this with `ip netns exec HUB python netns_observer.py ...`: the test
process stays in the host's namespace and reads the lines. Each line is one event with the
observer's monotonic time `t` (network namespaces share the monotonic clock with the
test), so the test measures latencies from its own actions:

    {"k": "ready", "t"}                                  subscriptions declared
    {"k": "state", "t", "robot", "seq", "mode", "err", "target"}
                                                         an AgentState; err = |target - pose|
    {"k": "status", "t", "src", "fields": {...}}         a Status (a few of its fields)
    {"k": "truth", "t", "vel": {robot: [v, w]}}          the world's ground truth
    {"k": "bad", "t", "key"}                             a payload that did not decode

Given --router, it waits for the router's TCP port before it opens the bus, so the test
can use its "ready" line as the sign that the router is up.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import socket
import sys
import time

from swarm.bus import BusProfile, open_bus
from swarm.process import run_until_signal
from swarm.protocol import AgentState, Keys, ProtocolError, Status, Truth, decode

STATUS_FIELDS = ("mode", "neighbours_alive", "neighbours_fresh", "stop_reason", "informed")


def emit(kind: str, **fields: object) -> None:
    sys.stdout.write(json.dumps({"k": kind, "t": time.monotonic(), **fields}) + "\n")
    sys.stdout.flush()


def wait_for_port(host: str, port: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while True:
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex((host, port)) == 0:
                return
        if time.monotonic() > deadline:
            raise SystemExit(f"observer: nothing listens on {host}:{port} after {timeout} s")
        time.sleep(0.05)


def on_state(keys: Keys, key: str, payload: bytes) -> None:
    try:
        s = decode(payload, AgentState)
    except ProtocolError:
        emit("bad", key=key)
        return
    err = math.hypot(s.target[0] - s.pose[0], s.target[1] - s.pose[1])
    emit("state", robot=s.robot, seq=s.seq, mode=s.mode, err=err, target=list(s.target))


def on_status(key: str, payload: bytes) -> None:
    try:
        s = decode(payload, Status)
    except ProtocolError:
        emit("bad", key=key)
        return
    emit("status", src=s.source, fields={k: s.fields[k] for k in STATUS_FIELDS if k in s.fields})


def on_truth(key: str, payload: bytes) -> None:
    try:
        t = decode(payload, Truth)
    except ProtocolError:
        emit("bad", key=key)
        return
    emit("truth", vel={r: list(v) for r, v in t.velocities.items()})


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--router", default=None, help="HOST:PORT of a router to wait for first")
    ap.add_argument("--bus", required=True, help="a swarm --bus spec")
    ap.add_argument("--swarm", default="default")
    args = ap.parse_args()
    if args.router:
        host, _, port = args.router.rpartition(":")
        wait_for_port(host, int(port), 20.0)
    keys = Keys(args.swarm)

    async def run(stop: asyncio.Event) -> None:
        bus = await open_bus(BusProfile.parse(args.bus))
        try:
            subs = [
                bus.subscribe(keys.state("*"), lambda k, p: on_state(keys, k, p)),
                bus.subscribe(keys.status("*"), on_status),
                bus.subscribe(keys.truth, on_truth),
            ]
            emit("ready")
            await stop.wait()
            for s in subs:
                s.close()
        finally:
            await bus.close()

    run_until_signal(run)


if __name__ == "__main__":
    main()
