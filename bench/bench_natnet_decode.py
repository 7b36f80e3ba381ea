"""Decode throughput of a NatNet 3.x frame with 10 rigid bodies (target: >= 20 000 frames/s).

Run: `python bench/bench_natnet_decode.py`; prints the figures and writes
bench/results/natnet_decode.md. One process, one core, best of several timed runs.
"""

from __future__ import annotations

import math
import os
import platform
import sys
import time
from pathlib import Path

from mocap_bridge.natnet import (
    FrameOfData,
    LabeledMarker,
    MarkerSet,
    NatNetVersion,
    RigidBody,
    decode_packet,
    encode_packet,
)

TARGET_FPS = 20_000
RESULT = Path(__file__).resolve().parent / "results" / "natnet_decode.md"


def frame(bodies: int, markers_per_body: int) -> FrameOfData:
    rbs = []
    labeled = []
    sets = []
    for i in range(1, bodies + 1):
        yaw = 0.3 * i
        rbs.append(
            RigidBody(
                i,
                (0.4 * i, 0.12, -0.3 * i),
                (0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)),
                0.0004,
                1,
            )
        )
        pts = tuple((0.4 * i + 0.01 * k, 0.15, -0.3 * i) for k in range(markers_per_body))
        if pts:
            sets.append(MarkerSet(f"tb3_{i}", pts))
        labeled += [
            LabeledMarker((i << 16) | (k + 1), p, 0.014, 10, 0.0003) for k, p in enumerate(pts)
        ]
    return FrameOfData(
        frame_number=162734,
        marker_sets=tuple(sets),
        rigid_bodies=tuple(rbs),
        labeled_markers=tuple(labeled),
        timestamp=1356.1166666666666,
        stamp_camera_mid_exposure=1416497730518,
        stamp_data_received=1416497745808,
        stamp_transmit=1416497748722,
        params=0,
    )


def measure(packet: bytes, version: NatNetVersion, seconds: float = 1.0) -> float:
    """Frames per second, the best of five runs of about `seconds / 5` each."""
    best = 0.0
    n = 2000
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            decode_packet(packet, version)
        dt = time.perf_counter() - t0
        best = max(best, n / dt)
        n = max(2000, int(best * seconds / 5))
    return best


def main() -> int:
    v = NatNetVersion(3, 0)
    cases = [
        ("10 rigid bodies (rigid bodies only)", frame(10, 0)),
        ("10 rigid bodies + 4 markers each (markersets and labeled markers)", frame(10, 4)),
    ]
    rows = []
    for label, f in cases:
        packet = encode_packet(f, v)
        assert encode_packet(decode_packet(packet, v), v) == packet
        fps = measure(packet, v)
        rows.append((label, len(packet), fps))
        print(f"{label}: {len(packet)} bytes, {fps:,.0f} frames/s, {1e6 / fps:.1f} us/frame")
    ok = rows[0][2] >= TARGET_FPS
    lines = [
        "# NatNet decode throughput",
        "",
        f"`python bench/bench_natnet_decode.py` - NatNet 3.0 frames, one core, "
        f"Python {platform.python_version()} on {platform.machine()}, best of 5 runs, "
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores.",
        "",
        "| frame | bytes | frames/s | us/frame |",
        "| --- | ---: | ---: | ---: |",
        *[f"| {label} | {size} | {fps:,.0f} | {1e6 / fps:.1f} |" for label, size, fps in rows],
        "",
        f"Target: >= {TARGET_FPS:,} frames/s for the 10-rigid-body frame: "
        f"{'met' if ok else 'NOT met'}.",
        "",
    ]
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text("\n".join(lines))
    print(f"wrote {RESULT}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
