"""Bridge latency, NatNet UDP in -> Zenoh out (target: p99 <= 2 ms).

Run: `python bench/bench_mocap_latency.py [--seconds 15] [--bodies 4,10] [--rate 120]`.
For each body count it starts a Zenoh router, `swarm mocap` and a probe as processes on
127.0.0.1; this process streams NatNet 3.0 frames with the sim's emitter. Both subscribers
take what an agent takes: the pose frame (`poses/mocap`, every robot in one sample, put
first) and the per-robot pose of the robot put last (`pose/<last>`). Latency runs from just
before the frame's `sendto` to the sample's arrival, on the system's monotonic clock
(CLOCK_MONOTONIC, shared by the processes of one machine), measured twice: in the probe, a
process that does nothing but record each sample in a plain Zenoh callback ("Zenoh out" as
a subscriber sees it, through the router), and in an asyncio handler behind swarm.bus's
thread-to-loop hand-off in this process (what an agent's loop sees; the hand-off and the
sender's own work on the same GIL are the subscriber's cost, not the bridge's). Both include
the bridge (socket, decode, mapping, validation, msgpack, Zenoh puts). The bridge's own
share (datagram arrival to the frame's last put) comes from its status. Writes
bench/results/mocap_latency.md.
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
    latency: dict[tuple[str, str], list[float]]  # (measured in, sample) -> seconds
    frames: int
    complete: int  # frames whose both samples reached the asyncio handler
    status: dict[str, object]


FRAME, OWN = "pose frame (every robot)", "last robot's own pose"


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


class Probe:
    """A subscriber process that only records (arrival, key, frame) per sample, then writes them."""

    def __init__(self, router: int, bodies: int, out: Path) -> None:
        self.out = out
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--probe", str(router), str(bodies), str(out)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
        )
        assert self.proc.stdout is not None
        if self.proc.stdout.readline().strip() != b"ready":
            raise SystemExit("the probe did not start")

    def finish(self) -> list[tuple[float, str, int]]:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(30)
        return [(at, key, frame) for at, key, frame in msgpack.unpackb(self.out.read_bytes())]


def subscribed_keys(bodies: int) -> tuple[str, str]:
    keys = Keys()
    return keys.poses("mocap"), keys.pose(f"tb3_{bodies}")


def run_probe(router: int, bodies: int, out: Path) -> int:
    arrivals: list[tuple[float, str, bytes]] = []

    def on_sample(sample: zenoh.Sample) -> None:
        arrivals.append((time.monotonic(), str(sample.key_expr), sample.payload.to_bytes()))

    session = zenoh.open(zenoh_config(BusProfile.local(router)))
    subs = [session.declare_subscriber(k, on_sample) for k in subscribed_keys(bodies)]
    print("ready", flush=True)
    sys.stdin.read()  # until the bench closes the pipe
    for sub in subs:
        sub.undeclare()
    session.close()
    # Only the frame number is needed; decoding waits until the run is over.
    rows = [(at, key, msgpack.unpackb(payload)["frame"]) for at, key, payload in arrivals]
    out.write_bytes(msgpack.packb(rows))
    return 0


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[max(0, min(len(ordered) - 1, round(q / 100 * len(ordered)) - 1))]


async def measure(
    probe: Probe, router: int, data_port: int, seconds: float, bodies: int, rate: float
) -> Phase:
    keys = Keys()
    bus = await open_bus(BusProfile.local(router))
    frame_key, own_key = subscribed_keys(bodies)
    kind = {frame_key: FRAME, own_key: OWN}
    sent: dict[int, float] = {}
    arrived: dict[str, dict[int, float]] = {FRAME: {}, OWN: {}}
    status: dict[str, object] = {}

    def on_sample(key: str, payload: bytes) -> None:
        now = time.monotonic()
        # Only the frame number is needed: skip validation to keep the probe's own cost low.
        frame = msgpack.unpackb(payload)["frame"]
        t0 = sent.get(frame)
        if t0 is not None:
            arrived[kind[key]][frame] = now - t0

    for key in kind:
        bus.subscribe(key, on_sample)
    bus.subscribe(keys.status("mocap"), lambda k, p: status.update(decode(p, Status).fields))
    poses = {i: (0.3 * i, 0.2, 0.1 * i) for i in range(1, bodies + 1)}
    try:
        with NatNetEmitter("3.0", ("127.0.0.1", data_port)) as emitter:
            # Warm up until the bridge publishes (its Zenoh session may still be opening).
            n = 0
            deadline = time.monotonic() + 30
            while not arrived[OWN]:
                if time.monotonic() > deadline:
                    raise SystemExit("the bridge published nothing within 30 s")
                n += 1
                sent[n] = time.monotonic()
                emitter.send_frame(n, time.time(), poses)
                await asyncio.sleep(0.02)
            await asyncio.sleep(0.5)
            for table in (sent, *arrived.values()):
                table.clear()
            period = 1.0 / rate
            start = time.monotonic()
            for k in range(int(seconds * rate)):
                n += 1
                delay = start + k * period - time.monotonic()
                if delay > 0:
                    await asyncio.sleep(delay)
                sent[n] = time.monotonic()
                emitter.send_frame(n, time.time(), poses)
            await asyncio.sleep(1.5)  # the last poses, and a status covering the run
    finally:
        await bus.close()
    latency: dict[tuple[str, str], list[float]] = {
        ("asyncio handler", what): list(values.values()) for what, values in arrived.items()
    }
    in_probe: dict[str, list[float]] = {FRAME: [], OWN: []}
    for at, key, frame in probe.finish():
        if frame in sent:
            in_probe[kind[key]].append(at - sent[frame])
    latency.update({("probe process", what): values for what, values in in_probe.items()})
    complete = sum(1 for f in sent if f in arrived[FRAME] and f in arrived[OWN])
    return Phase(bodies, latency, len(sent), complete, status)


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
            probe = Probe(router, bodies, Path(tmp) / "probe.msgpack")
            procs.append(probe.proc)
            return asyncio.run(measure(probe, router, data_port, seconds, bodies, rate))
        finally:
            for p in reversed(procs):
                p.terminate()
                p.wait(10)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--bodies", default="4,10", help="Comma-separated rigid-body counts.")
    ap.add_argument("--rate", type=float, default=120.0)
    ap.add_argument("--probe", nargs=3, help=argparse.SUPPRESS)  # ROUTER_PORT BODIES OUT
    args = ap.parse_args()
    if args.probe:
        return run_probe(int(args.probe[0]), int(args.probe[1]), Path(args.probe[2]))
    load = os.getloadavg()
    phases = [run_phase(int(b), args.seconds, args.rate) for b in args.bodies.split(",")]
    ms = 1000.0
    rows = []
    ok = True
    for ph in phases:
        if not ph.latency[("probe process", FRAME)]:
            print(f"{ph.bodies} bodies: no pose measured")
            return 1
        for (where, what), values in sorted(
            ph.latency.items(), key=lambda kv: kv[0][0] != "probe process"
        ):
            p50, p99, top = (percentile(values, 50), percentile(values, 99), max(values))
            rows.append(
                f"| {ph.bodies} | {where} | {what} | {p50 * ms:.3f} | {p99 * ms:.3f} "
                f"| {top * ms:.3f} | {len(values)} |"
            )
            print(
                f"{ph.bodies} bodies, {where}, {what}: p50 {p50 * ms:.3f} ms, "
                f"p99 {p99 * ms:.3f} ms, max {top * ms:.3f} ms"
            )
        ok = ok and percentile(ph.latency[("probe process", FRAME)], 99) * ms <= TARGET_P99_MS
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
        "emitter. Each subscriber takes what an agent takes: the pose frame (every robot in one "
        "sample, put first) and the per-robot pose of the robot put last. Latency from just "
        "before `sendto` to the sample's arrival, through the router, on the shared monotonic "
        "clock: in a probe process that only records each sample in a plain Zenoh callback "
        "(Zenoh out, as a subscriber receives it), and in an asyncio handler behind "
        "swarm.bus's hand-off in the sending process (what an agent's loop sees; the hand-off "
        "and the sender's work on the same GIL are the subscriber's cost). "
        f"Python {platform.python_version()} on {platform.machine()}, {os.cpu_count()} cores, "
        f"load average {load[0]:.2f} before and {os.getloadavg()[0]:.2f} after the run.",
        "",
        "| bodies | measured in | sample | p50 (ms) | p99 (ms) | max (ms) | samples |",
        "| ---: | --- | --- | ---: | ---: | ---: | ---: |",
        *rows,
        "",
        "| bodies | frames sent | both samples arrived | bridge's own share p50 (ms) | p99 (ms) |",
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
        f"Target: p99 <= {TARGET_P99_MS} ms from UDP in to Zenoh out for a frame's poses, "
        "judged on the pose frame in the probe process (an agent reads every robot from it, "
        "and its own pose from whichever of the two samples comes first): "
        f"{'met' if ok else 'NOT met'} on this run.",
        "",
    ]
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text("\n".join(lines))
    print(f"wrote {RESULT}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
