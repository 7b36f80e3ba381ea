"""Bridge latency, NatNet UDP in -> Zenoh out (target: p99 <= 2 ms).

Run: `python bench/bench_mocap_latency.py [--seconds 15] [--bodies 4,10] [--rate 120]`.
For each body count it starts a Zenoh router and `swarm mocap` as processes on 127.0.0.1;
this process streams NatNet 3.0 frames with the sim's emitter and subscribes to the poses.
A pose's latency runs from just before its frame's `sendto` to its arrival in this process,
measured twice: in a plain Zenoh callback (the sample is out of the bridge, through the
router and delivered: "Zenoh out" as a subscriber sees it), and in an asyncio handler behind
swarm.bus's thread-to-loop hand-off (what an agent's loop sees; the hand-off is the
subscriber's cost, not the bridge's). Both include the bridge (socket, decode, mapping,
validation, msgpack, Zenoh put). The bridge's own share (datagram arrival to the frame's
last put) comes from its status. Writes bench/results/mocap_latency.md.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import msgpack
import tomli_w
import zenoh

from sim.natnet_mocap import NatNetEmitter
from swarm.bus import BusProfile, open_bus, zenoh_config
from swarm.config import default_config
from swarm.protocol import Keys, Status, decode

TARGET_P99_MS = 2.0
RESULT = Path(__file__).resolve().parent / "results" / "mocap_latency.md"


@dataclass
class Phase:
    bodies: int
    first: list[float]  # in the asyncio handler
    last: list[float]
    callback_first: list[float]  # in the Zenoh callback
    callback_last: list[float]
    frames: int
    complete: int
    status: dict[str, object]


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def wait_tcp(port: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise SystemExit(f"the router did not listen on {port} within {timeout} s")


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[max(0, min(len(ordered) - 1, round(q / 100 * len(ordered)) - 1))]


async def measure(router: int, data_port: int, seconds: float, bodies: int, rate: float) -> Phase:
    keys = Keys()
    bus = await open_bus(BusProfile.local(router))
    sent: dict[int, float] = {}
    first: dict[int, float] = {}
    last: dict[int, float] = {}
    counts: dict[int, int] = {}
    status: dict[str, object] = {}

    def on_pose(key: str, payload: bytes) -> None:
        now = time.perf_counter()
        # Only the frame number is needed: skip validation to keep the probe's own cost low.
        frame = msgpack.unpackb(payload)["frame"]
        t0 = sent.get(frame)
        if t0 is None:
            return
        first.setdefault(frame, now - t0)
        last[frame] = now - t0
        counts[frame] = counts.get(frame, 0) + 1

    bus.subscribe(keys.pose("*"), on_pose)
    # The same poses in a plain callback on Zenoh's thread: record and return, nothing else.
    arrivals: list[tuple[float, bytes]] = []
    probe = zenoh.open(zenoh_config(BusProfile.local(router)))

    def on_sample(sample: zenoh.Sample) -> None:
        arrivals.append((time.perf_counter(), sample.payload.to_bytes()))

    probe_sub = probe.declare_subscriber(keys.pose("*"), on_sample)
    bus.subscribe(keys.status("mocap"), lambda k, p: status.update(decode(p, Status).fields))
    poses = {i: (0.3 * i, 0.2, 0.1 * i) for i in range(1, bodies + 1)}
    try:
        with NatNetEmitter("3.0", ("127.0.0.1", data_port)) as emitter:
            # Warm up until the bridge publishes (its Zenoh session may still be opening).
            n = 0
            deadline = time.monotonic() + 30
            while not counts:
                if time.monotonic() > deadline:
                    raise SystemExit("the bridge published nothing within 30 s")
                n += 1
                sent[n] = time.perf_counter()
                emitter.send_frame(n, time.time(), poses)
                await asyncio.sleep(0.02)
            await asyncio.sleep(0.5)
            for table in (sent, first, last, counts):
                table.clear()
            arrivals.clear()
            period = 1.0 / rate
            start = time.perf_counter()
            for k in range(int(seconds * rate)):
                n += 1
                delay = start + k * period - time.perf_counter()
                if delay > 0:
                    await asyncio.sleep(delay)
                sent[n] = time.perf_counter()
                emitter.send_frame(n, time.time(), poses)
            await asyncio.sleep(1.5)  # the last poses, and a status covering the run
    finally:
        probe_sub.undeclare()
        probe.close()
        await bus.close()
    cb_first: dict[int, float] = {}
    cb_last: dict[int, float] = {}
    for at, payload in list(arrivals):
        frame = msgpack.unpackb(payload)["frame"]
        if frame in sent:
            cb_first.setdefault(frame, at - sent[frame])
            cb_last[frame] = at - sent[frame]
    complete = sum(1 for f in sent if counts.get(f, 0) == bodies)
    return Phase(
        bodies,
        list(first.values()),
        list(last.values()),
        list(cb_first.values()),
        list(cb_last.values()),
        len(sent),
        complete,
        status,
    )


def run_phase(bodies: int, seconds: float, rate: float) -> Phase:
    router = free_port(socket.SOCK_STREAM)
    data_port = free_port(socket.SOCK_DGRAM)
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "swarm.toml"
        cfg.write_text(tomli_w.dumps(default_config(bodies)))
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
        swarm = [sys.executable, "-m", "swarm"]
        procs = [
            subprocess.Popen([*swarm, "router", "--listen", f"tcp/127.0.0.1:{router}"], **quiet)
        ]
        try:
            wait_tcp(router, 20)
            bridge = [
                *swarm, "mocap", "--config", str(cfg), "--data-port", str(data_port),
                "--natnet-version", "3.0", "--no-connect", "--status-period", "0.5",
                "--bus", f"local:{router}",
            ]  # fmt: skip
            procs.append(subprocess.Popen(bridge, **quiet))
            return asyncio.run(measure(router, data_port, seconds, bodies, rate))
        finally:
            for p in reversed(procs):
                p.terminate()
                p.wait(10)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--bodies", default="4,10", help="Comma-separated rigid-body counts.")
    ap.add_argument("--rate", type=float, default=120.0)
    args = ap.parse_args()
    load = os.getloadavg()
    phases = [run_phase(int(b), args.seconds, args.rate) for b in args.bodies.split(",")]
    ms = 1000.0
    rows = []
    ok = True
    for ph in phases:
        if not ph.last:
            print(f"{ph.bodies} bodies: no pose measured")
            return 1
        measured = (
            ("Zenoh callback", "first", ph.callback_first),
            ("Zenoh callback", "last", ph.callback_last),
            ("asyncio handler", "first", ph.first),
            ("asyncio handler", "last", ph.last),
        )
        for where, label, values in measured:
            p50, p99, top = (percentile(values, 50), percentile(values, 99), max(values))
            rows.append(
                f"| {ph.bodies} | {where} | {label} | {p50 * ms:.3f} | {p99 * ms:.3f} "
                f"| {top * ms:.3f} | {len(values)} |"
            )
            print(
                f"{ph.bodies} bodies, {where}, {label} pose of a frame: p50 {p50 * ms:.3f} ms, "
                f"p99 {p99 * ms:.3f} ms, max {top * ms:.3f} ms"
            )
        ok = ok and percentile(ph.callback_last, 99) * ms <= TARGET_P99_MS
        own = (ph.status.get("processing_p50_ms"), ph.status.get("processing_p99_ms"))
        print(
            f"{ph.bodies} bodies: frames sent {ph.frames}, complete {ph.complete}; bridge's "
            f"own processing p50 {own[0]} ms, p99 {own[1]} ms"
        )
    lines = [
        "# Mocap bridge latency: NatNet UDP in -> Zenoh out",
        "",
        f"`python bench/bench_mocap_latency.py --seconds {args.seconds:g} --bodies "
        f"{args.bodies} --rate {args.rate:g}`: for each body count, a router and `swarm mocap` "
        f"as processes on 127.0.0.1, NatNet 3.0 frames at {args.rate:g} Hz from the sim's "
        "emitter. Latency from just before `sendto` to the pose's arrival in a subscriber in "
        "the sending process, through the router: in a plain Zenoh callback (Zenoh out, as a "
        "subscriber receives it) and in an asyncio handler behind swarm.bus's hand-off (what "
        "an agent's loop sees; the hand-off is the subscriber's cost). `first` and `last` are "
        "the first and the last pose of each frame. "
        f"Python {platform.python_version()} on {platform.machine()}, {os.cpu_count()} cores, "
        f"load average {load[0]:.2f} before and {os.getloadavg()[0]:.2f} after the run.",
        "",
        "| bodies | measured in | pose | p50 (ms) | p99 (ms) | max (ms) | samples |",
        "| ---: | --- | --- | ---: | ---: | ---: | ---: |",
        *rows,
        "",
        "| bodies | frames sent | all poses arrived | bridge's own share p50 (ms) | p99 (ms) |",
        "| ---: | ---: | ---: | ---: | ---: |",
        *[
            f"| {ph.bodies} | {ph.frames} | {ph.complete} | "
            f"{ph.status.get('processing_p50_ms')} | {ph.status.get('processing_p99_ms')} |"
            for ph in phases
        ],
        "",
        "The bridge's own share is from its status: datagram arrival to the frame's last Zenoh "
        "put.",
        "",
        f"Target: p99 <= {TARGET_P99_MS} ms for the last pose of a frame, UDP in to Zenoh out "
        "(the callback rows): "
        f"{'met' if ok else 'NOT met'} on this run.",
        "",
    ]
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text("\n".join(lines))
    print(f"wrote {RESULT}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
